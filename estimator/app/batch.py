"""Many recordings: tightening sequences, batch folders, tracking, the results table.

- Files given together are one tightening sequence, in the order given.
- A folder is a batch: it is searched recursively, and every folder that holds recordings
  is one sequence, ordered by its ``manifest.csv`` (columns ``file`` and optionally
  ``step``) when it has one, else by a natural sort of the names.
- Files that share a manifest step are repeated taps of the same state: the tracker sees
  their inverse-variance combination.
- Every file gets its own random stream, derived from the seed and the file's name, so the
  results are identical for any number of parallel jobs.
"""

from __future__ import annotations

import logging
import math
import os
import re
import zlib
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from estimator.app.pipeline import EstimateOptions, SignalEstimate, estimate_file
from estimator.exceptions import BoltTensionError

__all__ = ["SIGNAL_EXTENSIONS", "SignalSequence", "SequenceResult", "discover_sequences",
           "run_sequences", "results_table", "combine_measurements", "natural_key"]

log = logging.getLogger(__name__)

SIGNAL_EXTENSIONS = (".wav", ".csv", ".txt", ".uff", ".unv")
MANIFEST_NAME = "manifest.csv"
RESULTS_COLUMNS = ["file", "sequence", "step", "frequency_hz", "frequency_std_hz",
                   "damping_ratio", "damping_ratio_std", "tension_kN_median",
                   "tension_kN_mean", "tension_kN_std", "tension_kN_ci90_low",
                   "tension_kN_ci90_high", "tracked_tension_kN", "tracked_tension_kN_std",
                   "filtered_tension_kN", "filtered_tension_kN_std", "status", "message"]


def natural_key(text: str):
    """Sort key that orders ``step_2`` before ``step_10``."""
    return [int(t) if t.isdigit() else t.lower() for t in re.split(r"(\d+)", text)]


@dataclass
class SignalSequence:
    """Recordings of one bolt in tightening order; ``steps[i]`` is the step of ``files[i]``."""

    name: str
    files: list[Path]
    steps: list[int]
    missing: list[str] = field(default_factory=list)


def _is_signal(path: Path) -> bool:
    name = path.name
    return (path.is_file() and not name.startswith(".") and name.lower() != MANIFEST_NAME
            and path.suffix.lower() in SIGNAL_EXTENSIONS and "tension_results" not in name)


def _read_manifest(folder: Path):
    import pandas as pd

    path = folder / MANIFEST_NAME
    try:
        table = pd.read_csv(path, comment="#", skipinitialspace=True)
    except (OSError, ValueError) as exc:
        raise BoltTensionError(f"{path}: cannot read the manifest ({exc})") from None
    if "file" not in table.columns:
        raise BoltTensionError(f"{path}: the manifest has no 'file' column")
    files = [str(f).strip() for f in table["file"]]
    if "step" in table.columns:
        steps = pd.to_numeric(table["step"], errors="coerce")
        if steps.isna().any():
            row = int(np.nonzero(steps.isna().to_numpy())[0][0]) + 2
            raise BoltTensionError(f"{path}: row {row}, column 'step': not a number")
        steps = [int(s) for s in steps]
    else:
        steps = list(range(1, len(files) + 1))
    return files, steps


def _folder_sequence(folder: Path, root: Path) -> SignalSequence | None:
    signals = sorted((p for p in folder.iterdir() if _is_signal(p)),
                     key=lambda p: natural_key(p.name))
    if not signals:
        return None
    name = str(folder.relative_to(root)) if folder != root else folder.name
    if (folder / MANIFEST_NAME).is_file():
        listed, steps = _read_manifest(folder)
        order = sorted(range(len(listed)), key=lambda i: (steps[i], i))
        files, out_steps, missing = [], [], []
        for i in order:
            path = folder / listed[i]
            if path.is_file():
                files.append(path)
                out_steps.append(steps[i])
            else:
                missing.append(listed[i])
        extra = [p for p in signals if p.name not in set(listed)]
        if extra:
            log.warning("%s: %d recordings not in the manifest are appended after it",
                        folder, len(extra))
            last = max(out_steps, default=0)
            files.extend(extra)
            out_steps.extend(range(last + 1, last + 1 + len(extra)))
        return SignalSequence(name, files, out_steps, missing)
    return SignalSequence(name, signals, list(range(1, len(signals) + 1)))


