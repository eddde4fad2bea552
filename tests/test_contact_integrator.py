"""Tests of estimator.contact.integrator: batched DOP853 against scipy's solve_ivp."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from estimator.contact.integrator import PolynomialOscillator, integrate_oscillators
from estimator.contact.model import ChainParameters, chain_system, static_equilibrium
from estimator.exceptions import ModelError

RTOL, ATOL = 1e-8, 1e-10          # the chains' default tolerances
SAME_AS_SCIPY_M = 1e-10           # one system: scipy's steps, so rounding-level differences
BATCH_ERROR_FACTOR = 1.0          # a system's global error in a batch / alone, at most
BATCH_COST_RANGE = (0.8, 1.25)    # a batch's evaluations / those of its costliest system
TIME_S = np.arange(500) * 0.01    # 5 s at the chains' output interval
SHORT_TIME_S = TIME_S[:200]       # 2 s, where a tight reference is needed too


def _chain(n_chains, preset="fig7"):
    """Eq. (24) of ``n_chains`` chains as an oscillator and its struck initial state."""
    p = ChainParameters.preset(preset)
    s = chain_system(n_chains, p)
    n = s.n_dof
    y0 = np.concatenate((static_equilibrium(s), np.zeros(n)))
    y0[n + 2] = p.impulse_for(n_chains)
    osc = PolynomialOscillator(mass_kg=1.0, stiffness_N_per_m=s.linear_stiffness,
                               damping_N_s_per_m=np.diag(s.damping).copy(),
                               quadratic_N_per_m2=np.zeros(n), cubic_N_per_m3=s.cubic,
                               load_N=s.load)
    return osc, y0


def _scipy(osc, y0, rtol=RTOL, atol=ATOL, time_s=TIME_S):
    """The same system through solve_ivp(method="DOP853")."""
    n = osc.n_dof

    def rhs(_t, y):
        x, v = y[:n], y[n:]
        force = (osc.load_N - osc.stiffness_N_per_m @ x - osc.damping_N_s_per_m * v
                 - osc.quadratic_N_per_m2 * x**2 - osc.cubic_N_per_m3 * x**3)
        return np.concatenate((v, force / osc.mass_kg))

    return solve_ivp(rhs, (0.0, time_s[-1]), y0, method="DOP853", t_eval=time_s, rtol=rtol,
                     atol=atol)


class TestIntegrateOscillators:
    def test_one_system_is_scipy_dop853(self):
        osc, y0 = _chain(2)
        (y,), nfev = integrate_oscillators([osc], [y0], TIME_S, rtol=RTOL, atol=ATOL)
        ref = _scipy(osc, y0)
        assert nfev == ref.nfev      # the same steps, rejections and dense outputs
        np.testing.assert_allclose(y, ref.y, rtol=0, atol=SAME_AS_SCIPY_M)

    def test_quadratic_term(self):
        # m ẍ + c ẋ + k x + q x² + g x³ = 0 (the backbone and oscillator form).
        osc = PolynomialOscillator(mass_kg=2.0, stiffness_N_per_m=np.array([[300.0]]),
                                   damping_N_s_per_m=np.array([0.5]),
                                   quadratic_N_per_m2=np.array([300.0]),
                                   cubic_N_per_m3=np.array([100.0]), load_N=np.zeros(1))
        y0 = np.array([0.0, 5.0])
        (y,), _ = integrate_oscillators([osc], [y0], TIME_S, rtol=1e-11, atol=1e-13)
        np.testing.assert_allclose(y, _scipy(osc, y0, 1e-11, 1e-13).y, rtol=0,
                                   atol=SAME_AS_SCIPY_M)

    def test_batch_is_as_accurate_as_each_system_alone(self):
        # A batch shares steps, as small as its most demanding system needs: each system's
        # global error (against rtol 1e-12) is no larger than alone (measured 0.07-0.75x).
        systems = [_chain(1), _chain(3, "fig8"), _chain(2)]
        ys, nfev = integrate_oscillators([s for s, _ in systems], [y for _, y in systems],
                                         SHORT_TIME_S, rtol=RTOL, atol=ATOL)
        alone = []
        for (osc, y0), y in zip(systems, ys, strict=True):
            assert y.shape == (2 * osc.n_dof, SHORT_TIME_S.size)
            np.testing.assert_array_equal(y[:, 0], y0)
            exact = _scipy(osc, y0, 1e-12, 1e-14, SHORT_TIME_S).y
            solo = _scipy(osc, y0, time_s=SHORT_TIME_S)
            alone.append(solo.nfev)
            n = osc.n_dof
            for part in (slice(0, n), slice(n, 2 * n)):    # x (m), then ẋ (m/s)
                batch_error = np.max(np.abs(y[part] - exact[part]))
                alone_error = np.max(np.abs(solo.y[part] - exact[part]))
                assert batch_error <= BATCH_ERROR_FACTOR * alone_error
        # One step sequence for all: about what the most demanding system needs alone.
        low, high = BATCH_COST_RANGE
        assert low * max(alone) <= nfev <= high * max(alone) < sum(alone)

    def test_runaway_is_an_error(self):
        # A softening spring beyond its turning point: x runs away in finite time.
        osc = PolynomialOscillator(mass_kg=1.0, stiffness_N_per_m=np.array([[100.0]]),
                                   damping_N_s_per_m=np.zeros(1),
                                   quadratic_N_per_m2=np.zeros(1),
                                   cubic_N_per_m3=np.array([-1000.0]), load_N=np.zeros(1))
        with pytest.raises(ModelError, match="integration failed"):
            integrate_oscillators([osc], [np.array([0.0, 50.0])], TIME_S, rtol=RTOL,
                                  atol=ATOL)

    def test_bad_arguments(self):
        osc, y0 = _chain(1)
        with pytest.raises(ModelError, match="one initial state per system"):
            integrate_oscillators([osc], [], TIME_S, rtol=RTOL, atol=ATOL)
        with pytest.raises(ModelError, match="one initial state per system"):
            integrate_oscillators([], [], TIME_S, rtol=RTOL, atol=ATOL)
