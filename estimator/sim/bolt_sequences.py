"""SYNTHETIC tightening sequences of single bolts of a population, and their tracking scores.

A bolt's deviation from its type is its own for the whole sequence. Two worlds draw it:

- :func:`population_sequence`, the calibration's own hierarchical model in factor form
  (``Population.persistent_factors``): ``z_k = mu(N_k) + A(N_k) x + tap_k + id_k`` with one
  ``x ~ N(0, B)`` per bolt (its random effects and the type's mean-curve error), so its
  offsets at two tensions are correlated as ``A(N1) B A(N2)^T`` (the self-consistent case);
- :func:`physical_sequence`, a world the likelihood does not assume: a bolt drawn with its
  own E, rho, l, d, boundary and damping coefficients (:func:`calibration.synthetic.draw_bolt`,
  the population that made the shipped training sets) and solved with the beam model, so its
  deviation from the type is as nonlinear as the physics makes it.

:func:`simulate_sequences` tracks such sequences and scores per-step, filtered and smoothed
estimates against the truth (:class:`estimator.sim.coverage.TrackingCheck`);
:func:`step_coverage90` scores the per-step 90 % intervals alone.
"""

from __future__ import annotations

import logging
import time

import numpy as np

from estimator.exceptions import ArgumentError, ModelError
from estimator.validation import as_positive_int

__all__ = ["population_sequence", "physical_sequence", "simulate_sequences",
           "measurements_from_modes", "step_coverage90", "gated_measurements",
           "gated_sequence"]

logger = logging.getLogger(__name__)


def measurements_from_modes(frequency_hz, damping_ratio, rng, *, frequency_std_hz=0.05,
                            damping_rel_std=0.05):
    """Identified modes of taps from true modal values (one step per column).

    Parameters
    ----------
    frequency_hz : array_like, shape (n_modes, n_steps)
        True frequencies of each mode at each step, Hz (after the bolt's own offset and the
        tap-to-tap scatter).
    damping_ratio : array_like, shape (n_steps,)
        True mode-1 damping ratio at each step, dimensionless.
    rng : numpy.random.Generator
        Source of the identification errors.
    frequency_std_hz : float
        Identification std of every frequency, Hz.
    damping_rel_std : float
        Identification std of the damping ratio, relative.

    Returns
    -------
    list of list of ModalMeasurement
        One list (modes 1..n_modes) per step.
    """
    from estimator.inference.likelihood import ModalMeasurement

    f = np.atleast_2d(np.asarray(frequency_hz, dtype=float))
    zeta = np.ravel(np.asarray(damping_ratio, dtype=float))
    out = []
    for k in range(f.shape[1]):
        z_meas = float(zeta[k] * np.exp(damping_rel_std * rng.standard_normal()))
        step = [ModalMeasurement(
            mode=j + 1, frequency_hz=float(f[j, k] + frequency_std_hz * rng.standard_normal()),
            frequency_std_hz=frequency_std_hz,
            damping_ratio=z_meas if j == 0 else None,
            damping_ratio_std=damping_rel_std * z_meas if j == 0 else None)
            for j in range(f.shape[0])]
        out.append(step)
    return out


def population_sequence(bolt, truth_N, rng, *, n_modes: int = 1, frequency_std_hz=0.05,
                        damping_rel_std=0.05):
    """SYNTHETIC measurements of ONE new bolt of the type along a tightening path, drawn from
    the population's factor form.

    Parameters
    ----------
    bolt : BoltModel
        The bolt type; its population must have the factor form (``has_factors``).
    truth_N : array_like
        True tension at each step, N.
    rng : numpy.random.Generator
        Random source (the bolt's offset, the tap scatter, the identification).
    n_modes : int
        Modes measured at each step (1..the population's modes).
    frequency_std_hz, damping_rel_std : float
        Identification stds (Hz, relative).

    Returns
    -------
    list of list of ModalMeasurement
        Modes 1..n_modes at each step.

    Raises
    ------
    ModelError
        The bolt has no population in factor form.
    ArgumentError
        ``n_modes`` exceeds the population's modes.
    """
    from estimator.inference.likelihood import population_of

    pop = population_of(bolt)
    if pop is None or not pop.has_factors:
        raise ModelError(f"bolt {getattr(bolt, 'name', '?')}: the population has no factor "
                         "form (random_effects_design, mean_design)")
    n_modes = as_positive_int(n_modes, "n_modes")
    if n_modes > len(pop.observable_modes):
        raise ArgumentError(f"n_modes must be <= {len(pop.observable_modes)}, got {n_modes}")
    truth = np.asarray(truth_N, dtype=float).ravel()
    design, cov = pop.persistent_factors(truth)
    lam, vec = np.linalg.eigh(0.5 * (cov + cov.T))
    x = (vec * np.sqrt(np.clip(lam, 0.0, None))) @ rng.standard_normal(lam.size)
    dev = design @ x + pop.tap_std[None] * rng.standard_normal((truth.size, pop.tap_std.size))
    f = np.stack([np.atleast_1d(bolt.frequency_hz(truth, k)) for k in range(1, n_modes + 1)])
    f = f * np.exp(dev[:, :n_modes].T)
    zeta = np.atleast_1d(bolt.damping_ratio(truth)) * np.exp(dev[:, -1])
    return measurements_from_modes(f, zeta, rng, frequency_std_hz=frequency_std_hz,
                                   damping_rel_std=damping_rel_std)


