"""One recording end to end: read, identify the bolt's bending modes, invert for tension.

This is the main job behind ``estimate-tension``; :mod:`estimator.app.batch` runs it over many
files and adds tracking across tightening steps.

How the bolt's modes are chosen
-------------------------------
1. The lowest bending mode is the lowest identified mode inside the model's predicted
   band for mode 1 over the config's tension range (:meth:`BoltModel.frequency_band_hz`);
   peaks outside it (the structure, the axial mode) are rejected.
2. Higher modes are looked for only when the calibration covers them (the config's
   ``population.modes``) or when they are forced (``force_higher_modes``, wide flagged
   uncertainty, see :mod:`estimator.inference.likelihood`). The tension posterior from mode 1
   predicts where modes 2..n must be. An identified mode inside that prediction (90 %
   interval, widened by 5 sigma of the model and between-bolt spread) that rings clearly
   (zeta <= 0.01, SNR >= 20 dB) joins the joint likelihood, and the tension is inverted
   again. This goes beyond the paper, which uses the lowest mode only. Where the
   calibration's leave-bolts-out cross-validation found modes 1..n less honest than mode 1
   (the population's ``higher_modes_from_kN``, written by ``calibrate-bolt``'s
   cross-validation, its default with 3 or more bolts; :mod:`calibration.cross_validation`),
   the higher modes are left out
   (flag ``modes_not_validated``) unless the mode-1 posterior's 90 % interval lies above it.
3. Never less honest than mode 1 alone: when the joint posterior's 90 % interval does not
   overlap mode 1's, the modes disagree; the intervals are widened to hold mode 1's, with a
   warning and the flag ``modes_disagree`` (:func:`reconcile_with_mode1`).
4. A lossy recording (OGG Vorbis/Opus, MP3: the recording's "lossy ..." quality flag) is
   identified by the half-power method when ``method="auto"``: the codec's error is neither
   white nor small in the band, so a parametric fit takes its artefacts for poles (Vorbis:
   modes 4 % off, or heavily damped poles beside the mode) and its stds are 10-2500x too
   small; the FFT peak carries the mode's energy and half-power's std stayed honest (|error| <
   4 std over 6 seeds, OGG and MP3). Its damping is kept out of the tension likelihood
   (Vorbis moved it by +344 % on average) unless ``lossy_damping`` asks for it, with a warning
   naming the file.
5. Every signal gets a model check (``model_check``: standardized residual of each
   observable, posterior-predictive p-value, ``ok``/``inconsistent``); an identified mode
   below 10 dB SNR gets a warning.
"""

from __future__ import annotations

import dataclasses
import logging
import os
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from estimator.constants import BAND_TOP_FRACTION_OF_FS, N_PER_KN
from estimator.exceptions import BoltTensionError

__all__ = ["SignalEstimate", "EstimateOptions", "estimate_signal", "estimate_file",
           "reconcile_with_mode1"]

logger = logging.getLogger(__name__)

_HIGHER_MODE_SIGMAS = 5.0  # widening of the predicted band of a higher mode, in sigma_f
# A higher mode joins only when it rings long and clearly enough to be trusted: at zeta > 0.01
# (fewer than ~16 cycles per time constant) the fitted frequency of a synthetic 3 kHz mode
# was 1 % off, five times its reported std.
_HIGHER_MODE_MAX_ZETA = 0.01
_HIGHER_MODE_MIN_SNR_DB = 20.0
_LOW_SNR_DB = 10.0  # an identified mode below this SNR gets a warning


@dataclass(frozen=True)
class EstimateOptions:
    """Options of the one-signal pipeline.

    Attributes
    ----------
    method : str
        Identification method: ``"auto"``, ``"esprit"``, ``"pencil"`` or ``"halfpower"``.
    inversion : str
        ``"emcee"`` (default) or ``"grid"``.
    use_damping : bool
        Use the damping ratio in the likelihood as well as the frequency.
    use_higher_modes : bool
        Add identified higher bending modes that the calibration covers to the joint
        likelihood (``False``: ``--lowest-mode-only``).
    force_higher_modes : bool
        Also add higher modes the calibration does not cover, with wide flagged uncertainty.
    prior_kN : (float, float) or None
        Gaussian prior (mean, std) in kN, truncated to the config's range; None: uniform.
    channel, force_channel : int or str or None
        Response and hammer channels of the recording.
    fs_hz : float or None
        Sampling rate (Hz) for CSV files that do not state it.
    band_margin : float
        Fractional widening of the predicted mode-1 band.
    lossy_damping : bool
        Use the damping of a lossy recording (OGG, MP3) in the likelihood too (default False:
        a codec shifts the damping, see the module's note 4).
    """

    method: str = "auto"
    inversion: str = "emcee"
    use_damping: bool = True
    use_higher_modes: bool = True
    force_higher_modes: bool = False
    prior_kN: tuple[float, float] | None = None
    channel: int | str | None = None
    force_channel: int | str | None = None
    fs_hz: float | None = None
    band_margin: float = 0.1
    lossy_damping: bool = False


