"""Tests of estimator.signal.modal on synthetic damped sinusoids with known f and zeta.

Fixtures in the style of sdypy-EMA: sums of exponentially damped sinusoids with a noisy
pre-trigger and a DC offset; tolerances are named per method.
"""

import numpy as np
import pytest

from estimator.exceptions import IdentificationError, SignalError
from estimator.signal import crb
from estimator.signal.modal import METHODS, Identification, Mode, identify, select_bolt_mode

FS = 8000.0
SIGMA = 1e-3
PARAMETRIC = ("auto", "esprit", "pencil")
# Relative tolerances on f and zeta at 60 dB SNR, 1 s records.
F_RTOL = {"auto": 1e-6, "esprit": 1e-6, "pencil": 1e-6, "prony": 1e-5, "halfpower": 1e-4}
Z_RTOL = {"auto": 1e-3, "esprit": 1e-3, "pencil": 1e-3, "prony": 1e-2, "halfpower": 0.05}
STD_HONESTY = (0.5, 2.0)  # reported std over actual scatter, Monte Carlo


def _record(f, z, a, *, duration_s=1.0, pre_s=0.05, sigma=SIGMA, onsets_s=(0.0,), seed=0,
            phase=0.3):
    rng = np.random.default_rng(seed)
    n, npre = int(duration_s * FS), int(pre_s * FS)
    x = rng.normal(0.0, sigma, npre + n) + 0.1
    for o in onsets_s:
        i = npre + int(o * FS)
        k = len(np.atleast_1d(f))
        x[i:] += crb.damped_sinusoids(x.size - i, FS, f, z, a, [phase] * k)
    return x


