"""Validation in worlds the likelihood does not assume (issue 11): the measured table.

For every world of :data:`estimator.sim.worlds.WORLDS` (all SYNTHETIC, seeded): a Monte Carlo
of ``--n-mc`` bolts gives the world-optimal estimators (all modes; mode 1 only). Two rows per
world, scored on the same ``--n-test`` new bolts x ``--taps`` taps (paired):

- ``calibrate_population``: the estimator calibrated on 5 training bolts of the world (16
  levels 0.5-40 kN, modes 1-3 and mode-1 damping) by the hierarchical fit the shipped
  configs use (``--standin`` for the old labelled stand-in instead);
- ``oracle``: the world's own Monte Carlo population (the likelihood's efficiency alone).

Coverage is given with its standard error clustered by test bolt (the taps of one bolt share
its offset). Times are CPU time of this process (``time.process_time``).

Learning curve (finite-sample against structural loss of the population fit): ``--train-bolts
5 10 20`` gives one calibrated row per number of training bolts, scored on the same test bolts
and taps (the test stream of the seed does not depend on it); ``--worlds A B ...`` (or
``--world A --world B``) restricts the worlds. The world-optimal Gaussian of a world is made
once and shared by its rows.

Run: ``python benchmarks/bench_worlds.py [--n-mc 400] [--n-test 12] [--taps 12] [--standin]
[--world NAME | --worlds NAME ...] [--train-bolts N ...] [--write FILE] [--json]``;
``make bench`` runs it through ``run_all.py`` (``main()`` returns the figures).
"""
from __future__ import annotations

import argparse
import json
import logging
import sys
import time
from pathlib import Path

import numpy as np

_HEADER = ("| world | population | taps | 90 % coverage | RMSE kN | / opt. all | / opt. mode 1 "
           "| / own mode 1 | width / opt. | false alarms | damping x5 flagged |\n"
           "|---|---|---|---|---|---|---|---|---|---|---|")
_LABEL = {"calibrate_population": "5 bolts", "oracle": "oracle", "stand-in": "stand-in"}


def _label(s: dict) -> str:
    """Row label: ``N bolts`` for a calibrated row (its number of training bolts)."""
    if s["method"] in ("calibrate_population", "stand-in") and "n_train" in s:
        if s["method"] == "calibrate_population":
            return f"{s['n_train']} bolts"
        return "stand-in" if s["n_train"] == 5 else f"stand-in, {s['n_train']} bolts"
    return _LABEL.get(s["method"], s["method"])


def _row(s: dict) -> str:
    return (f"| {s['world']} | {_label(s)} | {s['taps']} | "
            f"{100 * s['coverage90']:.0f} ± {100 * s['coverage90_se']:.0f} % | "
            f"{s['rmse_kN']:.3f} | {s['ratio_opt_all']:.2f} | {s['ratio_opt_mode1']:.2f} | "
            f"{s['ratio_own_mode1']:.2f} | {s['width_ratio_opt_all']:.2f} | "
            f"{100 * s['false_alarms']:.0f} % | {100 * s['damping5_flagged']:.0f} % |")


def run(n_mc=400, n_test=12, taps=12, seed=20261216, calibration=True, worlds=None,
        oracle=True, calibrated=True, train_bolts=(5,), cross_validate=False) -> list[dict]:
    """Evaluate every world; return one summary dict per (world, population) row.

    ``train_bolts``: numbers of training bolts, one calibrated row each (same test bolts and
    taps: ``evaluate_world`` draws them from their own stream of the seed).
    ``cross_validate``: the calibrated rows cross-validated and scored through their
    higher-mode gate (``calibrate-bolt --cross-validate``)."""
    from estimator.model.config import load_config
    from estimator.sim.worlds import WORLDS, evaluate_world

    base = load_config("M12x260")
    out = []
    names = list(worlds or WORLDS)
    for k, name in enumerate(names, 1):
        optimum = None
        cases = ([(False, n) for n in train_bolts] if calibrated else []) + (
            [(True, None)] if oracle else [])
        for use_oracle, n_train in cases:
            t0 = time.process_time()
            res = evaluate_world(WORLDS[name], base, rng=np.random.default_rng(seed),
                                 n_mc=n_mc, n_train=n_train or 5, n_test=n_test,
                                 taps_per_bolt=taps, use_calibration=calibration,
                                 oracle=use_oracle, optimum=optimum,
                                 cross_validate=cross_validate and not use_oracle)
            optimum = res.world_optimum
            s = res.summary()
            if not use_oracle:
                s["n_train"] = int(n_train)
            s["cpu_s"] = round(time.process_time() - t0, 1)
            if res.calibration is not None:
                cal = res.calibration
                s["calibration_wall_s"] = round(cal.elapsed_s, 1)
                s["random_effects"] = {k2: round(v, 6) for k2, v in cal.random_effects.items()}
                s["outliers"] = len(cal.outliers)
            out.append(s)
            print(f"[{k}/{len(names)}] " + _row(s), f"({s['cpu_s']:.0f} s CPU)",
                  file=sys.stderr, flush=True)
    return out