@dataclass
class SignalEstimate:
    """The result for one recording.

    Attributes
    ----------
    file : str
        The recording's path as given.
    bolt : str
        Bolt type.
    status : str
        ``"ok"``, ``"warning"`` (a result with quality flags) or ``"error"`` (no result).
    message : str
        The error, or the warnings joined, for tables.
    mode, identification, posterior, recording
        The selected :class:`~estimator.signal.modal.Mode`, the full identification, the
        :class:`~estimator.inference.inversion.TensionPosterior` and the recording (None on error).
    measurements : tuple
        The :class:`~estimator.inference.inversion.ModalMeasurement` used (mode 1 first).
    warnings : list of str
        Every warning, from reading, identification and inversion.
    step : int or None
        Position in a tightening sequence (set by the batch).
    model_check : dict or None
        ``{"status": "ok" | "inconsistent", "p_value", "residuals": {"frequency_1": r, ...,
        "damping_ratio": r}, "message"}`` (None on error).
    """

    file: str
    bolt: str
    status: str = "ok"
    message: str = ""
    mode: object = None
    identification: object = None
    posterior: object = None
    recording: object = field(default=None, repr=False)
    measurements: tuple = ()
    warnings: list[str] = field(default_factory=list)
    step: int | None = None
    band_hz: tuple[float, float] | None = None
    tracked: dict | None = None
    model_check: dict | None = None

    @property
    def ok(self) -> bool:
        """Whether the estimate succeeded (``status`` is not ``"error"``)."""
        return self.status != "error"

    def to_dict(self) -> dict:
        """JSON-ready dict of the estimate, as ``estimate-tension --json`` prints it.

        Returns
        -------
        dict
            ``file, bolt, status, frequency_hz, frequency_std_hz`` (Hz), ``damping_ratio,
            damping_ratio_std`` (dimensionless), ``tension_kN: {median, mean, std, ci90,
            ...}`` (kN), ``modes_used``, ``model_check``, ``warnings``, and
            ``tracked_tension_kN`` in a sequence; ``error`` instead of the values when the
            estimate failed.
        """
        out: dict = {"file": self.file, "bolt": self.bolt, "status": self.status}
        if self.step is not None:
            out["step"] = self.step
        if self.ok:
            m = self.mode
            out.update(frequency_hz=m.frequency_hz, frequency_std_hz=m.frequency_std_hz,
                       damping_ratio=m.damping_ratio, damping_ratio_std=m.damping_ratio_std,
                       snr_db=m.snr_db, identification_method=m.method, n_hits=m.n_hits,
                       doublet_frequencies_hz=(None if m.doublet is None else
                                               [d.frequency_hz for d in m.doublet]))
            post = self.posterior.to_dict()
            out["tension_kN"] = post.pop("tension_kN")
            post.pop("model_check", None)
            out["posterior"] = post
            out["modes_used"] = [
                {"mode": x.mode, "frequency_hz": x.frequency_hz,
                 "frequency_std_hz": x.frequency_std_hz} for x in self.measurements]
        else:
            out["error"] = self.message
        out["model_check"] = self.model_check
        if self.tracked is not None:
            out["tracked_tension_kN"] = self.tracked
        out["warnings"] = list(self.warnings)
        return out


def _prior(options: EstimateOptions):
    """The Gaussian tension prior (mean, std) in N from the options' kN, or None."""
    if options.prior_kN is None:
        return None
    mean, std = options.prior_kN
    return (mean * N_PER_KN, std * N_PER_KN)