class TestIdentify:
    @pytest.mark.parametrize("method", METHODS)
    def test_single_mode(self, method):
        x = _record(1234.0, 2e-3, 1.0)
        ident = identify(x, FS, method=method)
        assert isinstance(ident, Identification)
        assert len(ident) == 1
        m = ident[0]
        assert m.frequency_hz == pytest.approx(1234.0, rel=F_RTOL[method])
        assert m.damping_ratio == pytest.approx(2e-3, rel=Z_RTOL[method])
        assert 0 < m.frequency_std_hz < 1e-3 * 1234.0 and 0 < m.damping_ratio_std < 2e-3
        assert m.snr_db == pytest.approx(60.0, abs=1.5)
        assert m.n_hits == 1
        assert m.method.endswith(method) or method == "auto"

    @pytest.mark.parametrize("method", PARAMETRIC)
    def test_std_matches_crb(self, method):
        x = _record(1234.0, 2e-3, 1.0)
        m = identify(x, FS, method=method)[0]
        seg_n = identify(x, FS, method=method).hits[0]
        n = seg_n.stop_index - seg_n.start_index
        b = crb.cramer_rao_bound(n, FS, 1234.0, 2e-3, 1.0, SIGMA)
        assert m.frequency_std_hz == pytest.approx(b.frequency_std_hz[0], rel=0.1)
        assert m.damping_ratio_std == pytest.approx(b.damping_ratio_std[0], rel=0.1)
        assert m.residual < 0.01

    @pytest.mark.parametrize("method", ["esprit", "pencil", "halfpower"])
    def test_two_modes_ascending_and_f_range(self, method):
        x = _record([1900.0, 700.0], [3e-3, 2e-3], [0.5, 1.0])
        ident = identify(x, FS, method=method)
        assert [round(m.frequency_hz) for m in ident] == [700, 1900]
        only = identify(x, FS, f_range_hz=(1500.0, 2500.0), method=method)
        assert len(only) == 1 and only[0].frequency_hz == pytest.approx(1900.0, rel=1e-4)

    @pytest.mark.parametrize("method", PARAMETRIC)
    def test_doublet_resolved(self, method):
        x = _record([1000.0, 1008.0], [1e-3, 1.2e-3], [1.0, 0.6])
        ident = identify(x, FS, method=method)
        assert len(ident) == 1
        m = ident[0]
        assert m.is_doublet
        lo, hi = m.doublet
        assert lo.frequency_hz == pytest.approx(1000.0, rel=1e-6)
        assert hi.frequency_hz == pytest.approx(1008.0, rel=1e-6)
        assert lo.damping_ratio == pytest.approx(1e-3, rel=1e-2)
        assert hi.damping_ratio == pytest.approx(1.2e-3, rel=1e-2)
        # The value the inversion uses: the plain mean of the pair (DOUBLET_CHOICE).
        assert m.frequency_hz == pytest.approx(0.5 * (lo.frequency_hz + hi.frequency_hz),
                                               rel=1e-12)
        assert m.damping_ratio == pytest.approx(0.5 * (lo.damping_ratio + hi.damping_ratio),
                                                rel=1e-12)
        assert m.doublet_split_hz == pytest.approx(8.0, rel=1e-5)
        # Its std comes from the two-mode bound; never above the larger peak's own std.
        assert 0 < m.frequency_std_hz <= max(lo.frequency_std_hz, hi.frequency_std_hz)
        assert m.to_dict()["doublet"][1]["frequency_hz"] == pytest.approx(1008.0, rel=1e-6)

    @pytest.mark.parametrize("method", PARAMETRIC)
    def test_two_hits_combined(self, method):
        x = _record(700.0, 3e-3, 1.0, duration_s=0.8, onsets_s=(0.0, 0.4), sigma=3e-2)
        ident = identify(x, FS, method=method)
        assert len(ident.hits) == 2
        m = ident[0]
        assert m.n_hits == 2
        per_hit = [h.modes[0] for h in ident.hits]
        assert m.frequency_std_hz <= min(p.frequency_std_hz for p in per_hit)
        assert np.isfinite(m.frequency_scatter_hz)
        assert m.frequency_hz == pytest.approx(700.0, abs=5 * m.frequency_std_hz)
        assert min(p.frequency_hz for p in per_hit) <= m.frequency_hz
        assert m.frequency_hz <= max(p.frequency_hz for p in per_hit)

    def test_scatter_inflates_std(self):
        # Two hits of slightly different frequency (the bolt changed between taps).
        rng = np.random.default_rng(5)
        n, npre = int(0.4 * FS), int(0.05 * FS)
        x = rng.normal(0, SIGMA, npre + 2 * n)
        x[npre:npre + n] += crb.damped_sinusoids(n, FS, 700.0, 3e-3, 1.0)
        x[npre + n:] += crb.damped_sinusoids(n, FS, 700.5, 3e-3, 1.0)
        ident = identify(x, FS, method="esprit")
        m = ident[0]
        assert m.n_hits == 2
        assert m.frequency_std_hz > 0.2  # Birge-inflated to the 0.5 Hz scatter
        assert m.frequency_std_hz > 10 * ident.hits[0].modes[0].frequency_std_hz

    @pytest.mark.slow  # a Monte Carlo of synthetic taps
    @pytest.mark.parametrize("method", ["esprit", "pencil"])
    def test_std_is_honest_monte_carlo(self, method):
        rng = np.random.default_rng(2024)
        f, z, sigma = 900.0, 3e-3, 0.05
        ef, ez, sf, sz = [], [], [], []
        # 60 / 40 taps: the ratio's sampling error is ~9-11 %, against bounds at -50 / +100 %.
        for seed in range(60 if method == "esprit" else 40):
            x = _record(f, z, 1.0, duration_s=0.15, pre_s=0.02, sigma=sigma, seed=seed,
                        phase=rng.uniform(-np.pi, np.pi))
            m = identify(x, FS, f_range_hz=(700.0, 1100.0), method=method)[0]
            ef.append(m.frequency_hz - f)
            ez.append(m.damping_ratio - z)
            sf.append(m.frequency_std_hz)
            sz.append(m.damping_ratio_std)
        rf = np.mean(sf) / np.std(ef)
        rz = np.mean(sz) / np.std(ez)
        assert STD_HONESTY[0] < rf < STD_HONESTY[1]
        assert STD_HONESTY[0] < rz < STD_HONESTY[1]

    def test_halfpower_warns_on_short_record(self, caplog):
        x = _record(700.0, 2e-4, 1.0, duration_s=0.3)
        ident = identify(x, FS, method="halfpower")
        assert any("4 decay time constants" in w for w in ident.warnings)
        assert ident[0].frequency_hz == pytest.approx(700.0, rel=1e-3)

    def test_recording_like_object_and_outputs(self):
        class Rec:
            samples = _record(1234.0, 2e-3, 1.0)

        ident = identify(Rec(), FS)
        df = ident.to_pandas()
        assert list(df["frequency_hz"].round()) == [1234.0]
        d = ident.to_dict()
        assert d["modes"][0]["frequency_hz"] == pytest.approx(1234.0, rel=1e-6)
        assert d["method"].startswith("auto")
        assert [m.frequency_hz for m in ident] == [ident[0].frequency_hz]

    def test_bad_method(self):
        with pytest.raises(IdentificationError, match="method"):
            identify(_record(1234.0, 2e-3, 1.0), FS, method="magic")

    @pytest.mark.parametrize("band", [(100.0, 5000.0), (300.0, 200.0), (1.0,)])
    def test_bad_range(self, band):
        with pytest.raises(IdentificationError, match="f_range_hz"):
            identify(_record(1234.0, 2e-3, 1.0), FS, f_range_hz=band)

    def test_no_mode_in_range(self):
        with pytest.raises(IdentificationError, match="2500.0-3500.0 Hz"):
            identify(_record(1234.0, 2e-3, 1.0), FS, f_range_hz=(2500.0, 3500.0))

    def test_no_hit(self):
        with pytest.raises(SignalError, match="no hit"):
            identify(np.random.default_rng(0).normal(0, 1, 8000), FS)

    def test_bad_fs(self):
        with pytest.raises(SignalError, match="fs"):
            identify(_record(1234.0, 2e-3, 1.0), -1.0)


