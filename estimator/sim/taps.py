"""SYNTHETIC tap-test responses with known ground truth (not measurements).

The generator builds what an accelerometer on a tapped bolt would record, from
exactly known modal parameters, so that readers, hit segmentation and modal
identification can be tested against the truth:

- the modal impulse response ``h(t) = sum_k A_k exp(-zeta_k w_k t) sin(w_dk t)`` of the
  bending modes (``w_k = 2 pi f_k`` the natural frequency, ``w_dk = w_k sqrt(1 - zeta_k^2)``,
  i.e. the pole ``s_k = w_k (-zeta_k + i sqrt(1 - zeta_k^2))``),
- convolved, in closed form (no discretisation error), with a half-sine hammer pulse
  of duration ``pulse_duration_s`` per hit; the pulse low-passes the higher modes as
  a real hammer tip does,
- optionally a doublet (the first mode split into two equal halves ``f1 +/- split/2``:
  the two bending planes of a bolt with slightly asymmetric boundaries) and foreign
  peaks (structure or axial modes),
- scaled to a peak response amplitude, plus a DC offset and white Gaussian noise at
  a given SNR (peak response amplitude to noise RMS), with a pre-trigger segment.

Frequencies in the truth are natural frequencies ``|s_k| / 2 pi`` and damping ratios
``-Re(s_k) / |s_k|``, the quantities the forward model (paper Eqs. 16 and 19) gives.
Amplitudes and phases in the truth describe the free decay after each hit,
``a exp(-zeta w (t - t_hit)) sin(w_d (t - t_hit) + phase)``, referred to the hit instant
``t_hit`` (the start of the hammer pulse) and to the first hit.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field

import numpy as np

from estimator.constants import BAND_TOP_FRACTION_OF_FS
from estimator.exceptions import ArgumentError
from estimator.signal.recording import (
    FLOAT_FORMATS,
    PCM_FORMATS,
    SAMPLE_FORMATS,
    Recording,
    to_pcm_codes,
)
from estimator.validation import (
    as_finite_array,
    as_float,
    as_nonnegative,
    as_positive,
    as_positive_int,
)

__all__ = ["SyntheticTap", "bolt_tap", "quantize", "tap_response"]

logger = logging.getLogger(__name__)


@dataclass(frozen=True, eq=False)
class SyntheticTap:
    """A SYNTHETIC tap response and its ground truth.

    Attributes
    ----------
    samples : numpy.ndarray
        Recorded response: clean response + DC offset + noise (fraction of full scale
        when written to WAV), float64.
    force : numpy.ndarray
        Hammer force: the sampled half-sine pulse train, peak 1 per unit hit.
    fs_hz : float
        Sampling rate in Hz.
    truth : dict
        Ground truth: ``frequency_hz``, ``damped_frequency_hz``, ``damping_ratio``,
        ``amplitude``, ``phase_rad`` (arrays, one entry per mode component), ``kind``
        (tuple: ``"bending-1"``, ``"bending-1a"``/``"bending-1b"`` for a doublet,
        ``"bending-2"``..., ``"foreign"``), ``mode1_frequency_hz`` and
        ``mode1_damping_ratio`` (the unsplit lowest bending mode), ``hit_times_s``,
        ``hit_amplitudes``, ``pulse_duration_s``, ``snr_db``, ``dc_offset``,
        ``noise_std``, ``peak_amplitude``, ``synthetic`` (True).
    noise_std : float
        Standard deviation of the added white noise (same unit as ``samples``).
    clean : numpy.ndarray
        Noise-free response without DC offset.
    """

    samples: np.ndarray
    force: np.ndarray
    fs_hz: float
    truth: dict = field(default_factory=dict)
    noise_std: float = 0.0
    clean: np.ndarray | None = None

    @property
    def time_s(self) -> np.ndarray:
        """Sample times in seconds."""
        return np.arange(self.samples.size) / self.fs_hz

    @property
    def duration_s(self) -> float:
        """Record length in seconds."""
        return self.samples.size / self.fs_hz

    def to_pandas(self):
        """The record as a table.

        Returns
        -------
        pandas.DataFrame
            ``time_s`` (s), ``samples``, ``force`` and ``clean`` (full scale).
        """
        import pandas as pd

        return pd.DataFrame({"time_s": self.time_s, "samples": self.samples,
                             "force": self.force, "clean": self.clean})

    def to_recording(self, *, with_force: bool = False, unit: str = "FS") -> Recording:
        """Wrap as an in-memory :class:`~estimator.signal.recording.Recording` (``source=None``).

        Parameters
        ----------
        with_force : bool
            Attach the hammer channel as ``Recording.force``.
        unit : str
            Unit label of the samples.

        Returns
        -------
        Recording
            The samples at ``fs_hz`` (Hz), flagged ``synthetic``.
        """
        flags = ("synthetic",)
        return Recording(samples=self.samples, fs_hz=self.fs_hz, unit=unit, source=None,
                         channel=0, force=self.force if with_force else None,
                         quality_flags=flags)


def _pulse_integral(s: np.ndarray, u: np.ndarray, pulse_duration_s: float) -> np.ndarray:
    """``J(u) = int_0^u sin(pi tau / T) exp(-s tau) dtau`` for 0 <= u <= T, closed form.

    ``s`` has shape (n_modes, 1), ``u`` shape (n,), result (n_modes, n).
    """
    a = math.pi / pulse_duration_s
    p = 1j * a - s
    m = -1j * a - s
    return ((np.exp(p * u) - 1.0) / p - (np.exp(m * u) - 1.0) / m) / 2j


def tap_response(frequencies_hz, damping_ratios, amplitudes, *, fs_hz, duration_s, rng,
                 pre_trigger_s=0.05, hit_times_s=None, hit_amplitudes=None,
                 pulse_duration_s=1e-4, snr_db=40.0, peak_amplitude=0.5, dc_offset=0.0,
                 doublet_split_hz=None, foreign_peaks=()) -> SyntheticTap:
    """Make a SYNTHETIC tap response with known modal parameters.

    Parameters
    ----------
    frequencies_hz : array_like
        Natural frequencies of the bolt's bending modes in Hz, each below ``fs_hz / 2``.
        The first entry is the lowest bending mode.
    damping_ratios : array_like
        Damping ratios (dimensionless, 0 < zeta < 1), one per mode.
    amplitudes : array_like
        Relative modal impulse-response amplitudes (dimensionless, sign allowed), one
        per mode; the hammer pulse then filters them, and the sum is scaled to
        ``peak_amplitude``.
    fs_hz : float
        Sampling rate in Hz.
    duration_s : float
        Record length in seconds.
    rng : numpy.random.Generator
        Source of the noise.
    pre_trigger_s : float
        Time of the (first) hit in seconds when ``hit_times_s`` is None.
    hit_times_s : array_like, optional
        Start times of the hammer pulses in seconds (default ``[pre_trigger_s]``).
    hit_amplitudes : array_like, optional
        Relative force of each hit (dimensionless, default all 1).
    pulse_duration_s : float
        Duration of the half-sine hammer pulse in seconds.
    snr_db : float or None
        Peak response amplitude to noise RMS, in dB (``20 log10``). None or inf: no noise.
    peak_amplitude : float
        Peak absolute value of the clean response (fraction of full scale for WAV).
    dc_offset : float
        Constant added to the samples (same unit as ``peak_amplitude``).
    doublet_split_hz : float, optional
        Split the FIRST mode into two components of half its amplitude at
        ``f1 - split/2`` and ``f1 + split/2`` (Hz), same damping.
    foreign_peaks : sequence of (f_hz, zeta, amplitude)
        Extra modes (structure, axial mode): frequency in Hz, damping ratio,
        relative amplitude as for ``amplitudes``.

    Returns
    -------
    SyntheticTap
    """
    if not isinstance(rng, np.random.Generator):
        raise ArgumentError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")
    fs = as_positive(fs_hz, "fs_hz")
    duration = as_positive(duration_s, "duration_s")
    n = int(round(duration * fs))
    if n < 2:
        raise ArgumentError(f"duration_s={duration_s} gives fewer than 2 samples at fs_hz={fs}")
    f, z, a, kinds = _mode_table(frequencies_hz, damping_ratios, amplitudes, doublet_split_hz,
                                 foreign_peaks, fs)
    f1_nominal, z1_nominal = float(np.atleast_1d(frequencies_hz)[0]), float(
        np.atleast_1d(damping_ratios)[0])
    hits, hit_amp = _hit_table(pre_trigger_s, hit_times_s, hit_amplitudes, duration)
    T = as_positive(pulse_duration_s, "pulse_duration_s")
    peak_amp = as_positive(peak_amplitude, "peak_amplitude")
    dc = as_float(dc_offset, "dc_offset")
    snr = math.inf if snr_db is None else as_float(snr_db, "snr_db")
    if snr == -math.inf:
        raise ArgumentError("snr_db must not be -inf")

    # Poles s_k = w_k (-zeta_k + i sqrt(1 - zeta_k^2)) (docs/assumptions.md#frequency-scale)
    w = 2 * math.pi * f
    s = (w * (-z + 1j * np.sqrt(1 - z**2)))[:, None]
    clean, force = _hammer_response(s, a, hits, hit_amp, T, n, fs)
    peak_raw = float(np.max(np.abs(clean)))
    if peak_raw == 0.0:
        raise ArgumentError("the response is identically zero (check amplitudes and hit times)")
    scale = peak_amp / peak_raw
    clean *= scale

    # Free-decay amplitude and phase after the first hit, referred to the hit instant.
    residue = scale * hit_amp[0] * a * _pulse_integral(s, np.array([T]), T)[:, 0]
    noise_std = 0.0 if math.isinf(snr) else peak_amp / 10 ** (snr / 20)
    noise = rng.standard_normal(n) * noise_std if noise_std > 0 else np.zeros(n)
    samples = clean + dc + noise

    truth = {
        "synthetic": True,
        "frequency_hz": f,
        "damped_frequency_hz": f * np.sqrt(1 - z**2),
        "damping_ratio": z,
        "amplitude": np.abs(residue),
        "phase_rad": np.angle(residue),
        "kind": tuple(kinds),
        "mode1_frequency_hz": f1_nominal,
        "mode1_damping_ratio": z1_nominal,
        "hit_times_s": hits,
        "hit_amplitudes": hit_amp,
        "pulse_duration_s": T,
        "snr_db": snr,
        "dc_offset": dc,
        "noise_std": noise_std,
        "peak_amplitude": peak_amp,
    }
    return SyntheticTap(samples=samples, force=force, fs_hz=fs, truth=truth,
                        noise_std=noise_std, clean=clean)


def _mode_table(frequencies_hz, damping_ratios, amplitudes, doublet_split_hz, foreign_peaks,
                fs):
    """Validated (f_hz, zeta, amplitude, kind) arrays: bending modes, doublet halves, foreign."""
    f = np.atleast_1d(as_finite_array(frequencies_hz, "frequencies_hz")).astype(float)
    z = np.atleast_1d(as_finite_array(damping_ratios, "damping_ratios")).astype(float)
    a = np.atleast_1d(as_finite_array(amplitudes, "amplitudes")).astype(float)
    if f.ndim != 1 or f.size == 0:
        raise ArgumentError("frequencies_hz must be a non-empty 1-D sequence")
    if z.shape != f.shape or a.shape != f.shape:
        raise ArgumentError(f"frequencies_hz, damping_ratios and amplitudes must have the same "
                         f"length, got {f.size}, {z.size}, {a.size}")
    kinds = [f"bending-{k + 1}" for k in range(f.size)]
    if doublet_split_hz is not None:
        split = as_positive(doublet_split_hz, "doublet_split_hz")
        if split / 2 >= f[0]:
            raise ArgumentError(f"doublet_split_hz={split} must be < 2 * f1 = {2 * f[0]}")
        f = np.concatenate([[f[0] - split / 2, f[0] + split / 2], f[1:]])
        z = np.concatenate([[z[0], z[0]], z[1:]])
        a = np.concatenate([[a[0] / 2, a[0] / 2], a[1:]])
        kinds = ["bending-1a", "bending-1b"] + kinds[1:]
    for i, peak in enumerate(foreign_peaks):
        try:
            pf, pz, pa = peak
        except (TypeError, ValueError):
            raise ArgumentError(f"foreign_peaks[{i}] must be (f_hz, zeta, amplitude), "
                             f"got {peak!r}") from None
        f = np.append(f, as_positive(pf, f"foreign_peaks[{i}] f_hz"))
        z = np.append(z, as_positive(pz, f"foreign_peaks[{i}] zeta"))
        a = np.append(a, as_float(pa, f"foreign_peaks[{i}] amplitude"))
        kinds.append("foreign")
    if np.any(f <= 0) or np.any(f >= fs / 2):
        raise ArgumentError(f"frequencies_hz must lie in (0, fs_hz/2 = {fs / 2:g}), got {f}")
    if np.any(z <= 0) or np.any(z >= 1):
        raise ArgumentError(f"damping_ratios must lie in (0, 1), got {z}")
    if not np.any(a != 0):
        raise ArgumentError("amplitudes must not all be zero")
    return f, z, a, kinds


def _hit_table(pre_trigger_s, hit_times_s, hit_amplitudes, duration):
    """Validated hit times (s) and relative forces, in time order."""
    pre = as_nonnegative(pre_trigger_s, "pre_trigger_s")
    hits = (np.array([pre]) if hit_times_s is None
            else np.atleast_1d(as_finite_array(hit_times_s, "hit_times_s")).astype(float))
    if hits.size == 0 or np.any(hits < 0) or np.any(hits >= duration):
        raise ArgumentError(f"hit_times_s must lie in [0, duration_s={duration}), got {hits}")
    hit_amp = (np.ones(hits.size) if hit_amplitudes is None
               else np.atleast_1d(as_finite_array(hit_amplitudes, "hit_amplitudes")).astype(float))
    if hit_amp.shape != hits.shape:
        raise ArgumentError("hit_amplitudes must have one entry per hit time")
    order = np.argsort(hits, kind="stable")
    return hits[order], hit_amp[order]


def _hammer_response(s, a, hits, hit_amp, pulse_s, n, fs):
    """Closed-form response to the half-sine pulses, and the sampled force (unscaled)."""
    t = np.arange(n) / fs
    clean = np.zeros(n)
    force = np.zeros(n)
    for th, ah in zip(hits, hit_amp, strict=True):
        tau = t - th
        on = tau >= 0
        tt = tau[on]
        # Impulse response convolved with the half-sine pulse: Im(A e^{s tau} J(min(tau, T)))
        J = _pulse_integral(s, np.minimum(tt, pulse_s), pulse_s)
        clean[on] += ah * np.imag(a[:, None] * np.exp(s * tt) * J).sum(axis=0)
        in_pulse = on & (tau <= pulse_s)
        force[in_pulse] += ah * np.sin(math.pi * tau[in_pulse] / pulse_s)
    return clean, force


def quantize(samples, sample_format: str) -> np.ndarray:
    """Round samples to the grid of a WAV sample format, as writing and reading it would.

    Parameters
    ----------
    samples : array_like
        Samples as a fraction of full scale (dimensionless).
    sample_format : {"uint8", "int16", "int24", "int32", "float32", "float64"}
        Target format. PCM formats clip to ``[-1, 1 - 2**(1-bits)]`` and round to the
        nearest code (error <= half a code, ``2**-bits``); float32 rounds to single
        precision.

    Returns
    -------
    numpy.ndarray
        float64 samples on the format's grid.
    """
    if sample_format not in SAMPLE_FORMATS:
        raise ArgumentError(f"sample_format must be one of {SAMPLE_FORMATS}, got {sample_format!r}")
    x = np.asarray(samples, dtype=np.float64)
    if sample_format in PCM_FORMATS:
        return to_pcm_codes(x, sample_format) / 2.0 ** (PCM_FORMATS[sample_format] - 1)
    if FLOAT_FORMATS[sample_format] == 32:
        return x.astype(np.float32).astype(np.float64)
    return x.copy()


def bolt_tap(bolt, tension_N, *, rng, n_modes=3, relative_amplitudes=(1.0, 0.5, 0.25),
             fs_hz=48000.0, duration_s=1.0, max_frequency_fraction=BAND_TOP_FRACTION_OF_FS,
             **kwargs) -> SyntheticTap:
    """Make a SYNTHETIC tap response of a bolt model at a given tension.

    Frequencies and damping ratios of the first ``n_modes`` bending modes come from
    ``bolt.modes(tension_N, n_modes)`` (paper Eqs. 16 and 19 through the bolt model).
    Modes above ``max_frequency_fraction * fs_hz`` are left out, as an anti-alias
    filter would remove them.

    Parameters
    ----------
    bolt : estimator.model.bolt.BoltModel
        Bolt model (anything with a ``modes(tension_N, n_modes)`` method returning
        ``frequency_hz`` and ``damping_ratio`` of shape ``(n_modes, ...)``).
    tension_N : float
        Axial tension in newtons.
    rng : numpy.random.Generator
        Source of the noise.
    n_modes : int
        Number of bending modes to include.
    relative_amplitudes : sequence of float
        Relative modal impulse-response amplitudes (dimensionless), at least
        ``n_modes`` entries.
    fs_hz : float
        Sampling rate in Hz.
    duration_s : float
        Record length in seconds.
    max_frequency_fraction : float
        Modes above this fraction of ``fs_hz`` are dropped (dimensionless).
    **kwargs
        Passed to :func:`tap_response` (``snr_db``, ``dc_offset``, ``pre_trigger_s``,
        ``hit_times_s``, ``doublet_split_hz``, ``foreign_peaks``...).

    Returns
    -------
    SyntheticTap
        ``truth`` also holds ``tension_N`` and ``bolt`` (the model's name).
    """
    n_modes = as_positive_int(n_modes, "n_modes")
    tension = as_nonnegative(tension_N, "tension_N")
    rel = np.asarray(relative_amplitudes, dtype=float)
    if rel.ndim != 1 or rel.size < n_modes:
        raise ArgumentError(f"relative_amplitudes needs at least n_modes={n_modes} entries, "
                         f"got {relative_amplitudes!r}")
    fs = as_positive(fs_hz, "fs_hz")
    modes = bolt.modes(tension, n_modes)
    f = np.asarray(modes.frequency_hz, dtype=float).reshape(n_modes, -1)[:, 0]
    z = np.asarray(modes.damping_ratio, dtype=float).reshape(n_modes, -1)[:, 0]
    keep = f < max_frequency_fraction * fs
    if not keep[0]:
        raise ArgumentError(f"mode 1 at {f[0]:.1f} Hz is above {max_frequency_fraction} * "
                         f"fs_hz = {max_frequency_fraction * fs:g} Hz")
    if not np.all(keep):
        logger.info("bolt_tap: modes above %.0f Hz left out: %s", max_frequency_fraction * fs,
                    np.round(f[~keep], 1))
    tap = tap_response(f[keep], z[keep], rel[:n_modes][keep], fs_hz=fs, duration_s=duration_s,
                       rng=rng, **kwargs)
    tap.truth["tension_N"] = tension
    tap.truth["bolt"] = getattr(bolt, "name", None)
    return tap