def reconcile_with_mode1(joint, mode1):
    """The joint posterior, its intervals widened to hold mode 1's when the two disagree.

    The modes disagree when the joint 90 % interval misses mode 1's. Either estimate may then
    be the wrong one for this bolt; on bolts of a population it is mostly mode 1: a bolt's
    common frequency offset moves mode 1's tension and cancels in the mode ratios. Falling
    back to mode 1 there (the rule until 2026-12-21) doubled the per-step RMSE of a 5-bolt
    M12x260 calibration on physical bolts (0.61 -> 1.21 kN) and lowered its coverage by up to
    2 points (docs/population.md, "Session 7"). So the joint median is kept and the 68 % and
    90 % intervals become the union of both (never narrower than mode 1's), the std the
    larger of the two; the result is flagged ``modes_disagree``.

    Parameters
    ----------
    joint, mode1 : TensionPosterior
        The posterior of every mode used, and of mode 1 alone (N).

    Returns
    -------
    (TensionPosterior, str or None)
        The posterior to report, and the warning when they disagree (None otherwise).
    """
    lo1, hi1 = mode1.ci90_N
    lo, hi = joint.ci90_N
    if not (hi < lo1 or lo > hi1):
        return joint, None

    def union(a, b):
        return (min(a[0], b[0]), max(a[1], b[1]))

    widened = dataclasses.replace(
        joint, ci90_N=union(joint.ci90_N, mode1.ci90_N),
        ci68_N=union(joint.ci68_N, mode1.ci68_N), std_N=max(joint.std_N, mode1.std_N),
        flags=joint.flags + ("modes_disagree",))
    return widened, (
        f"modes disagree: the joint 90 % interval {lo / N_PER_KN:.2f}-{hi / N_PER_KN:.2f} kN "
        f"misses mode 1's {lo1 / N_PER_KN:.2f}-{hi1 / N_PER_KN:.2f} kN; the interval is "
        "widened to hold both (the joint median is kept)")


