"""Tests of estimator.inference.tracking: UKF + RTS over tightening steps."""

from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np
import pytest
from fakes import RANGE_N, FakeBolt
from scipy import stats

from estimator.exceptions import InversionError
from estimator.inference.inversion import ModalMeasurement, grid_posterior
from estimator.inference.likelihood import DISCREPANCY_TAP_SHARE
from estimator.inference.tracking import (
    TrackResult,
    increment_scale_from_estimates,
    process_model,
    track_tension,
)
from estimator.model.config import Population

SAMPLES = Path(__file__).resolve().parents[1] / "sample_signals"
NEES_BAND = (0.005, 0.995)  # two-sided 99 % chi-square band of the averaged NEES


class SqrtBolt(FakeBolt):
    """Test-only analytic bolt: f = f0 sqrt(1 + N/N0), zeta = zeta0 / (1 + N/N1), two modes."""

    def __init__(self, f0=400.0, n0=60e3, zeta0=0.004, n1=20e3, rel=1e-3, lnstd=0.1,
                 n_modes=2):
        super().__init__(f0, n0, zeta0, n1, rel, lnstd, RANGE_N, n_modes)


class LinearBolt(SqrtBolt):
    """ln f = ln a + b N and no discrepancy: the tracking problem (observable ln f) is
    linear-Gaussian."""

    A_HZ, B_PER_N = 400.0, 7e-6

    def __init__(self):
        super().__init__(rel=0.0, n_modes=1)

    def frequency_hz(self, tension_N, mode=1):
        return self.A_HZ * np.exp(self.B_PER_N * np.asarray(tension_N, dtype=float))


def plain_kalman(zs, r_var, a, b, drift, q_var, x0, p0):
    """Scalar Kalman filter + RTS smoother, x_k = x_{k-1} + drift + w, z = a + b x + v
    (``r_var``: one variance per step)."""
    n = len(zs)
    xf, pf, xp, pp = (np.zeros(n) for _ in range(4))
    x, p = x0, p0
    for k, z in enumerate(zs):
        if k > 0:
            x, p = x + drift, p + q_var
        xp[k], pp[k] = x, p
        if z is not None:
            s = b * p * b + r_var[k]
            gain = p * b / s
            x, p = x + gain * (z - (a + b * x)), (1 - gain * b) * p
        xf[k], pf[k] = x, p
    xs, ps = xf.copy(), pf.copy()
    for k in range(n - 2, -1, -1):
        c = pf[k] / pp[k + 1]
        xs[k] = xf[k] + c * (xs[k + 1] - xp[k + 1])
        ps[k] = pf[k] + c * c * (ps[k + 1] - pp[k + 1])
    return xf, pf, xs, ps


def draw_sequence(bolt, rng, n_steps, scale_N, start_N, f_std):
    """Truth from the half-normal tightening prior and measurements from the model: one bolt,
    whose offset from the type (1 - DISCREPANCY_TAP_SHARE of the discrepancy variance)
    persists over the sequence, plus tap-to-tap scatter (the rest) and identification."""
    truth = start_N + np.concatenate([[0.0], np.cumsum(np.abs(rng.normal(0, scale_N,
                                                                          n_steps - 1)))])
    share = DISCREPANCY_TAP_SHARE
    bolt_f, bolt_z = rng.standard_normal(2) * math.sqrt(1 - share)
    meas = []
    for n_true in truth:
        e = rng.standard_normal(3)
        f = (float(bolt.frequency_hz(n_true)) * math.exp(bolt.rel * (bolt_f + math.sqrt(share)
                                                                     * e[0])) + f_std * e[1])
        zeta = float(bolt.damping_ratio(n_true)) * math.exp(
            bolt.lnstd * (bolt_z + math.sqrt(share) * e[2]))
        meas.append(ModalMeasurement(frequency_hz=f, frequency_std_hz=f_std,
                                     damping_ratio=zeta, damping_ratio_std=0.0))
    return truth, meas


class TestProcessModel:
    def test_half_normal_moments(self):
        drift, var = process_model(1000.0)
        samples = np.abs(np.random.default_rng(0).normal(0, 1000.0, 200_000))
        assert drift == pytest.approx(1000.0 * math.sqrt(2 / math.pi), rel=1e-12)
        assert drift == pytest.approx(samples.mean(), rel=0.01)
        assert var == pytest.approx(samples.var(), rel=0.01)

    def test_random_walk(self):
        assert process_model(500.0, monotone=False) == (0.0, 250_000.0)

    def test_bad_scale(self):
        with pytest.raises(InversionError, match="increment_scale_N"):
            process_model(-1.0)