def _mode(f):
    return Mode(frequency_hz=f, damping_ratio=1e-3, frequency_std_hz=0.01,
                damping_ratio_std=1e-5, amplitude=1.0, snr_db=40.0, residual=0.01,
                method="esprit")


class TestSelectBoltMode:
    def test_lowest_in_band(self):
        modes = [_mode(150.0), _mode(900.0), _mode(1100.0), _mode(2600.0)]
        assert select_bolt_mode(modes, (800.0, 1500.0)).frequency_hz == 900.0

    def test_rejects_foreign_peaks(self):
        modes = [_mode(150.0), _mode(2600.0)]
        with pytest.raises(IdentificationError, match="800.0-1500.0 Hz"):
            select_bolt_mode(modes, (800.0, 1500.0))

    def test_bad_band(self):
        with pytest.raises(IdentificationError, match="band_hz"):
            select_bolt_mode([_mode(900.0)], (1500.0, 800.0))

    def test_with_identification(self):
        ident = identify(_record([700.0, 1900.0], [2e-3, 3e-3], [1.0, 0.5]), FS)
        assert select_bolt_mode(ident, (1500.0, 2500.0)).frequency_hz == pytest.approx(
            1900.0, rel=1e-5)


# ------------------------------------------------------------------ field recordings (issue 12)

FIELD_SEEDS = 4
# RMSE over the bound of the usable data, per hostile case that the front end handles.
FIELD_RMSE_OVER_CRB = {  # case: (frequency, damping)
    "clipped first 0.4 s": (2.0, 2.5),
    "no pre-trigger (tap at sample 0)": (2.0, 2.5),
    "DC drift (0.2 FS)": (2.0, 3.0),
    "low SNR 6 dB (force trigger)": (2.0, 3.0),
}
# Structured noise (issue 12): RMSE over the bound and reported std over the actual RMSE, with
# FIELD_SEEDS fixed seeds. The bound of the hum cases is that of a hum-free record (a line on
# the mode, fitted as a nuisance, costs about 1.2x); that of pink noise is white noise of the
# in-band level. Measured (4 seeds): hum 50 Hz f 0.40, zeta 2.05, std/actual 3.1 / 0.60;
# pink f 0.88, zeta 1.67 (seeds 1-3 carry zeta errors near -2 bounds in every case of
# this tap, the hum-free drift case included).
STRUCTURED_RMSE_OVER_CRB = {  # case: (frequency, damping)
    "mains hum 50 Hz + 19 harmonics": (2.5, 3.0),
    "mains hum 60 Hz + 15 harmonics": (2.0, 3.0),
    "pink noise (40 dB)": (2.0, 3.0),
}
STRUCTURED_STD_OVER_CRB = (0.7, 1.6)  # reported std over the bound: honest, not inflated


def _field_errors(name, seeds):
    from estimator.sim.hostile import hostile_case

    ef, ez, sf = [], [], []
    for seed in range(seeds):
        c = hostile_case(name, np.random.default_rng(seed))
        ident = identify(c.samples, c.fs_hz, c.band_hz, force=c.force)
        m = min(ident, key=lambda q: abs(q.frequency_hz - c.frequency_hz))
        ef.append((m.frequency_hz - c.frequency_hz) / c.crb_frequency_std_hz)
        ez.append((m.damping_ratio - c.damping_ratio) / c.crb_damping_std)
        sf.append(m.frequency_std_hz / c.crb_frequency_std_hz)
    return (float(np.sqrt(np.mean(np.square(ef)))), float(np.sqrt(np.mean(np.square(ez)))),
            float(np.mean(sf)))