def estimate_signal(recording, bolt, *, rng, options: EstimateOptions | None = None,
                    file: str | None = None) -> SignalEstimate:
    """Identify and invert one :class:`~estimator.signal.recording.Recording` for ``bolt``.

    Parameters
    ----------
    recording : Recording
        The tap-test record.
    bolt : BoltModel
        The bolt type (see :func:`estimator.load_bolt`).
    rng : numpy.random.Generator
        Random generator for the sampler.
    options : EstimateOptions, optional
        Pipeline options.
    file : str, optional
        Name to report (default: the recording's source).

    Returns
    -------
    SignalEstimate
        The identified lowest mode (Hz, dimensionless damping), the tension posterior (N;
        kN in ``to_dict``), the modes used, the model check and the warnings.

    Raises
    ------
    BoltTensionError
        When no tension can be estimated (no mode in the band, bad signal...).
    """
    from estimator.inference.inversion import estimate_tension, grid_posterior
    from estimator.inference.likelihood import higher_modes_join, population_of
    from estimator.signal.modal import identify, select_bolt_mode

    options = options or EstimateOptions()
    name = file if file is not None else str(recording.source or "<signal>")
    warnings: list[str] = [f"recording: {flag}" for flag in recording.quality_flags]
    n_model = bolt.config.n_modes
    band1 = bolt.frequency_band_hz(1, margin=options.band_margin)
    nyquist_band = BAND_TOP_FRACTION_OF_FS * recording.fs_hz
    if band1[0] >= nyquist_band:
        raise BoltTensionError(
            f"{name}: sampling rate {recording.fs_hz:g} Hz is too low for the bolt's first "
            f"bending band {band1[0]:.0f}-{band1[1]:.0f} Hz")
    top_mode = _top_higher_mode(bolt, options, n_model)
    top = band1[1]
    if top_mode > 1:
        top = bolt.frequency_band_hz(top_mode, margin=options.band_margin)[1]
    f_range = (band1[0], min(top, nyquist_band))
    codec = lossy_codec_of(recording.quality_flags)
    method = options.method
    use_damping = options.use_damping
    if codec is not None:
        if method == "auto":
            method = "halfpower"  # note 4: the FFT peak carries the mode's energy
        if use_damping and not options.lossy_damping:
            use_damping = False
            warnings.append(f"{name}: lossy format ({codec}): damping not used for the "
                            "tension")
    ident = identify(recording.samples, recording.fs_hz, f_range_hz=f_range,
                     method=method, force=recording.force, rng=rng)
    warnings.extend(ident.warnings)
    mode1 = select_bolt_mode(ident, band1)
    # A lossy file's damping stays out of the measurements themselves, so that neither the
    # inversion nor the tracking across steps (estimator.app.batch) can use it.
    meas = [_measurement(mode1, 1, damping=use_damping or codec is None)]
    prior = _prior(options)
    kwargs = dict(prior=prior, use_damping=use_damping,
                  force_higher_modes=options.force_higher_modes)
    first = None
    gated = False
    if top_mode > 1:
        # Locate the tension from mode 1 on the (fast, deterministic) grid, then look for
        # the higher modes where that posterior says they must be.
        first = grid_posterior(bolt, meas, **kwargs)
        if options.force_higher_modes or higher_modes_join(bolt, first):
            meas.extend(_higher_modes(bolt, ident, mode1, first, top_mode,
                                      damping=use_damping or codec is None))
        else:
            # The calibration's cross-validation found modes 1..n less honest than mode 1
            # below this tension (calibration.cross_validation), and mode 1 cannot place the
            # tap above it: mode 1 alone here. A flag, not a warning: nothing is wrong with
            # the tap.
            gated = True
            logger.info("%s: higher modes left out below %.3g kN (not validated by the "
                        "calibration); mode 1 gives %.2f kN, its 90 %% interval from %.2f kN",
                        name, population_of(bolt).higher_modes_from_kN,
                        first.median_N / N_PER_KN, first.ci90_N[0] / N_PER_KN)
    if first is not None and len(meas) == 1 and options.inversion == "grid":
        posterior = first  # no higher mode joined: the mode-1 grid posterior is the result
    else:
        posterior = estimate_tension(bolt, meas, rng=rng, method=options.inversion, **kwargs)
    if first is not None and len(posterior.observables) > len(first.observables):
        posterior, disagreement = reconcile_with_mode1(posterior, first)
        if disagreement:
            warnings.append(disagreement)
    if gated:
        posterior = dataclasses.replace(posterior,
                                        flags=posterior.flags + ("modes_not_validated",))
    for m in meas:
        if m.snr_db is not None and m.snr_db < _LOW_SNR_DB:
            warnings.append(f"mode {m.mode} was identified at SNR {m.snr_db:.1f} dB "
                            f"(< {_LOW_SNR_DB:g} dB): its frequency and damping may be biased")
    warnings.extend(posterior.warnings)
    check = posterior.model_check
    if check is not None and check["status"] != "ok":
        warnings.append(check["message"])
    status = "warning" if warnings else "ok"
    return SignalEstimate(file=name, bolt=bolt.name, status=status,
                          message="; ".join(warnings), mode=mode1, identification=ident,
                          posterior=posterior, recording=recording, measurements=tuple(meas),
                          warnings=warnings, band_hz=band1, model_check=check)


_CODEC_NAMES = {"VORBIS": "Vorbis", "OPUS": "Opus", "MPEG_LAYER_III": "MP3",
                "MPEG_LAYER_II": "MP2", "MPEG_LAYER_I": "MP1"}


def lossy_codec_of(quality_flags) -> str | None:
    """Name of the lossy codec a recording's quality flags report (``"OGG Vorbis"``), or None.

    Parameters
    ----------
    quality_flags : sequence of str
        :attr:`Recording.quality_flags`; the flag of a lossy file reads
        ``"lossy <FORMAT> (<SUBTYPE>) encoding: ..."`` (:func:`formats.quality_flags_of`).

    Returns
    -------
    str or None
        ``"<FORMAT> <codec>"`` (``"OGG Vorbis"``, ``"MP3"``), None for a lossless recording.
    """
    for flag in quality_flags:
        m = re.match(r"lossy (\S+) \((\S+)\) encoding", str(flag))
        if m:
            fmt, codec = m.group(1), _CODEC_NAMES.get(m.group(2), m.group(2).title())
            return codec if codec.upper().startswith(fmt.upper()) else f"{fmt} {codec}"
    return None