class TestTrackTension:
    def test_linear_gaussian_equals_kalman(self):
        bolt = LinearBolt()
        rng = np.random.default_rng(3)
        f_std, scale = 2.0, 4e3
        truth = np.linspace(5e3, 40e3, 9)
        zs = [float(bolt.frequency_hz(n)) + f_std * rng.standard_normal() for n in truth]
        zs[4] = None  # a missing step
        steps = [None if z is None else ModalMeasurement(frequency_hz=z, frequency_std_hz=f_std)
                 for z in zs]
        x0, s0 = 6e3, 3e3
        track = track_tension(bolt, steps, increment_scale_N=scale, use_damping=False,
                              initial_mean_N=x0, initial_std_N=s0, state="tension")
        drift, q_var = process_model(scale)
        log_zs = [None if z is None else math.log(z) for z in zs]
        r_var = [None if z is None else (f_std / z) ** 2 for z in zs]
        xf, pf, xs, ps = plain_kalman(log_zs, r_var, math.log(bolt.A_HZ), bolt.B_PER_N, drift,
                                      q_var, x0, s0 ** 2)
        # rtol 1e-6: the likelihood's mean is a table (2e-6 in ln f), not the closed form.
        np.testing.assert_allclose(track.filtered_mean_N, xf, rtol=1e-6)
        np.testing.assert_allclose(track.filtered_std_N, np.sqrt(pf), rtol=1e-6)
        np.testing.assert_allclose(track.smoothed_mean_N, xs, rtol=1e-6)
        np.testing.assert_allclose(track.smoothed_std_N, np.sqrt(ps), rtol=1e-6)
        assert track.measured.tolist() == [True] * 4 + [False] + [True] * 4

    @pytest.mark.slow
    @pytest.mark.parametrize("state", ["log_tension", "tension"])
    def test_nees_within_chi2_band(self, state):
        # Seeded Monte Carlo: per-step average NEES of the state over M runs ~ chi2(M)/M.
        bolt = SqrtBolt()
        rng = np.random.default_rng(11)
        m_runs, n_steps, scale, f_std = 60, 8, 3e3, 1.0
        x0, s0 = 8e3, 2e3
        v0 = math.log1p((s0 / x0) ** 2)  # the lognormal of that mean and std
        nees = np.zeros((m_runs, n_steps))
        for i in range(m_runs):
            if state == "tension":
                start = x0 + s0 * rng.standard_normal()
            else:
                start = math.exp(math.log(x0) - 0.5 * v0 + math.sqrt(v0) * rng.standard_normal())
            truth, meas = draw_sequence(bolt, rng, n_steps, scale, start, f_std)
            tr = track_tension(bolt, meas, increment_scale_N=scale, initial_mean_N=x0,
                               initial_std_N=s0, state=state)
            x_true = np.log(truth) if state == "log_tension" else truth
            nees[i] = ((x_true - tr.filtered_state_mean) / tr.filtered_state_std) ** 2
        anees = nees.mean(axis=0)
        lo, hi = stats.chi2.ppf(NEES_BAND, m_runs) / m_runs
        assert np.all((anees > lo) & (anees < hi)), (anees, lo, hi)

    def test_smoother_beats_per_step(self):
        # Noisy identification (f_std 2 Hz, ~600 N per step) and steps of the same size.
        bolt = SqrtBolt()
        rng = np.random.default_rng(7)
        err_step, err_smooth, err_filt = [], [], []
        for _ in range(12):
            truth, meas = draw_sequence(bolt, rng, 10, 600.0, rng.uniform(3e3, 30e3), 2.0)
            tr = track_tension(bolt, meas, increment_scale_N=600.0)
            per_step = np.array([grid_posterior(bolt, m).median_N for m in meas])
            err_step.append(per_step - truth)
            err_smooth.append(tr.smoothed_mean_N - truth)
            err_filt.append(tr.filtered_mean_N - truth)
        rmse = {k: float(np.sqrt(np.mean(np.square(v)))) for k, v in
                (("step", err_step), ("filtered", err_filt), ("smoothed", err_smooth))}
        assert rmse["smoothed"] < 0.8 * rmse["step"], rmse
        assert rmse["smoothed"] < rmse["filtered"], rmse

    def test_missing_step_is_predicted(self):
        bolt = SqrtBolt()
        rng = np.random.default_rng(2)
        truth, meas = draw_sequence(bolt, rng, 6, 3e3, 5e3, 1.0)
        meas[3] = None
        tr = track_tension(bolt, meas, increment_scale_N=3e3, state="tension")
        assert not tr.measured[3]
        drift, q_var = process_model(3e3)
        assert tr.filtered_mean_N[3] == pytest.approx(tr.filtered_mean_N[2] + drift, rel=1e-12)
        assert tr.filtered_std_N[3] == pytest.approx(
            math.sqrt(tr.filtered_std_N[2] ** 2 + q_var), rel=1e-12)
        # The smoother brings the next step's information back into the gap.
        assert tr.smoothed_std_N[3] < tr.filtered_std_N[3]

    def test_missing_step_log_state(self):
        # Log state: x' = ln(exp(x) + d), Q = q / (N + d)**2. For a narrow state (std << 1)
        # the predicted median is N + d and the predicted state variance is, by the delta
        # method, (N s / (N + d))**2 + Q (tolerance REL_DELTA covers the 2nd order).
        rel_delta = 0.01
        bolt = SqrtBolt()
        rng = np.random.default_rng(2)
        truth, meas = draw_sequence(bolt, rng, 6, 3e3, 5e3, 0.2)
        meas[3] = None
        tr = track_tension(bolt, meas, increment_scale_N=3e3)
        drift, q_var = process_model(3e3)
        median2 = math.exp(tr.filtered_state_mean[2])
        assert math.exp(tr.filtered_state_mean[3]) == pytest.approx(median2 + drift,
                                                                    rel=rel_delta)
        s2 = tr.filtered_state_std[2]
        expected_var = (median2 * s2 / (median2 + drift)) ** 2 + q_var / (median2 + drift) ** 2
        assert tr.filtered_state_std[3] ** 2 == pytest.approx(expected_var, rel=rel_delta)
        assert tr.smoothed_std_N[3] < tr.filtered_std_N[3]
        assert s2 < 0.05  # the narrow-state premise

    def test_log_state_reports_lognormal_moments(self):
        bolt = SqrtBolt()
        truth, meas = draw_sequence(bolt, np.random.default_rng(5), 5, 3e3, 5e3, 1.0)
        tr = track_tension(bolt, meas, increment_scale_N=3e3)
        m, v = tr.smoothed_state_mean, tr.smoothed_state_std ** 2
        np.testing.assert_allclose(tr.smoothed_mean_N, np.exp(m + v / 2), rtol=1e-12)
        np.testing.assert_allclose(tr.smoothed_std_N, np.exp(m + v / 2) * np.sqrt(np.expm1(v)),
                                   rtol=1e-12)
        assert tr.state == "log_tension"

    def test_default_start_uses_grid_posterior(self):
        bolt = SqrtBolt()
        rng = np.random.default_rng(4)
        truth, meas = draw_sequence(bolt, rng, 4, 3e3, 10e3, 0.5)
        steps = [None] + meas
        post = grid_posterior(bolt, meas[0], n_samples=2000)
        tr = track_tension(bolt, steps, increment_scale_N=3e3, state="tension")
        # The start is the first step's posterior (a Gaussian sum over a dense grid): its
        # moments are the grid posterior's (2000 stratified quantiles) to 1 % of a std.
        assert abs(tr.filtered_mean_N[1] - post.mean_N) < 0.01 * post.std_N
        assert tr.filtered_std_N[1] == pytest.approx(post.std_N, rel=0.01)
        assert "no_initial_data" in tr.flags
        log = track_tension(bolt, steps, increment_scale_N=3e3)
        ln = np.log(post.samples_N)
        assert abs(log.filtered_state_mean[1] - ln.mean()) < 0.01 * ln.std()
        assert log.filtered_state_std[1] == pytest.approx(ln.std(), rel=0.01)

    def test_multimode_steps_and_ignored_mode(self):
        bolt = SqrtBolt(n_modes=2)
        grid = np.linspace(0.0, 45.0, 9)
        bolt.population = Population(
            n_bolts=6, modes=(1, 2), observables=("ln_f1", "ln_f2"), tension_kN=grid,
            between_bolt_cov=np.repeat((np.eye(2) * 1e-6)[None], 9, 0),
            mean_cov=np.zeros((9, 2, 2)), tap_std=np.full(2, 1e-4), method="test")
        n_true = np.array([10e3, 14e3, 18e3])
        steps = [[ModalMeasurement(frequency_hz=float(bolt.frequency_hz(n, m)),
                                   frequency_std_hz=0.5, mode=m) for m in (1, 2, 3)]
                 for n in n_true]
        tr = track_tension(bolt, steps, increment_scale_N=3e3)
        assert "mode_ignored" in tr.flags
        one = track_tension(bolt, [s[:1] for s in steps], increment_scale_N=3e3)
        assert tr.filtered_std_N[-1] < one.filtered_std_N[-1]
        assert np.all(np.abs(tr.smoothed_mean_N - n_true) < 3 * tr.smoothed_std_N)

    def test_bad_arguments(self):
        bolt = SqrtBolt()
        m = ModalMeasurement(frequency_hz=450.0, frequency_std_hz=1.0)
        with pytest.raises(InversionError, match="steps"):
            track_tension(bolt, [])
        with pytest.raises(InversionError, match="steps"):
            track_tension(bolt, [None, None])
        with pytest.raises(InversionError, match=r"steps\[1\]"):
            track_tension(bolt, [m, 3.0])
        with pytest.raises(InversionError, match="steps"):
            track_tension(bolt, 5)
        with pytest.raises(InversionError, match="increment_scale_N"):
            track_tension(bolt, [m], increment_scale_N=0.0)
        with pytest.raises(InversionError, match="initial_std_N"):
            track_tension(bolt, [m], initial_mean_N=1e3)
        with pytest.raises(InversionError, match="initial_std_N"):
            track_tension(bolt, [m], initial_mean_N=1e3, initial_std_N=-1.0)
        with pytest.raises(InversionError, match="alpha"):
            track_tension(bolt, [m], alpha=0.0)
        with pytest.raises(InversionError, match="state"):
            track_tension(bolt, [m], state="force")
        with pytest.raises(InversionError, match="n_iterations"):
            track_tension(bolt, [m], n_iterations=0)
        with pytest.raises(InversionError, match="initial_mean_N"):
            track_tension(bolt, [m], initial_mean_N=0.0, initial_std_N=1e3)
        # The tension state accepts any finite start.
        track_tension(bolt, [m], initial_mean_N=0.0, initial_std_N=1e3, state="tension")