class TestFieldRecordings:
    """Each case of issue 12's table, as a seeded SYNTHETIC recording with a real number."""

    def test_clipped_tap_gives_the_damping_within_its_std(self):
        # Issue 12: the fit through the clipped samples gave zeta = 1.1e-5 +/- 5e-7 (truth 1.27e-4).
        from estimator.sim.hostile import hostile_case

        c = hostile_case("clipped first 0.4 s", np.random.default_rng(0))
        m = identify(c.samples, c.fs_hz, c.band_hz)[0]
        assert abs(m.damping_ratio - c.damping_ratio) < 3 * m.damping_ratio_std
        assert abs(m.frequency_hz - c.frequency_hz) < 3 * m.frequency_std_hz
        # The std counts only the unclipped ring: at least the bound of that part.
        assert m.damping_ratio_std > 0.8 * c.crb_damping_std

    def test_clean_tap_at_sample_zero_is_a_hit(self):
        # Issue 12: "no hit found" for a clean tap without pre-trigger or noise.
        from estimator.sim.taps import tap_response

        tap = tap_response([3000.0], [1.27e-4], [1.0], fs_hz=48_000.0, duration_s=0.3,
                           rng=np.random.default_rng(0), snr_db=None, pre_trigger_s=0.0)
        ident = identify(tap.samples, 48_000.0, (2500.0, 3500.0))
        assert ident[0].frequency_hz == pytest.approx(3000.0, rel=1e-7)
        assert ident[0].damping_ratio == pytest.approx(1.27e-4, rel=1e-3)
        assert any("no pre-trigger" in w for w in ident.warnings)

    def test_dc_drift_does_not_leak_into_the_damping(self):
        rf, rz, _ = _field_errors("DC drift (0.2 FS)", 1)
        assert rf < 3.0 and rz < 4.0

    @pytest.mark.slow
    def test_dc_drift_std_is_honest(self):
        # Issue 12 gap: the drift cut the tap into three hits and the std was 2.3x the bound
        # (std/actual 2.06 f, 2.37 zeta). The drift is now removed before the hits are found.
        # Measured (seeds 0-11): f RMSE/CRB 0.86, zeta 1.36, std/CRB 1.01.
        rf, rz, std_over_crb = _field_errors("DC drift (0.2 FS)", 12)
        assert rf < 1.5 and rz < 1.5
        assert 0.9 < std_over_crb < 1.15

    @pytest.mark.slow
    def test_fixture_mode_std_is_the_bound(self):
        # Issue 12 gap (a): std/actual 3.0 in the 8-seed benchmark was its sampling: over 40
        # seeds f RMSE/CRB is 0.98 (std/actual 1.03). The fixture and the bolt mode share one
        # band fit, which must keep both in the flat passband (a band at the 6 dB point made
        # the std 1.6x the bound). Measured (seeds 0-5): f 0.68, zeta 0.77, std/CRB 1.003.
        # (It replaces this case of test_near_the_bound, whose limits were 2.0 / 2.5 / > 0.7.)
        rf, rz, std_over_crb = _field_errors("fixture mode 12 % above the band", 6)
        assert rf < 1.5 and rz < 1.5
        assert 0.9 < std_over_crb < 1.15

    @pytest.mark.slow
    @pytest.mark.parametrize("name", sorted(FIELD_RMSE_OVER_CRB))
    def test_near_the_bound(self, name):
        rf, rz, std_over_crb = _field_errors(name, FIELD_SEEDS)
        f_max, z_max = FIELD_RMSE_OVER_CRB[name]
        assert rf < f_max and rz < z_max
        assert std_over_crb > 0.7  # never claims more than the bound

    @pytest.mark.slow
    @pytest.mark.parametrize("name", sorted(STRUCTURED_RMSE_OVER_CRB))
    def test_structured_noise_near_the_bound(self, name):
        rf, rz, std_over_crb = _field_errors(name, FIELD_SEEDS)
        f_max, z_max = STRUCTURED_RMSE_OVER_CRB[name]
        assert rf < f_max and rz < z_max
        lo, hi = STRUCTURED_STD_OVER_CRB
        assert lo < std_over_crb < hi

    def test_hum_on_the_mode_is_fitted_as_a_nuisance(self):
        # 800 Hz is the 16th harmonic of 50 Hz: the line is fitted beside the mode, whose
        # std is the bound with that nuisance (about 1.2x the hum-free bound).
        rf, rz, std_over_crb = _field_errors("mains hum 50 Hz + 19 harmonics", 1)
        assert rf < 3.0 and rz < 3.0
        assert 1.1 < std_over_crb < 1.4


