"""Simulation-based check of the whole pipeline: do the credible intervals hold?

SYNTHETIC taps at known tensions go through exactly what a user's recording goes through
(hit segmentation, identification, mode selection, inversion). For a config with a
``population`` section each tap is a new bolt of the type: its observables spread as the
population says (correlated across modes). Otherwise the taps are generated with a model
discrepancy equal to the calibration scatter: each mode's true frequency is
``f_model(N) (1 + sigma_f e)`` and its damping ``zeta_model(N) exp(sigma_zeta e')`` with
independent standard normal e, e' per mode and tap (sigma from the config's
``discrepancy``). With ``calibration_uncertainty=True`` each tap also comes from a bolt
whose coefficients are one draw of the calibration posterior (the config's
``posterior.samples_file``), which is the other uncertainty the inversion accounts for. The
90 % intervals should then contain the truth about 90 % of the time.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from estimator.constants import BAND_TOP_FRACTION_OF_FS, N_PER_KN
from estimator.validation import as_positive_int

__all__ = ["CoverageResult", "simulate_coverage", "synthetic_measurement", "synthetic_sequence",
           "tightening_path", "simulate_tracking", "TrackingCheck"]



@dataclass(frozen=True)
class CoverageResult:
    """Outcome of :func:`simulate_coverage`.

    Attributes
    ----------
    true_tension_N, median_N, std_N : ndarray
        Per trial (NaN where the pipeline failed).
    inside90, inside68 : ndarray of bool
        Whether the 90 % and 68 % intervals contain the truth.
    n_failed : int
        Trials without a tension (no mode found...).
    """

    true_tension_N: np.ndarray
    median_N: np.ndarray
    std_N: np.ndarray
    inside90: np.ndarray
    inside68: np.ndarray
    n_failed: int
    messages: tuple[str, ...] = ()

    @property
    def coverage90(self) -> float:
        """Share of the successful trials whose 90 % interval holds the truth."""
        ok = np.isfinite(self.median_N)
        return float(np.mean(self.inside90[ok]))

    @property
    def coverage68(self) -> float:
        """Share of the successful trials whose 68 % interval holds the truth."""
        ok = np.isfinite(self.median_N)
        return float(np.mean(self.inside68[ok]))

    @property
    def rmse_N(self) -> float:
        """Root-mean-square error of the posterior medians, N (successful trials)."""
        ok = np.isfinite(self.median_N)
        return float(np.sqrt(np.mean((self.median_N[ok] - self.true_tension_N[ok]) ** 2)))

    @property
    def bias_N(self) -> float:
        """Mean error of the posterior medians, N (successful trials)."""
        ok = np.isfinite(self.median_N)
        return float(np.mean(self.median_N[ok] - self.true_tension_N[ok]))

    def to_dict(self) -> dict:
        """The summary as JSON-ready data.

        Returns
        -------
        dict
            ``n_trials, n_failed, coverage90, coverage68`` and ``rmse_kN, bias_kN,
            mean_std_kN`` (kN).
        """
        return {"n_trials": int(self.true_tension_N.size), "n_failed": self.n_failed,
                "coverage90": self.coverage90, "coverage68": self.coverage68,
                "rmse_kN": self.rmse_N / N_PER_KN, "bias_kN": self.bias_N / N_PER_KN,
                "mean_std_kN": float(np.nanmean(self.std_N)) / N_PER_KN}

    def to_pandas(self):
        """One row per trial.

        Returns
        -------
        pandas.DataFrame
            ``true_tension_kN, median_kN, std_kN`` (kN), ``inside90, inside68``.
        """
        import pandas as pd

        return pd.DataFrame({"true_tension_kN": self.true_tension_N / N_PER_KN,
                             "median_kN": self.median_N / N_PER_KN, "std_kN": self.std_N / N_PER_KN,
                             "inside90": self.inside90, "inside68": self.inside68})


def simulate_coverage(bolt, n_trials: int, *, rng, tension_kN=(0.5, 44.0), snr_db=(30.0, 50.0),
                      fs_hz: float = 48000.0, duration_s: float = 1.0, inversion: str = "grid",
                      n_modes: int = 3, relative_amplitudes=(1.0, 0.5, 0.25),
                      calibration_uncertainty: bool = False, progress=None) -> CoverageResult:
    """Run ``n_trials`` SYNTHETIC taps through the pipeline and score its intervals.

    Parameters
    ----------
    bolt : BoltModel
        The bolt type; its config's ``discrepancy`` sets the generated model error.
    n_trials : int
        Number of taps.
    rng : numpy.random.Generator
        Source of every random draw (tension, discrepancy, noise, sampler).
    tension_kN : (float, float)
        True tensions are uniform on this range, kN.
    snr_db : (float, float)
        Peak-amplitude-to-noise ratio, uniform on this range, dB.
    fs_hz, duration_s : float
        Sampling rate (Hz) and record length (s).
    inversion : str
        ``"grid"`` or ``"emcee"``.
    n_modes : int
        Bending modes in the synthetic tap.
    relative_amplitudes : sequence of float
        Impulse-response amplitudes of the modes.
    calibration_uncertainty : bool
        Draw each tap's bolt coefficients from the calibration posterior samples.
    progress : callable, optional
        ``progress(iterable, total)`` wrapper.

    Returns
    -------
    CoverageResult
        Per-trial truth, median and std (N) and interval hits, and the failures.
    """
    from estimator.app.pipeline import EstimateOptions, estimate_signal
    from estimator.exceptions import BoltTensionError
    from estimator.model.bolt import BoltModel
    from estimator.sim.taps import tap_response

    n_trials = as_positive_int(n_trials, "n_trials")
    disc = bolt.config.discrepancy
    options = EstimateOptions(inversion=inversion)
    truth = rng.uniform(tension_kN[0], tension_kN[1], n_trials) * N_PER_KN
    med = np.full(n_trials, np.nan)
    std = np.full(n_trials, np.nan)
    in90 = np.zeros(n_trials, bool)
    in68 = np.zeros(n_trials, bool)
    failed, messages = 0, []
    trials = range(n_trials) if progress is None else progress(range(n_trials), n_trials)
    draws = _posterior_draws(bolt, n_trials, rng) if calibration_uncertainty else None
    population_draw = _population_sampler(bolt, n_modes, rng)
    for i in trials:
        source = bolt if draws is None else BoltModel(bolt.config.replace_parameters(**draws[i]))
        modes = source.modes(truth[i], n_modes)
        f = modes.frequency_hz[:, 0] * (1 + disc.frequency_rel_std * rng.standard_normal(n_modes))
        z = modes.damping_ratio[:, 0] * np.exp(disc.damping_log_std
                                               * rng.standard_normal(n_modes))
        if population_draw is not None:
            # A NEW bolt of the type: its observables spread as the population says
            # (between-bolt + mean curve + tap, correlated across the modes).
            f, z = population_draw(modes.frequency_hz[:, 0], modes.damping_ratio[:, 0],
                                   truth[i])
        keep = f < BAND_TOP_FRACTION_OF_FS * fs_hz
        tap = tap_response(f[keep], z[keep], np.asarray(relative_amplitudes[:n_modes])[keep],
                           fs_hz=fs_hz, duration_s=duration_s, rng=rng,
                           pre_trigger_s=float(rng.uniform(0.02, 0.08)),
                           snr_db=float(rng.uniform(*snr_db)),
                           dc_offset=float(rng.normal(0, 0.01)))
        try:
            est = estimate_signal(tap.to_recording(), bolt, rng=rng, options=options,
                                  file=f"synthetic-{i}")
        except BoltTensionError as exc:
            failed += 1
            messages.append(str(exc))
            continue
        p = est.posterior
        med[i], std[i] = p.median_N, p.std_N
        in90[i] = p.ci90_N[0] <= truth[i] <= p.ci90_N[1]
        in68[i] = p.ci68_N[0] <= truth[i] <= p.ci68_N[1]
    return CoverageResult(truth, med, std, in90, in68, failed, tuple(messages))


def _population_sampler(bolt, n_modes: int, rng):
    """Draw (f, zeta) of a new bolt of the type from its population, or None without one."""
    from estimator.inference.likelihood import ModalMeasurement, TensionLikelihood, population_of

    pop = population_of(bolt)
    if pop is None:
        return None
    f0 = bolt.modes(np.array([0.5 * sum(bolt.tension_range_N)]), n_modes).frequency_hz[:, 0]
    probe = [ModalMeasurement(mode=k + 1, frequency_hz=float(f0[k]), frequency_std_hz=1e-9,
                              damping_ratio=1e-3 if k == 0 else None,
                              damping_ratio_std=1e-12 if k == 0 else None)
             for k in range(n_modes)]
    lik = TensionLikelihood(bolt, probe)
    f_rows = [k for kind, k, _ in lik.axes if kind == "f"]

    def draw(f, zeta, tension_N):
        cov = lik.model_covariance(np.array([tension_N]))[0]
        dev = rng.multivariate_normal(np.zeros(cov.shape[0]), cov)
        f, zeta = f.copy(), zeta.copy()
        for j, k in enumerate(f_rows):
            f[k - 1] *= np.exp(dev[j])
        if lik.has_damping:
            zeta[0] *= np.exp(dev[-1])
        return f, zeta

    return draw


def _posterior_draws(bolt, n: int, rng) -> list[dict]:
    """``n`` random rows of the calibration posterior as coefficient dicts."""
    from estimator.exceptions import ModelError
    from estimator.model.config import PARAMETER_NAMES

    post = bolt.config.posterior or {}
    if not post.get("samples_file"):
        raise ModelError(f"{bolt.name}: the config has no calibration posterior samples")
    with np.load(bolt.config.resolve(post["samples_file"])) as data:
        names = [str(x) for x in data["names"]]
        samples = np.asarray(data["samples"])
    cols = [j for j, name in enumerate(names) if name in PARAMETER_NAMES]
    rows = rng.integers(0, samples.shape[0], n)
    return [{names[j]: float(samples[r, j]) for j in cols} for r in rows]


def synthetic_measurement(bolt, tension_N: float, rng, *, frequency_std_hz: float = 0.05,
                          damping_rel_std: float = 0.05, mode: int = 1):
    """A SYNTHETIC identified mode at a known tension, without going through a signal.

    ``f = f_model(N) (1 + sigma_f e1) + frequency_std_hz e2`` and
    ``zeta = zeta_model(N) exp(sigma_lnzeta e3 + damping_rel_std e4)``, with the model sigmas
    from ``bolt.model_uncertainty`` (discrepancy, plus calibration spread when present).

    Parameters
    ----------
    bolt : BoltModel
        The bolt type (any object with the BoltModel methods).
    tension_N : float
        True tension, N.
    rng : numpy.random.Generator
        Random source.
    frequency_std_hz : float
        Identification std of the frequency, Hz.
    damping_rel_std : float
        Identification std of the damping ratio, relative.
    mode : int
        Mode number.

    Returns
    -------
    ModalMeasurement
        The measured frequency (Hz) and damping ratio with their stds.
    """
    from estimator.inference.inversion import ModalMeasurement

    rel, lnstd = (float(np.ravel(v)[0]) for v in bolt.model_uncertainty(
        np.array([tension_N]), mode=mode))
    f = float(np.ravel(bolt.frequency_hz(tension_N, mode))[0])
    zeta = float(np.ravel(bolt.damping_ratio(tension_N, mode))[0])
    e = rng.standard_normal(4)
    zeta_meas = zeta * float(np.exp(lnstd * e[2] + damping_rel_std * e[3]))
    return ModalMeasurement(mode=mode, frequency_hz=f * (1 + rel * e[0]) + frequency_std_hz * e[1],
                            frequency_std_hz=frequency_std_hz, damping_ratio=zeta_meas,
                            damping_ratio_std=damping_rel_std * zeta_meas)


def synthetic_sequence(bolt, truth_N, rng, *, frequency_std_hz: float = 0.05,
                       damping_rel_std: float = 0.05):
    """SYNTHETIC mode-1 measurements of ONE bolt along a tightening path.

    The bolt's own offset from its type persists over the whole sequence: ``z_k = mu(N_k) +
    L(N_k) u + tap_k + identification_k`` with ``u ~ N(0, I)`` drawn once, L the Cholesky
    factor of the persistent covariance and the tap part from the shared likelihood
    (:meth:`~estimator.inference.likelihood.TensionLikelihood.persistent_covariance`,
    ``tap_var``: the population's, or the discrepancy split without one).

    Parameters
    ----------
    bolt : BoltModel
        The bolt type.
    truth_N : array_like
        True tension at each step, N.
    rng : numpy.random.Generator
        Random source.
    frequency_std_hz : float
        Identification std of f, Hz.
    damping_rel_std : float
        Identification std of zeta, relative.

    Returns
    -------
    list of ModalMeasurement
    """
    from estimator.inference.likelihood import ModalMeasurement, TensionLikelihood

    truth = np.asarray(truth_N, dtype=float).ravel()
    f0 = float(np.ravel(bolt.frequency_hz(truth[0], 1))[0])
    probe = ModalMeasurement(frequency_hz=f0, frequency_std_hz=frequency_std_hz,
                             damping_ratio=1e-3, damping_ratio_std=1e-4)
    lik = TensionLikelihood(bolt, probe)
    pers = lik.persistent_covariance(truth)
    chol = np.linalg.cholesky(pers + 1e-14 * np.eye(pers.shape[1])[None])
    u = rng.standard_normal(pers.shape[1])
    f = np.atleast_1d(bolt.frequency_hz(truth, 1))
    zeta = np.atleast_1d(bolt.damping_ratio(truth, 1))
    out = []
    for k in range(truth.size):
        dev = chol[k] @ u + np.sqrt(lik.tap_var) * rng.standard_normal(lik.tap_var.size)
        f_meas = f[k] * np.exp(dev[0]) + frequency_std_hz * rng.standard_normal()
        z_meas = zeta[k] * np.exp(dev[1] + damping_rel_std * rng.standard_normal())
        out.append(ModalMeasurement(mode=1, frequency_hz=float(f_meas),
                                    frequency_std_hz=frequency_std_hz,
                                    damping_ratio=float(z_meas),
                                    damping_ratio_std=damping_rel_std * float(z_meas)))
    return out


def tightening_path(rng, n_steps: int = 10) -> np.ndarray:
    """A SYNTHETIC monotone tightening path, N: from 0.5-2 kN up to 30-42 kN, with
    Dirichlet(2)-varied increments.

    Parameters
    ----------
    rng : numpy.random.Generator
        Random source.
    n_steps : int
        Number of steps (>= 2).

    Returns
    -------
    ndarray, shape (n_steps,)
        Tensions, N, ascending.
    """
    start = rng.uniform(0.5e3, 2e3)
    rise = rng.uniform(30e3, 42e3) - start
    return start + np.concatenate([[0.0], np.cumsum(rise * rng.dirichlet(
        np.full(n_steps - 1, 2.0)))])


@dataclass(frozen=True)
class TrackingCheck:
    """Outcome of :func:`simulate_tracking`; arrays of shape (n_sequences, n_steps), N.

    ``nees_filtered`` and ``nees_smoothed`` are the normalised squared errors of the
    log-tension state.
    """

    truth_N: np.ndarray
    step_error_N: np.ndarray
    filtered_error_N: np.ndarray
    smoothed_error_N: np.ndarray
    nees_filtered: np.ndarray
    nees_smoothed: np.ndarray
    track_seconds: np.ndarray

    def rmse_kN(self) -> dict:
        """RMSE of the per-step medians, the filtered and the smoothed track.

        Returns
        -------
        dict of str to float
            ``step``, ``filtered``, ``smoothed``: RMSE, kN.
        """
        return {k: float(np.sqrt(np.mean(np.square(v)))) / N_PER_KN for k, v in
                (("step", self.step_error_N), ("filtered", self.filtered_error_N),
                 ("smoothed", self.smoothed_error_N))}


def simulate_tracking(bolt, n_sequences: int, *, rng, n_steps: int = 10,
                      frequency_std_hz: float = 0.05, damping_rel_std: float = 0.05
                      ) -> TrackingCheck:
    """Track SYNTHETIC tightening sequences and score per-step, filtered and smoothed
    estimates against the truth.

    Each sequence is a :func:`tightening_path` of one bolt (:func:`synthetic_sequence`: its
    offset from the type persists over the steps); the per-step estimate is the
    grid-posterior median, and the tracker's increment scale comes from those estimates
    (:func:`estimator.inference.tracking.increment_scale_from_estimates`).

    Parameters
    ----------
    bolt : BoltModel
        The bolt type.
    n_sequences : int
        Number of sequences.
    rng : numpy.random.Generator
        Random source.
    n_steps : int
        Steps per sequence.
    frequency_std_hz, damping_rel_std : float
        Identification stds (Hz, relative) of the synthetic measurements.

    Returns
    -------
    TrackingCheck
        Errors (N) of the per-step, filtered and smoothed estimates, their NEES, and the
        tracker's CPU time per sequence (s).
    """
    # The scoring loop is estimator.sim.bolt_sequences.simulate_sequences; this world is
    # its ``sequence``.
    from estimator.sim.bolt_sequences import simulate_sequences

    check, _ = simulate_sequences(bolt, n_sequences, rng=rng, sequence=synthetic_sequence,
                                  n_steps=n_steps, frequency_std_hz=frequency_std_hz,
                                  damping_rel_std=damping_rel_std)
    return check
