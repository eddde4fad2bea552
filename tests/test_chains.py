"""Tests of the contact-chain model, paper Section 5 (Eqs. 24-30, Table 1)."""

from __future__ import annotations

import argparse
import dataclasses
import json

import numpy as np
import pytest

from estimator.cli import chains_command
from estimator.contact.chains import (
    REPORTED_DIGITS,
    REPORTED_K2_DIGITS,
    ChainParameters,
    ChainResponse,
    ChainSystem,
    ChainTable,
    analyse_chain,
    band_window,
    chain_system,
    chain_table,
    correction_force,
    coupling_matrix,
    coupling_sweep,
    end_taper,
    equation_24_residual,
    first_mode_mass,
    fit_correction,
    fit_correction_force,
    linear_modes,
    mechanical_energy,
    quadratic_in_band_fraction,
    response_spectrum,
    simulate_chain,
    static_equilibrium,
)
from estimator.exceptions import ModelError

STATIC_RESIDUAL_TOL_N = 1e-8      # Newton solution of Eq. (24) at rest
LINEAR_K3_FRACTION = 1e-3         # |k3| of a linear system (k̄ = 0) / |k3| with k̄ = 1000
CONTROL_K3_FRACTION = 1e-3        # |k3| of the linearised control run / |k3| of the system
LINEAR_K1_RTOL = 1e-3             # k1 = m ω1² - k_c for a linear single-mode response
ENERGY_RISE_TOL = 1e-9            # allowed energy rise per sample, relative to E(0)
ENERGY_CONSERVATION_TOL = 1e-7    # relative drift of E when c = 0
SHORT_S = 20.0                    # short records for tests that do not need Table 1
DUFFING_K_LIN = -700.0            # k1 of the Duffing ground truth (N/m)
# Consistent fit of a known k3: measured 0.4 % at 0.8 m, 2-3 % at 0.2 m. The rest is the
# rig's own floor (~1/A²): its observed mass carries the damper, so ẍ jumps at t = 0 in the
# odd extension of the record (the chains' observed mass 3 has no damper).
DUFFING_K3_RTOL = 0.05
DUFFING_K1_RTOL = 0.005
# Quadratic + cubic oscillator against its small-amplitude effective cubic (measured 7.8 % at
# 0.22 m: higher-order amplitude terms plus the floor; the plain fit is 36 % off).
DUFFING_EFFECTIVE_RTOL = 0.1
DUFFING_K2_RTOL = 0.05            # Eq. (30) k2 with a band widened past 2 ω1 (measured 1.6 %)


def _digits(fit):
    # k1, k3 of both fits to REPORTED_DIGITS significant digits, the small k2 of Eq. (30) to
    # REPORTED_K2_DIGITS (its third digit moves when the sampling interval is halved).
    main = [f"{v:.{REPORTED_DIGITS}g}" for v in
            (fit.k1_eq29, fit.k3_eq29, fit.k1_eq30, fit.k3_eq30)]
    return [*main, f"{fit.k2_eq30:.{REPORTED_K2_DIGITS}g}"]


@pytest.fixture(scope="module")
def table_fig7() -> ChainTable:
    return chain_table((1, 2, 3, 4), preset="fig7", control=True)


@pytest.fixture(scope="module")
def table_fig8() -> ChainTable:
    return chain_table((1, 2, 3, 4), preset="fig8")


class TestCouplingMatrix:
    def test_one_chain_is_path_laplacian(self):
        k = 123.0
        expected = k * np.array([[1, -1, 0], [-1, 2, -1], [0, -1, 1]])
        np.testing.assert_array_equal(coupling_matrix(1, k), expected)

    def test_grid_laplacian_matches_eq25_pattern(self):
        k = 2.0
        K = coupling_matrix(3, k)
        # Eq. (25): diagonal 2k 3k 2k | 3k 4k 3k | 2k 3k 2k, rows sum to zero.
        np.testing.assert_array_equal(np.diag(K) / k, [2, 3, 2, 3, 4, 3, 2, 3, 2])
        np.testing.assert_allclose(K.sum(axis=1), 0.0, atol=1e-12)
        assert K[0, 3] == -k and K[0, 2] == 0 and K[3, 6] == -k and K[1, 4] == -k
        np.testing.assert_array_equal(K, K.T)

    def test_bad_arguments(self):
        with pytest.raises(ModelError, match="n_chains"):
            coupling_matrix(0, 1.0)
        with pytest.raises(ModelError, match="coupling_stiffness_N_per_m"):
            coupling_matrix(1, -1.0)


