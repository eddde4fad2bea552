"""Tests of estimator.app.pipeline: mode gating, model check, warnings (SYNTHETIC taps)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from estimator.app.pipeline import EstimateOptions, estimate_signal
from estimator.model.bolt import BoltModel, load_bolt
from estimator.sim.taps import bolt_tap
from estimator.sim.worlds import WORLDS, oracle_population, world_gaussian


@pytest.fixture(scope="module")
def bolt():
    """The shipped type without its population section (the discrepancy fallback), with a
    fixed discrepancy so that the tests do not move with the shipped calibration."""
    from estimator.model.config import Discrepancy

    return BoltModel(dataclasses.replace(load_bolt("M12x260").config, population=None,
                                         discrepancy=Discrepancy(1e-3, 0.1)))


@pytest.fixture(scope="module")
def population_bolt(bolt):
    opt = world_gaussian(WORLDS["common_mode"], bolt.config, rng=np.random.default_rng(0),
                         n_bolts=40)
    return BoltModel(bolt.config, population=oracle_population(opt, WORLDS["common_mode"]))


def _tap(bolt, tension_N, seed, **kwargs):
    return bolt_tap(bolt, tension_N, rng=np.random.default_rng(seed), snr_db=45.0,
                    **kwargs).to_recording()


class TestEstimateSignal:
    def test_no_population_uses_mode_one_only(self, bolt):
        est = estimate_signal(_tap(bolt, 20e3, 1), bolt, rng=np.random.default_rng(1),
                              options=EstimateOptions(inversion="grid"))
        assert est.posterior.observables == ("frequency_1", "damping_ratio")
        assert [m.mode for m in est.measurements] == [1]
        d = est.to_dict()
        assert d["model_check"]["status"] == "ok"
        assert set(d["model_check"]) == {"status", "p_value", "residuals", "message"}
        assert d["tension_kN"]["ci90"][0] < 20.0 < d["tension_kN"]["ci90"][1]

    def test_population_lets_higher_modes_join(self, population_bolt):
        rec = _tap(population_bolt, 30e3, 2)
        est = estimate_signal(rec, population_bolt, rng=np.random.default_rng(2),
                              options=EstimateOptions(inversion="grid"))
        assert est.posterior.observables[:2] == ("frequency_1", "frequency_2")
        low = estimate_signal(rec, population_bolt, rng=np.random.default_rng(2),
                              options=EstimateOptions(inversion="grid",
                                                      use_higher_modes=False))
        assert low.posterior.observables == ("frequency_1", "damping_ratio")
        assert np.diff(est.posterior.ci90_N)[0] < np.diff(low.posterior.ci90_N)[0]

    def test_higher_modes_left_out_below_the_validated_tension(self, population_bolt):
        # A calibration whose cross-validation validated the higher modes only from 35 kN
        # (calibration.cross_validation): a 30 kN tap uses mode 1 alone, with a warning;
        # forced higher modes still join.
        gated = BoltModel(population_bolt.config, population=dataclasses.replace(
            population_bolt.population, higher_modes_from_kN=35.0))
        rec = _tap(population_bolt, 30e3, 2)
        est = estimate_signal(rec, gated, rng=np.random.default_rng(2),
                              options=EstimateOptions(inversion="grid"))
        assert est.posterior.observables == ("frequency_1", "damping_ratio")
        assert [m.mode for m in est.measurements] == [1]
        assert "modes_not_validated" in est.posterior.flags  # a flag, not a warning:
        assert not any("valid" in w for w in est.warnings)  # nothing is wrong with the tap
        assert est.posterior.ci90_N[0] < 30e3 < est.posterior.ci90_N[1]
        forced = estimate_signal(rec, gated, rng=np.random.default_rng(2),
                                 options=EstimateOptions(inversion="grid",
                                                         force_higher_modes=True))
        assert len(forced.measurements) > 1
        below = BoltModel(population_bolt.config, population=dataclasses.replace(
            population_bolt.population, higher_modes_from_kN=20.0))
        est = estimate_signal(rec, below, rng=np.random.default_rng(2),
                              options=EstimateOptions(inversion="grid"))
        assert est.posterior.observables[:2] == ("frequency_1", "frequency_2")

    def test_forced_higher_modes_are_flagged(self, bolt):
        est = estimate_signal(_tap(bolt, 30e3, 3), bolt, rng=np.random.default_rng(3),
                              options=EstimateOptions(inversion="grid",
                                                      force_higher_modes=True))
        if len(est.measurements) > 1:
            assert "forced_mode" in est.posterior.flags
        else:  # no higher mode rang clearly enough: nothing to force
            assert est.posterior.observables == ("frequency_1", "damping_ratio")

    def test_damping_five_times_is_inconsistent(self, bolt):
        class Damped5(BoltModel):
            def modes(self, tension_N, n_modes=None):
                out = super().modes(tension_N, n_modes)
                return dataclasses.replace(out, damping_ratio=5 * out.damping_ratio)

        rec = _tap(Damped5(bolt.config), 20e3, 4)
        est = estimate_signal(rec, bolt, rng=np.random.default_rng(4),
                              options=EstimateOptions(inversion="grid"))
        assert est.model_check["status"] == "inconsistent"
        assert "damping_ratio" in est.model_check["message"]
        assert est.model_check["message"] in est.warnings
        assert est.ok  # a result, with a warning: exit codes unchanged


class TestReconcileWithMode1:
    """The joint posterior against mode 1's (SYNTHETIC measurements of the shipped M12x260)."""

    @staticmethod
    def _posteriors(joint_kN, mode1_kN):
        """Grid posteriors of modes 1-3 at ``joint_kN`` and of mode 1 at ``mode1_kN``."""
        from estimator.inference.inversion import grid_posterior
        from estimator.inference.likelihood import ModalMeasurement

        bolt = load_bolt("M12x260")

        def meas(t_kN, modes):
            return [ModalMeasurement(mode=k, frequency_hz=float(bolt.frequency_hz(t_kN * 1e3, k)),
                                     frequency_std_hz=0.05) for k in modes]

        return grid_posterior(bolt, meas(joint_kN, (1, 2, 3))), grid_posterior(
            bolt, meas(mode1_kN, (1,)))

    def test_agreeing_modes_keep_the_joint_posterior(self):
        from estimator.app.pipeline import reconcile_with_mode1

        joint, one = self._posteriors(20.0, 20.0)
        out, warning = reconcile_with_mode1(joint, one)
        assert out is joint and warning is None

    def test_disagreeing_modes_widen_to_hold_both(self):
        # Mode 1 says about 40 kN where modes 1-3 say 10 kN: the intervals do not overlap.
        # The joint median is kept and the intervals become the union; the std is the
        # larger one.
        from estimator.app.pipeline import reconcile_with_mode1

        joint, one = self._posteriors(10.0, 40.0)
        assert joint.ci90_N[1] < one.ci90_N[0] or joint.ci90_N[0] > one.ci90_N[1]
        out, warning = reconcile_with_mode1(joint, one)
        assert out.median_N == joint.median_N
        assert out.ci90_N == (min(joint.ci90_N[0], one.ci90_N[0]),
                              max(joint.ci90_N[1], one.ci90_N[1]))
        assert out.ci68_N[0] <= min(joint.ci68_N[0], one.ci68_N[0]) + 1e-9
        assert out.std_N == max(joint.std_N, one.std_N)
        assert "modes_disagree" in out.flags and "modes_disagree" not in joint.flags
        assert warning.startswith("modes disagree: the joint 90 % interval")
        assert "widened to hold both" in warning
