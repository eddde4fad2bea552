"""Tests of estimator.contact.backbone: the small-amplitude limit of the chains (Section 5)."""

from __future__ import annotations

import numpy as np
import pytest

from estimator.contact.backbone import (
    backbone_k3,
    backbone_k3_many,
    effective_cubic,
    small_amplitude_limit,
    small_amplitude_table,
)
from estimator.contact.model import (
    DEFAULT_COUPLING_N_PER_M,
    ChainParameters,
    chain_system,
    linear_modes,
    static_equilibrium,
)
from estimator.contact.simulation import ChainRun
from estimator.contact.table import analyse_chains
from estimator.exceptions import ModelError

BACKBONE_RTOL = 0.002       # normal form against the simulated backbone (measured <= 0.07 %)
# The Eq. (28)-(29) pipeline started on the first mode against the limit, per chain count:
# modal velocity -> relative tolerance (measured worst 5.1 % at 6, 11.5 % at 4, 3 chains).
PIPELINE_LIMIT_RTOL = {6.0: 0.08, 4.0: 0.15}
PIPELINE_K1_RTOL = 0.005       # its k1 against m ω1² - k_c
SWEEP_K_N_PER_M = np.geomspace(400.0, 20000.0, 25)
BACKBONE_CASES = ((1, 2500.0), (2, 2500.0), (3, 2500.0), (4, 2500.0), (4, 1000.0),
                  (3, 5000.0))   # (chains, k N/m)
BATCH_RTOL = 1e-6   # one case alone against the same case in a batch (both within rtol 1e-11)


def _params(preset="fig7", k=DEFAULT_COUPLING_N_PER_M, **kw):
    return ChainParameters.preset(preset, coupling_stiffness_N_per_m=float(k), **kw)


@pytest.fixture(scope="module")
def simulated_backbones() -> dict:
    """The undamped Eq. (24) started on mode 1, every case of BACKBONE_CASES in one batch."""
    k3 = backbone_k3_many([(n, _params(k=k)) for n, k in BACKBONE_CASES])
    return dict(zip(BACKBONE_CASES, k3, strict=True))


@pytest.fixture(scope="module")
def first_mode_fits() -> dict:
    """The Eq. (28)-(29) pipeline on 1-4 chains started on the first mode alone, per modal
    velocity of PIPELINE_LIMIT_RTOL: all eight runs in one batch."""
    velocities = sorted(PIPELINE_LIMIT_RTOL)
    runs = [ChainRun(n, _params(), first_mode_velocity=v) for v in velocities
            for n in (1, 2, 3, 4)]
    fits = iter(analyse_chains(runs))
    return {v: [next(fits) for _ in range(4)] for v in velocities}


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
        with pytest.raises(ModelError, match="modes must be"):
            effective_cubic([], np.zeros((0, 0)), [], [])
        with pytest.raises(ModelError, match="modes"):
            effective_cubic([1.0, 3.0], [[np.nan, 0.0], [0.0, 1.0]], [1.0, 1.0], [1.0, 1.0])


class TestSmallAmplitudeLimit:
    @pytest.mark.slow
    @pytest.mark.parametrize("n, k", BACKBONE_CASES)
    def test_matches_simulated_backbone(self, n, k, simulated_backbones):
        # Undamped Eq. (24) started on mode 1, frequency from zero crossings: no perturbation
        # theory in the reference.
        limit = small_amplitude_limit(n, _params(k=k))
        assert simulated_backbones[(n, k)] == pytest.approx(limit.k3, rel=BACKBONE_RTOL)

    @pytest.mark.slow
    def test_one_case_alone_is_the_batched_case(self, simulated_backbones):
        # backbone_k3 integrates its case alone: the batch shares steps, not results.
        one = backbone_k3(1, _params())
        assert one == pytest.approx(simulated_backbones[(1, 2500.0)], rel=BATCH_RTOL)

    def test_observed_mass_scales_k3(self):
        # k3 = m Γ / Φ_o1²: the same Γ seen from another mass.
        p = _params()
        s = chain_system(2, p)
        _, modes = linear_modes(s, static_equilibrium(s))
        a = small_amplitude_limit(2, p)
        b = small_amplitude_limit(2, p, observed_mass=0)
        assert b.observed_mass == 0
        assert b.k3 * modes[0, 0] ** 2 == pytest.approx(a.k3 * modes[2, 0] ** 2, rel=1e-12)

    def test_near_internal_resonance_is_flagged(self):
        # 4 chains, Fig. 7 preloads: a mode crosses 2 ω1 near k = 1665 N/m.
        lim = small_amplitude_limit(4, _params(k=1665.0))
        assert lim.resonant and np.isnan(lim.k3) and lim.to_dict()["k3"] is None
        assert np.isfinite(lim.k3_cubic_only)
        assert not small_amplitude_limit(4, _params(k=2500.0)).resonant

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

    @pytest.mark.slow
    @pytest.mark.parametrize("velocity", sorted(PIPELINE_LIMIT_RTOL))
    def test_eq29_pipeline_started_on_first_mode_reaches_limit(self, velocity,
                                                              first_mode_fits):
        # The paper's FFT route (consistent fit), started on the first mode alone (mass-3
        # amplitudes 0.07-0.23 m): measured 84.3, 33.3, -19.5, -38.3 N/m³ at modal velocity
        # 6 against the limit 85.3, 31.8, -18.6, -39.2.
        p = _params()
        for lim, fit in zip(small_amplitude_table(parameters=p), first_mode_fits[velocity],
                            strict=True):
            assert fit.n_chains == lim.n_chains
            assert fit.k3_eq29 == pytest.approx(lim.k3, rel=PIPELINE_LIMIT_RTOL[velocity])
            assert fit.k1_eq29 == pytest.approx(lim.k1, rel=PIPELINE_K1_RTOL)

    @pytest.mark.parametrize("preset", ["fig7", "fig8"])
    def test_trend_over_coupling(self, preset):
        # The findings stated in docs/section5.md, over k = 400-20000 N/m.
        checked = 0
        for k in SWEEP_K_N_PER_M:
            table = small_amplitude_table(parameters=_params(preset, k))
            if any(lim.resonant for lim in table):
                continue   # 2:1 window (test_near_internal_resonance_is_flagged)
            checked += 1
            k3 = np.array([lim.k3 for lim in table])
            cubic = np.array([lim.k3_cubic_only for lim in table])
            assert np.all(np.diff(k3) < 0), (k, k3)         # signed k3 falls strictly
            assert np.all(np.diff(cubic) < 0), (k, cubic)   # cubic part alone falls
            assert abs(k3[3]) < abs(k3[0]), (k, k3)         # 4 chains below 1 chain
            assert k3[0] > 0 > k3[3]                        # hardening -> softening
        assert checked >= len(SWEEP_K_N_PER_M) - 3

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