class TestChainSystem:
    def test_eq26_layout(self):
        s = chain_system(2, ChainParameters())
        np.testing.assert_array_equal(np.diag(s.damping), [0.5, 0, 0, 0.5, 0, 0])
        np.testing.assert_array_equal(np.diag(s.contact), [1000, 0, 0, 1000, 0, 0])
        np.testing.assert_array_equal(s.cubic, [1000, 0, 0, 1000, 0, 0])
        np.testing.assert_array_equal(s.load, [0, 0, 100, 0, 0, 400])

    def test_too_many_chains(self):
        with pytest.raises(ModelError, match="n_chains"):
            chain_system(5, ChainParameters())

    def test_parameter_validation(self):
        with pytest.raises(ModelError, match="mass_kg"):
            ChainParameters(mass_kg=0.0)
        with pytest.raises(ModelError, match="damping_N_s_per_m"):
            ChainParameters(damping_N_s_per_m=-1.0)
        with pytest.raises(ModelError, match="preset"):
            ChainParameters.preset("fig9")
        with pytest.raises(ModelError, match="preloads_N"):
            ChainParameters(preloads_N=(float("nan"),))


class TestStaticEquilibrium:
    @pytest.mark.parametrize("n", [1, 2, 3, 4])
    def test_solves_eq24_at_rest(self, n):
        s = chain_system(n, ChainParameters())
        x = static_equilibrium(s)
        residual = equation_24_residual(s, x, np.zeros(s.n_dof), np.zeros(s.n_dof))
        assert np.max(np.abs(residual)) < STATIC_RESIDUAL_TOL_N

    def test_one_chain_analytic(self):
        # Whole preload passes through the chain: k_c x1 + k̄ x1³ = P, x_{j+1} = x_j + P/k.
        p = ChainParameters(coupling_stiffness_N_per_m=250.0)
        x = static_equilibrium(chain_system(1, p))
        P = p.preloads_N[0]
        roots = np.roots([p.cubic_stiffness_N_per_m3, 0.0, p.contact_stiffness_N_per_m, -P])
        x1 = roots[np.abs(roots.imag) < 1e-12].real[0]
        np.testing.assert_allclose(x, [x1, x1 + P / 250.0, x1 + 2 * P / 250.0], rtol=1e-12)


class TestSimulation:
    def test_impulse_is_initial_velocity(self):
        r = simulate_chain(1, duration_s=1.0, impact_mass=2)
        np.testing.assert_allclose(r.velocity_m_s[:, 0], [0, 0, 50.0])
        np.testing.assert_allclose(r.displacement_m[:, 0], r.equilibrium_m)

    def test_energy_decays_with_damping(self):
        r = simulate_chain(2, duration_s=SHORT_S)
        e = mechanical_energy(r)
        assert np.all(np.diff(e) <= ENERGY_RISE_TOL * abs(e[0]))
        assert e[-1] < e[0] - 1.0  # lost a measurable amount of energy (J)

    def test_energy_conserved_without_damping(self):
        p = ChainParameters(damping_N_s_per_m=0.0)
        # Tight tolerances: this checks the physics, not the default (Table 1) accuracy.
        e = mechanical_energy(simulate_chain(2, p, duration_s=SHORT_S, rtol=1e-10,
                                             atol=1e-12))
        assert np.ptp(e) <= ENERGY_CONSERVATION_TOL * abs(e[0])

    def test_spectrum_peak_at_linear_mode_for_linear_system(self):
        p = ChainParameters(cubic_stiffness_N_per_m3=0.0)
        r = simulate_chain(1, p, duration_s=SHORT_S)
        omega, amp = response_spectrum(r, 0)
        natural, _ = linear_modes(r.system, r.equilibrium_m)
        # The peak of mass 1's spectrum is a natural frequency, within one FFT bin.
        assert np.min(np.abs(natural - omega[np.argmax(amp)])) <= 2 * np.pi / SHORT_S

    def test_unsupported_chain_has_no_equilibrium(self):
        p = ChainParameters(coupling_stiffness_N_per_m=0.0)
        with pytest.raises(ModelError, match="equilibrium"):
            static_equilibrium(chain_system(1, p))

    def test_bad_arguments(self):
        with pytest.raises(ModelError, match="impact_mass"):
            simulate_chain(1, duration_s=1.0, impact_mass=3)
        with pytest.raises(ModelError, match="sample_interval_s"):
            simulate_chain(1, duration_s=10.0, sample_interval_s=0.5)
        with pytest.raises(ModelError, match="duration_s"):
            simulate_chain(1, duration_s=-1.0)