class TestInnovationCheck:
    def test_unrelated_bolts_flag_the_right_steps(self):
        # A monotone sequence with two taps of much looser bolts in it (steps 3 and 6).
        bolt = SqrtBolt()
        rng = np.random.default_rng(31)
        truth, meas = draw_sequence(bolt, rng, 8, 4e3, 6e3, 0.5)
        _, loose = draw_sequence(bolt, rng, 2, 1.0, 1e3, 0.5)
        meas[3], meas[6] = loose[0], loose[1]
        tr = track_tension(bolt, meas, increment_scale_N=4e3)
        assert tr.step_status[3] == "inconsistent" and tr.step_status[6] == "inconsistent"
        assert tr.nis[3] > tr.nis_threshold[3]
        assert any(w.startswith("step 3: innovation NIS") for w in tr.warnings)
        # The first step's check is the profile statistic (the tension is fitted): one dof
        # fewer than its observables.
        assert tr.nis_dof.tolist() == [1] + [2] * 7
        assert tr.nis_threshold[0] == pytest.approx(stats.chi2.ppf(0.999, 1))
        assert tr.nis_threshold[1] == pytest.approx(stats.chi2.ppf(0.999, 2))

    def test_not_one_bolt_warning(self):
        bolt = SqrtBolt()
        rng = np.random.default_rng(32)
        taps = [draw_sequence(bolt, rng, 1, 1.0, n, 0.5)[1][0]
                for n in (30e3, 2e3, 35e3, 1e3, 40e3, 3e3)]
        tr = track_tension(bolt, taps, increment_scale_N=4e3)
        assert "not_one_bolt" in tr.flags
        assert "do not look like one bolt" in tr.warnings[tr.flags.index("not_one_bolt")]

    def test_predicted_step_has_no_status(self):
        bolt = SqrtBolt()
        _, meas = draw_sequence(bolt, np.random.default_rng(33), 3, 3e3, 8e3, 0.5)
        tr = track_tension(bolt, [meas[0], None, meas[2]], increment_scale_N=3e3)
        assert tr.step_status[1] == "" and math.isnan(tr.nis[1]) and tr.nis_dof[1] == 0
        d = tr.to_dict()["tracking"]
        assert d["status"][1] == "" and d["nis"][1] is None

    @pytest.mark.slow
    def test_no_false_flags_on_one_bolt(self):
        bolt = SqrtBolt()
        rng = np.random.default_rng(34)
        flags = []
        for _ in range(13):  # 104 steps: at most one flagged
            _, meas = draw_sequence(bolt, rng, 8, 3e3, 4e3, 0.5)
            tr = track_tension(bolt, meas, increment_scale_N=3e3)
            flags.extend(s == "inconsistent" for s in tr.step_status)
        assert np.mean(flags) <= 0.01


