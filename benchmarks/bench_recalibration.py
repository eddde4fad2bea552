"""Honesty of a type recalibrated on fresh training draws (issue 11): tracking and per-step.

One calibration is one draw of 5 training bolts, and its error is common to every sequence
tracked with it: a Monte Carlo of 30 sequences on one calibration measures that draw, not the
method. Here each shipped type is recalibrated on ``DRAWS`` fresh SYNTHETIC training sets
(``scripts/make_training_data.py`` with seeds ``[draw, type index]``; the shipped set is the
draw ``20240611``) with :func:`calibration.population.calibrate_population`, and each result
is scored on new bolts of the same physical population (their own E, rho, l, d, boundary and
damping coefficients, solved with the beam model; :func:`estimator.sim.bolt_sequences.
physical_sequence`): 30 tightening sequences x 10 steps, mode 1 and its damping, and modes
1-3 with the damping.

Per draw and observable set: the smoothed NEES averaged over the sequences at each step
(its 99 % band for 30 sequences is 0.46-1.79), the steps flagged ``inconsistent`` (valid taps:
false alarms), the smoothed and per-step RMSE (kN), and the per-step 90 % coverage (all steps
and the first two, about 1.3 and 5 kN).

Each draw is also cross-validated (:func:`calibration.cross_validation.cross_validate`, as
``calibrate-bolt --cross-validate``). Its gate ``higher_modes_from_kN`` is scored as the
signal pipeline applies it: modes 1-3 with mode 1 alone below the gate
(:func:`estimator.sim.bolt_sequences.gated_sequence`), tracked and per step.

Run as a script (``python benchmarks/bench_recalibration.py [--draws 1 2 3]``); :func:`main`
returns the figures.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import logging  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
BOLTS = ("M12x260", "M12x140")
DRAWS = (1, 2, 3)
SHIPPED_DRAW = 20240611  # scripts/make_training_data.SEED: the shipped training sets
N_SEQUENCES, N_STEPS = 30, 10
MC_SEED = 20261216


def _training(name: str, draw: int, folder: Path):
    """The SYNTHETIC training set of ``name`` for training draw ``draw`` (TrainingData),
    written to ``folder`` by the generator of the shipped sets."""
    sys.path.insert(0, str(ROOT / "scripts"))
    try:
        import make_training_data as make
    finally:
        sys.path.pop(0)
    from calibration.data import read_training_csv
    from calibration.synthetic import CAPTION

    index = list(CAPTION).index(name)
    path = folder / f"{name}-draw{draw}.csv"
    path.write_text(make.make_training_csv(name, np.random.default_rng([draw, index])))
    return read_training_csv(path)


def _score(bolt, n_modes: int, gated: bool = False) -> dict:
    """Tracker and per-step figures of one calibrated type on new physical bolts (with the
    higher-mode gate of the signal pipeline when ``gated``)."""
    from estimator.sim.bolt_sequences import (
        gated_sequence,
        physical_sequence,
        simulate_sequences,
    )

    res, tracks = simulate_sequences(bolt, N_SEQUENCES, rng=np.random.default_rng(MC_SEED),
                                     sequence=gated_sequence if gated else physical_sequence,
                                     n_modes=n_modes)
    nees = res.nees_smoothed.mean(axis=0)
    rmse = res.rmse_kN()
    return {"nees_per_step": [round(float(v), 2) for v in nees],
            "nees_max": round(float(nees.max()), 2), "nees_mean": round(float(nees.mean()), 2),
            "flags": int(sum(s == "inconsistent" for t in tracks for s in t.step_status)),
            "smoothed_rmse_kN": round(rmse["smoothed"], 3),
            "step_rmse_kN": round(rmse["step"], 3)}


def _coverage(bolt, n_modes: int, gated: bool = False) -> dict:
    """90 % coverage of the per-step grid posterior on 300 taps of new physical bolts: all
    steps and the first two (about 1.3 and 5 kN)."""
    from estimator.sim.bolt_sequences import step_coverage90

    hit, _ = step_coverage90(bolt, N_SEQUENCES, rng=np.random.default_rng(MC_SEED + 1),
                             n_steps=N_STEPS, n_modes=n_modes, gate_higher_modes=gated)
    return {"step_coverage90": round(float(hit.mean()), 3),
            "step_coverage90_first_two": [round(float(v), 3) for v in hit[:, :2].mean(axis=0)]}


def run(draws=DRAWS, bolts=BOLTS) -> dict:
    """Figures per type and draw (see the module docstring)."""
    import tempfile

    import estimator
    from calibration.cross_validation import cross_validate
    from calibration.population import calibrate_population
    from estimator.model.bolt import BoltModel

    logging.getLogger("estimator").setLevel(logging.ERROR)
    logging.getLogger("calibration").setLevel(logging.ERROR)
    out = {}
    jobs = [(name, d) for name in bolts for d in (*draws, SHIPPED_DRAW)]
    for k, (name, draw) in enumerate(jobs, start=1):
        config = estimator.load_bolt(name).config
        t0 = time.perf_counter()
        with tempfile.TemporaryDirectory() as tmp:
            data = _training(name, draw, Path(tmp))
        cal = calibrate_population(config, data, rng=np.random.default_rng(0))
        seconds = time.perf_counter() - t0
        bolt = BoltModel(cal.config)
        row = {"calibration_s": round(seconds, 1)}
        for n_modes in (1, 3):
            row[f"modes_{n_modes}"] = {**_score(bolt, n_modes), **_coverage(bolt, n_modes)}
        # calibrate-bolt --cross-validate: the gate, and modes 1-3 through it
        cv = cross_validate(config, data, rng=np.random.default_rng(1))
        gated = BoltModel(cv.apply(cal.config))
        row["higher_modes_from_kN"] = cv.to_dict()["higher_modes_from_kN"]
        row["modes_3_gated"] = {**_score(gated, 3, gated=True), **_coverage(gated, 3, True)}
        out.setdefault(name, {})["shipped" if draw == SHIPPED_DRAW else f"draw_{draw}"] = row
        print(f"[{k}/{len(jobs)}] {name} draw {draw}: mode 1 NEES max "
              f"{row['modes_1']['nees_max']}, modes 1-3 NEES max {row['modes_3']['nees_max']}, "
              f"flags {row['modes_1']['flags']}/{row['modes_3']['flags']}; gate "
              f"{row['higher_modes_from_kN']} kN: first two steps "
              f"{row['modes_3']['step_coverage90_first_two']} -> "
              f"{row['modes_3_gated']['step_coverage90_first_two']}", file=sys.stderr,
              flush=True)
    in_band = [r[f"modes_{m}"]["nees_max"] < 1.79 for v in out.values() for r in v.values()
               for m in (1, 3)]
    out["summary"] = {"draws_x_types_x_observable_sets": len(in_band),
                      "nees_in_band_at_every_step": int(sum(in_band)),
                      "nees_band": [0.46, 1.79], "sequences": N_SEQUENCES,
                      "steps": N_STEPS}
    return out


def main() -> dict:
    return run()


if __name__ == "__main__":
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--draws", type=int, nargs="+", default=list(DRAWS))
    p.add_argument("--bolts", nargs="+", default=list(BOLTS))
    args = p.parse_args()
    import json

    print(json.dumps(run(args.draws, args.bolts), indent=1))