def markdown(rows: list[dict], args) -> str:
    """The table and its legend as markdown."""
    from estimator.sim.worlds import WORLDS

    lines = [
        "## Validation in worlds the likelihood does not assume (SYNTHETIC)",
        "",
        f"Generated by `python benchmarks/bench_worlds.py --n-mc {args.n_mc} --n-test "
        f"{args.n_test} --taps {args.taps}{' --standin' if args.standin else ''}"
        + ("" if list(args.train_bolts) == [5] else
           " --train-bolts " + " ".join(map(str, args.train_bolts))) + "` "
        "(bolt type M12x260, seed 20261216). Each world draws bolts with the project's beam "
        "solver; the world-optimal estimators come from a Monte Carlo of "
        f"{args.n_mc} of the world's bolts (a Gaussian over ln f1, ln f2, ln f3, ln zeta1 at "
        "each tension, grid posterior). Both rows of a world estimate the same "
        f"{args.n_test} new bolts x {args.taps} taps (2-43 kN).",
        "",
        "Population `5 bolts`: `calibrate_population` (the hierarchical fit of the shipped "
        "configs) on 5 training bolts of the world, 16 levels (0.5-40 kN), modes 1-3 and "
        "mode-1 damping; `oracle`: the world's own Monte Carlo population (the likelihood's "
        "efficiency alone).",
        "",
        "Columns: 90 % coverage of the default estimate ± its standard error clustered by "
        "test bolt (target 85-95 %); its RMSE; RMSE over the world-optimal all-mode RMSE "
        "(goal <= 1.3), over the world-optimal mode-1 RMSE (goal <= 0.6 where the spread is "
        "mostly common-mode), over our own mode-1-only estimate (`--lowest-mode-only`; never "
        "worse: <= 1); mean 90 % width over the optimum's; model-check false alarms on valid "
        "taps (goal <= 5 %); share of the same taps with the damping ratio x 5 flagged "
        "`inconsistent` (goal 100 %).",
        "",
        _HEADER,
    ]
    lines += [_row(s) for s in rows]
    lines += ["", "Worlds:", ""]
    lines += [f"- `{w.name}`: {w.description}" for w in WORLDS.values()]
    return "\n".join(lines) + "\n"


def _parser():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--n-mc", type=int, default=400)
    p.add_argument("--n-test", type=int, default=12)
    p.add_argument("--taps", type=int, default=12)
    p.add_argument("--seed", type=int, default=20261216)
    p.add_argument("--standin", action="store_true",
                   help="the labelled stand-in population instead of calibrate_population")
    p.add_argument("--world", action="append", help="only this world (repeatable)")
    p.add_argument("--worlds", nargs="+", help="only these worlds")
    p.add_argument("--train-bolts", nargs="+", type=int, default=[5],
                   help="training bolts of the calibrated rows (learning curve: 5 10 20)")
    p.add_argument("--no-oracle", action="store_true")
    p.add_argument("--oracle-only", action="store_true", help="only the oracle rows")
    p.add_argument("--write", type=Path, help="write the markdown table to this file")
    p.add_argument("--json", action="store_true")
    p.add_argument("--cross-validate", action="store_true",
                   help="cross-validate each calibration and score through its higher-mode "
                        "gate, as calibrate-bolt --cross-validate and the pipeline do")
    return p


def main(argv=None) -> dict:
    """Run the benchmark and print the table; return the figures (``run_all`` convention:
    ``main()`` with no arguments runs the defaults)."""
    args = _parser().parse_args([] if argv is None else argv)
    logging.basicConfig(level=logging.ERROR)
    rows = run(args.n_mc, args.n_test, args.taps, seed=args.seed,
               calibration=not args.standin,
               worlds=(args.world or []) + (args.worlds or []) or None,
               oracle=not args.no_oracle, calibrated=not args.oracle_only,
               train_bolts=tuple(args.train_bolts), cross_validate=args.cross_validate)
    text = markdown(rows, args)
    print(json.dumps(rows, indent=1) if args.json else text)
    if args.write:
        from estimator.atomic import write_text_atomic

        write_text_atomic(args.write, text)
    return {"worlds": {f"{s['world']} / {_label(s)}":
                       {k: v for k, v in s.items() if k not in ("world", "random_effects")}
                       for s in rows}}


if __name__ == "__main__":
    main(sys.argv[1:])