class TestTrackResultOutput:
    def test_to_pandas_and_dict(self):
        bolt = SqrtBolt()
        truth, meas = draw_sequence(bolt, np.random.default_rng(0), 3, 3e3, 5e3, 1.0)
        tr = track_tension(bolt, meas, increment_scale_N=3e3)
        assert isinstance(tr, TrackResult)
        df = tr.to_pandas()
        assert list(df.index) == [0, 1, 2]
        assert df["tracked_tension_kN"].to_numpy() == pytest.approx(tr.smoothed_mean_N / 1e3)
        assert df["filtered_tension_kN_std"].to_numpy() == pytest.approx(
            tr.filtered_std_N / 1e3)
        d = tr.to_dict()
        assert d["steps"][2]["tracked_tension_kN"]["mean"] == pytest.approx(
            tr.smoothed_mean_N[2] / 1e3)
        assert d["increment_scale_kN"] == pytest.approx(3.0)
        import json

        json.dumps(d)


class TestIncrementScaleFromEstimates:
    @pytest.mark.slow
    def test_reusing_the_medians_is_harmless(self):
        # The scale is one summary of the sequence (its total rise), computed from the same
        # per-step estimates the filter then uses. Seeded Monte Carlo: tracked 90 % coverage
        # and RMSE with that scale match those with the true scale of the prior.
        bolt = SqrtBolt()
        rng = np.random.default_rng(21)
        scale, z90 = 3e3, stats.norm.ppf(0.95)
        hits = {"data": [], "true": []}
        err = {"data": [], "true": []}
        for _ in range(20):
            truth, meas = draw_sequence(bolt, rng, 8, scale, 5e3, 0.5)
            posts = [grid_posterior(bolt, m, n_samples=50) for m in meas]
            data_scale = increment_scale_from_estimates(
                [p.median_N for p in posts], [p.std_N for p in posts], RANGE_N)
            for key, s_used in (("data", data_scale), ("true", scale)):
                tr = track_tension(bolt, meas, increment_scale_N=s_used)
                z = np.abs(np.log(truth) - tr.smoothed_state_mean) / tr.smoothed_state_std
                hits[key].extend(z < z90)
                err[key].extend(tr.smoothed_mean_N - truth)
        cover = {k: np.mean(v) for k, v in hits.items()}
        rmse = {k: math.sqrt(np.mean(np.square(v))) for k, v in err.items()}
        assert abs(cover["data"] - cover["true"]) < 0.06, cover
        assert 0.8 <= cover["data"] <= 0.97, cover
        assert rmse["data"] < 1.1 * rmse["true"], rmse

    def test_mean_increment_matches_average_rise(self):
        med = np.array([1e3, 3e3, 6e3, 10e3, 15e3])  # rise 14 kN over 4 steps
        s = increment_scale_from_estimates(med, np.full(5, 100.0), RANGE_N)
        assert process_model(s)[0] == pytest.approx(3.5e3, rel=1e-12)

    def test_floors(self):
        flat = np.full(4, 10e3)
        assert increment_scale_from_estimates(flat, np.full(4, 800.0), RANGE_N) == 800.0
        assert increment_scale_from_estimates(flat, np.full(4, 1.0), RANGE_N) == pytest.approx(
            0.01 * 45e3)
        assert increment_scale_from_estimates([5e3], [1.0], RANGE_N) == pytest.approx(
            0.15 * 45e3)

    def test_bad_arguments(self):
        with pytest.raises(InversionError, match="stds_N"):
            increment_scale_from_estimates([1e3, 2e3], [1.0], RANGE_N)
        with pytest.raises(InversionError, match="medians_N"):
            increment_scale_from_estimates([1e3, np.nan], [1.0, 1.0], RANGE_N)
        with pytest.raises(InversionError, match="tension_range_N"):
            increment_scale_from_estimates([1e3, 2e3], [1.0, 1.0], (45e3, 0.0))