def physical_sequence(bolt, truth_N, rng, *, n_modes: int = 1, frequency_std_hz=0.05,
                      damping_rel_std=0.05, world=None):
    """SYNTHETIC measurements of ONE bolt drawn from the type's physical population (its own
    E, rho, l, d, c1..c4 and damping coefficients about the caption coefficients) and solved
    with the beam model, with the world's tap scatter and identification errors.

    Parameters
    ----------
    bolt : BoltModel
        The bolt type (a shipped type: its caption coefficients are the world's centre).
    truth_N : array_like
        True tension at each step, N.
    rng : numpy.random.Generator
        Random source.
    n_modes : int
        Modes measured at each step.
    frequency_std_hz, damping_rel_std : float
        Identification stds (Hz, relative).
    world : calibration.synthetic.PopulationWorld, optional
        The spreads (default: the one of the shipped training sets).

    Returns
    -------
    list of list of ModalMeasurement
    """
    from calibration.synthetic import PopulationWorld, draw_bolt, nominal_config
    from estimator.model.bolt import BoltModel

    world = PopulationWorld() if world is None else world
    truth = np.asarray(truth_N, dtype=float).ravel()
    one = draw_bolt(nominal_config(bolt.config), world, rng)
    modes = BoltModel(one).modes(truth, n_modes=n_modes)
    f = modes.frequency_hz[:n_modes] * np.exp(
        rng.normal(0.0, world.frequency_tap_std, (n_modes, truth.size)))
    zeta = modes.damping_ratio[0] * np.exp(rng.normal(0.0, world.damping_tap_std, truth.size))
    return measurements_from_modes(f, zeta, rng, frequency_std_hz=frequency_std_hz,
                                   damping_rel_std=damping_rel_std)


def gated_measurements(bolt, measurements) -> list:
    """One step's measurements with the calibration's higher-mode gate, as the signal
    pipeline applies it: mode 1 alone unless its grid posterior's 90 % interval lies at or
    above the population's ``higher_modes_from_kN``
    (:func:`estimator.inference.likelihood.higher_modes_join`).

    Parameters
    ----------
    bolt : BoltModel
        The bolt type.
    measurements : list of ModalMeasurement
        One step (mode 1 first; frequencies in Hz).

    Returns
    -------
    list of ModalMeasurement
    """
    from estimator.inference.inversion import grid_posterior
    from estimator.inference.likelihood import higher_modes_join

    meas = list(measurements)
    if len(meas) < 2:
        return meas
    first = grid_posterior(bolt, meas[:1])
    return meas if higher_modes_join(bolt, first) else meas[:1]


def gated_sequence(bolt, truth_N, rng, *, inner=physical_sequence, **kwargs):
    """``inner(bolt, truth_N, rng, **kwargs)`` with :func:`gated_measurements` at every step
    (SYNTHETIC: what the batch pipeline hands the tracker).

    Parameters
    ----------
    bolt : BoltModel
        The bolt type.
    truth_N : array_like
        True tension at each step, N.
    rng : numpy.random.Generator
        Random source.
    inner : callable
        The sequence generator (default :func:`physical_sequence`).
    **kwargs
        Passed to ``inner``.

    Returns
    -------
    list of list of ModalMeasurement
    """
    return [gated_measurements(bolt, m) for m in inner(bolt, truth_N, rng, **kwargs)]


