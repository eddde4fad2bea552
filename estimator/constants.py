"""Numbers that more than one module relies on, defined once, each with the reason for it."""

from __future__ import annotations

__all__ = [
    "N_PER_KN",
    "MAD_TO_STD",
    "BAND_FLOOR_HZ",
    "BAND_TOP_FRACTION_OF_FS",
    "CLIP_COUNT",
    "LOSS_NAMES",
]

#: Newtons per kilonewton. The API works in N (SI); users read and type tensions in kN.
N_PER_KN = 1e3

#: Median absolute deviation to standard deviation for a normal sample (1 / Phi^-1(3/4)):
#: robust scatter estimates stay comparable with the Gaussian stds used everywhere else.
MAD_TO_STD = 1.4826

#: Default low edge of the searched band, Hz. Below it lie hammer rebounds, fixture rigid-body
#: motion and microphone roll-off, not bolt bending modes.
BAND_FLOOR_HZ = 20.0

#: Default high edge of the searched band as a fraction of the sampling rate: converters'
#: anti-alias filters roll off between about 0.45 fs and the Nyquist frequency 0.5 fs.
BAND_TOP_FRACTION_OF_FS = 0.45

#: This many samples at full scale or more make a record "clipped": one or two can be a true
#: peak that just touches the rail, three in a row are the converter's limit.
CLIP_COUNT = 3

#: Least-squares losses accepted for calibration (those of ``scipy.optimize.least_squares``).
LOSS_NAMES = ("linear", "soft_l1", "huber", "cauchy")