def _off_nominal_hum_errors(mains, n_harmonics, seeds):
    """(f, zeta) errors over the hum-free bound of an 800 Hz tap under an off-nominal hum,
    2 s at 48 kHz, hum 30x the noise; and the hum frequencies found."""
    from estimator.sim.hostile import mains_hum
    from estimator.sim.taps import tap_response

    fs, f, z = 48_000.0, 800.0, 1.8e-3
    ef, ez, found = [], [], []
    for seed in seeds:
        rng = np.random.default_rng(seed)
        tap = tap_response([f], [z], [1.0], fs_hz=fs, duration_s=2.0, rng=rng, snr_db=50.0,
                           pre_trigger_s=0.05, peak_amplitude=0.5)
        x = tap.samples + mains_hum(tap.samples.size, fs, amplitude=30 * tap.noise_std,
                                    mains_hz=mains, n_harmonics=n_harmonics, rng=rng)
        tr = tap.truth
        start = int(round(tr["hit_times_s"][0] * fs))
        b = crb.cramer_rao_bound(x.size - start, fs, f, z, tr["amplitude"], tap.noise_std,
                                 tr["phase_rad"])
        ident = identify(x, fs, (700.0, 900.0))
        m = min(ident, key=lambda q: abs(q.frequency_hz - f))
        ef.append((m.frequency_hz - f) / b.frequency_std_hz[0])
        ez.append((m.damping_ratio - z) / b.damping_ratio_std[0])
        found.append([float(w.split("mains hum at ")[1].split(" Hz")[0])
                      for w in ident.warnings if "mains hum at" in w])
    return np.array(ef), np.array(ez), found


class TestOffNominalHum:
    """Issue 12 (f): mains 50.17 and 59.8 Hz, inside the grid's +-0.5 Hz tolerance."""

    @pytest.mark.parametrize(("mains", "n"), [(50.17, 20), (59.8, 16)])
    def test_found_removed_and_mode_at_the_bound(self, mains, n):
        # Before the coarse search the hum was found at 50.14 Hz (2 s) or 50.00 Hz (12 s).
        ef, ez, found = _off_nominal_hum_errors(mains, n, [0])
        # The warning rounds to 0.01 Hz (tests/test_noise.py: found within 0.005 Hz).
        assert found == [[pytest.approx(mains, abs=0.01)]]
        f_max, z_max = STRUCTURED_RMSE_OVER_CRB["mains hum 50 Hz + 19 harmonics"]
        assert abs(ef[0]) < f_max and abs(ez[0]) < z_max

    @pytest.mark.slow
    def test_rmse_over_seeds(self):
        # 4 seeds: 50.17 Hz f RMSE/CRB 0.71, zeta 1.93 (2.17 and 2.14 while the Gauss-Newton
        # step of the mains frequency stopped 8e-4 Hz short); 59.8 Hz f 0.53, zeta 1.95 (this
        # tap's seeds 1-3 carry zeta errors near -2 bounds in every case).
        for mains, n in [(50.17, 20), (59.8, 16)]:
            ef, ez, _ = _off_nominal_hum_errors(mains, n, range(FIELD_SEEDS))
            f_max, z_max = STRUCTURED_RMSE_OVER_CRB["mains hum 50 Hz + 19 harmonics"]
            assert np.sqrt(np.mean(ef**2)) < f_max and np.sqrt(np.mean(ez**2)) < z_max


HUM_50 = "mains hum 50 Hz + 19 harmonics"


class TestHumSecondPass:
    """The mains frequency again on the record with the identified modes subtracted.

    The hum fit weights the loud hit down, so it measured the mains on a shorter record: 109
    microhertz rms under the 800 Hz tap of seeds [777, 0-15] (47 for the hum alone), a line
    drifting 2.5 mHz at the 16th harmonic left under the mode; 64 seeds gave zeta RMSE/CRB 1.46
    and std/actual 0.85 (the exact mains frequency: 1.31 / 0.95)."""

    @pytest.mark.slow
    def test_mains_frequency_error_falls(self, monkeypatch):
        from estimator.signal import modal
        from estimator.signal.noise import find_mains_hum
        from estimator.sim.hostile import hostile_case

        second = []

        def spy(x, fs, **kw):
            h = find_mains_hum(x, fs, **kw)
            second.append(h.fundamental_hz)
            return h

        monkeypatch.setattr(modal, "find_mains_hum", spy)
        e1, e2 = [], []
        for seed in range(4):
            c = hostile_case(HUM_50, np.random.default_rng([777, seed]))
            e1.append(find_mains_hum(c.samples, c.fs_hz).fundamental_hz - 50.0)
            identify(c.samples, c.fs_hz, c.band_hz)
            e2.append(second[-1] - 50.0)
        # Measured: 112 -> 43 microhertz rms (seeds [777, 0-3]).
        r1, r2 = np.sqrt(np.mean(np.square(e1))), np.sqrt(np.mean(np.square(e2)))
        assert r2 < 0.5 * r1 and r2 < 6e-5

    @pytest.mark.slow
    def test_zeta_std_is_honest(self):
        # Measured (seeds [777, 0-23]): f RMSE/CRB 1.41, zeta 1.58, std/actual 0.88 / 0.79
        # (before the second pass: the 64 seeds [777, i] gave zeta 1.46 / 0.85, now 1.35 /
        # 0.92; their first 24 are the unlucky ones). The std is the bound with the line on
        # the mode as a nuisance, 1.22x the hum-free bound.
        rf, rz, hf, hz = _hum_honesty(24)
        assert rz < 1.8 and rf < 1.7
        assert 0.7 < hz < 1.43 and 0.7 < hf < 1.43