def simulate_sequences(bolt, n_sequences: int, *, rng, sequence=population_sequence,
                       n_steps: int = 10, progress=None, **kwargs):
    """Track SYNTHETIC one-bolt tightening sequences and score them against the truth.

    Each sequence follows :func:`estimator.sim.coverage.tightening_path`; its measurements
    come from ``sequence(bolt, truth_N, rng, **kwargs)``. The per-step estimate is the
    grid-posterior median; the tracker's increment scale comes from those estimates.

    Parameters
    ----------
    bolt : BoltModel
        The bolt type.
    n_sequences : int
        Number of sequences.
    rng : numpy.random.Generator
        Random source.
    sequence : callable
        ``sequence(bolt, truth_N, rng, **kwargs)`` -> one list of measurements per step.
    n_steps : int
        Steps per sequence.
    progress : callable, optional
        ``progress(done, total)`` after each sequence.

    Returns
    -------
    (TrackingCheck, list of TrackResult)
        The scores (arrays (n_sequences, n_steps)) and every track (for its NIS check).
    """
    from estimator.inference.inversion import grid_posterior
    from estimator.inference.tracking import increment_scale_from_estimates, track_tension
    from estimator.sim.coverage import TrackingCheck, tightening_path

    n_sequences = as_positive_int(n_sequences, "n_sequences")
    shape = (n_sequences, n_steps)
    truth, step, filt, smooth = (np.zeros(shape) for _ in range(4))
    nees_f, nees_s = np.zeros(shape), np.zeros(shape)
    seconds = np.zeros(n_sequences)
    tracks = []
    for i in range(n_sequences):
        truth[i] = tightening_path(rng, n_steps)
        meas = sequence(bolt, truth[i], rng, **kwargs)
        posts = [grid_posterior(bolt, m) for m in meas]
        med = np.array([p.median_N for p in posts])
        scale = increment_scale_from_estimates(med, [p.std_N for p in posts],
                                               bolt.tension_range_N)
        t0 = time.process_time()
        tr = track_tension(bolt, meas, increment_scale_N=scale)
        seconds[i] = time.process_time() - t0
        tracks.append(tr)
        step[i], filt[i], smooth[i] = (med - truth[i], tr.filtered_mean_N - truth[i],
                                       tr.smoothed_mean_N - truth[i])
        log_truth = np.log(truth[i])
        nees_f[i] = ((log_truth - tr.filtered_state_mean) / tr.filtered_state_std) ** 2
        nees_s[i] = ((log_truth - tr.smoothed_state_mean) / tr.smoothed_state_std) ** 2
        if progress is not None:
            progress(i + 1, n_sequences)
    return TrackingCheck(truth, step, filt, smooth, nees_f, nees_s, seconds), tracks


def step_coverage90(bolt, n_sequences: int, *, rng, sequence=physical_sequence,
                    n_steps: int = 10, gate_higher_modes: bool = False,
                    **kwargs) -> tuple[np.ndarray, np.ndarray]:
    """Per-step 90 % coverage of the grid posterior on SYNTHETIC one-bolt sequences.

    Each sequence follows :func:`estimator.sim.coverage.tightening_path`; its taps come from
    ``sequence(bolt, truth_N, rng, **kwargs)`` (default :func:`physical_sequence`: a new bolt
    of the type's physical population) and each is inverted on its own.

    Parameters
    ----------
    bolt : BoltModel
        The bolt type.
    n_sequences : int
        Number of sequences (one bolt each).
    rng : numpy.random.Generator
        Random source.
    sequence : callable
        ``sequence(bolt, truth_N, rng, **kwargs)`` -> one list of measurements per step.
    n_steps : int
        Steps per sequence.
    gate_higher_modes : bool
        Apply the calibration's higher-mode gate as the signal pipeline does: mode 1 alone
        unless its posterior's 90 % interval lies above the population's
        ``higher_modes_from_kN`` (:func:`gated_measurements`).
    **kwargs
        Passed to ``sequence`` (``n_modes``, ``frequency_std_hz`` in Hz, ...).

    Returns
    -------
    (hit, truth_N) : ndarray of bool, ndarray of float, both (n_sequences, n_steps)
        Whether the truth lies in the 90 % interval, and the true tensions (N).
    """
    from estimator.inference.inversion import grid_posterior
    from estimator.sim.coverage import tightening_path

    n_sequences = as_positive_int(n_sequences, "n_sequences")
    hit = np.zeros((n_sequences, n_steps), bool)
    truth = np.zeros((n_sequences, n_steps))
    for i in range(n_sequences):
        truth[i] = tightening_path(rng, n_steps)
        for k, m in enumerate(sequence(bolt, truth[i], rng, **kwargs)):
            step = gated_measurements(bolt, m) if gate_higher_modes else m
            low, high = grid_posterior(bolt, step).ci90_N
            hit[i, k] = low <= truth[i, k] <= high
    return hit, truth