class TestFitCorrection:
    def test_recovers_exact_polynomial(self):
        x = np.linspace(-0.3, 0.3, 101)
        (k1, k3), rms = fit_correction(x, -900.0 * x + 250.0 * x**3, 29)
        np.testing.assert_allclose([k1, k3], [-900.0, 250.0], rtol=1e-10)
        coef, _ = fit_correction(x, 2.0 * x - 5.0 * x**2 + 7.0 * x**3, 30)
        np.testing.assert_allclose(coef, [2.0, -5.0, 7.0], rtol=1e-10)
        assert rms < 1e-10

    def test_given_regressors_and_damping_term(self):
        t = np.linspace(0.0, 10.0, 501)
        x, cube, square, v = np.sin(t), 0.3 * np.sin(1.1 * t), np.cos(0.7 * t), np.cos(t)
        force = -700.0 * x + 120.0 * cube + 9.0 * square + 0.25 * v
        coef, rms = fit_correction(x, force, 29, cube_m3=cube, velocity_m_s=v,
                                   square_m2=square)
        assert rms > 1.0  # the square is not in the Eq. (29) model
        coef, rms = fit_correction(x, force, 30, square_m2=square, cube_m3=cube,
                                   velocity_m_s=v)
        np.testing.assert_allclose(coef, [-700.0, 9.0, 120.0, 0.25], rtol=1e-10)
        assert rms < 1e-9

    def test_bad_arguments(self):
        with pytest.raises(ModelError, match="equation"):
            fit_correction(np.ones(5), np.ones(5), 31)
        with pytest.raises(ModelError, match="x_m"):
            fit_correction([np.nan] * 5, np.ones(5))
        with pytest.raises(ModelError, match="same length"):
            fit_correction(np.ones(5), np.ones(5), cube_m3=np.ones(4))
        with pytest.raises(ModelError, match="velocity_m_s"):
            fit_correction(np.ones(5), np.ones(5), velocity_m_s=[np.inf] * 5)
        with pytest.raises(ModelError, match="identically zero"):
            fit_correction(np.linspace(0, 1, 6), np.ones(6), cube_m3=np.zeros(6))
        with pytest.raises(ModelError, match="linearly dependent"):
            x = np.linspace(0, 1, 6)
            fit_correction(x, np.ones(6), cube_m3=2.0 * x)


def _duffing_response(k3_N_per_m3, velocity_m_s, k2_N_per_m2=0.0, duration_s=60.0):
    """A one-mass Duffing oscillator m ẍ + c ẋ + (k_c + k_lin) x + k2 x² + k3 x³ = 0 with the
    captions' m, c, k_c and k_lin = DUFFING_K_LIN (so k1 = k_lin), as a ChainResponse."""
    from scipy.integrate import solve_ivp

    m, c, kc = 1.0, 0.5, 1000.0

    def rhs(_t, y):
        x, v = y
        return [v, -(c * v + (kc + DUFFING_K_LIN) * x + k2_N_per_m2 * x**2
                     + k3_N_per_m3 * x**3) / m]

    t = np.arange(int(round(duration_s / 0.01))) * 0.01
    sol = solve_ivp(rhs, (0.0, t[-1]), [0.0, velocity_m_s], method="DOP853", t_eval=t,
                    rtol=1e-11, atol=1e-13)
    one = np.ones((1, 1))
    system = ChainSystem(n_chains=1, mass=m * one, damping=c * one, contact=kc * one,
                         coupling=DUFFING_K_LIN * one, cubic=np.zeros(1), load=np.zeros(1),
                         base_index=np.array([0]), preload_index=np.array([0]))
    return ChainResponse(system=system, time_s=t, displacement_m=sol.y[:1],
                         velocity_m_s=sol.y[1:], equilibrium_m=np.zeros(1), impact_mass=0,
                         impulse_N_s=velocity_m_s, n_rhs_evaluations=sol.nfev)