def _hum_honesty(n):
    """(f RMSE/CRB, zeta RMSE/CRB, f std/actual, zeta std/actual) of the 50 Hz hum case over
    seeds [777, 0..n-1], against the hum-free bound."""
    from estimator.sim.hostile import hostile_case

    e = []
    for seed in range(n):
        c = hostile_case(HUM_50, np.random.default_rng([777, seed]))
        m = min(identify(c.samples, c.fs_hz, c.band_hz),
                key=lambda q: abs(q.frequency_hz - c.frequency_hz))
        e.append(((m.frequency_hz - c.frequency_hz) / c.crb_frequency_std_hz,
                  (m.damping_ratio - c.damping_ratio) / c.crb_damping_std,
                  m.frequency_std_hz / c.crb_frequency_std_hz,
                  m.damping_ratio_std / c.crb_damping_std))
    e = np.array(e)
    rf, rz = np.sqrt(np.mean(e[:, 0] ** 2)), np.sqrt(np.mean(e[:, 1] ** 2))
    return rf, rz, float(np.mean(e[:, 2]) / rf), float(np.mean(e[:, 3]) / rz)


class TestLowSnr:
    def _weak(self, snr_db, seed=0):
        from estimator.sim.taps import tap_response

        return tap_response([800.0], [1.8e-3], [1.0], fs_hz=48_000.0, duration_s=1.0,
                            rng=np.random.default_rng(seed), snr_db=snr_db)

    def test_under_10_dB_warns(self):
        from estimator.signal.modal import LOW_SNR_WARN_DB

        tap = self._weak(7.0)
        ident = identify(tap.samples, 48_000.0, (700.0, 900.0), force=tap.force)
        m = ident[0]
        assert m.snr_db < LOW_SNR_WARN_DB
        assert any("low SNR" in w and "800" in w for w in ident.warnings)
        assert abs(m.frequency_hz - 800.0) < 4 * m.frequency_std_hz

    def test_below_the_honest_level_is_an_error_for_the_hit(self):
        from estimator.signal.modal import LOW_SNR_ERROR_DB
        from estimator.sim.taps import tap_response

        # 0.3 dB peak SNR (fitted 0.2 dB, seed 0): under the 1 dB the Monte Carlo found.
        assert LOW_SNR_ERROR_DB == 1.0
        tap = tap_response([3000.0], [1.27e-4], [1.0], fs_hz=48_000.0, duration_s=1.5,
                           rng=np.random.default_rng(0), snr_db=0.3)
        with pytest.raises(IdentificationError,
                           match=r"hit 1 at .*SNR 0\.2 dB, below 1 dB .*no longer honest"):
            identify(tap.samples, 48_000.0, (2700.0, 3300.0), force=tap.force)

    def test_short_decay_below_the_honest_level_is_an_error(self):
        # A heavily damped mode (2 kHz, zeta 1e-2, tau 8 ms) at 7 dB peak SNR holds 26.7 dB
        # over its decay (seed 0), under LOW_DECAY_SNR_ERROR_DB: the Monte Carlo found its
        # std dishonest at 10 dB peak (f RMSE 11x the bound, std/actual 0.18), not at 11.
        from estimator.signal.modal import LOW_DECAY_SNR_ERROR_DB
        from estimator.sim.taps import tap_response

        assert LOW_DECAY_SNR_ERROR_DB == 30.0
        tap = tap_response([2000.0], [1e-2], [1.0], fs_hz=48_000.0, duration_s=0.3,
                           rng=np.random.default_rng(0), snr_db=7.0)
        with pytest.raises(IdentificationError, match=r"26\.7 dB over its decay .*no longer"):
            identify(tap.samples, 48_000.0, (1800.0, 2200.0), force=tap.force)

    def test_decay_snr_is_the_energy_over_the_noise(self):
        from estimator.signal.modal import decay_snr_db

        fs, f, z, a, sigma, dur = 48_000.0, 2000.0, 1e-2, 0.3, 0.01, 0.05
        x = crb.damped_sinusoids(int(dur * fs), fs, f, z, a, 0.4)
        m = Mode(frequency_hz=f, damping_ratio=z, frequency_std_hz=1.0, damping_ratio_std=1.0,
                 amplitude=a, snr_db=20 * np.log10(a / sigma), residual=0.0, method="esprit")
        assert decay_snr_db(m, fs, dur) == pytest.approx(
            10 * np.log10(np.sum(x**2) / sigma**2), abs=0.02)

    @pytest.mark.slow
    @pytest.mark.parametrize(("f", "zeta", "duration_s", "snr_db"), [
        (800.0, 1.8e-3, 1.0, 2.0), (800.0, 1.8e-3, 1.0, 3.0), (2000.0, 1e-2, 0.3, 12.0)])
    def test_std_is_honest_above_the_error_level(self, f, zeta, duration_s, snr_db):
        # Just above the two limits the reported std covers the scatter (24 seeds: ratios
        # carry ~15 % of sampling error). The 3 dB row of the hostile table had 9 of 16
        # modes left out under the former 3 dB limit, and the survivors' zeta std/actual 1.59.
        from estimator.sim.hostile import _bound, _tap

        e, lost = [], 0
        for seed in range(24):
            tap = _tap(np.random.default_rng([12, seed]), f, zeta, duration_s=duration_s,
                       snr_db=snr_db)
            bf, bz = _bound(tap)
            try:
                m = identify(tap.samples, 48_000.0, (0.9 * f, 1.1 * f), force=tap.force)[0]
            except IdentificationError:
                lost += 1  # fitted SNR under a limit: the selection is the cost of the limit
                continue
            e.append((m.frequency_hz - f, m.damping_ratio - zeta, m.frequency_std_hz,
                      m.damping_ratio_std, bf, bz))
        assert lost <= 1
        e = np.array(e)
        rf, rz = np.sqrt(np.mean(e[:, 0] ** 2)), np.sqrt(np.mean(e[:, 1] ** 2))
        assert 0.7 < np.mean(e[:, 2]) / rf < 1.4
        assert 0.7 < np.mean(e[:, 3]) / rz < 1.4
        assert rf / np.mean(e[:, 4]) < 1.4 and rz / np.mean(e[:, 5]) < 1.4


