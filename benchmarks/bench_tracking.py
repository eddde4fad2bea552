"""CPU time of tracking one bolt's tightening sequence (issue 14: <= 15 ms CPU per step).

SYNTHETIC sequences (seeded): for each shipped type (M12x260, M12x140), 3 bolts of the
population's factor form and 3 physical bolts (beam model, their own E, rho, l, d, boundary),
10 tightening steps each (:func:`estimator.sim.coverage.tightening_path`), mode 1 and its
damping identified at every step. Each sequence is tracked (default settings, increment scale
from the per-step grid posteriors) after one warm-up track; the figure is CPU time of this
process (``time.process_time``, BLAS single-threaded) per step, median over the sequences and
repetitions. Load on the machine distorts it less than wall time, but not to nothing.

Run as a script (``python benchmarks/bench_tracking.py``); :func:`main` returns the numbers.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import logging  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

SEED = 123
BOLTS = ("M12x260", "M12x140")
N_PER_WORLD = 3  # sequences per world (population factor form, physical)
N_STEPS = 10
REPEATS = 3
F_STD_HZ = 0.05  # synthetic identification std of f, Hz
ZETA_REL_STD = 0.05  # synthetic identification std of zeta, relative


def _sequences(bolt, rng):
    from estimator.inference.inversion import grid_posterior
    from estimator.inference.tracking import increment_scale_from_estimates
    from estimator.sim.bolt_sequences import physical_sequence, population_sequence
    from estimator.sim.coverage import tightening_path

    out = []
    for _ in range(N_PER_WORLD):
        for make in (population_sequence, physical_sequence):
            truth = tightening_path(rng, N_STEPS)
            meas = make(bolt, truth, rng, frequency_std_hz=F_STD_HZ,
                        damping_rel_std=ZETA_REL_STD)
            posts = [grid_posterior(bolt, m) for m in meas]
            out.append((meas, increment_scale_from_estimates(
                [p.median_N for p in posts], [p.std_N for p in posts], bolt.tension_range_N)))
    return out


def main() -> dict:
    import estimator
    from estimator.inference.tracking import track_tension

    logging.getLogger("estimator").setLevel(logging.ERROR)  # flags of flat first taps
    figures = {}
    for name in BOLTS:
        bolt = estimator.load_bolt(name)
        seqs = _sequences(bolt, np.random.default_rng(SEED))
        track_tension(bolt, seqs[0][0], increment_scale_N=seqs[0][1])  # warm-up
        per_step = []
        for _ in range(REPEATS):
            for meas, scale in seqs:
                t0 = time.process_time()
                track_tension(bolt, meas, increment_scale_N=scale)
                per_step.append((time.process_time() - t0) / N_STEPS)
        per_step = np.array(per_step) * 1e3
        figures[name] = {"cpu_ms_per_step_median": round(float(np.median(per_step)), 1),
                         "cpu_ms_per_step_max": round(float(per_step.max()), 1),
                         "sequences": len(seqs), "steps": N_STEPS, "repeats": REPEATS}
    return figures


if __name__ == "__main__":
    import json

    print(json.dumps(main(), indent=2))
