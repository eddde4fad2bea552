"""Tests of calibration.evaluator: the tabulated modal quantities against the direct solve."""

from __future__ import annotations

import numpy as np
import pytest
from calibration_cases import EVAL_TOL, bare_config

from calibration.evaluator import ModalTable, modal_quantities
from estimator.exceptions import CalibrationError
from estimator.model.beam import solve_modes_many
from estimator.model.bolt import BoltModel


@pytest.fixture(scope="module")
def base_config():
    return bare_config()


class TestModalTable:
    def test_matches_direct_solve(self):
        p = np.array([0.05, 0.4, 3.0, 12.0])
        tab = ModalTable(p, 1.0, 1.0, k_range=(np.full(4, 1e-2), np.full(4, 1e8)))
        rng = np.random.default_rng(0)
        k = np.exp(rng.uniform(np.log(1e-2), np.log(1e8), (30, p.size)))
        q = tab.evaluate_kn(k)
        d = solve_modes_many(np.broadcast_to(p, k.shape).ravel(), k.ravel(), k.ravel(),
                             n_modes=1)
        err = np.abs(q["omega"][..., 0].ravel() / d["omega"][:, 0] - 1)
        assert err.max() <= EVAL_TOL
        assert np.allclose(q["boundary_u"][..., 0].ravel(), d["boundary_u"][:, 0], rtol=1e-5)

    def test_damping_matches_eq19(self, base_config):
        model = BoltModel(base_config)
        tension = np.array([700.0, 5e3, 30e3])
        p = model.p(tension)
        tab = ModalTable(p, 1.0, 1.0)
        omega, zeta = modal_quantities(base_config.parameters(), p, tab)
        direct = model.modes(tension, n_modes=1)
        f = omega[0, :, 0] * model.section.omega0_rad_s / (2 * np.pi)
        assert np.allclose(f, direct.frequency_hz[0], rtol=EVAL_TOL)
        assert np.allclose(zeta[0, :, 0], direct.damping_ratio[0], rtol=1e-5)

    def test_rejects_zero_tension(self):
        with pytest.raises(CalibrationError, match="p must be > 0"):  # a ValueError too
            ModalTable([0.0, 1.0], 1.0, 1.0)
