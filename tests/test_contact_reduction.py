"""Tests of estimator.contact.reduction: Eq. (28) correction force, band windows, the fits."""

from __future__ import annotations

import numpy as np
import pytest

from estimator.contact.model import ChainParameters
from estimator.contact.reduction import (
    as_fit_method,
    band_window,
    correction_force,
    end_taper,
    fit_correction,
    fit_correction_force,
    quadratic_in_band_fraction,
)
from estimator.contact.simulation import simulate_chain, simulate_oscillator, simulate_oscillators
from estimator.contact.table import analyse_chain
from estimator.exceptions import ModelError

LINEAR_K1_RTOL = 1e-3             # k1 = m ω1² - k_c for a linear single-mode response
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


#: The Duffing ground truths of these tests, (k3 N/m³, initial velocity m/s, k2 N/m²).
DUFFING_CASES = ((100.0, 20.0, 0.0), (100.0, 5.0, 0.0), (-50.0, 5.0, 0.0), (100.0, 5.0, 300.0))


@pytest.fixture(scope="module")
def duffing():
    """One-mass Duffing oscillators m ẍ + c ẋ + (k_c + k_lin) x + k2 x² + k3 x³ = 0 with the
    captions' m, c, k_c and k_lin = DUFFING_K_LIN (so k1 = k_lin), as ChainResponses keyed by
    DUFFING_CASES: one batched integration (60 s, rtol 1e-11)."""
    k3, v0, k2 = (np.array(column) for column in zip(*DUFFING_CASES, strict=True))
    responses = simulate_oscillators(v0, linear_N_per_m=DUFFING_K_LIN, quadratic_N_per_m2=k2,
                                     cubic_N_per_m3=k3)
    return dict(zip(DUFFING_CASES, responses, strict=True))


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

    def test_as_fit_method(self):
        assert as_fit_method("plain") == "plain"
        with pytest.raises(ModelError, match="fit_method"):
            as_fit_method("robust")


class TestDuffingGroundTruth:
    """The Eq. (28)-(29) pipeline on a single oscillator whose F_cor(x) is known exactly."""

    @pytest.mark.parametrize("k3, v0", [pytest.param(100.0, 20.0, marks=pytest.mark.slow),
                                        (100.0, 5.0),
                                        pytest.param(-50.0, 5.0, marks=pytest.mark.slow)])
    def test_consistent_fit_recovers_k3(self, k3, v0, duffing):
        cf = correction_force(duffing[(k3, v0, 0.0)], mass_index=0)
        (k1, k3_fit), damping, _ = fit_correction_force(cf, 29, "consistent")
        assert k3_fit == pytest.approx(k3, rel=DUFFING_K3_RTOL)
        assert k1 == pytest.approx(DUFFING_K_LIN, rel=DUFFING_K1_RTOL)
        assert abs(damping) < 0.05  # the oscillator's damping is the reduced model's c

    @pytest.mark.slow
    def test_plain_fit_is_attenuated(self, duffing):
        # Why "consistent" is the default: the plain regression on x³ loses ~30 % of k3.
        cf = correction_force(duffing[(100.0, 20.0, 0.0)], mass_index=0)
        (_, k3_plain), damping, _ = fit_correction_force(cf, 29, "plain")
        assert 0.65 < k3_plain / 100.0 < 0.75 and np.isnan(damping)

    @pytest.mark.slow
    def test_quadratic_term_gives_effective_cubic(self, duffing):
        # Eq. (29) of a k2 + k3 oscillator measures k3 - 10 k2²/(9 k_lin') (Nayfeh & Mook),
        # k_lin' = k_c + k_lin the linear stiffness: the small-amplitude limit.
        k2, k3, v0 = 300.0, 100.0, 5.0
        cf = correction_force(duffing[(k3, v0, k2)], mass_index=0)
        (_, k3_fit), _, _ = fit_correction_force(cf, 29, "consistent")
        expected = k3 - 10.0 * k2**2 / (9.0 * (1000.0 + DUFFING_K_LIN))
        assert k3_fit == pytest.approx(expected, rel=DUFFING_EFFECTIVE_RTOL)

    @pytest.mark.slow
    def test_widened_band_identifies_k2(self, duffing):
        # With 2 ω1 inside a widened band, Eq. (30) recovers k2 (measured 305 vs 300 N/m²);
        # its k3 is then not the bare cubic (the band still excludes the static shift that
        # x² also drives), which is why the default band stops below 2 ω1.
        w1 = np.sqrt(1000.0 + DUFFING_K_LIN)
        cf = correction_force(duffing[(100.0, 5.0, 300.0)], mass_index=0,
                              band_rad_s=(0.5 * w1, 2.6 * w1))
        (_, k2, _), _, _ = fit_correction_force(cf, 30, "consistent")
        assert k2 == pytest.approx(300.0, rel=DUFFING_K2_RTOL)

    def test_bad_method(self):
        cf = correction_force(simulate_oscillator(5.0, linear_N_per_m=DUFFING_K_LIN,
                                                  cubic_N_per_m3=100.0, duration_s=10.0),
                              mass_index=0)
        with pytest.raises(ModelError, match="fit_method"):
            fit_correction_force(cf, 29, "robust")
        with pytest.raises(ModelError, match="fit_method"):
            analyse_chain(1, fit_method="robust")


class TestEndTaper:
    def test_end_taper(self):
        w = end_taper(10, 0.2)
        np.testing.assert_allclose(w[:8], 1.0)
        assert w[-1] == 0.0
        with pytest.raises(ModelError, match="taper_fraction"):
            end_taper(10, 0.7)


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
    @pytest.mark.slow
    def test_linear_single_mode_gives_linear_force(self):
        # Linear system: the band-limited first-mode response obeys F_cor = (m ω1² - k_c) x.
        # Stepped exactly (linearised=True, identical to the integrated k̄ = 0 system:
        # test_contact_simulation).
        p = ChainParameters(cubic_stiffness_N_per_m3=0.0)
        r = simulate_chain(1, p, duration_s=SHORT_S, linearised=True)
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

    @pytest.mark.slow
    def test_quadratic_in_band_fraction(self):
        # x² of a first-mode response lives at 0 and 2 ω1 whatever the springs: the
        # linearised system, stepped exactly, shows it (measured 5e-5 and 0.73; the
        # integrated cubic system 3e-4 and 0.59).
        r = simulate_chain(1, ChainParameters(coupling_stiffness_N_per_m=5000.0),
                           duration_s=30.0, linearised=True)
        default = correction_force(r)
        w1 = default.first_mode_rad_s
        widened = correction_force(r, band_rad_s=(0.5 * w1, 2.6 * w1))
        assert quadratic_in_band_fraction(default) < 0.04
        assert quadratic_in_band_fraction(widened) > 0.2