class TestDoublets:
    """Split 0.05-1 % at SNR 20-50 dB: the pair's mean against the two-mode bound."""

    @pytest.mark.slow
    @pytest.mark.parametrize(("split", "snr_db", "zeta", "rmse_max"), [
        (5e-4, 20.0, 1.27e-4, 1.5), (5e-4, 50.0, 1.27e-4, 1.5), (2e-3, 35.0, 1.27e-4, 1.5),
        (2e-3, 20.0, 1e-3, 1.6), (1e-2, 20.0, 1e-3, 2.2), (1e-2, 50.0, 1e-3, 4.0),
        # Was 4-19x: the beats of a 1 % split had cut the decay into 62 ms hits (5 seeds now
        # 0.63-0.68).
        (1e-2, 20.0, 1.27e-4, 1.5), (1e-2, 50.0, 1.27e-4, 1.5),
    ])
    def test_mean_of_the_pair_at_the_two_mode_bound(self, split, snr_db, zeta, rmse_max):
        from estimator.sim.hostile import two_mode_doublet

        tau = 1 / (2 * np.pi * 3000.0 * zeta)
        errs = []
        for seed in range(4):
            x, tr = two_mode_doublet(48_000.0, min(8 * tau, 3.0) + 0.05, 3000.0, split, zeta,
                                     snr_db, rng=np.random.default_rng(seed))
            m = identify(x, 48_000.0, (2700.0, 3300.0))[0]
            assert m.is_doublet
            errs.append((m.frequency_hz - 3000.0) / tr["crb_mean_frequency_std_hz"])
        assert float(np.sqrt(np.mean(np.square(errs)))) < rmse_max

    def test_resolved_doublet_gives_the_mean(self):
        from estimator.sim.hostile import two_mode_doublet

        x, tr = two_mode_doublet(48_000.0, 1.0, 3000.0, 2e-3, 1e-3, 40.0,
                                 rng=np.random.default_rng(0))
        m = identify(x, 48_000.0, (2700.0, 3300.0))[0]
        assert m.is_doublet and m.doublet_split_hz == pytest.approx(6.0, abs=0.05)
        assert abs(m.frequency_hz - 3000.0) < 4 * tr["crb_mean_frequency_std_hz"]
        assert m.frequency_std_hz == pytest.approx(tr["crb_mean_frequency_std_hz"], rel=0.2)