def discover_sequences(paths) -> list[SignalSequence]:
    """Turn command-line paths into tightening sequences.

    Parameters
    ----------
    paths : sequence of path
        Files (one sequence, in the order given) and folders (searched recursively; each
        folder holding recordings is one sequence).

    Raises
    ------
    BoltTensionError
        For a path that does not exist, or a folder without recordings.
    """
    files: list[Path] = []
    sequences: list[SignalSequence] = []
    for raw in paths:
        path = Path(raw)
        if path.is_dir():
            found = []
            for folder, dirs, _ in os.walk(path):
                dirs[:] = sorted((d for d in dirs if not d.startswith(".")), key=natural_key)
                seq = _folder_sequence(Path(folder), path)
                if seq is not None:
                    found.append(seq)
            if not found:
                raise BoltTensionError(
                    f"{path}: no recordings found (looked for {', '.join(SIGNAL_EXTENSIONS)} "
                    "files, recursively)")
            sequences.extend(found)
        elif path.exists():
            files.append(path)
        else:
            raise BoltTensionError(f"{path}: no such file or folder")
    if files:
        name = "files" if len(files) > 1 else files[0].stem
        sequences.insert(0, SignalSequence(name, files, list(range(1, len(files) + 1))))
    return sequences


def _file_rng(seed: int, name: str) -> np.random.Generator:
    return np.random.default_rng([seed, zlib.crc32(name.encode("utf-8"))])


# --- worker side -----------------------------------------------------------------------
_WORKER: dict = {}


def _init_worker(bolt_source, options, seed, plot_dir):
    from estimator.model.bolt import load_bolt

    _WORKER.update(bolt=load_bolt(bolt_source), options=options, seed=seed, plot_dir=plot_dir)
    logging.getLogger("estimator").setLevel(logging.ERROR)


def _work(task):
    index, path, display = task
    bolt, options = _WORKER["bolt"], _WORKER["options"]
    est = estimate_file(path, bolt, rng=_file_rng(_WORKER["seed"], display), options=options,
                        display_name=display)
    if _WORKER.get("plot_dir") is not None and est.ok:
        from estimator.app.plots import plot_spectrum

        try:
            plot_spectrum(est, Path(_WORKER["plot_dir"]) / f"spectrum_{_slug(display)}.png")
        except (OSError, ValueError) as exc:  # a plot never costs the result
            est.warnings.append(f"spectrum plot not written: {exc}")
    est.recording = None  # keep results small across processes
    return index, est


def _slug(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9._-]+", "_", text).strip("_") or "signal"


# --- tracking ------------------------------------------------------------------------------
def combine_measurements(measurements):
    """Inverse-variance combination of repeated measurements of the same mode.

    The measurement variances shrink; the model discrepancy, added later by the tracker,
    does not (it is common to all taps of one state).
    """
    from estimator.inference.inversion import ModalMeasurement

    by_mode: dict[int, list] = {}
    for m in measurements:
        by_mode.setdefault(m.mode, []).append(m)
    out = []
    for mode, group in sorted(by_mode.items()):
        if len(group) == 1:
            out.append(group[0])
            continue
        w = np.array([1 / m.frequency_std_hz**2 for m in group])
        f = float(np.sum(w * [m.frequency_hz for m in group]) / w.sum())
        f_std = float(1 / math.sqrt(w.sum()))
        damped = [m for m in group if m.damping_ratio is not None and m.damping_ratio > 0
                  and m.damping_ratio_std]
        zeta = zeta_std = None
        if damped:
            lw = np.array([(m.damping_ratio / m.damping_ratio_std) ** 2 for m in damped])
            ln = float(np.sum(lw * [math.log(m.damping_ratio) for m in damped]) / lw.sum())
            zeta = math.exp(ln)
            zeta_std = zeta / math.sqrt(lw.sum())
        out.append(ModalMeasurement(mode=mode, frequency_hz=f, frequency_std_hz=f_std,
                                    damping_ratio=zeta, damping_ratio_std=zeta_std))
    return out


def default_increment_scale(estimates: list[SignalEstimate], tension_range_N) -> float:
    """Tracker increment scale (N) from a sequence's successful per-step estimates; see
    :func:`estimator.inference.tracking.increment_scale_from_estimates`."""
    from estimator.inference.tracking import increment_scale_from_estimates

    ok = [e for e in estimates if e.ok]
    return increment_scale_from_estimates([e.posterior.median_N for e in ok],
                                          [e.posterior.std_N for e in ok], tension_range_N,
                                          steps=[e.step for e in ok])


@dataclass
class SequenceResult:
    """Estimates of one sequence, with the tracked tension when it has two or more steps."""

    sequence: SignalSequence
    estimates: list[SignalEstimate]
    track: object = None
    track_steps: list[int] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)


def _track(seq_result: SequenceResult, bolt, options: EstimateOptions, increment_scale_N,
           monotone: bool):
    from estimator.inference.tracking import track_tension

    ests = seq_result.estimates
    steps = sorted({e.step for e in ests})
    items = []
    for s in steps:
        meas = [m for e in ests if e.step == s and e.ok for m in e.measurements]
        items.append(combine_measurements(meas) if meas else None)
    if sum(it is not None for it in items) < 2:
        return
    scale = (increment_scale_N if increment_scale_N is not None
             else default_increment_scale(ests, bolt.tension_range_N))
    track = track_tension(bolt, items, increment_scale_N=scale, monotone=monotone,
                          use_damping=options.use_damping)
    seq_result.track = track
    seq_result.track_steps = steps
    seq_result.warnings.extend(track.warnings)
    for e in ests:
        i = steps.index(e.step)
        e.tracked = {"mean": track.smoothed_mean_N[i] / 1e3, "std": track.smoothed_std_N[i] / 1e3,
                     "filtered_mean": track.filtered_mean_N[i] / 1e3,
                     "filtered_std": track.filtered_std_N[i] / 1e3}