class TestDuffingGroundTruth:
    """The Eq. (28)-(29) pipeline on a single oscillator whose F_cor(x) is known exactly."""

    @pytest.mark.parametrize("k3, v0", [(100.0, 20.0), (100.0, 5.0), (-50.0, 5.0)])
    def test_consistent_fit_recovers_k3(self, k3, v0):
        cf = correction_force(_duffing_response(k3, v0), mass_index=0)
        (k1, k3_fit), damping, _ = fit_correction_force(cf, 29, "consistent")
        assert k3_fit == pytest.approx(k3, rel=DUFFING_K3_RTOL)
        assert k1 == pytest.approx(DUFFING_K_LIN, rel=DUFFING_K1_RTOL)
        assert abs(damping) < 0.05  # the oscillator's damping is the reduced model's c

    def test_plain_fit_is_attenuated(self):
        # Why "consistent" is the default: the plain regression on x³ loses ~30 % of k3.
        cf = correction_force(_duffing_response(100.0, 20.0), mass_index=0)
        (_, k3_plain), damping, _ = fit_correction_force(cf, 29, "plain")
        assert 0.65 < k3_plain / 100.0 < 0.75 and np.isnan(damping)

    def test_quadratic_term_gives_effective_cubic(self):
        # Eq. (29) of a k2 + k3 oscillator measures k3 - 10 k2²/(9 k_lin') (Nayfeh & Mook),
        # k_lin' = k_c + k_lin the linear stiffness: the small-amplitude limit.
        k2, k3, v0 = 300.0, 100.0, 5.0
        cf = correction_force(_duffing_response(k3, v0, k2_N_per_m2=k2), mass_index=0)
        (_, k3_fit), _, _ = fit_correction_force(cf, 29, "consistent")
        expected = k3 - 10.0 * k2**2 / (9.0 * (1000.0 + DUFFING_K_LIN))
        assert k3_fit == pytest.approx(expected, rel=DUFFING_EFFECTIVE_RTOL)

    def test_widened_band_identifies_k2(self):
        # With 2 ω1 inside a widened band, Eq. (30) recovers k2 (measured 305 vs 300 N/m²);
        # its k3 is then not the bare cubic (the band still excludes the static shift that
        # x² also drives), which is why the default band stops below 2 ω1.
        w1 = np.sqrt(1000.0 + DUFFING_K_LIN)
        cf = correction_force(_duffing_response(100.0, 5.0, k2_N_per_m2=300.0), mass_index=0,
                              band_rad_s=(0.5 * w1, 2.6 * w1))
        (_, k2, _), _, _ = fit_correction_force(cf, 30, "consistent")
        assert k2 == pytest.approx(300.0, rel=DUFFING_K2_RTOL)

    def test_bad_method(self):
        cf = correction_force(_duffing_response(100.0, 5.0, duration_s=10.0), mass_index=0)
        with pytest.raises(ModelError, match="fit_method"):
            fit_correction_force(cf, 29, "robust")
        with pytest.raises(ModelError, match="fit_method"):
            analyse_chain(1, fit_method="robust")

    def test_end_taper(self):
        w = end_taper(10, 0.2)
        np.testing.assert_allclose(w[:8], 1.0)
        assert w[-1] == 0.0
        with pytest.raises(ModelError, match="taper_fraction"):
            end_taper(10, 0.7)


class TestFirstModeMass:
    @pytest.mark.parametrize("n", [1, 4])
    def test_is_preloaded_end_for_captions(self, n):
        s = chain_system(n, ChainParameters())
        assert first_mode_mass(s, static_equilibrium(s)) == 2  # mass 3 of chain 1

    def test_matches_mode_shape(self):
        s = chain_system(1, ChainParameters(coupling_stiffness_N_per_m=100.0))
        x = static_equilibrium(s)
        _, modes = linear_modes(s, x)
        # Soft coupling: mass 1 barely moves in the first mode, mass 3 most.
        assert abs(modes[0, 0]) < 0.1 * abs(modes[2, 0])
        assert first_mode_mass(s, x) == 2


