"""SYNTHETIC hostile recordings: what field records add to a clean tap (not measurements).

Each function takes samples (e.g. :attr:`estimator.sim.taps.SyntheticTap.samples`) and returns a
new array with one ordinary field problem added, with an explicit ``rng`` where randomness is
involved, so that every test and benchmark built on them is seeded:

- :func:`clip_at` -- a converter that saturates (the rails at +/- a level);
- :func:`clip_level_for` -- the level at which a decay clips for its first ``clip_s`` seconds;
- :func:`mains_hum` -- 50 or 60 Hz mains pick-up and its harmonics;
- :func:`pink_noise` -- 1/f noise (microphone and amplifier flicker, room rumble);
- :func:`dc_drift` -- a slow baseline drift (AC-coupling recovery, temperature);
- :func:`two_mode_doublet` -- a doublet with unequal peaks and its two-mode Cramér-Rao bound;
- :func:`write_long_wav` -- a long record written block by block, for the streaming benchmark.

A fixture mode just outside the band is :func:`estimator.sim.taps.tap_response`'s
``foreign_peaks``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from estimator.exceptions import ArgumentError
from estimator.signal import crb
from estimator.validation import as_nonnegative, as_positive

__all__ = ["HOSTILE_CASES", "HostileCase", "clip_at", "clip_level_for", "dc_drift",
           "hostile_case", "mains_hum", "pink_in_band_std", "pink_noise", "two_mode_doublet",
           "write_long_wav"]


def clip_at(samples, level: float) -> np.ndarray:
    """Saturate samples at ``+/- level`` (a converter's rails).

    Parameters
    ----------
    samples : array_like
        Samples, signal units.
    level : float
        Rail, signal units (> 0).

    Returns
    -------
    numpy.ndarray
    """
    lv = as_positive(level, "level")
    return np.clip(np.asarray(samples, dtype=np.float64), -lv, lv)


def clip_level_for(peak_amplitude: float, frequency_hz: float, damping_ratio: float,
                   clip_s: float) -> float:
    """Rail at which a single-mode decay clips for its first ``clip_s`` seconds.

    Parameters
    ----------
    peak_amplitude : float
        Initial amplitude of the decay, signal units.
    frequency_hz : float
        Natural frequency, Hz.
    damping_ratio : float
        Damping ratio, dimensionless.
    clip_s : float
        Clipped time after the impact, s.

    Returns
    -------
    float
        The envelope ``A exp(-zeta w clip_s)``, signal units.
    """
    w = 2 * math.pi * as_positive(frequency_hz, "frequency_hz")
    return float(as_positive(peak_amplitude, "peak_amplitude")
                 * math.exp(-as_positive(damping_ratio, "damping_ratio") * w
                            * as_nonnegative(clip_s, "clip_s")))


def mains_hum(n: int, fs_hz: float, *, amplitude: float, mains_hz: float = 50.0,
              n_harmonics: int = 7, rng) -> np.ndarray:
    """Mains pick-up: the fundamental and its harmonics, amplitude falling as 1/k.

    Parameters
    ----------
    n : int
        Number of samples.
    fs_hz : float
        Sampling rate, Hz.
    amplitude : float
        Amplitude of the fundamental, signal units.
    mains_hz : float
        50 or 60 Hz.
    n_harmonics : int
        Harmonics included (1 = fundamental only); those at or above Nyquist are left out.
    rng : numpy.random.Generator
        Draws each harmonic's phase.

    Returns
    -------
    numpy.ndarray
    """
    fs = as_positive(fs_hz, "fs_hz")
    t = np.arange(int(n)) / fs
    out = np.zeros(t.size)
    for k in range(1, int(n_harmonics) + 1):
        if k * mains_hz >= fs / 2:
            break
        out += amplitude / k * np.cos(2 * math.pi * k * mains_hz * t + rng.uniform(0, 2 * math.pi))
    return out


def pink_noise(n: int, *, std: float, rng, f_min_fraction: float = 1e-4) -> np.ndarray:
    """Gaussian 1/f noise of a given std (white noise shaped by 1/sqrt(f) in the FFT domain).

    Parameters
    ----------
    n : int
        Number of samples.
    std : float
        Standard deviation of the result, signal units.
    rng : numpy.random.Generator
        Source of the noise.
    f_min_fraction : float
        Below this fraction of the sampling rate the spectrum is flat (no infinite DC power).

    Returns
    -------
    numpy.ndarray
    """
    n = int(n)
    spec = np.fft.rfft(rng.standard_normal(n))
    f = np.fft.rfftfreq(n)
    spec /= np.sqrt(np.maximum(f, f_min_fraction))
    spec[0] = 0.0
    x = np.fft.irfft(spec, n)
    return x * (as_positive(std, "std") / np.std(x))


def pink_in_band_std(n: int, fs_hz: float, frequency_hz: float, *, std: float,
                     f_min_fraction: float = 1e-4) -> float:
    """Std of the white noise with the expected PSD of :func:`pink_noise` at ``frequency_hz``.

    The PSD of the shaped noise is ``c / max(f, f_min)``; ``c`` follows from its std (the sum
    of ``1 / max(f_k, f_min)`` over the FFT bins). This is the noise level of the Cramér-Rao
    bound of a narrow band at ``frequency_hz`` (locally white noise), exact for the generator.

    Parameters
    ----------
    n : int
        Number of samples of the noise record.
    fs_hz : float
        Sampling rate, Hz.
    frequency_hz : float
        Frequency of the band, Hz.
    std : float
        Std of the pink noise, signal units.
    f_min_fraction : float
        As in :func:`pink_noise`.

    Returns
    -------
    float
        ``sqrt(PSD(f) fs / 2)``, signal units.
    """
    n = int(n)
    f = np.fft.rfftfreq(n)[1:]
    var_unit = 2.0 / n * float(np.sum(1.0 / np.maximum(f, f_min_fraction)))
    f0 = as_positive(frequency_hz, "frequency_hz") / as_positive(fs_hz, "fs_hz")
    return float(as_positive(std, "std") * math.sqrt((1.0 / max(f0, f_min_fraction)) / var_unit))


def dc_drift(n: int, fs_hz: float, *, span: float, period_s: float = 20.0) -> np.ndarray:
    """A slow baseline drift: a quarter of a sine of period ``period_s``, rising by ``span``.

    Parameters
    ----------
    n : int
        Number of samples.
    fs_hz : float
        Sampling rate, Hz.
    span : float
        Total rise over a quarter period, signal units.
    period_s : float
        Period of the drift, s (a record shorter than a quarter of it sees part of the rise).

    Returns
    -------
    numpy.ndarray
    """
    t = np.arange(int(n)) / as_positive(fs_hz, "fs_hz")
    return span * np.sin(2 * math.pi * t / as_positive(period_s, "period_s"))


def two_mode_doublet(fs_hz: float, duration_s: float, frequency_hz: float, split_rel: float,
                     damping_ratio: float, snr_db: float, *, rng, amplitude_ratio: float = 0.6,
                     pre_trigger_s: float = 0.05):
    """A SYNTHETIC doublet: two close modes of unequal amplitude, and its two-mode CRB.

    Parameters
    ----------
    fs_hz : float
        Sampling rate, Hz.
    duration_s : float
        Record length, s.
    frequency_hz : float
        Centre of the pair (the mean the identification must return), Hz.
    split_rel : float
        Split over the centre frequency, dimensionless (0.0005 to 0.01 for 0.05-1 %).
    damping_ratio : float
        Damping ratio of both peaks, dimensionless.
    snr_db : float
        Peak amplitude of the stronger peak over the noise std, dB.
    rng : numpy.random.Generator
        Source of the noise and of the phases.
    amplitude_ratio : float
        Amplitude of the upper peak over the lower, dimensionless.
    pre_trigger_s : float
        Noise before the decay, s.

    Returns
    -------
    (samples, truth) : (numpy.ndarray, dict)
        ``truth`` holds ``frequency_hz`` (both peaks), ``mean_frequency_hz``,
        ``damping_ratio``, ``noise_std``, ``start_index`` and ``crb_mean_frequency_std_hz``
        and ``crb_mean_damping_std``: the std bound of the pair's mean from the two-mode model.
    """
    fs = as_positive(fs_hz, "fs_hz")
    n = int(round(as_positive(duration_s, "duration_s") * fs))
    pre = int(round(as_nonnegative(pre_trigger_s, "pre_trigger_s") * fs))
    fc = as_positive(frequency_hz, "frequency_hz")
    f = np.array([fc * (1 - split_rel / 2), fc * (1 + split_rel / 2)])
    z = np.full(2, as_positive(damping_ratio, "damping_ratio"))
    a = np.array([1.0, amplitude_ratio])
    p = rng.uniform(-math.pi, math.pi, 2)
    sigma = 1.0 / 10 ** (snr_db / 20)
    x = rng.normal(0.0, sigma, n)
    x[pre:] += crb.damped_sinusoids(n - pre, fs, f, z, a, p)
    b = crb.cramer_rao_bound(n - pre, fs, f, z, a, sigma, p)
    c = b.covariance
    truth = {
        "synthetic": True, "frequency_hz": f, "mean_frequency_hz": fc, "damping_ratio": z,
        "noise_std": sigma, "start_index": pre,
        "crb_mean_frequency_std_hz": 0.5 * math.sqrt(c[2, 2] + c[6, 6] + 2 * c[2, 6]),
        "crb_mean_damping_std": 0.5 * math.sqrt(c[3, 3] + c[7, 7] + 2 * c[3, 7]),
    }
    return x, truth


def write_long_wav(path, duration_s: float, *, fs_hz: float = 48000.0,
                   hit_times_s=(30.0,), frequency_hz: float = 3000.0,
                   damping_ratio: float = 1.27e-4, snr_db: float = 50.0, rng,
                   block_s: float = 10.0, hum_amplitude: float = 0.0,
                   mains_hz: float = 50.0, hum_harmonics: int = 20) -> Path:
    """Write a long SYNTHETIC 16-bit WAV (noise with a few taps) block by block.

    Parameters
    ----------
    path : str or os.PathLike
        Output file (benchmarks write it in a temporary directory: it is never committed).
    duration_s : float
        Record length, s.
    fs_hz : float
        Sampling rate, Hz.
    hit_times_s : sequence of float
        Tap times, s.
    frequency_hz, damping_ratio : float
        The tapped mode, Hz and dimensionless.
    snr_db : float
        Tap amplitude (0.5 of full scale) over the noise std, dB.
    rng : numpy.random.Generator
        Source of the noise.
    block_s : float
        Samples generated and written per step, s (memory scales with it).
    hum_amplitude : float
        Fundamental of a mains hum (:func:`mains_hum`, harmonics falling as 1/k), continuous
        over the whole file, fraction of full scale; 0: none.
    mains_hz : float
        Mains frequency, Hz.
    hum_harmonics : int
        Harmonics of the hum.

    Returns
    -------
    pathlib.Path
    """
    import soundfile as sf

    hum_phases = rng.uniform(0, 2 * math.pi, int(hum_harmonics)) if hum_amplitude else ()

    fs = as_positive(fs_hz, "fs_hz")
    n = int(round(as_positive(duration_s, "duration_s") * fs))
    amp = 0.5
    sigma = amp / 10 ** (snr_db / 20)
    step = int(block_s * fs)
    hits = [int(round(t * fs)) for t in hit_times_s]
    w = 2 * math.pi * frequency_hz
    wd = w * math.sqrt(1 - damping_ratio**2)
    path = Path(path)
    with sf.SoundFile(str(path), "w", samplerate=int(fs), channels=1, subtype="PCM_16",
                      format="WAV") as f:
        for b0 in range(0, n, step):
            m = min(step, n - b0)
            x = rng.normal(0.0, sigma, m)
            idx = np.arange(b0, b0 + m)
            for k, ph in enumerate(hum_phases, start=1):
                if k * mains_hz < fs / 2:
                    x += hum_amplitude / k * np.cos(2 * math.pi * k * mains_hz * idx / fs + ph)
            for h in hits:
                on = idx >= h
                # Past 50 decay time constants the ring is far below one code: skip it.
                if np.any(on) and (b0 - h) * damping_ratio * w / fs < 50:
                    t = (idx[on] - h) / fs
                    x[on] += amp * np.exp(-damping_ratio * w * t) * np.sin(wd * t)
            f.write(x)
    return path


# ------------------------------------------------------------------ the hostile cases


@dataclass(frozen=True)
class HostileCase:
    """One SYNTHETIC hostile recording with its truth and the bound to judge it by.

    Attributes
    ----------
    name : str
        Case name (a key of :data:`HOSTILE_CASES`).
    samples : numpy.ndarray
        The record, fraction of full scale.
    fs_hz : float
        Sampling rate, Hz.
    band_hz : (float, float)
        Band to identify in, Hz.
    frequency_hz, damping_ratio : float
        The truth (for a doublet: the mean of the pair), Hz and dimensionless.
    crb_frequency_std_hz, crb_damping_std : float
        The Cramér-Rao bound of the data that can be used (after the last clipped sample; the
        two-mode bound of the pair's mean for a doublet; white noise of the in-band level for
        pink noise), Hz and dimensionless.
    force : numpy.ndarray or None
        Hammer channel, when the case triggers on it.
    """

    name: str
    samples: np.ndarray
    fs_hz: float
    band_hz: tuple[float, float]
    frequency_hz: float
    damping_ratio: float
    crb_frequency_std_hz: float
    crb_damping_std: float
    force: np.ndarray | None = None


_FS = 48_000.0
_F0, _Z0 = 3000.0, 1.27e-4      # a stiff bolt's first bending mode (tau = 0.42 s)
_F1, _Z1 = 800.0, 1.8e-3        # a loose long bolt (tau = 0.11 s)


def _tap(rng, f, z, *, duration_s, snr_db, pre_s=0.05, peak=0.5, **kw):
    """A single-mode tap (estimator.sim.taps.tap_response) and its free-decay truth."""
    from estimator.sim.taps import tap_response

    return tap_response([f], [z], [1.0], fs_hz=_FS, duration_s=duration_s, rng=rng,
                        snr_db=snr_db, pre_trigger_s=pre_s, peak_amplitude=peak, **kw)


def _bound(tap, n_skip=0, noise_std=None):
    """CRB (f std, zeta std) of mode 1 of a tap from ``n_skip`` samples after its impact on."""
    tr = tap.truth
    f, z, a, p = (tr["frequency_hz"], tr["damping_ratio"], tr["amplitude"], tr["phase_rad"])
    t_skip = n_skip / tap.fs_hz
    decay = np.exp(-z * 2 * np.pi * f * t_skip)
    start = int(round(tr["hit_times_s"][0] * tap.fs_hz)) + n_skip
    b = crb.cramer_rao_bound(tap.samples.size - start, tap.fs_hz, f, z, a * decay,
                             noise_std or tap.noise_std, p)
    return float(b.frequency_std_hz[0]), float(b.damping_ratio_std[0])


def _case_clipped(rng):
    """The bolt's mode clipped for its first 0.4 s (bound: the ring after the last clip)."""
    tap = _tap(rng, _F0, _Z0, duration_s=3.0, snr_db=50.0, peak=1.0)
    level = clip_level_for(1.0, _F0, _Z0, 0.4)
    x = clip_at(tap.samples, level)
    last = int(np.flatnonzero(np.abs(x) >= level)[-1])
    n_skip = last + 1 - int(round(tap.truth["hit_times_s"][0] * _FS))
    return tap, x, _bound(tap, n_skip), None


def _case_no_pretrigger(rng):
    """A tap at sample 0: no pre-trigger noise before the hit."""
    tap = _tap(rng, _F0, _Z0, duration_s=3.0, snr_db=50.0, pre_s=0.0)
    return tap, tap.samples, _bound(tap), None


def _case_hum(mains_hz: float, n_harmonics: int):
    """Case maker: mains hum at ``mains_hz`` (Hz) with ``n_harmonics`` lines, 30x the noise."""
    def make(rng):
        tap = _tap(rng, _F1, _Z1, duration_s=1.0, snr_db=50.0)
        hum = mains_hum(tap.samples.size, _FS, amplitude=30 * tap.noise_std,
                        mains_hz=mains_hz, n_harmonics=n_harmonics, rng=rng)
        return tap, tap.samples + hum, _bound(tap), None
    return make


def _case_fixture(rng):
    """A fixture mode 12 % above the bolt's (outside a +/-10 % band), as strong, more damped."""
    tap = _tap(rng, _F0, _Z0, duration_s=3.0, snr_db=50.0,
               foreign_peaks=[(1.12 * _F0, 1e-3, 1.0)])
    b = crb.cramer_rao_bound(tap.samples.size - int(0.05 * _FS), _FS,
                             tap.truth["frequency_hz"], tap.truth["damping_ratio"],
                             tap.truth["amplitude"], tap.noise_std, tap.truth["phase_rad"])
    return tap, tap.samples, (float(b.frequency_std_hz[0]), float(b.damping_ratio_std[0])), None


def _case_pink(rng):
    """Pink noise 40 dB under the peak instead of white (bound: the in-band noise level)."""
    tap = _tap(rng, _F1, _Z1, duration_s=1.0, snr_db=None)
    sigma = 0.5 / 10 ** (40.0 / 20)
    noise = pink_noise(tap.samples.size, std=sigma, rng=rng)
    level = pink_in_band_std(noise.size, _FS, _F1, std=sigma)
    return tap, tap.samples + noise, _bound(tap, noise_std=level), None


def _case_drift(rng):
    """A slow DC drift of 0.2 of full scale under the tap."""
    tap = _tap(rng, _F1, _Z1, duration_s=1.0, snr_db=50.0)
    drift = dc_drift(tap.samples.size, _FS, span=0.2, period_s=8.0)
    return tap, tap.samples + drift, _bound(tap), None


def _case_low_snr(snr_db):
    """Case maker: a tap at ``snr_db`` (dB), with the hammer channel to find the hit."""
    def make(rng):
        tap = _tap(rng, _F1, _Z1, duration_s=1.0, snr_db=snr_db)
        return tap, tap.samples, _bound(tap), tap.force
    return make


_MAKERS = {
    "clipped first 0.4 s": (_case_clipped, _F0, _Z0),
    "no pre-trigger (tap at sample 0)": (_case_no_pretrigger, _F0, _Z0),
    "mains hum 50 Hz + 19 harmonics": (_case_hum(50.0, 20), _F1, _Z1),
    "mains hum 60 Hz + 15 harmonics": (_case_hum(60.0, 16), _F1, _Z1),
    "fixture mode 12 % above the band": (_case_fixture, _F0, _Z0),
    "pink noise (40 dB)": (_case_pink, _F1, _Z1),
    "DC drift (0.2 FS)": (_case_drift, _F1, _Z1),
    "low SNR 6 dB (force trigger)": (_case_low_snr(6.0), _F1, _Z1),
    "low SNR 3 dB (force trigger)": (_case_low_snr(3.0), _F1, _Z1),
}

#: Names of the hostile cases :func:`hostile_case` makes.
HOSTILE_CASES = tuple(_MAKERS)


def hostile_case(name: str, rng) -> HostileCase:
    """Make one SYNTHETIC hostile recording (see :data:`HOSTILE_CASES`).

    Parameters
    ----------
    name : str
        Case name.
    rng : numpy.random.Generator
        Source of the noise and phases.

    Returns
    -------
    HostileCase
        The samples (full scale), the rate (Hz), the mode's true frequency (Hz) and damping
        ratio, the band searched (Hz) and the Cramér-Rao stds the estimate should reach.

    Raises
    ------
    ArgumentError
        Unknown case name.
    """
    if name not in _MAKERS:
        raise ArgumentError(f"unknown hostile case {name!r}; known: {HOSTILE_CASES}")
    make, f, z = _MAKERS[name]
    _tap_obj, x, (bf, bz), force = make(rng)
    return HostileCase(name=name, samples=x, fs_hz=_FS, band_hz=(0.9 * f, 1.1 * f),
                       frequency_hz=f, damping_ratio=z, crb_frequency_std_hz=bf,
                       crb_damping_std=bz, force=force)
