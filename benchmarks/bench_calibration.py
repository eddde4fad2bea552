"""Benchmark: least-squares and Bayesian calibration of the shipped bolt types.

Targets (issue 4): least squares <= 20 s, Bayesian <= 3 min per bolt type.
Run: ``python benchmarks/bench_calibration.py`` (prints and returns a dict).
"""

from __future__ import annotations

import json
import logging
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]


def main() -> dict:
    from calibration.bayes import predictive_spread, sample_posterior
    from calibration.data import read_training_csv
    from calibration.fit import calibrate
    from estimator.model.config import load_config

    logging.basicConfig(level=logging.WARNING)
    out = {}
    for name in ("M12x260", "M12x140"):
        config = load_config(REPO / "configs" / f"{name}.yaml")
        data = read_training_csv(REPO / "configs" / "training" / f"{name}.csv")
        t0 = time.perf_counter()
        result = calibrate(config, data, rng=np.random.default_rng(0))
        t_ls = time.perf_counter() - t0
        t0 = time.perf_counter()
        bayes = sample_posterior(result, rng=np.random.default_rng(1))
        predictive_spread(result.problem, bayes.names, bayes.samples, result.values,
                          result.config, np.random.default_rng(2))
        t_b = time.perf_counter() - t0
        out[name] = {"least_squares_s": round(t_ls, 2), "table_build_s":
                     round(result.problem.build_time_s, 2), "bayes_s": round(t_b, 2),
                     "bayes_steps": bayes.n_steps, "tau_max": round(float(np.max(bayes.tau)), 1),
                     "acceptance": round(bayes.acceptance, 3), "converged": bayes.converged,
                     "targets_s": {"least_squares": 20, "bayes": 180}}
    print(json.dumps(out, indent=2))
    return out


if __name__ == "__main__":
    main()
