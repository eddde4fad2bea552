"""Tests of estimator.contact.table: one chain count, Table 1 and the coupling sweep."""

from __future__ import annotations

import dataclasses
import json

import contact_tables
import numpy as np
import pytest

from estimator.contact.model import ChainParameters
from estimator.contact.simulation import (
    DEFAULT_ATOL,
    DEFAULT_DURATION_S,
    DEFAULT_RTOL,
    DEFAULT_SAMPLE_INTERVAL_S,
    ChainRun,
    simulate_chain,
)
from estimator.contact.table import (
    REPORTED_DIGITS,
    REPORTED_K2_DIGITS,
    ChainTable,
    analyse_chain,
    analyse_chains,
    analyse_response,
    chain_table,
    chain_tables,
    coupling_sweep,
)
from estimator.exceptions import ModelError

LINEAR_K3_FRACTION = 1e-3         # |k3| of a linear system (k̄ = 0) / |k3| with k̄ = 1000
CONTROL_K3_FRACTION = 1e-3        # |k3| of the linearised control run / |k3| of the system
LINEAR_K1_RTOL = 1e-3             # k1 = m ω1² - k_c for a linear single-mode response
SHORT_S = 20.0                    # short records for tests that do not need Table 1
TINY_S = 10.0                     # records for tests of options and bookkeeping only


def _digits(fit):
    # k1, k3 of both fits to REPORTED_DIGITS significant digits, the small k2 of Eq. (30) to
    # REPORTED_K2_DIGITS (its third digit moves when the sampling interval is halved).
    main = [f"{v:.{REPORTED_DIGITS}g}" for v in
            (fit.k1_eq29, fit.k3_eq29, fit.k1_eq30, fit.k3_eq30)]
    return [*main, f"{fit.k2_eq30:.{REPORTED_K2_DIGITS}g}"]


@pytest.fixture(scope="module")
def table_fig7() -> ChainTable:
    return contact_tables.table_fig7()


@pytest.fixture(scope="module")
def table_fig8() -> ChainTable:
    return contact_tables.table_fig8()


class TestAnalyseChain:
    @pytest.mark.slow   # needs Table 1 (the shared fixture)
    def test_linear_system_has_no_cubic_term(self, table_fig7):
        # A linear system gives |k3| < 0.1 % of the cubic system's at the default k.
        # Reference: the Fig. 7 one-chain fit (k̄ = 1000). The linear system is stepped
        # exactly (linearised=True, identical to the integrated k̄ = 0 system:
        # test_contact_simulation).
        reference = table_fig7.fits[0]
        linear = analyse_chain(1, ChainParameters(cubic_stiffness_N_per_m3=0.0),
                               linearised=True)
        assert abs(linear.k3_eq29) < LINEAR_K3_FRACTION * abs(reference.k3_eq29)
        assert abs(linear.k3_eq30) < LINEAR_K3_FRACTION * abs(reference.k3_eq30)
        # ... and k1 is m ω1² - k_c of the linear first mode.
        np.testing.assert_allclose(linear.k1_eq29, linear.first_mode_rad_s**2 - 1000.0,
                                   rtol=LINEAR_K1_RTOL)

    @pytest.mark.slow   # needs Table 1 (the shared fixture)
    def test_linear_system_soft_coupling(self, table_fig7):
        # k = 100 N/m, where mass 1 barely moves in the first mode. The linear system is
        # stepped exactly (linearised=True, identical to k̄ = 0, test_contact_simulation).
        linear = analyse_chain(1, ChainParameters(cubic_stiffness_N_per_m3=0.0,
                                                  coupling_stiffness_N_per_m=100.0),
                               linearised=True)
        assert abs(linear.k3_eq29) < LINEAR_K3_FRACTION * abs(table_fig7.fits[0].k3_eq29)

    @pytest.mark.slow
    def test_halving_step_and_tolerances_changes_no_reported_digit(self):
        # Default, halved tolerances, halved sampling interval; both fits from each. The
        # integrator's steps do not depend on the output grid (dense output), so the
        # default record is every other sample of the halved-interval run: two
        # integrations give the three records.
        fine = simulate_chain(1, sample_interval_s=0.5 * DEFAULT_SAMPLE_INTERVAL_S)
        default = dataclasses.replace(fine, time_s=fine.time_s[::2],
                                      displacement_m=fine.displacement_m[:, ::2],
                                      velocity_m_s=fine.velocity_m_s[:, ::2])
        assert default.time_s.size == round(DEFAULT_DURATION_S / DEFAULT_SAMPLE_INTERVAL_S)
        np.testing.assert_allclose(default.sample_interval_s, DEFAULT_SAMPLE_INTERVAL_S)
        tight = simulate_chain(1, rtol=0.5 * DEFAULT_RTOL, atol=0.5 * DEFAULT_ATOL)
        responses = [default, tight, fine]
        a, b, c = (analyse_response(r) for r in responses)
        assert _digits(a) == _digits(b) == _digits(c)
        # The plain fit reports a (near-zero) k2: its REPORTED_K2_DIGITS hold too.
        plain = [analyse_response(r, fit_method="plain") for r in responses]
        assert np.isfinite(plain[0].k2_eq30)
        assert _digits(plain[0]) == _digits(plain[1]) == _digits(plain[2])

    def test_analyse_chain_is_simulation_then_response(self):
        r = simulate_chain(1, duration_s=SHORT_S, linearised=True)
        a = analyse_response(r)
        b = analyse_chain(1, duration_s=SHORT_S, linearised=True)
        assert a.to_dict() == b.to_dict() and a.linearised

    def test_bad_observed_mass(self):
        # Refused before the simulation.
        with pytest.raises(ModelError, match="observed_mass"):
            analyse_chain(1, duration_s=5.0, observed_mass=7)
        with pytest.raises(ModelError, match="observed_mass"):
            analyse_chains([ChainRun(2), ChainRun(1)], duration_s=5.0, observed_mass=5)


