"""The nondimensional beam, paper Eqs. (13)-(19): analytic limits and an independent FE check."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg

from estimator.exceptions import BoltTensionError, ModelError
from estimator.model import beam
from estimator.model.beam import (
    alpha_from_omega,
    frequency_equation,
    omega_from_alpha,
    solve_damped_modes,
    solve_modes,
    solve_modes_many,
)

INF = np.inf
EXACT_RTOL = 1e-10  # closed forms
FE_RTOL = 2e-6  # 120 Hermite elements against the exact solution, first four modes
FE_ATOL_W2 = 2e-4  # FE round-off in w^2 (stiffness entries ~1/h^3 swamp tiny eigenvalues)
CLAMPED_ALPHA = np.array([4.730040745, 7.853204624, 10.995607838])  # published roots


def tensioned_string_beam(n, p):
    """w_n = (n pi)^2 sqrt(1 + p/(n pi)^2): pinned-pinned and guided-guided (exact)."""
    npi = n * np.pi
    return npi**2 * np.sqrt(1 + p / npi**2)


def fe_frequencies(p, k_u, k_theta, n_modes=4, n_el=120):
    """Independent reference: Hermite beam elements with geometric (tension) stiffness.

    Energy 1/2 int(phi''^2 + p phi'^2) + end springs, kinetic 1/2 int phi^2 (Eq. 18's
    functional); infinite springs remove the DOF; exact zero modes are dropped.
    """
    h = 1.0 / n_el
    kb = np.array([[12, 6 * h, -12, 6 * h], [6 * h, 4 * h * h, -6 * h, 2 * h * h],
                   [-12, -6 * h, 12, -6 * h], [6 * h, 2 * h * h, -6 * h, 4 * h * h]]) / h**3
    kg = p / (30 * h) * np.array([[36, 3 * h, -36, 3 * h], [3 * h, 4 * h * h, -3 * h, -h * h],
                                  [-36, -3 * h, 36, -3 * h], [3 * h, -h * h, -3 * h, 4 * h * h]])
    me = h / 420 * np.array([[156, 22 * h, 54, -13 * h], [22 * h, 4 * h * h, 13 * h, -3 * h * h],
                             [54, 13 * h, 156, -22 * h], [-13 * h, -3 * h * h, -22 * h, 4 * h * h]])
    ndof = 2 * (n_el + 1)
    K = np.zeros((ndof, ndof))
    M = np.zeros((ndof, ndof))
    for e in range(n_el):
        idx = slice(2 * e, 2 * e + 4)
        K[idx, idx] += kb + kg
        M[idx, idx] += me
    keep = np.ones(ndof, bool)
    for dof, k in ((0, k_u), (ndof - 2, k_u), (1, k_theta), (ndof - 1, k_theta)):
        if np.isinf(k):
            keep[dof] = False
        else:
            K[dof, dof] += k
    K, M = K[np.ix_(keep, keep)], M[np.ix_(keep, keep)]
    w2 = scipy.linalg.eigh(K, M, eigvals_only=True, subset_by_index=[0, n_modes + 1])
    # The exact zero mode (k_u = 0) comes out at ~1e-4 from FE round-off; every genuine
    # mode of the random sets below has w^2 >= 12 * 1e-3.
    w2 = w2[w2 > 5e-3] if k_u == 0 else w2
    return np.sqrt(np.abs(w2[:n_modes]))


class TestSolveModesAnalytic:
    @pytest.mark.parametrize("p", [0.0, 1.0, 10.0, 200.0])
    def test_pinned_pinned(self, p):
        m = solve_modes(p, INF, 0.0, n_modes=4)
        n = np.arange(1, 5)
        np.testing.assert_allclose(m.alpha, n * np.pi, rtol=EXACT_RTOL)
        np.testing.assert_allclose(m.omega, tensioned_string_beam(n, p), rtol=EXACT_RTOL)

    @pytest.mark.parametrize("p", [0.0, 5.0, 200.0])
    def test_guided_guided(self, p):
        m = solve_modes(p, 0.0, INF, n_modes=4)
        n = np.arange(1, 5)
        np.testing.assert_allclose(m.omega, tensioned_string_beam(n, p), rtol=EXACT_RTOL)

    def test_clamped_clamped_published_roots(self):
        m = solve_modes(0.0, INF, INF, n_modes=3)
        np.testing.assert_allclose(m.alpha, CLAMPED_ALPHA, rtol=1e-9)

    def test_free_free_elastic_modes_skip_rigid_body_modes(self):
        m = solve_modes(0.0, 0.0, 0.0, n_modes=3)
        np.testing.assert_allclose(m.alpha, CLAMPED_ALPHA, rtol=1e-9)
        assert list(m.symmetric) == [True, False, True]

    @pytest.mark.parametrize("p", [1e4, 1e6])
    def test_taut_string_limit(self, p):
        # Clamped beam under large tension (boundary-layer expansion):
        # w_n / (n pi sqrt(p)) = 1 + 2/sqrt(p) + (4 + n^2 pi^2 / 2)/p + O(p^-3/2).
        m = solve_modes(p, INF, INF, n_modes=3)
        n = np.arange(1, 4)
        ratio = m.omega / (n * np.pi * np.sqrt(p))
        expected = 1 + 2 / np.sqrt(p) + (4 + (n * np.pi) ** 2 / 2) / p
        assert np.all(np.abs(ratio - expected) < (10 + 15 * n**2) / p**1.5)
        # Pinned ends approach the same string exactly as the formula says.
        np.testing.assert_allclose(solve_modes(p, INF, 0.0).omega,
                                   tensioned_string_beam(n, p), rtol=1e-9)

    def test_soft_springs_give_rigid_like_modes_first(self):
        k = 1e-6
        m = solve_modes(0.0, k, 0.0, n_modes=4)
        # Translation w^2 = 2 k and rotation w^2 = 6 k (rigid shapes, Eq. 18), then elastic.
        np.testing.assert_allclose(m.omega[:2] ** 2, [2 * k, 6 * k], rtol=1e-5)
        np.testing.assert_allclose(m.alpha[2:], CLAMPED_ALPHA[:2], rtol=1e-6)

    @pytest.mark.parametrize("k", [1e-20, 1e-60, 1e-200])
    def test_rigid_like_modes_below_double_precision(self, k):
        m = solve_modes(0.0, k, 0.0, n_modes=3)
        np.testing.assert_allclose(m.omega[:2] ** 2, [2 * k, 6 * k], rtol=1e-9)
        np.testing.assert_allclose(m.alpha[2], CLAMPED_ALPHA[0], rtol=1e-9)
        assert np.all(np.isfinite(m.zeta))

    def test_no_overflow_at_large_beta(self):
        m = solve_modes(1e6, 10.0, 10.0, n_modes=3)
        assert np.all(np.isfinite(m.omega)) and np.all(np.isfinite(m.coefficients))
        x = np.linspace(0, 1, 11)
        assert np.all(np.isfinite(m.shape(x, 3, derivative=2)))


class TestSolveModesAgainstFiniteElements:
    """No missed, duplicated or spurious roots anywhere in parameter space."""

    @pytest.mark.parametrize("seed", range(4))
    def test_random_parameters(self, seed):
        rng = np.random.default_rng(seed)
        for _ in range(8):
            p = float(rng.choice([0.0, rng.uniform(0, 200), 10 ** rng.uniform(-3, 2.3)]))
            # Finite springs above ~1e5 make the FE reference ill-conditioned (a penalty).
            k_u = float(rng.choice([0.0, INF, 10 ** rng.uniform(-3, 5)]))
            k_t = float(rng.choice([0.0, INF, 10 ** rng.uniform(-3, 5)]))
            m = solve_modes(p, k_u, k_t, n_modes=4)
            ref = fe_frequencies(p, k_u, k_t)
            np.testing.assert_allclose(m.omega**2, ref**2, rtol=5 * FE_RTOL, atol=FE_ATOL_W2,
                                       err_msg=f"p={p}, k_u={k_u}, k_theta={k_t}")
            assert np.all(np.diff(m.omega) > 0)

    def test_bolt_like_veering_region(self):
        # Low tension: the spring-supported translation mode veers into the first bending mode.
        for k in (10.0, 50.0, 200.0, 500.0, 2000.0):
            m = solve_modes(0.05, k, k, n_modes=4)
            np.testing.assert_allclose(m.omega**2, fe_frequencies(0.05, k, k) ** 2,
                                       rtol=2 * FE_RTOL, atol=FE_ATOL_W2)

    def test_finer_scan_finds_the_same_roots(self, monkeypatch):
        cases = [(0.0, 3.0, 0.5), (150.0, 0.2, 40.0), (2.0, 1e5, 1e-2), (0.01, 1e-3, 1e3)]
        coarse = [solve_modes(*c, n_modes=5).alpha for c in cases]
        monkeypatch.setattr(beam, "_GRID_STEP", beam._GRID_STEP / 8)
        for c, a in zip(cases, coarse, strict=True):
            np.testing.assert_allclose(solve_modes(*c, n_modes=5).alpha, a, rtol=1e-12)


class TestRayleighQuotient:
    """Eq. (16) and Eq. (18) must agree (Fig. 2)."""

    @pytest.mark.parametrize("params", [(0.0, INF, INF), (3.0, 2000.0, 2000.0),
                                        (13.7, 2e5, 2e5), (0.1, 5.0, 5.0), (200.0, 0.0, 7.0),
                                        (0.0, 1e-6, 0.0)])
    def test_eq16_equals_eq18(self, params):
        m = solve_modes(*params, n_modes=4)
        np.testing.assert_allclose(m.omega_rayleigh, m.omega, rtol=1e-8)

    def test_mode_shapes_are_normalised_and_satisfy_boundary_conditions(self):
        p, k_u, k_t = 3.0, 500.0, 80.0
        m = solve_modes(p, k_u, k_t, n_modes=3)
        x, w = np.polynomial.legendre.leggauss(80)
        x, w = 0.5 * (x + 1), 0.5 * w
        for mode in (1, 2, 3):
            phi = m.shape(x, mode)
            assert phi**2 @ w == pytest.approx(1.0, rel=1e-12)
            # Corrected Eq. (11) at x = 1: phi'' = -k_theta phi'.
            d1, d2 = m.shape(1.0, mode, 1), m.shape(1.0, mode, 2)
            assert d2 == pytest.approx(-k_t * d1, rel=1e-8, abs=1e-9)

    def test_mode_shape_symmetry_alternates(self):
        m = solve_modes(3.0, 500.0, 500.0, n_modes=4)
        x = np.linspace(0, 1, 21)
        for mode in range(1, 5):
            phi = m.shape(x, mode)
            sign = 1 if m.symmetric[mode - 1] else -1
            np.testing.assert_allclose(phi[::-1], sign * phi, atol=1e-12)
        assert list(m.symmetric) == [True, False, True, False]


class TestDampingEq19:
    def test_external_damping_is_exact(self):
        # d_e only: lambda^2 + d_e lambda + w^2 = 0, so zeta = d_e/(2 w) exactly.
        d = solve_damped_modes(3.0, 2000.0, 2000.0, d_e=0.01)
        np.testing.assert_allclose(d.zeta, 0.01 / (2 * d.undamped.omega), rtol=1e-8)
        np.testing.assert_allclose(d.zeta_eq19, d.zeta, rtol=1e-8)

    def test_boundary_damping_agrees_to_second_order(self):
        # M12x260-like values at N = 10 kN (p = 3): Eq. (19) holds to O(zeta^2).
        errs = []
        for scale in (1.0, 0.1):
            d = solve_damped_modes(3.0, 2000.0, 2000.0, d_u=2.4 * scale, d_theta=2.4 * scale,
                                   d_e=5e-3 * scale)
            errs.append(np.abs(d.zeta_eq19 / d.zeta - 1))
        assert np.all(errs[0] < 5e-3)
        # Ten times less damping: the error falls by about 10^2 (second order).
        assert np.all(errs[1] < errs[0] / 30)

    def test_where_eq19_stops_holding(self):
        # Soft, heavily damped boundary (p = 0.5, k = 50): Eq. (19) is within 0.1 % at
        # zeta ~ 0.04 but 29 % off for the third mode at zeta ~ 0.2.
        light = solve_damped_modes(0.5, 50.0, 50.0, d_u=0.5, d_theta=0.5)
        heavy = solve_damped_modes(0.5, 50.0, 50.0, d_u=4.0, d_theta=4.0)
        assert abs(light.zeta_eq19[0] / light.zeta[0] - 1) < 1e-3
        assert abs(heavy.zeta_eq19[2] / heavy.zeta[2] - 1) > 0.25

    def test_internal_damping_as_the_paper_poses_it(self):
        # With Eqs. (2)-(5) free of d_i terms, (1 + d_i lambda) multiplies the whole of
        # int phi (phi'''' - p phi''), springs included, so w d_i / 2 is exact to first
        # order for the paper's problem -- even where the springs hold most of the energy.
        d = solve_damped_modes(3.0, 30.0, 30.0, d_i=1e-4)
        und = d.undamped
        assert und.strain_fraction[0] < 0.2
        np.testing.assert_allclose(d.zeta_eq19, und.omega * 1e-4 / 2, rtol=1e-12)
        np.testing.assert_allclose(d.zeta, d.zeta_eq19, rtol=1e-4)

    def test_rigid_support_dampers_do_no_work(self):
        m = solve_modes(2.0, INF, INF, d_u=INF, d_theta=5.0, n_modes=2)
        np.testing.assert_allclose(m.zeta, 0.0, atol=1e-12)


class TestSolveModesMany:
    def test_matches_scalar_calls(self):
        p = np.array([0.0, 0.5, 3.0, 150.0])
        k = np.array([INF, 20.0, 2000.0, 0.0])
        many = solve_modes_many(p, k, k[::-1], 0.1, 0.2, 1e-3, 0.0, n_modes=3)
        for i in range(p.size):
            one = solve_modes(p[i], k[i], k[::-1][i], 0.1, 0.2, 1e-3, 0.0, n_modes=3)
            np.testing.assert_allclose(many["omega"][i], one.omega, rtol=1e-12)
            np.testing.assert_allclose(many["zeta"][i], one.zeta, rtol=1e-12)

    def test_rejects_negative(self):
        with pytest.raises(ValueError, match="k_u"):
            solve_modes_many([1.0], [-1.0], [1.0])


class TestFrequencyEquation:
    def test_roots_are_zeros_of_eq15(self):
        m = solve_modes(3.0, 200.0, 50.0, n_modes=3)
        g_sym, g_anti = frequency_equation(m.alpha, 3.0, 200.0, 50.0)
        g = np.where(m.symmetric, g_sym, g_anti)
        scale = np.abs(frequency_equation(m.alpha + 0.01, 3.0, 200.0, 50.0)[0])
        assert np.all(np.abs(g) < 1e-10 * np.maximum(scale, 1e-30))

    def test_omega_alpha_round_trip(self):
        alpha = np.array([1e-3, 0.5, 4.73, 20.0])
        for p in (0.0, 3.0, 200.0):
            np.testing.assert_allclose(alpha_from_omega(omega_from_alpha(alpha, p), p), alpha,
                                       rtol=1e-12)


class TestSolveModesValidation:
    @pytest.mark.parametrize("kwargs, name", [
        (dict(p=-1.0, k_u=1.0, k_theta=1.0), "p"),
        (dict(p=np.nan, k_u=1.0, k_theta=1.0), "p"),
        (dict(p=np.inf, k_u=1.0, k_theta=1.0), "p"),
        (dict(p=1.0, k_u=-1.0, k_theta=1.0), "k_u"),
        (dict(p=1.0, k_u=1.0, k_theta="stiff"), "k_theta"),
        (dict(p=1.0, k_u=1.0, k_theta=1.0, d_e=-1e-3), "d_e"),
        (dict(p=1.0, k_u=1.0, k_theta=1.0, n_modes=0), "n_modes"),
        (dict(p=1.0, k_u=1.0, k_theta=1.0, n_modes=2.5), "n_modes"),
    ])
    def test_bad_arguments(self, kwargs, name):
        with pytest.raises(ModelError, match=name):
            solve_modes(**kwargs)

    def test_errors_are_project_and_value_errors(self):
        with pytest.raises(BoltTensionError):
            solve_modes(-1.0, 1.0, 1.0)
        with pytest.raises(ValueError):
            solve_modes(-1.0, 1.0, 1.0)

    def test_shape_mode_out_of_range(self):
        m = solve_modes(1.0, 1.0, 1.0, n_modes=2)
        with pytest.raises(ModelError, match="mode must be in 1..2, got 3"):
            m.shape(0.5, mode=3)
        with pytest.raises(ModelError, match="derivative must be 0, 1 or 2"):
            m.shape(0.5, mode=1, derivative=3)

    @pytest.mark.parametrize("kwargs, match", [
        (dict(p=[1.0, 2.0], k_u=[1.0, 2.0, 3.0], k_theta=1.0), "do not broadcast"),
        (dict(p=[1.0], k_u=[1.0], k_theta=["stiff"]), "k_theta must be numeric"),
        (dict(p=[np.inf], k_u=[1.0], k_theta=[1.0]), "p must be finite"),
        (dict(p=[1.0], k_u=[np.nan], k_theta=[1.0]), "k_u must be >= 0 and not NaN"),
        (dict(p=[1.0], k_u=[1.0], k_theta=[1.0], n_modes=0), "n_modes"),
    ])
    def test_many_bad_arguments(self, kwargs, match):
        with pytest.raises(ModelError, match=match):
            solve_modes_many(**kwargs)

    def test_damped_non_convergence_is_a_model_error(self, monkeypatch):
        import scipy.optimize

        def fails(*args, **kwargs):
            raise RuntimeError("Failed to converge after 200 iterations")

        monkeypatch.setattr(scipy.optimize, "newton", fails)
        with pytest.raises(ModelError, match="damped mode 1 did not converge"):
            solve_damped_modes(1.0, 10.0, 10.0, d_u=0.1)

    def test_to_pandas(self):
        df = solve_modes(0.0, INF, INF, n_modes=3).to_pandas()
        assert list(df["mode"]) == [1, 2, 3]
        np.testing.assert_allclose(df["alpha"], CLAMPED_ALPHA, rtol=1e-9)
