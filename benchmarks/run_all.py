"""Run the benchmarks, save their figures and write docs/benchmarks.md (``make bench``).

Tests never time anything; speed and accuracy figures are measured here. Every
``benchmarks/bench_*.py`` is discovered automatically and run in name order. A bench module
exposes ``main() -> dict`` (``run() -> dict`` is accepted too) and returns its figures:
numbers, strings, booleans, lists and nested dicts of them. A bench that fails is reported
and the others still run; the exit code is then 1.

The figures go to ``benchmarks/results.json`` (merged with earlier runs, so that a run of a
few benches keeps the others' figures, each with its own date), and ``docs/benchmarks.md`` is
rendered from that file, one section per bench, both written atomically.

Usage::

    python benchmarks/run_all.py                  # every bench
    python benchmarks/run_all.py forward modal    # some (``bench_`` prefix optional)
    python benchmarks/run_all.py --list           # what would run
    python benchmarks/run_all.py --docs-only      # re-render docs/benchmarks.md
"""

from __future__ import annotations

import argparse
import datetime as dt
import importlib.util
import json
import logging
import math
import os
import platform
import sys
import time
import traceback
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
RESULTS = HERE / "results.json"
DOCS = ROOT / "docs" / "benchmarks.md"
ENTRY_POINTS = ("main", "run")  # the bench convention is main(); run() is accepted too
_SIGNIFICANT = 4  # digits shown in docs/benchmarks.md
_MAX_LIST = 12  # list entries shown in one table cell


def discover(folder: Path | None = None) -> list[str]:
    """Names of the bench modules in ``folder`` (default: this one), ``bench_*.py``, sorted."""
    return sorted(p.stem for p in (folder or HERE).glob("bench_*.py"))


