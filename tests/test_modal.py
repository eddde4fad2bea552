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

    @pytest.mark.parametrize("method", ["esprit", "pencil"])
    def test_std_is_honest_monte_carlo(self, method):
        rng = np.random.default_rng(2024)
        f, z, sigma = 900.0, 3e-3, 0.05
        ef, ez, sf, sz = [], [], [], []
        for seed in range(200 if method == "esprit" else 100):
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
