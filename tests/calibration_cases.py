"""Shared cases of the calibration tests: a bolt config, SYNTHETIC single-curve training data
with known generating coefficients, and the least-squares result on them."""

from __future__ import annotations

import dataclasses

import numpy as np

from calibration.data import TrainingData
from calibration.fit import calibrate
from estimator.model.bolt import BoltModel
from estimator.model.config import load_config

# Generating coefficients of the recovery tests: NOT the shipped (caption) ones.
TRUE = {"c1": 5.0e4, "c2": 0.6, "c3": 8.0, "c4": 1.2, "cbar_u": 2.0e-3, "cbar_theta": 0.8e-3,
        "d_e": 3.0e-3}
SIGMA_F, SIGMA_Z = 1e-3, 0.10  # true scatter: relative, lognormal
F_TOL, Z_TOL = 1e-3, 0.05  # recovery: f within 0.1 %, zeta within 5 %
SIGMA_TOL = 0.30  # estimated sigmas within 30 % of the truth
EVAL_TOL = 1e-6  # fast evaluator vs direct solve, relative error in f


def synthetic(config, params, rng, n_tests=3, n_levels=20):
    model = BoltModel(config.replace_parameters(**params))
    t, f, z, test = [], [], [], []
    for k in range(n_tests):
        levels = np.geomspace(0.5e3, 40e3, n_levels) * (1 + 0.02 * k)
        modes = model.modes(levels, n_modes=1)
        t.append(levels)
        f.append(modes.frequency_hz[0] * np.exp(rng.normal(0, SIGMA_F, n_levels)))
        z.append(modes.damping_ratio[0] * np.exp(rng.normal(0, SIGMA_Z, n_levels)))
        test += [str(k + 1)] * n_levels
    return TrainingData.from_arrays(np.concatenate(t), np.concatenate(f), np.concatenate(z),
                                    test=test)


def bare_config():
    """The shipped geometry without its calibration record: the starting values are the
    config's coefficients."""
    return dataclasses.replace(load_config("M12x260"), calibration=None, posterior=None,
                               provenance=None, population=None)


def least_squares_case(base_config):
    """(config, data, least-squares result) on 3 tests x 20 levels of known coefficients."""
    data = synthetic(base_config, TRUE, np.random.default_rng(12345))
    result = calibrate(base_config, data, multistart=4, rng=np.random.default_rng(1))
    return base_config, data, result


def curves(config, tension):
    m = BoltModel(config).modes(tension, n_modes=1)
    return m.frequency_hz[0], m.damping_ratio[0]