def _measurement(mode, number, damping=True):
    """ModalMeasurement of an identified mode (without its damping when ``damping`` is False)."""
    from estimator.inference.likelihood import ModalMeasurement

    return ModalMeasurement(mode=number, frequency_hz=mode.frequency_hz,
                            frequency_std_hz=mode.frequency_std_hz,
                            damping_ratio=mode.damping_ratio if damping else None,
                            damping_ratio_std=mode.damping_ratio_std if damping else None,
                            snr_db=getattr(mode, "snr_db", None))


def _top_higher_mode(bolt, options, n_model) -> int:
    """Highest mode worth looking for: calibrated ones, or all the model's when forced."""
    if not options.use_higher_modes or n_model < 2:
        return 1
    if options.force_higher_modes:
        return n_model
    from estimator.inference.likelihood import population_of

    pop = population_of(bolt)
    if pop is None:
        return 1
    covered = [int(o[4:]) for o in pop.observables if str(o).startswith("ln_f")]
    return min(max(covered, default=1), n_model)


def _higher_modes(bolt, ident, mode1, posterior, n_model, damping=True):
    """Identified modes 2..n that sit where the mode-1 posterior says they must be."""
    from estimator.inference.likelihood import population_of

    sur = bolt.surrogate()
    lo_n, hi_n = posterior.ci90_N
    grid = np.linspace(lo_n, hi_n, 33)
    pop = population_of(bolt)
    used = {id(mode1)}
    out = []
    for m in range(2, min(n_model, sur.n_modes) + 1):
        f = sur.frequency_hz(grid, m)
        if not np.all(np.isfinite(f)):
            continue
        rel, _ = bolt.model_uncertainty(grid, m)
        spread = float(np.max(rel))
        name = f"ln_f{m}"
        if pop is not None and name in pop.observables:
            # The between-bolt spread where mode 1 puts the tension (it is ten times larger
            # near 0 kN than at working tensions; its maximum over the range would let a
            # mode 3 peak pass for mode 2).
            j = list(pop.observables).index(name)
            between = np.asarray(pop.between_bolt_cov, dtype=float)[:, j, j]
            t_pop = np.asarray(pop.tension_kN, dtype=float) * N_PER_KN
            spread = max(spread, float(np.sqrt(np.max(np.interp(grid, t_pop, between)))))
        widen = _HIGHER_MODE_SIGMAS * spread
        lo, hi = float(f.min()) * (1 - widen), float(f.max()) * (1 + widen)
        cands = [x for x in ident if lo <= x.frequency_hz <= hi and id(x) not in used
                 and x.damping_ratio <= _HIGHER_MODE_MAX_ZETA
                 and x.snr_db >= _HIGHER_MODE_MIN_SNR_DB]
        if len(cands) != 1:
            continue  # none, or ambiguous: leave the mode out rather than guess
        x = cands[0]
        used.add(id(x))
        out.append(_measurement(x, m, damping))
    return out


def estimate_file(path: str | os.PathLike, bolt, *, rng, options: EstimateOptions | None = None,
                  display_name: str | None = None) -> SignalEstimate:
    """Read ``path`` and run :func:`estimate_signal`; a failure becomes ``status="error"``.

    Parameters
    ----------
    path : path
        WAV, CSV or UFF recording.
    bolt : BoltModel
        The bolt type.
    rng : numpy.random.Generator
        Random generator for the sampler.
    options : EstimateOptions, optional
        Pipeline options.
    display_name : str, optional
        Name to report instead of ``path``.

    Returns
    -------
    SignalEstimate
        As :func:`estimate_signal`; an unreadable file or a failed estimate gives
        ``status="error"`` with a one-line message naming the file (never raises for
        bad input).
    """
    from estimator.signal.recording import read_recording

    options = options or EstimateOptions()
    name = display_name or os.fspath(path)
    try:
        rec = read_recording(Path(path), channel=options.channel,
                             force_channel=options.force_channel, fs_hz=options.fs_hz)
        return estimate_signal(rec, bolt, rng=rng, options=options, file=name)
    except (BoltTensionError, OSError, ValueError) as exc:
        text = " ".join(str(exc).split()) or exc.__class__.__name__
        if not text.startswith(name) and os.fspath(path) not in text:
            text = f"{name}: {text}"
        logger.debug("failed on %s", name, exc_info=True)
        return SignalEstimate(file=name, bolt=bolt.name, status="error", message=text)