class TestBandWindow:
    def test_shape(self):
        w = np.linspace(0.0, 20.0, 2001)
        g = band_window(w, 5.0, 15.0, 0.25)
        assert np.all(g[(w < 5.0) | (w > 15.0)] == 0.0)
        np.testing.assert_allclose(g[(w >= 7.5) & (w <= 12.5)], 1.0)
        np.testing.assert_allclose(g[np.argmin(np.abs(w - 6.25))], 0.5, atol=1e-2)
        assert np.all(np.diff(g[w <= 10.0]) >= 0.0)
        assert np.all(np.diff(g[w >= 10.0]) <= 0.0)

    def test_bad_edge(self):
        with pytest.raises(ModelError, match="edge_fraction"):
            band_window(np.ones(3), 1.0, 2.0, 0.6)


class TestCorrectionForce:
    def test_linear_single_mode_gives_linear_force(self):
        # Linear system: the band-limited first-mode response obeys F_cor = (m ω1² - k_c) x.
        p = ChainParameters(cubic_stiffness_N_per_m3=0.0)
        r = simulate_chain(1, p, duration_s=SHORT_S)
        cf = correction_force(r, p)
        assert cf.mass_index == 2
        ratio = np.dot(cf.force_N, cf.x_m) / np.dot(cf.x_m, cf.x_m)
        np.testing.assert_allclose(ratio, cf.first_mode_rad_s**2 - 1000.0, rtol=LINEAR_K1_RTOL)

    def test_bad_arguments(self):
        r = simulate_chain(1, duration_s=5.0)
        with pytest.raises(ModelError, match="mass_index"):
            correction_force(r, mass_index=3)
        with pytest.raises(ModelError, match="skip_periods"):
            correction_force(r, skip_periods=-1.0)
        with pytest.raises(ModelError, match="band_rad_s"):
            correction_force(r, band_rad_s=(10.0, 1.0))


class TestAnalyseChain:
    def test_linear_system_has_no_cubic_term(self, table_fig7):
        # The defect being fixed: the old pipeline gave k̄ = 0 and k̄ = 1000 the same k3.
        # Now a linear system gives |k3| < 1 % of the cubic system's at the default k
        # (measured: ~2e-5 of it). Reference: the Fig. 7 one-chain fit (k̄ = 1000).
        reference = table_fig7.fits[0]
        linear = analyse_chain(1, ChainParameters(cubic_stiffness_N_per_m3=0.0))
        assert abs(linear.k3_eq29) < LINEAR_K3_FRACTION * abs(reference.k3_eq29)
        assert abs(linear.k3_eq30) < LINEAR_K3_FRACTION * abs(reference.k3_eq30)
        # ... and k1 is m ω1² - k_c of the linear first mode.
        np.testing.assert_allclose(linear.k1_eq29, linear.first_mode_rad_s**2 - 1000.0,
                                   rtol=LINEAR_K1_RTOL)

    def test_linear_system_soft_coupling(self, table_fig7):
        # k = 100 N/m, where the old pipeline failed (mass 1 barely in the first mode). The
        # linear system is stepped exactly (linearised=True, identical to k̄ = 0, see below).
        linear = analyse_chain(1, ChainParameters(cubic_stiffness_N_per_m3=0.0,
                                                  coupling_stiffness_N_per_m=100.0),
                               linearised=True)
        assert abs(linear.k3_eq29) < LINEAR_K3_FRACTION * abs(table_fig7.fits[0].k3_eq29)

    def test_linearised_run_equals_nonlinear_run_when_linear(self):
        p = ChainParameters(cubic_stiffness_N_per_m3=0.0)
        a = simulate_chain(2, p, duration_s=10.0)
        b = simulate_chain(2, p, duration_s=10.0, linearised=True)
        np.testing.assert_allclose(b.displacement_m, a.displacement_m, atol=1e-6)

    def test_halving_step_and_tolerances_changes_no_reported_digit(self, table_fig7):
        a = table_fig7.fits[0]   # default rtol, atol and sample interval, one chain
        b = analyse_chain(1, rtol=0.5e-8, atol=0.5e-10)
        c = analyse_chain(1, sample_interval_s=0.005)
        assert _digits(a) == _digits(b) == _digits(c)
        # The plain fit reports a (near-zero) k2: its REPORTED_K2_DIGITS hold too.
        plain = [analyse_chain(1, fit_method="plain", **kw)
                 for kw in ({}, {"rtol": 0.5e-8, "atol": 0.5e-10}, {"sample_interval_s": 0.005})]
        assert np.isfinite(plain[0].k2_eq30)
        assert _digits(plain[0]) == _digits(plain[1]) == _digits(plain[2])

    def test_bad_observed_mass(self):
        with pytest.raises(ModelError, match="observed_mass"):
            analyse_chain(1, duration_s=5.0, observed_mass=7)