@pytest.mark.slow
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


class TestChainTableOptions:
    def test_plain_method_selectable(self):
        t = chain_table((1,), fit_method="plain", duration_s=TINY_S)
        f = t.fits[0]
        assert f.fit_method == "plain" and np.isnan(f.damping_correction_N_s_per_m)
        assert np.isfinite(f.k2_eq30)

    def test_tables_in_one_batch_are_the_tables_alone(self):
        # chain_tables simulates every run of every table together; each table is what
        # chain_table gives for it alone (linearised runs: exact, so equal to the last bit;
        # the batched integration itself: test_contact_integrator).
        specs = [{"chains": (1,), "preset": "fig7", "control": True},
                 {"chains": (2, 1), "preset": "fig8"}]
        both = chain_tables(specs, duration_s=TINY_S, linearised=True)
        alone = [chain_table(**spec, duration_s=TINY_S, linearised=True) for spec in specs]
        assert [t.to_dict() for t in both] == [t.to_dict() for t in alone]
        assert [f.n_chains for f in both[1]] == [2, 1] and both[1].preset == "fig8"
        with pytest.raises(ModelError, match="unknown table key"):
            chain_tables([{"chain": (1,)}])

    def test_bad_arguments(self):
        with pytest.raises(ModelError, match="chains"):
            chain_table((0,))
        with pytest.raises(ModelError, match="chains"):
            chain_table((5,))
        with pytest.raises(ModelError, match="k"):
            chain_table((1,), k=-1.0)
        with pytest.raises(ModelError, match="chains"):
            chain_table(())

    def test_parameters_override(self):
        p = ChainParameters.preset("fig8")
        t = chain_table((1,), k=50.0, parameters=p, duration_s=SHORT_S, linearised=True)
        assert t.parameters.coupling_stiffness_N_per_m == 50.0
        assert t.parameters.preloads_N == p.preloads_N
        assert dataclasses.replace(p, coupling_stiffness_N_per_m=50.0) == t.parameters
        assert t.preset is None


class TestCouplingSweep:
    @pytest.mark.slow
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
