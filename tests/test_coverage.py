"""Tests of estimator.sim.coverage: simulation-based coverage of the whole pipeline.

Taps at known tensions, generated with a model discrepancy equal to the calibration
scatter, go through segmentation, identification, mode selection and inversion; the 90 %
intervals must contain the truth 90 % of the time, within the binomial band of the number
of taps.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

import estimator
import estimator.model.config  # noqa: F401  (the tests use estimator.model.config.*)
from estimator.exceptions import BoltTensionError
from estimator.sim.coverage import simulate_coverage

N_TRIALS = 80   # per bolt type; each trial is a full pipeline run on a 1 s synthetic tap
#: Half-width of the asserted coverage bands, in binomial standard deviations of a coverage
#: estimated from N_TRIALS taps: a pipeline whose intervals are exactly calibrated lands
#: outside a band 1.2 % of the time (at N_TRIALS = 80: 90 % +- 8.4 %, 68 % +- 13 %).
BAND_Z = 2.5
RMSE_TO_STD = (0.7, 1.3)   # RMSE over the typical posterior std (its N_TRIALS estimate: ~8 %)


def _binomial_band(nominal: float, n: int) -> tuple[float, float]:
    """``nominal`` +- BAND_Z binomial standard deviations of a rate estimated from n trials."""
    half = BAND_Z * math.sqrt(nominal * (1.0 - nominal) / n)
    return nominal - half, nominal + half


@pytest.mark.slow  # N_TRIALS synthetic taps through the whole pipeline, per bolt type
@pytest.mark.parametrize("name", ["M12x260", "M12x140"])
def test_credible_intervals_hold(name):
    bolt = estimator.load_bolt(name)
    res = simulate_coverage(bolt, N_TRIALS, rng=np.random.default_rng(2026))
    assert res.n_failed == 0, res.messages
    low, high = _binomial_band(0.90, N_TRIALS)
    assert low <= res.coverage90 <= high, res.to_dict()     # measured 0.94, 0.85
    low, high = _binomial_band(0.68, N_TRIALS)
    assert low <= res.coverage68 <= high, res.to_dict()     # measured 0.75, 0.63
    # Honest uncertainty: the RMSE matches the typical posterior std (the population's
    # bolt-to-bolt spread sets both).
    typical_std = float(np.sqrt(np.nanmean(res.std_N ** 2)))
    assert RMSE_TO_STD[0] * typical_std < res.rmse_N < RMSE_TO_STD[1] * typical_std, \
        res.to_dict()                                         # measured 0.87, 1.08


def test_wrong_bolt_type_is_flagged():
    # Taps of the short bolt read with the long bolt's model: its frequencies are out of
    # reach, and the result must say so rather than return a confident number.
    from estimator.app.pipeline import estimate_signal
    from estimator.sim.taps import bolt_tap

    short, long_ = estimator.load_bolt("M12x140"), estimator.load_bolt("M12x260")
    rng = np.random.default_rng(4)
    tap = bolt_tap(short, 20e3, rng=rng)
    try:
        est = estimate_signal(tap.to_recording(), long_, rng=rng)
    except BoltTensionError as exc:
        assert "band" in str(exc)
    else:
        assert est.posterior.flags, "a mismatched bolt type must raise a flag"


@pytest.mark.parametrize("name", ["M12x260", "M12x140"])
def test_every_shipped_sample_gives_its_tension(name):
    import pandas as pd

    from estimator.app.pipeline import EstimateOptions, estimate_file

    folder = estimator.model.config.shipped_config_path(name).parents[1] / "sample_signals" / name
    if not folder.is_dir():  # an installed package ships no samples
        pytest.skip("sample_signals/ not present")
    truth = pd.read_csv(folder / "manifest.csv", comment="#")
    bolt = estimator.load_bolt(name)
    for row in truth.itertuples():
        hammer = "hammer" in row.file
        opts = EstimateOptions(inversion="grid", channel=0 if hammer else None,
                               force_channel=1 if hammer else None)
        est = estimate_file(folder / row.file, bolt, rng=np.random.default_rng(0),
                            options=opts)
        assert est.status == "ok", (row.file, est.message)
        # Each sample is one bolt of the population (not a training bolt): a 90 % interval
        # misses it one time in ten; the 99.8 % interval must hold it.
        lo, hi = np.quantile(est.posterior.samples_N, [0.001, 0.999])
        assert lo <= row.tension_kN * 1e3 <= hi, (row.file, est.posterior.median_N)
        assert est.mode.frequency_hz == pytest.approx(row.frequency_hz, rel=1e-4)