class TestChainTable:
    @pytest.mark.parametrize("preset", ["fig7", "fig8"])
    def test_k3_falls_strictly_with_chains(self, preset, table_fig7, table_fig8):
        table = table_fig7 if preset == "fig7" else table_fig8
        k3_29 = np.abs([f.k3_eq29 for f in table])
        k3_30 = np.abs([f.k3_eq30 for f in table])
        assert np.all(np.diff(k3_29) < 0), k3_29
        assert np.all(np.diff(k3_30) < 0), k3_30
        assert np.all(np.diff(np.abs([f.k3_eq29_norm for f in table])) < 0)
        assert k3_29[0] / k3_29[-1] > 4.0  # 4.3x at the default k (paper: ~30x)

    def test_control_run_has_no_cubic_term(self, table_fig7):
        # The linearised system through the identical pipeline: k3 ~ 0 next to the real one.
        for f in table_fig7:
            assert abs(f.k3_eq29_control) < CONTROL_K3_FRACTION * abs(f.k3_eq29)
            assert abs(f.k3_eq30_control) < CONTROL_K3_FRACTION * abs(f.k3_eq30)

    def test_k2_not_identifiable_from_first_mode_band(self, table_fig7):
        # x² lives at 0 and 2 ω1, both outside the band: k2 is NaN and Eq. (30)'s k3 is the
        # Eq. (29) one.
        for f in table_fig7:
            assert np.isnan(f.k2_eq30) and f.k3_eq30 == f.k3_eq29
        assert table_fig7.to_dict()[3]["eq30"]["k2"] is None

    def test_quadratic_in_band_fraction(self):
        r = simulate_chain(1, ChainParameters(coupling_stiffness_N_per_m=5000.0),
                           duration_s=30.0)
        default = correction_force(r)
        w1 = default.first_mode_rad_s
        widened = correction_force(r, band_rad_s=(0.5 * w1, 2.6 * w1))
        assert quadratic_in_band_fraction(default) < 0.04
        assert quadratic_in_band_fraction(widened) > 0.2

    def test_plain_method_selectable(self):
        t = chain_table((1,), fit_method="plain", duration_s=SHORT_S)
        f = t.fits[0]
        assert f.fit_method == "plain" and np.isnan(f.damping_correction_N_s_per_m)
        assert np.isfinite(f.k2_eq30)

    def test_first_mode_share_falls_with_chains(self, table_fig7):
        # Fig. 7a: the response of mass 3 spreads over more modes as chains are added.
        share = [f.first_mode_share for f in table_fig7]
        assert share == pytest.approx([0.897, 0.788, 0.650, 0.614], abs=0.005)

    def test_k1_negative_softer_than_contact(self, table_fig7):
        # Paper: k1 < 0, the chain as a whole is softer than k_c.
        assert all(f.k1_eq29 < 0 and f.k1_eq30 < 0 for f in table_fig7)

    def test_outputs(self, table_fig7):
        df = table_fig7.to_pandas()
        assert list(df.index) == [1, 2, 3, 4]
        d = table_fig7.to_dict()
        assert d[0]["chains"] == 1 and set(d[0]["eq30"]) == {"k1", "k2", "k3"}
        json.dumps(d)

    def test_bad_arguments(self):
        with pytest.raises(ModelError, match="chains"):
            chain_table((0,))
        with pytest.raises(ModelError, match="chains"):
            chain_table((5,))
        with pytest.raises(ModelError, match="k"):
            chain_table((1,), k=-1.0)

    def test_parameters_override(self):
        p = ChainParameters.preset("fig8")
        t = chain_table((1,), k=50.0, parameters=p, duration_s=SHORT_S)
        assert t.parameters.coupling_stiffness_N_per_m == 50.0
        assert t.parameters.preloads_N == p.preloads_N
        assert dataclasses.replace(p, coupling_stiffness_N_per_m=50.0) == t.parameters