def run_sequences(sequences: list[SignalSequence], bolt_source, *, options: EstimateOptions,
                  seed: int = 0, jobs: int = 1, plot_dir=None, progress=None,
                  increment_scale_N=None, monotone: bool = True) -> list[SequenceResult]:
    """Estimate every recording of every sequence, then track each sequence.

    Parameters
    ----------
    sequences : list of SignalSequence
        From :func:`discover_sequences`.
    bolt_source : str, path or BoltConfig
        What :func:`estimator.load_bolt` takes (workers load it themselves).
    options : EstimateOptions
        Pipeline options.
    seed : int
        Base seed; each file's stream is derived from it and the file's name.
    jobs : int
        Worker processes (1: in this process).
    plot_dir : path, optional
        Write a spectrum plot per signal there.
    progress : callable, optional
        ``progress(iterable, total) -> iterable`` wrapper (a progress bar).
    increment_scale_N : float, optional
        Tracker increment scale (N); default from each sequence (see
        :func:`default_increment_scale`).
    monotone : bool
        Use the tightening-only (half-normal increment) prior in the tracker.
    """
    from estimator.model.bolt import load_bolt

    tasks = []
    for si, seq in enumerate(sequences):
        for fi, path in enumerate(seq.files):
            tasks.append(((si, fi), path, _display_name(path)))
    results: dict = {}
    wrap = progress or (lambda it, total: it)
    if jobs > 1 and len(tasks) > 1:
        with ProcessPoolExecutor(max_workers=jobs, initializer=_init_worker,
                                 initargs=(bolt_source, options, seed, plot_dir)) as pool:
            for key, est in wrap(pool.map(_work, tasks, chunksize=1), len(tasks)):
                results[key] = est
    else:
        _init_worker(bolt_source, options, seed, plot_dir)
        for task in wrap(tasks, len(tasks)):
            key, est = _work(task)
            results[key] = est
    bolt = load_bolt(bolt_source)
    out = []
    for si, seq in enumerate(sequences):
        ests = [results[(si, fi)] for fi in range(len(seq.files))]
        for est, step in zip(ests, seq.steps, strict=True):
            est.step = step
        for name in seq.missing:
            ests.append(SignalEstimate(file=str(Path(seq.name) / name), bolt=bolt.name,
                                       status="error",
                                       message=f"{name}: listed in the manifest but missing"))
        res = SequenceResult(seq, ests)
        if len(seq.files) > 1:
            _track(res, bolt, options, increment_scale_N, monotone)
        out.append(res)
    return out


def _display_name(path: Path) -> str:
    try:
        return os.path.relpath(path)
    except ValueError:
        return str(path)


def _finite_or_none(value):
    """``value`` as float, or None when it is not finite (an empty CSV cell)."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        return None
    return v if math.isfinite(v) else None


def results_table(results: list[SequenceResult]):
    """One row per signal with the columns of :data:`RESULTS_COLUMNS` (tension in kN)."""
    import pandas as pd

    rows = []
    for res in results:
        for e in res.estimates:
            row = dict.fromkeys(RESULTS_COLUMNS)
            row.update(file=e.file, sequence=res.sequence.name, step=e.step, status=e.status,
                       message=e.message)
            if e.ok:
                m, p = e.mode, e.posterior
                row.update(frequency_hz=m.frequency_hz, frequency_std_hz=m.frequency_std_hz,
                           damping_ratio=m.damping_ratio,
                           damping_ratio_std=m.damping_ratio_std,
                           tension_kN_median=p.median_N / 1e3, tension_kN_mean=p.mean_N / 1e3,
                           tension_kN_std=p.std_N / 1e3,
                           tension_kN_ci90_low=p.ci90_N[0] / 1e3,
                           tension_kN_ci90_high=p.ci90_N[1] / 1e3)
            if e.tracked is not None:
                row.update(tracked_tension_kN=e.tracked["mean"],
                           tracked_tension_kN_std=e.tracked["std"],
                           filtered_tension_kN=e.tracked["filtered_mean"],
                           filtered_tension_kN_std=e.tracked["filtered_std"])
            rows.append({k: (_finite_or_none(v) if isinstance(v, float) else v)
                         for k, v in row.items()})
    return pd.DataFrame(rows, columns=RESULTS_COLUMNS)