# --- the real bolt models ------------------------------------------------------------------
F_STD_HZ = 0.05  # synthetic identification std of f, Hz
ZETA_REL_STD = 0.05  # synthetic identification std of zeta, relative


def manifest(bolt_name):
    rows = [r for r in csv.DictReader(
        line for line in (SAMPLES / bolt_name / "manifest.csv").read_text().splitlines()
        if not line.startswith("#"))]
    seen, out = set(), []
    for r in rows:
        if r["step"] not in seen:
            seen.add(r["step"])
            out.append((float(r["tension_kN"]) * 1e3, float(r["frequency_hz"]),
                        float(r["damping_ratio"])))
    return out


@pytest.fixture(scope="module", params=["M12x260", "M12x140"])
def real_bolt(request):
    import estimator

    return request.param, estimator.load_bolt(request.param)


class TestRealBolt:
    # The shipped sample sequences (1, 3, 6, ..., 40 kN) with their model f and zeta and the
    # identification stds of the shipped signals; the old tension-state UKF put step 2 at
    # -0.1 +- 1.1 kN and step 3 at 7.0 +- 0.3 kN (M12x260).
    F_STD_SAMPLE_HZ = 2e-4
    ZETA_REL_SAMPLE = 1e-3
    Z_MAX = 3.0  # every smoothed value within 3 smoothed std of the truth
    N_SEQUENCES = {"M12x260": 100, "M12x140": 40}  # Monte Carlo tightening sequences

    def test_sample_sequence_tracked_within_3_std(self, real_bolt):
        name, bolt = real_bolt
        rows = manifest(name)
        truth = np.array([r[0] for r in rows])
        meas = [ModalMeasurement(frequency_hz=f, frequency_std_hz=self.F_STD_SAMPLE_HZ,
                                 damping_ratio=z, damping_ratio_std=self.ZETA_REL_SAMPLE * z)
                for _, f, z in rows]
        posts = [grid_posterior(bolt, m) for m in meas]
        scale = increment_scale_from_estimates([p.median_N for p in posts],
                                               [p.std_N for p in posts], bolt.tension_range_N)
        tr = track_tension(bolt, meas, increment_scale_N=scale)
        z_s = np.abs(tr.smoothed_mean_N - truth) / tr.smoothed_std_N
        z_f = np.abs(tr.filtered_mean_N - truth) / tr.filtered_std_N
        assert np.all(z_s < self.Z_MAX), (name, tr.smoothed_mean_N, tr.smoothed_std_N)
        assert np.all(z_f < self.Z_MAX), (name, tr.filtered_mean_N, tr.filtered_std_N)
        assert not tr.flags

    def test_iterated_update_is_honest_at_low_tension(self, real_bolt):
        # Why the update is iterated: one UKF update, linearised over the wide prior, misses.
        name, bolt = real_bolt
        rows = manifest(name)[:3]
        meas = [ModalMeasurement(frequency_hz=f, frequency_std_hz=self.F_STD_SAMPLE_HZ,
                                 damping_ratio=z, damping_ratio_std=self.ZETA_REL_SAMPLE * z)
                for _, f, z in rows]
        one = track_tension(bolt, meas, increment_scale_N=5.4e3, n_iterations=1)
        it = track_tension(bolt, meas, increment_scale_N=5.4e3)
        truth = np.array([r[0] for r in rows])
        err_one = np.abs(one.filtered_mean_N - truth)[1:]
        err_it = np.abs(it.filtered_mean_N - truth)[1:]
        # The sample bolt's own offset from its type dominates both errors at these steps
        # (it is one bolt of the population); the iterated track must stay honest about it.
        assert np.all(err_it < 3 * it.filtered_std_N[1:]), (err_it, err_one, it.filtered_std_N)