def _load(name: str, folder: Path | None = None):
    """Import ``folder/<name>.py`` as a fresh module."""
    folder = folder or HERE
    spec = importlib.util.spec_from_file_location(name, folder / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _entry_point(module):
    """The bench's ``main`` (or ``run``) function."""
    for attr in ENTRY_POINTS:
        fn = getattr(module, attr, None)
        if callable(fn):
            return fn
    raise AttributeError(f"{module.__name__} defines neither main() nor run()")


def _summary(module) -> str:
    """First line of the bench's docstring."""
    doc = (module.__doc__ or "").strip()
    return doc.splitlines()[0].strip() if doc else ""


def _jsonable(value):
    """``value`` with numpy scalars/arrays as Python numbers/lists and NaN/inf as None."""
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if hasattr(value, "tolist") and not isinstance(value, (str, bytes)):  # numpy
        return _jsonable(value.tolist())
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if value is None or isinstance(value, (bool, int, float, str)):
        return value
    return str(value)


def run_bench(name: str, folder: Path | None = None) -> dict:
    """Run one bench; return its entry (status, seconds, finished_utc, summary, figures)."""
    t0 = time.perf_counter()
    entry: dict = {"status": "ok"}
    try:
        module = _load(name, folder)
        entry["summary"] = _summary(module)
        figures = _entry_point(module)()
        if not isinstance(figures, dict):
            raise TypeError(f"{name} returned {type(figures).__name__}, not a dict")
        entry["figures"] = _jsonable(figures)
    except (Exception, SystemExit) as exc:  # report and go on: one broken bench hides no other
        entry["status"] = "failed"
        entry["error"] = f"{type(exc).__name__}: {exc}"
        traceback.print_exc()
    entry["seconds"] = round(time.perf_counter() - t0, 2)
    entry["finished_utc"] = dt.datetime.now(dt.UTC).strftime("%Y-%m-%d %H:%M UTC")
    return entry


def _machine() -> dict:
    """Where the figures were measured (timings depend on it)."""
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else None
    import numpy

    return {"python": platform.python_version(), "numpy": numpy.__version__,
            "platform": platform.platform(terse=True), "cpus": os.cpu_count(),
            "omp_num_threads": os.environ.get("OMP_NUM_THREADS", "unset"),
            "load_average_1min": None if load is None else round(load, 2)}


def load_results(path: Path | None = None) -> dict:
    """The saved results (``{"benches": {name: entry}}``), empty if none or unreadable."""
    path = path or RESULTS
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return {"benches": {}}
    if not isinstance(data, dict) or not isinstance(data.get("benches"), dict):
        return {"benches": {}}  # an older layout: start afresh
    return data


# ---------------------------------------------------------------------------
# Markdown
# ---------------------------------------------------------------------------
def _scalar(value) -> bool:
    """Whether ``value`` fits in one table cell as it is."""
    return value is None or isinstance(value, (bool, int, float, str))


def _cell(value) -> str:
    """One table cell: numbers to 4 significant digits, short lists inline."""
    if value is None:
        text = "–"
    elif isinstance(value, bool):
        text = "yes" if value else "no"
    elif isinstance(value, int):
        text = str(value)
    elif isinstance(value, float):
        text = f"{value:.{_SIGNIFICANT}g}"
    elif isinstance(value, list):
        shown = ", ".join(_cell(v) for v in value[:_MAX_LIST])
        text = shown + (f", … ({len(value)} values)" if len(value) > _MAX_LIST else "")
    elif isinstance(value, dict):
        text = "; ".join(f"{k}: {_cell(v)}" for k, v in value.items())
    else:
        text = str(value)
    return text.replace("|", "\\|").replace("\n", " ")


def _flatten(value, prefix: str = ""):
    """(dotted key, cell value) pairs of a nested dict; lists of dicts get [i] keys."""
    if isinstance(value, dict):
        for key, item in value.items():
            yield from _flatten(item, f"{prefix}.{key}" if prefix else str(key))
    elif isinstance(value, list) and value and all(isinstance(v, dict) for v in value):
        for i, item in enumerate(value):
            yield from _flatten(item, f"{prefix}[{i}]")
    else:
        yield prefix, value


def _pairs_table(pairs) -> list[str]:
    """A two-column figure | value table."""
    lines = ["| figure | value |", "|---|---|"]
    lines += [f"| {_cell(k)} | {_cell(v)} |" for k, v in pairs]
    return lines


def _matrix(block: dict) -> list[str] | None:
    """Rows = keys, columns = inner keys, when every value is a dict of scalars."""
    if not block or not all(isinstance(v, dict) and v and all(_scalar(x) for x in v.values())
                            for v in block.values()):
        return None
    columns: list[str] = []
    for inner in block.values():
        columns += [c for c in inner if c not in columns]
    lines = ["| | " + " | ".join(_cell(c) for c in columns) + " |",
             "|---|" + "---|" * len(columns)]
    for row, inner in block.items():
        lines.append(f"| {_cell(row)} | "
                     + " | ".join(_cell(inner.get(c)) if c in inner else "" for c in columns)
                     + " |")
    return lines


def _figures_markdown(figures: dict) -> list[str]:
    """Tables for one bench: its top-level scalars, then one sub-table per nested block."""
    lines: list[str] = []
    flat = [(k, v) for k, v in figures.items() if not isinstance(v, dict)]
    if flat:
        lines += _pairs_table(flat) + [""]
    for key, block in figures.items():
        if not isinstance(block, dict):
            continue
        lines += [f"**{_cell(key)}**", ""]
        lines += (_matrix(block) or _pairs_table(_flatten(block))) + [""]
    return lines


def render_markdown(results: dict, names: list[str]) -> str:
    """docs/benchmarks.md from the saved results; ``names`` are every discovered bench."""
    benches = results.get("benches", {})
    lines = ["# Benchmarks", "",
             "Generated by `make bench` (`benchmarks/run_all.py`) from "
             "`benchmarks/results.json`; do not edit by hand. Timings depend on the machine "
             "and its load at the time, which each section states. Accuracy figures come from "
             "SYNTHETIC data made by seeded generators.", ""]
    for name in sorted(set(names) | set(benches)):
        entry = benches.get(name)
        lines += [f"## {name}", ""]
        if entry is None:
            lines += ["Not measured yet: run `make bench`.", ""]
            continue
        if entry.get("summary"):
            lines += [entry["summary"], ""]
        machine = entry.get("machine") or {}
        where = ", ".join(f"{k} {v}" for k, v in machine.items())
        lines += [f"Measured {entry.get('finished_utc', '?')} in {entry.get('seconds', '?')} s"
                  + (f" ({where})." if where else "."), ""]
        if name not in names:
            lines += ["(This bench no longer exists; its last figures are kept.)", ""]
        if entry.get("status") != "ok":
            lines += [f"**Failed:** `{_cell(entry.get('error', 'unknown error'))}`", ""]
            if entry.get("figures"):
                lines += ["Last successful figures:", ""]
        figures = entry.get("figures")
        if isinstance(figures, dict) and figures:
            lines += _figures_markdown(figures)
    return "\n".join(lines).rstrip() + "\n"


def write_outputs(results: dict, names: list[str], results_path: Path | None = None,
                  docs_path: Path | None = None) -> None:
    """Save ``results`` to ``results_path`` and render ``docs_path`` from that file."""
    from estimator.atomic import write_text_atomic

    results_path, docs_path = results_path or RESULTS, docs_path or DOCS
    write_text_atomic(results_path, json.dumps(results, indent=2, allow_nan=False) + "\n")
    saved = load_results(results_path)  # the docs show exactly what the file holds
    write_text_atomic(docs_path, render_markdown(saved, names))


def _resolve(requested: list[str], available: list[str]) -> list[str]:
    """Bench names from the command line, with or without the ``bench_`` prefix."""
    out = []
    for item in requested:
        name = item if item.startswith("bench_") else f"bench_{item}"
        name = name.removesuffix(".py")
        if name not in available:
            raise SystemExit(f"run_all: no benchmarks/{name}.py (have: "
                             f"{', '.join(available) or 'none'})")
        out.append(name)
    return out


def _run_benches(names: list[str], available: list[str], results: dict) -> list[str]:
    """Run ``names`` in order into ``results``, saving after each; return the failed ones."""
    failed = []
    machine = _machine()
    t_all = time.perf_counter()
    for i, name in enumerate(names, 1):
        print(f"\n=== [{i}/{len(names)}] {name} ===", flush=True)
        entry = run_bench(name)
        entry["machine"] = machine
        if entry["status"] != "ok":
            failed.append(name)
            old = results["benches"].get(name, {})
            if old.get("figures"):
                entry["figures"] = old["figures"]  # keep the last good figures, marked
            print(f"--- {name} FAILED after {entry['seconds']:.1f} s: {entry['error']}",
                  flush=True)
        else:
            print(f"--- {name}: {entry['seconds']:.1f} s (total "
                  f"{time.perf_counter() - t_all:.0f} s)", flush=True)
        results["benches"][name] = entry
        write_outputs(results, available)  # after every bench: nothing lost on a crash
    return failed


def main(argv=None) -> int:
    """Run the requested benches (default all); return 1 if any failed."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("benches", nargs="*", help="bench names (default: all)")
    parser.add_argument("--list", action="store_true", help="list the benches and exit")
    parser.add_argument("--docs-only", action="store_true",
                        help="re-render docs/benchmarks.md from results.json, run nothing")
    args = parser.parse_args(argv)
    available = discover()
    if args.list:
        print("\n".join(available))
        return 0
    names = _resolve(args.benches, available) if args.benches else available
    results = load_results()
    failed: list[str] = []
    if not args.docs_only:
        # Quality warnings (e.g. half-power on short records) are part of what is measured;
        # one line per trial would bury the figures.
        loggers = [logging.getLogger(n) for n in ("estimator", "calibration")]
        levels = [lg.level for lg in loggers]
        for lg in loggers:
            lg.setLevel(logging.ERROR)
        try:
            failed = _run_benches(names, available, results)
        finally:
            for lg, level in zip(loggers, levels, strict=True):
                lg.setLevel(level)
    write_outputs(results, available)
    print(f"\nfigures saved to {RESULTS}; tables in {DOCS}")
    if failed:
        print(f"FAILED: {', '.join(failed)}")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
