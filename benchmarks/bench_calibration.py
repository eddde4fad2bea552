"""Benchmark: population calibration of the shipped bolt types, and recovery of a known spread.

Targets (issue 11): calibration of 5 bolts x 16 levels x 3 modes <= 5 min (300 s).
Recovery: 6 SYNTHETIC bolts that differ by a common frequency scale (std 1 %), fitted over
several seeds: the recovered std of ``ln_w0_scale`` against the drawn bolts' own std.
Cross-validation: the extra time of ``calibrate-bolt``'s cross-validation (5 refits; the
default with 3 or more bolts) on the shipped M12x260 set, and its verdict. A default
``calibrate-bolt`` of 5 bolts takes the fit plus this.
Run: ``python benchmarks/bench_calibration.py [--quick]`` (prints and returns a dict).
"""

from __future__ import annotations

import dataclasses
import json
import logging
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "tests"))
TARGET_S = 300.0


def shipped(name: str) -> dict:
    """Time the population calibration of a shipped type on its training set."""
    from calibration.data import read_training_csv
    from calibration.population import calibrate_population
    from estimator.model.config import load_config

    config = load_config(REPO / "configs" / f"{name}.yaml")
    data = read_training_csv(REPO / "configs" / "training" / f"{name}.csv")
    t0 = time.perf_counter()
    res = calibrate_population(config, data, rng=np.random.default_rng(0))
    elapsed = time.perf_counter() - t0
    ls = res.least_squares
    return {"rows": data.n_points, "bolts": res.n_bolts, "modes": res.modes,
            "seconds": round(elapsed, 1), "least_squares_s": round(ls.elapsed_s, 1),
            "passes": res.passes, "target_s": TARGET_S, "within_target": elapsed <= TARGET_S,
            "ln_w0_scale_std": round(res.random_effects["ln_w0_scale"], 5),
            "outliers": len(res.outliers)}


def cross_validation(name: str) -> dict:
    """Time ``calibrate-bolt``'s cross-validation (its default) on a shipped training set
    (:func:`calibration.cross_validation.cross_validate`: 5 folds) and give its verdict."""
    from calibration.cross_validation import cross_validate
    from calibration.data import read_training_csv
    from estimator.model.config import load_config

    config = load_config(REPO / "configs" / f"{name}.yaml")
    data = read_training_csv(REPO / "configs" / "training" / f"{name}.csv")
    t0 = time.perf_counter()
    cv = cross_validate(config, data, rng=np.random.default_rng(0)).to_dict()
    keys = ("folds", "higher_modes_from_kN", "coverage90_all_modes", "coverage90_mode1")
    return {"seconds": round(time.perf_counter() - t0, 1), **{k: cv[k] for k in keys}}


def recovery(seeds) -> dict:
    """Recovered common-scale std over ``seeds`` (6 bolts x 10 levels x 3 modes each)."""
    from calibration_cases import bare_config
    from test_population import common_scale_population

    from calibration.population import calibrate_population

    cfg = dataclasses.replace(bare_config(), calibration={
        "free_parameters": {"c4": None, "cbar_u": None, "d_e": None}, "multistart": 2})
    ratios, corr_min, times = [], [], []
    for seed in seeds:
        data, a = common_scale_population(cfg, np.random.default_rng(seed))
        t0 = time.perf_counter()
        res = calibrate_population(cfg, data, rng=np.random.default_rng(0))
        times.append(time.perf_counter() - t0)
        ratios.append(res.random_effects["ln_w0_scale"] / np.std(a))
        b = res.population.between_bolt_cov
        sd = np.sqrt(np.einsum("nii->ni", b))
        corr_min.append(float(np.min(b[:, 0, 1:3] / (sd[:, :1] * sd[:, 1:3]))))
    return {"seeds": list(seeds), "std_ratio": [round(r, 3) for r in ratios],
            "std_ratio_mean": round(float(np.mean(ratios)), 3),
            "cross_mode_corr_min": round(min(corr_min), 4),
            "seconds_each": round(float(np.mean(times)), 1)}


def main(argv=None) -> dict:
    """Run the benchmark; ``--quick`` skips the M12x140 calibration and uses 2 seeds."""
    argv = sys.argv[1:] if argv is None else argv
    quick = "--quick" in argv
    logging.basicConfig(level=logging.ERROR)
    out = {"M12x260": shipped("M12x260")}
    if not quick:
        out["M12x140"] = shipped("M12x140")
    out["recovery_common_scale_1pct"] = recovery([2024, 1, 2] if not quick else [2024, 1])
    if not quick:
        out["cross_validation_M12x260"] = cross_validation("M12x260")
    print(json.dumps(out, indent=2))
    return out


if __name__ == "__main__":
    main()