class TestCouplingSweep:
    def test_monotone_flags(self):
        seen = []
        sweep = coupling_sweep((100.0,), chains=(1, 2), duration_s=30.0,
                               iterate=lambda ks: seen.extend(ks) or ks)
        assert seen == [100.0]
        df = sweep.to_pandas()
        assert len(df) == 2
        expected = abs(df.k3_eq29.iloc[1]) < abs(df.k3_eq29.iloc[0])
        assert sweep.monotone("k3_eq29").tolist() == [expected]

    def test_empty(self):
        with pytest.raises(ModelError, match="k_values"):
            coupling_sweep(())


def _parse(argv):
    parser = argparse.ArgumentParser(prog="bolt-model")
    sub = parser.add_subparsers(dest="command")
    chains_command.add_parser(sub)
    return parser.parse_args(argv)


class TestCli:
    def test_json_and_plot(self, capsys, tmp_path):
        args = _parse(["chains", "--chains", "1", "--json", "--plot", str(tmp_path)])
        assert args.func(args) == 0
        out = json.loads(capsys.readouterr().out)
        assert out[0]["chains"] == 1
        assert set(out[0]["eq29"]) == {"k1", "k3"}
        assert set(out[0]["eq30"]) == {"k1", "k2", "k3"}
        for name in ("fig7a_spectra.png", "fig7b_eq29.png", "fig8_eq30.png"):
            assert (tmp_path / name).read_bytes()[:4] == b"\x89PNG"

    def test_json_has_small_amplitude_limit(self, capsys):
        args = _parse(["chains", "--chains", "1", "--json", "--no-control",
                       "--impulse-scale", "0.1"])
        assert args.func(args) == 0
        row = json.loads(capsys.readouterr().out)[0]
        assert row["small_amplitude"]["k3"] == pytest.approx(85.26, abs=0.01)
        assert row["fit_method"] == "consistent"
        assert row["amplitude_m"] == pytest.approx(0.126, rel=0.05)   # scale 0.1: ~0.13 m
        args = _parse(["chains", "--chains", "1", "--json", "--no-control", "--fit", "plain"])
        assert args.func(args) == 0
        assert json.loads(capsys.readouterr().out)[0]["fit_method"] == "plain"

    def test_sweep(self, capsys):
        args = _parse(["chains", "--chains", "2", "1", "--sweep", "2500", "--json"])
        assert args.func(args) == 0
        out = json.loads(capsys.readouterr().out)
        assert [row["k"] for row in out] == [2500.0]
        assert [c["chains"] for c in out[0]["chains"]] == [1, 2]   # sorted
        k3 = [abs(c["eq29"]["k3"]) for c in out[0]["chains"]]
        assert out[0]["falls_eq29"] == (k3[1] < k3[0]) and out[0]["falls_eq29"]
        # The library sorts by chain count too when judging the fall.
        sweep = coupling_sweep((2500.0,), chains=(2, 1))
        assert sweep.monotone("k3_eq29").tolist() == [True]
        text = chains_command.format_sweep(sweep)
        assert "Eq29 falls" in text and f"{k3[1]:.{REPORTED_DIGITS}g}" in text

    def test_text_table(self, table_fig7):
        text = chains_command.format_table(table_fig7)
        assert "Eq29 k3" in text and "0.0158" in text and "ctrl k3" in text
        assert f"{table_fig7.fits[0].k3_eq29:.{REPORTED_DIGITS}g}" in text

    @pytest.mark.parametrize("argv, option", [(["--chains", "0"], "--chains"),
                                              (["--chains", "5"], "--chains"),
                                              (["--k", "-1"], "--k"),
                                              (["--k", "nan"], "--k"),
                                              (["--impulse-scale", "0"], "--impulse-scale"),
                                              (["--chains", "1", "1"], "--chains"),
                                              (["--k", "100", "--sweep", "200"], "--sweep"),
                                              (["--sweep", "-5"], "--sweep")])
    def test_bad_options(self, argv, option):
        args = _parse(["chains", *argv])
        with pytest.raises(ValueError, match=option):
            chains_command.run(args)