# --- Monte Carlo on population bolts ---------------------------------------------------------
# Each sequence is ONE bolt of the type, tightened through 10 steps (tightening_path, 0.5-2 kN
# up to 30-42 kN), mode 1 and its damping identified at each step. Before the tracker's
# persistent state came from the population's factor form (it was L(N) u, AR(1) in ln N, and
# started from one Gaussian), M12x260 population sequences gave a smoothed RMSE of 1.35x the
# per-step one (4.17 against 3.09 kN) and smoothed NEES 28, 5.8, 3.2, 2.1 ... over the steps.
# Measured at commit 80a85d7 (10 sequences, this seed): smoothed / per-step RMSE 0.48 (M12x260),
# 0.50 (M12x140), 0.66 (M12x260, factor world); smoothed NEES 0.71-1.96, 1.70-2.27, 1.21-1.97;
# M12x140 3 of 100 steps flagged (30 sequences: 4 of 300, seed 7: 3, seed 11: 5).
# With the mean-curve discrepancy (tracking.py Eq. D1) and the validation gate, 30 sequences x
# 10 steps per type (seeds 20261216 / 7 / 11):
#   M12x140 flags 1 / 1 / 0 of 300 (were 4 / 3 / 5), smoothed NEES 0.70-0.99 / 0.80-1.22 /
#           0.56-0.84 (band 0.46-1.79; were 0.91-1.40 / 1.23-2.32 / 1.04-1.73), smoothed
#           RMSE 3.07 / 3.48 / 2.31 kN (were 3.02 / 3.79 / 2.31; per-step 5.59 / 4.47 / 4.13);
#   M12x260 flags 0 / 0 / 0, smoothed NEES 0.82-1.42 / 0.48-0.92 / 1.03-1.86 (were
#           0.95-1.98 / 0.71-1.17 / 1.18-2.03), smoothed RMSE 1.74 / 1.39 / 1.78 kN (were
#           1.92 / 1.63 / 1.82; per-step 2.89 / 2.59 / 2.93).
# With the discrepancy carried whatever the persistent share (2026-12-21, third session),
# seed 20261216: M12x260 NEES 0.75-1.12, smoothed 1.83 kN (was 1.74), 0 flags. M12x140,
# recalibrated the same day (hierarchical fit of calibration.population on its shipped
# training set; the config before: NEES 0.70-0.99, 3.07 kN, 1 flag): NEES 0.87-0.98, 2.93 kN,
# 0 flags. On types recalibrated on fresh training draws the discrepancy took the modes-1-3
# flags from 20-31 to 5-12 of 300 (benchmarks/bench_recalibration.py, docs/population.md).
MC_SEQUENCES = 30  # the factor world (10 sequences: a band so wide that one bolt moved it)
MC_SEED = 20261216
PHYSICAL_MC_SEQUENCES = 30  # physical world: 300 steps per type
SMOOTHED_OVER_STEP_MAX = 0.8  # smoothed RMSE / per-step RMSE
# Inconsistent steps of 300 (issue 15: <= 1 %, i.e. 3); measured 0 (M12x260) and 0 (M12x140).
MC_MAX_FLAGS = {"M12x260": 0, "M12x140": 0}
# Smoothed RMSE measured on this seed (kN), with 5 % slack: the test fails if it goes back up
# (before the discrepancy: 1.92 and 3.02 kN).
MC_SMOOTHED_RMSE_MAX_KN = {"M12x260": 1.83 * 1.05, "M12x140": 2.93 * 1.05}


@pytest.fixture(scope="module")
def physical_mc(real_bolt):
    """Bolts drawn with their own E, rho, l, d, boundary and damping coefficients and solved
    with the beam model: a world the likelihood does not assume."""
    from estimator.sim.bolt_sequences import physical_sequence, simulate_sequences

    name, bolt = real_bolt
    return name, simulate_sequences(bolt, PHYSICAL_MC_SEQUENCES,
                                    rng=np.random.default_rng(MC_SEED),
                                    sequence=physical_sequence,
                                    frequency_std_hz=F_STD_HZ, damping_rel_std=ZETA_REL_STD)


def nees_band(n_seq):
    return stats.chi2.ppf(NEES_BAND, n_seq) / n_seq


@pytest.mark.slow
class TestPopulationMonteCarlo:
    def test_smoother_beats_per_step(self, physical_mc):
        name, (res, _) = physical_mc
        rmse = res.rmse_kN()
        assert rmse["smoothed"] < SMOOTHED_OVER_STEP_MAX * rmse["step"], (name, rmse)
        assert rmse["smoothed"] <= 1.05 * rmse["filtered"], (name, rmse)
        assert rmse["smoothed"] < MC_SMOOTHED_RMSE_MAX_KN[name], (name, rmse)

    def test_smoothed_nees_in_band_at_every_step(self, physical_mc):
        # The steps of one sequence share the bolt's offset: the band of n_seq values, at
        # every step, the first low-tension ones included.
        name, (res, _) = physical_mc
        lo, hi = nees_band(res.nees_smoothed.shape[0])
        anees = res.nees_smoothed.mean(axis=0)
        assert np.all((anees > lo) & (anees < hi)), (name, anees.round(2), lo, hi)

    def test_no_false_flags(self, physical_mc):
        name, (_, tracks) = physical_mc
        steps = sum(len(t.step_status) for t in tracks)
        assert steps == PHYSICAL_MC_SEQUENCES * 10 == 300
        flags = sum(s == "inconsistent" for t in tracks for s in t.step_status)
        assert flags <= MC_MAX_FLAGS[name] <= 0.01 * steps, (
            name, [t.nis.round(1) for t in tracks])



