"""Tests of estimator.tracking: UKF + RTS over tightening steps."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import stats

from estimator.exceptions import InversionError
from estimator.inversion import ModalMeasurement, grid_posterior
from estimator.tracking import TrackResult, process_model, track_tension

RANGE_N = (0.0, 45e3)


class SqrtBolt:
    """Test-only analytic bolt: f = f0 sqrt(1 + N/N0), zeta = zeta0 / (1 + N/N1)."""

    def __init__(self, f0=400.0, n0=60e3, zeta0=0.004, n1=20e3, rel=1e-3, lnstd=0.1,
                 n_modes=2):
        self.f0, self.n0, self.zeta0, self.n1 = f0, n0, zeta0, n1
        self.rel, self.lnstd, self.n_modes = rel, lnstd, n_modes
        self.tension_range_N = RANGE_N

    def frequency_hz(self, tension_N, mode=1):
        n = np.asarray(tension_N, dtype=float)
        return self.f0 * mode ** 2 * np.sqrt(1 + n / (self.n0 * mode ** 2))

    def damping_ratio(self, tension_N, mode=1):
        return self.zeta0 / mode / (1 + np.asarray(tension_N, dtype=float) / self.n1)

    def evaluate(self, tension_N):
        n = np.atleast_1d(np.asarray(tension_N, dtype=float))
        m = np.arange(1, self.n_modes + 1)[:, None]
        return self.frequency_hz(n[None, :], m), self.damping_ratio(n[None, :], m)

    def surrogate(self, n_modes=None):
        return self

    def model_uncertainty(self, tension_N, mode=1):
        n = np.asarray(tension_N, dtype=float)
        return np.full(n.shape, self.rel), np.full(n.shape, self.lnstd)


class LinearBolt(SqrtBolt):
    """f = a + b N and no relative discrepancy: the tracking problem is linear-Gaussian."""

    A_HZ, B_HZ_PER_N = 400.0, 3e-3

    def __init__(self):
        super().__init__(rel=0.0, n_modes=1)

    def frequency_hz(self, tension_N, mode=1):
        return self.A_HZ + self.B_HZ_PER_N * np.asarray(tension_N, dtype=float)


def plain_kalman(zs, r_var, a, b, drift, q_var, x0, p0):
    """Scalar Kalman filter + RTS smoother, x_k = x_{k-1} + drift + w, z = a + b x + v."""
    n = len(zs)
    xf, pf, xp, pp = (np.zeros(n) for _ in range(4))
    x, p = x0, p0
    for k, z in enumerate(zs):
        if k > 0:
            x, p = x + drift, p + q_var
        xp[k], pp[k] = x, p
        if z is not None:
            s = b * p * b + r_var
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
    """Truth from the half-normal tightening prior and measurements from the model."""
    truth = start_N + np.concatenate([[0.0], np.cumsum(np.abs(rng.normal(0, scale_N,
                                                                          n_steps - 1)))])
    meas = []
    for n_true in truth:
        e = rng.standard_normal(3)
        f = float(bolt.frequency_hz(n_true)) * (1 + bolt.rel * e[0]) + f_std * e[1]
        zeta = float(bolt.damping_ratio(n_true)) * math.exp(bolt.lnstd * e[2])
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
                              initial_mean_N=x0, initial_std_N=s0)
        drift, q_var = process_model(scale)
        xf, pf, xs, ps = plain_kalman(zs, f_std ** 2, bolt.A_HZ, bolt.B_HZ_PER_N, drift, q_var,
                                      x0, s0 ** 2)
        np.testing.assert_allclose(track.filtered_mean_N, xf, rtol=1e-9)
        np.testing.assert_allclose(track.filtered_std_N, np.sqrt(pf), rtol=1e-9)
        np.testing.assert_allclose(track.smoothed_mean_N, xs, rtol=1e-9)
        np.testing.assert_allclose(track.smoothed_std_N, np.sqrt(ps), rtol=1e-9)
        assert track.measured.tolist() == [True] * 4 + [False] + [True] * 4

    def test_nees_within_chi2_band(self):
        # Seeded Monte Carlo: per-step average NEES over M runs ~ chi2(M)/M.
        bolt = SqrtBolt()
        rng = np.random.default_rng(11)
        m_runs, n_steps, scale, f_std = 200, 8, 3e3, 1.0
        x0, s0 = 8e3, 2e3
        nees = np.zeros((m_runs, n_steps))
        for i in range(m_runs):
            start = x0 + s0 * rng.standard_normal()
            truth, meas = draw_sequence(bolt, rng, n_steps, scale, start, f_std)
            tr = track_tension(bolt, meas, increment_scale_N=scale, initial_mean_N=x0,
                               initial_std_N=s0)
            nees[i] = ((truth - tr.filtered_mean_N) / tr.filtered_std_N) ** 2
        anees = nees.mean(axis=0)
        lo, hi = stats.chi2.ppf([0.005, 0.995], m_runs) / m_runs
        assert np.all((anees > lo) & (anees < hi)), (anees, lo, hi)

    def test_smoother_beats_per_step(self):
        # Noisy identification (f_std 2 Hz, ~600 N per step) and steps of the same size.
        bolt = SqrtBolt()
        rng = np.random.default_rng(7)
        err_step, err_smooth, err_filt = [], [], []
        for _ in range(25):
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
        tr = track_tension(bolt, meas, increment_scale_N=3e3)
        assert not tr.measured[3]
        drift, q_var = process_model(3e3)
        assert tr.filtered_mean_N[3] == pytest.approx(tr.filtered_mean_N[2] + drift, rel=1e-12)
        assert tr.filtered_std_N[3] == pytest.approx(
            math.sqrt(tr.filtered_std_N[2] ** 2 + q_var), rel=1e-12)
        # The smoother brings the next step's information back into the gap.
        assert tr.smoothed_std_N[3] < tr.filtered_std_N[3]

    def test_default_start_uses_grid_posterior(self):
        bolt = SqrtBolt()
        rng = np.random.default_rng(4)
        truth, meas = draw_sequence(bolt, rng, 4, 3e3, 10e3, 0.5)
        steps = [None] + meas
        tr = track_tension(bolt, steps, increment_scale_N=3e3)
        post = grid_posterior(bolt, meas[0])
        assert tr.filtered_mean_N[1] == pytest.approx(post.mean_N, rel=1e-12)
        assert tr.filtered_std_N[1] == pytest.approx(post.std_N, rel=1e-12)
        assert "no_initial_data" in tr.flags

    def test_multimode_steps_and_ignored_mode(self):
        bolt = SqrtBolt(n_modes=2)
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
