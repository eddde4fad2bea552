"""Tests of the small-amplitude limit of the contact-chain model (paper Section 5)."""

from __future__ import annotations

import numpy as np
import pytest

from estimator.chain_backbone import (
    backbone_k3,
    effective_cubic,
    small_amplitude_limit,
    small_amplitude_table,
    write_coupling_figure,
)
from estimator.chains import (
    DEFAULT_COUPLING_N_PER_M,
    ChainParameters,
    analyse_chain,
    chain_system,
    linear_modes,
    static_equilibrium,
)
from estimator.exceptions import ModelError

BACKBONE_RTOL = 0.01        # normal form against the simulated backbone (measured <= 0.3 %)
PIPELINE_LIMIT_FRACTION = 0.1  # pipeline on a first-mode start vs the limit, of |k3(1)|
PIPELINE_K1_RTOL = 0.005       # its k1 against m ω1² - k_c
SWEEP_K_N_PER_M = np.geomspace(400.0, 20000.0, 25)


def _params(preset="fig7", k=DEFAULT_COUPLING_N_PER_M, **kw):
    return ChainParameters.preset(preset, coupling_stiffness_N_per_m=float(k), **kw)


class TestEffectiveCubic:
    def test_single_dof_closed_form(self):
        # Nayfeh & Mook: u'' + w² u + a u² + g u³ = 0 has w_nl² = w² + (3/4)(g - 10a²/9w²) A².
        w, a, g = 3.0, 2.0, 5.0
        gamma, cubic = effective_cubic([w], [[1.0]], [a], [g])
        assert gamma == pytest.approx(g - 10.0 * a**2 / (9.0 * w**2), rel=1e-12)
        assert cubic == g

    def test_no_quadratic_term_is_modal_cubic(self):
        phi = np.array([[0.6, -0.8], [0.8, 0.6]])
        gamma, cubic = effective_cubic([1.0, 3.0], phi, [0.0, 0.0], [2.0, 7.0])
        assert gamma == pytest.approx(2.0 * 0.6**4 + 7.0 * 0.8**4, rel=1e-12) == cubic

    def test_internal_resonance_and_shapes(self):
        with pytest.raises(ModelError, match="2:1 internal resonance"):
            effective_cubic([1.0, 2.0], np.eye(2), [1.0, 1.0], [1.0, 1.0])
        with pytest.raises(ModelError, match="modes must be"):
            effective_cubic([1.0, 3.0], np.eye(3), [1.0, 1.0], [1.0, 1.0])
        with pytest.raises(ModelError, match="omega_rad_s"):
            effective_cubic([0.0, 3.0], np.eye(2), [1.0, 1.0], [1.0, 1.0])


class TestSmallAmplitudeLimit:
    @pytest.mark.parametrize("n", [1, 2, 3, 4])
    def test_matches_simulated_backbone(self, n):
        # Undamped Eq. (24) started on mode 1, frequency from zero crossings: no perturbation
        # theory in the reference.
        limit = small_amplitude_limit(n, _params())
        assert backbone_k3(n, _params()) == pytest.approx(limit.k3, rel=BACKBONE_RTOL)

    def test_k1_is_first_mode_minus_contact(self):
        p = _params()
        s = chain_system(2, p)
        w, _ = linear_modes(s, static_equilibrium(s))
        lim = small_amplitude_limit(2, p)
        assert lim.k1 == pytest.approx(w[0] ** 2 - 1000.0, rel=1e-12)
        assert lim.k1 < 0 and lim.observed_mass == 2

    def test_linear_system_has_zero_k3(self):
        lim = small_amplitude_limit(3, _params(cubic_stiffness_N_per_m3=0.0))
        assert lim.k3 == 0.0 and lim.k3_cubic_only == 0.0

    def test_eq29_pipeline_started_on_first_mode_reaches_limit(self):
        # The paper's FFT route (consistent fit), started on the first mode alone with a
        # modal velocity of 3 (mass-3 amplitudes 0.05-0.11 m): measured 88.6, 37.3, -18.7,
        # -38.6 N/m³ against 85.3, 31.8, -18.6, -39.2.
        p = _params()
        limits = small_amplitude_table(parameters=p)
        tolerance = PIPELINE_LIMIT_FRACTION * limits[0].k3
        for lim in limits:
            fit = analyse_chain(lim.n_chains, p, first_mode_velocity=3.0)
            assert abs(fit.k3_eq29 - lim.k3) < tolerance, (lim.n_chains, fit.k3_eq29)
            assert fit.k1_eq29 == pytest.approx(lim.k1, rel=PIPELINE_K1_RTOL)

    @pytest.mark.parametrize("preset", ["fig7", "fig8"])
    def test_trend_over_coupling(self, preset):
        # The findings stated in the module docstring, over k = 400-20000 N/m.
        for k in SWEEP_K_N_PER_M:
            table = small_amplitude_table(parameters=_params(preset, k))
            k3 = np.array([lim.k3 for lim in table])
            cubic = np.array([lim.k3_cubic_only for lim in table])
            assert np.all(np.diff(k3) < 0), (k, k3)         # signed k3 falls strictly
            assert np.all(np.diff(cubic) < 0), (k, cubic)   # cubic part alone falls
            assert abs(k3[3]) < abs(k3[0]), (k, k3)         # 4 chains below 1 chain
            assert k3[0] > 0 > k3[3]                        # hardening -> softening

    def test_abs_k3_not_monotone_at_default_k(self):
        # The paper's strict fall of |k3| to 4 chains is not the small-amplitude limit.
        k3 = [lim.k3 for lim in small_amplitude_table(parameters=_params())]
        assert k3 == pytest.approx([85.26, 31.82, -18.56, -39.25], abs=0.01)
        assert abs(k3[3]) > abs(k3[2])

    def test_bad_arguments(self):
        with pytest.raises(ModelError, match="observed_mass"):
            small_amplitude_limit(1, observed_mass=3)
        with pytest.raises(ModelError, match="chains"):
            small_amplitude_table(())
        with pytest.raises(ModelError, match="modal_amplitude"):
            backbone_k3(1, modal_amplitude=0.0)

    def test_to_dict(self):
        d = small_amplitude_limit(1).to_dict()
        assert set(d) >= {"k1", "k3", "k3_cubic_only"} and d["observed_mass"] == 3


class TestImpulseScale:
    def test_scales_every_impulse(self):
        p = _params().with_impulse_scale(0.1)
        assert p.impulses_N_s == pytest.approx((5.0, 10.0, 14.0, 20.0))
        with pytest.raises(ModelError, match="impulse_scale"):
            _params().with_impulse_scale(0.0)


class TestCouplingFigure:
    def test_writes_png(self, tmp_path):
        path = write_coupling_figure(tmp_path, "fig8", n_points=20)
        assert path.name == "chains_k3_vs_coupling_fig8.png"
        assert path.read_bytes()[:4] == b"\x89PNG"

    def test_bad_range(self, tmp_path):
        with pytest.raises(ModelError, match="k_range"):
            write_coupling_figure(tmp_path, k_range_N_per_m=(0.0, 10.0))