# The same physical Monte Carlo with modes 1-3 and the mode-1 damping at every step (the
# default observables where the calibration covers the higher modes). Measured on this seed,
# 30 sequences x 10 steps, before (commit 80a85d7) -> with the mean-curve discrepancy and
# the gate: M12x140 17 -> 1 flagged steps, smoothed RMSE 4.87 -> 3.78 kN (per-step 4.30),
# smoothed NEES 9.1-28.7 -> 2.7-3.3; M12x260 12 -> 2 flagged, smoothed 0.70 -> 0.66 kN
# (per-step 0.66), NEES 1.2-13.9 -> 0.67-2.51. Seed 7: M12x140 26 -> 1, 4.66 -> 3.59 kN,
# NEES up to 33.7 -> 3.1; M12x260 13 -> 2, 0.74 -> 0.58 kN, NEES up to 46 -> 2.5.
# The NEES was still above its band (0.46-1.79): that M12x140 config's mean curves were about
# 3x their own std off the physical world's in every mode (f3 - f1 at 10 kN: -5.2 % against
# 1.6 %), and the discrepancy carried them once more, not three times.
# Third session (discrepancy ungated): M12x260 0 flags, smoothed 0.65 kN (per-step 0.66),
# NEES 0.44-3.14. M12x140 recalibrated: 0 flags, 1.46 kN (per-step 1.96; the config before:
# 3.78 kN, per-step 4.30), NEES 0.74-2.67 (before: 2.5-3.3). OPEN: the first, low-tension
# steps stay above the band.
MC3_MAX_FLAGS = {"M12x260": 0, "M12x140": 0}
MC3_SMOOTHED_RMSE_MAX_KN = {"M12x260": 0.65 * 1.05, "M12x140": 1.46 * 1.05}
MC3_NEES_MAX = {"M12x260": 3.5, "M12x140": 3.0}


@pytest.fixture(scope="module")
def physical_mc_three_modes(real_bolt):
    """:func:`physical_mc` with modes 1-3 identified at every step."""
    from estimator.sim.bolt_sequences import physical_sequence, simulate_sequences

    name, bolt = real_bolt
    return name, simulate_sequences(bolt, PHYSICAL_MC_SEQUENCES,
                                    rng=np.random.default_rng(MC_SEED),
                                    sequence=physical_sequence, n_modes=3,
                                    frequency_std_hz=F_STD_HZ, damping_rel_std=ZETA_REL_STD)


@pytest.mark.slow
class TestPopulationMonteCarloThreeModes:
    def test_no_false_flags(self, physical_mc_three_modes):
        name, (_, tracks) = physical_mc_three_modes
        assert {int(d) for t in tracks for d in t.nis_dof[1:]} == {4}  # f1, f2, f3, zeta1
        flags = sum(s == "inconsistent" for t in tracks for s in t.step_status)
        assert flags <= MC3_MAX_FLAGS[name] <= 3, (name, [t.nis.round(1) for t in tracks])

    def test_smoothed_rmse_and_nees(self, physical_mc_three_modes):
        name, (res, _) = physical_mc_three_modes
        rmse = res.rmse_kN()
        assert rmse["smoothed"] < MC3_SMOOTHED_RMSE_MAX_KN[name], (name, rmse)
        assert rmse["smoothed"] < 1.05 * rmse["step"], (name, rmse)
        anees = res.nees_smoothed.mean(axis=0)
        assert np.all(anees < MC3_NEES_MAX[name]), (name, anees.round(2))

class TestPopulationSequenceErrors:
    # estimator.sim.bolt_sequences, the SYNTHETIC sequences of the Monte Carlo below.
    def test_step_coverage_needs_a_sequence(self):
        from estimator.sim.bolt_sequences import step_coverage90

        with pytest.raises(ValueError, match="n_sequences"):
            step_coverage90(SqrtBolt(), 0, rng=np.random.default_rng(0))

    def test_gated_sequence_keeps_mode_one_below_the_gate(self):
        # The shipped M12x140 validates its higher modes from 6.88 kN: a SYNTHETIC physical
        # bolt's steps at 2 and 30 kN keep mode 1 alone, then all three modes.
        import estimator
        from estimator.sim.bolt_sequences import gated_measurements, gated_sequence

        bolt = estimator.load_bolt("M12x140")
        steps = gated_sequence(bolt, [2e3, 30e3], np.random.default_rng(3), n_modes=3)
        assert [[m.mode for m in step] for step in steps] == [[1], [1, 2, 3]]
        assert gated_measurements(bolt, steps[0]) == steps[0]  # one mode: unchanged

    def test_bolt_without_factor_form_is_a_model_error(self):
        from estimator.exceptions import ModelError
        from estimator.sim.bolt_sequences import population_sequence

        with pytest.raises(ModelError, match=r"bolt \?: the population has no factor form"):
            population_sequence(SqrtBolt(), [10e3], np.random.default_rng(0))

    def test_too_many_modes_is_an_argument_error(self):
        import estimator
        from estimator.exceptions import ArgumentError
        from estimator.sim.bolt_sequences import population_sequence

        bolt = estimator.load_bolt("M12x260")  # population of modes 1-3
        with pytest.raises(ArgumentError, match=r"n_modes must be <= 3, got 4"):
            population_sequence(bolt, [10e3], np.random.default_rng(0), n_modes=4)