class TestUnresolvedDoublets:
    """A split under the half-power width (0.05 % at zeta 1e-3): one singular value over the
    noise, so the model order saw one pole; the score test of its residual opens a two-pole
    fit (modal._resolve_doublet). Before: 7 of 20 seeds split, reported std / actual against
    the pair's mean 0.32 (f) and 0.23 (zeta)."""

    def _pair(self, seed, snr_db=20.0):
        from estimator.sim.hostile import two_mode_doublet

        tau = 1 / (2 * np.pi * 3000.0 * 1e-3)
        return two_mode_doublet(48_000.0, 8 * tau + 0.05, 3000.0, 5e-4, 1e-3, snr_db,
                                rng=np.random.default_rng([99, seed]))

    def test_fitted_with_two_poles_and_the_pair_bound(self):
        x, tr = self._pair(0)
        m = identify(x, 48_000.0, (2700.0, 3300.0))[0]
        assert m.is_doublet
        bf, bz = tr["crb_mean_frequency_std_hz"], tr["crb_mean_damping_std"]
        assert abs(m.frequency_hz - 3000.0) < 3 * m.frequency_std_hz
        assert abs(m.damping_ratio - 1e-3) < 3 * m.damping_ratio_std
        assert 0.6 < m.frequency_std_hz / bf < 1.6 and 0.6 < m.damping_ratio_std / bz < 1.6

    @pytest.mark.parametrize("snr_db", [20.0, 50.0])
    def test_single_mode_is_not_split(self, snr_db):
        from estimator.sim.taps import tap_response

        for seed in range(4):
            tap = tap_response([3000.0], [1e-3], [1.0], fs_hz=48_000.0, duration_s=0.5,
                               rng=np.random.default_rng(seed), snr_db=snr_db)
            m = identify(tap.samples, 48_000.0, (2700.0, 3300.0))[0]
            assert not m.is_doublet

    @pytest.mark.slow
    def test_std_is_honest(self):
        # 12 seeds: f RMSE/CRB 0.90, zeta 1.09; std/actual 1.04 / 0.86 (all 12 split).
        e = []
        for seed in range(12):
            x, tr = self._pair(seed)
            m = identify(x, 48_000.0, (2700.0, 3300.0))[0]
            assert m.is_doublet
            bf, bz = tr["crb_mean_frequency_std_hz"], tr["crb_mean_damping_std"]
            e.append(((m.frequency_hz - 3000.0) / bf, (m.damping_ratio - 1e-3) / bz,
                      m.frequency_std_hz / bf, m.damping_ratio_std / bz))
        e = np.array(e)
        rf, rz = np.sqrt(np.mean(e[:, 0] ** 2)), np.sqrt(np.mean(e[:, 1] ** 2))
        assert rf < 1.4 and rz < 1.5
        assert 0.7 < np.mean(e[:, 2]) / rf < 1.43 and 0.7 < np.mean(e[:, 3]) / rz < 1.43


class TestPartialDoublets:
    """A hit that sees one peak of another hit's doublet is not averaged into the pair's mean."""

    def test_record_with_a_late_beat_taken_for_a_hit(self):
        # 1 % split at zeta 1.27e-4, 50 dB, seed [99, 0]: a beat 5.4 decay times in, at 4 dB
        # SNR, is a second hit holding only the lower peak (2985 Hz). Averaged with the first
        # hit's mean (3000 Hz) it had given an error of 6.5 bounds with a std of 1764 bounds
        # (Birge ratio); now 0.46 bounds with a std of 1.00 bound.
        from estimator.sim.hostile import two_mode_doublet

        tau = 1 / (2 * np.pi * 3000.0 * 1.27e-4)
        x, tr = two_mode_doublet(48_000.0, min(8 * tau, 3.0) + 0.05, 3000.0, 1e-2, 1.27e-4,
                                 50.0, rng=np.random.default_rng([99, 0]))
        ident = identify(x, 48_000.0, (2700.0, 3300.0))
        m = ident[0]
        assert len(ident.hits) == 2 and m.is_doublet
        bf = tr["crb_mean_frequency_std_hz"]
        assert abs(m.frequency_hz - 3000.0) < 2 * bf
        assert 0.8 < m.frequency_std_hz / bf < 1.25

    def test_single_peak_matching_a_doublet_peak_is_left_out(self):
        from estimator.signal.modal import _combine_hits

        def mode(f, std=0.01, doublet=None):
            return Mode(frequency_hz=f, damping_ratio=1e-3, frequency_std_hz=std,
                        damping_ratio_std=1e-5, amplitude=1.0, snr_db=30.0, residual=0.0,
                        method="esprit", doublet=doublet)

        pair = mode(3000.0, doublet=(mode(2985.0), mode(3015.0)))
        out = _combine_hits([[pair], [mode(2985.1)]], 0.01)
        assert len(out) == 1 and out[0].frequency_hz == 3000.0 and out[0].n_hits == 1
        # A single mode nearer the pair's mean is another hit's unresolved view: combined.
        out = _combine_hits([[pair], [mode(3000.2)]], 0.01)
        assert out[0].n_hits == 2