@pytest.mark.slow
def test_factor_world_smoothed_and_nees():
    """The calibration's own model (offset A(N) x, x ~ N(0, B) once per bolt) on M12x260."""
    import estimator
    from estimator.sim.bolt_sequences import simulate_sequences

    bolt = estimator.load_bolt("M12x260")
    res, tracks = simulate_sequences(bolt, MC_SEQUENCES, rng=np.random.default_rng(MC_SEED),
                                     frequency_std_hz=F_STD_HZ, damping_rel_std=ZETA_REL_STD)
    # 300 steps: 2 flagged (<= 1 %, issue 15); smoothed NEES 0.91-1.70, RMSE 2.26 kN against
    # 3.15 per step (third session; with the discrepancy gated: 1.14-1.51, 2.04 kN)
    assert sum(s == "inconsistent" for t in tracks for s in t.step_status) <= 3
    rmse = res.rmse_kN()
    assert rmse["smoothed"] < SMOOTHED_OVER_STEP_MAX * rmse["step"], rmse
    lo, hi = nees_band(MC_SEQUENCES)
    anees = res.nees_smoothed.mean(axis=0)
    assert np.all((anees > lo) & (anees < hi)), (anees.round(2), lo, hi)


def test_random_walk_update_survives_a_lost_covariance():
    # A SYNTHETIC M12x140 bolt (physical world, seed 123) tracked as a random walk: the
    # iterated update once raised LinAlgError when an iterate's covariance lost positive
    # definiteness; it now keeps the last good iterate and flags the step.
    import estimator

    bolt = estimator.load_bolt("M12x140")
    rows = [(2234.5864932429986, 0.0031068814794489442), (2986.4815913218818, 0.001906937862968899),
            (3264.89758014489, 0.0008332529267331295), (3404.8401822709307, 0.000299945585977232),
            (3453.35246813859, 0.000227449798242259), (3494.5962949019104, 0.0001118969571350931),
            (3496.859500132501, 0.00010361793888455866), (3515.428405506052, 7.141602479130384e-05),
            (3547.3972931876187, 4.358483471977685e-05), (3554.035595734588, 3.449420133914948e-05)]
    meas = [ModalMeasurement(frequency_hz=f, frequency_std_hz=0.05, damping_ratio=z,
                             damping_ratio_std=ZETA_REL_STD * z) for f, z in rows]
    tr = track_tension(bolt, meas, increment_scale_N=6577.746640389465, monotone=False)
    assert np.all(np.isfinite(tr.smoothed_mean_N)) and np.all(tr.smoothed_std_N > 0)
    # The track still rises with the frequencies, to the top of the range (45 kN).
    assert tr.smoothed_mean_N[-1] > 25e3 and np.all(np.diff(tr.filtered_mean_N[-4:]) > -5e3)


def test_random_walk_survives_an_indefinite_innovation_covariance():
    # A SYNTHETIC M12x140 bolt (physical world, 3 modes, seed 1) tracked as a random walk:
    # at step 2 the unscented S came out indefinite (eigenvalues -65 ... 3.8e17), its
    # log-determinant -inf, the mixture weights NaN, and track_tension raised ValueError
    # ("max() arg is an empty sequence"). S is now R plus the positive part of S - R.
    import estimator
    from estimator.sim.bolt_sequences import physical_sequence
    from estimator.sim.coverage import tightening_path

    bolt = estimator.load_bolt("M12x140")
    rng = np.random.default_rng(1)
    truth = tightening_path(rng, 8)
    meas = physical_sequence(bolt, truth, rng, n_modes=3)
    tr = track_tension(bolt, meas, increment_scale_N=4e3, monotone=False)
    assert np.all(np.isfinite(tr.smoothed_mean_N)) and np.all(tr.smoothed_std_N > 0)
    assert np.all(np.isfinite(tr.nis))
    # That random walk ran off to 1.7e40 kN at step 1 (sigma points at e^+-10 times a 0.7 kN
    # state) and was reported ok. Its ln N step variance is now capped: it no longer runs
    # off. With the config calibrated before 2026-12-21 (third session) this three-mode walk
    # was still poor and flagged at every step; with the recalibrated M12x140 only the jump
    # from 1.3 to 8.3 kN and the step after it are flagged, and the smoothed track stays
    # within 2.5 kN of the truth.
    assert np.all(tr.filtered_mean_N < 100e3)
    assert tr.step_status[3:] == ("ok",) * 5
    assert "not_one_bolt" not in tr.flags
    assert np.max(np.abs(tr.smoothed_mean_N - truth)) < 2.5e3


def test_random_walk_follows_a_jump_from_slack():
    # A SYNTHETIC M12x260 bolt (physical world, 3 modes) tightened 0.63 -> 9.4 -> ... 32.8 kN,
    # tracked as a random walk of 4 kN steps. The monotone model's validation gate rejected
    # the first jump, and with no drift the walk never came back to the data: 7 of 8 steps
    # flagged, 288 kN at the end. Without the gate for the random walk it follows.
    import estimator
    from estimator.sim.bolt_sequences import physical_sequence
    from estimator.sim.coverage import tightening_path

    bolt = estimator.load_bolt("M12x260")
    truth = tightening_path(np.random.default_rng(3), 8)
    meas = physical_sequence(bolt, truth, np.random.default_rng(103), n_modes=3)
    tr = track_tension(bolt, meas, increment_scale_N=4e3, monotone=False)
    rmse_kN = np.sqrt(np.mean((tr.smoothed_mean_N - truth) ** 2)) / 1e3
    assert rmse_kN < 0.5, rmse_kN  # measured 0.28 kN
    assert "track_diverged" not in tr.flags
    assert sum(s == "inconsistent" for s in tr.step_status) <= 1  # the 0.6 -> 9.4 kN jump
    # The monotone tracker on the same taps stays consistent at every step.
    assert track_tension(bolt, meas, increment_scale_N=4e3).step_status == ("ok",) * 8
