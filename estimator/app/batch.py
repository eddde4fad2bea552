"""Many recordings: estimate every file, track every tightening sequence.

The unit of work is one file (read, identify, invert); a sequence's tracking runs afterwards,
in the calling process, on the sequence's finished estimates. The files can run in this
process (``jobs=1``), in a pool of local processes (``jobs > 1``) or on a Dask cluster
(``scheduler=``, :mod:`estimator.app.cluster`); the results are identical row for row,
because every file gets its own random stream, derived from the seed and the file's name,
never from the worker that ran it.

Which files form a sequence is decided by :mod:`estimator.app.sequences`; the table and JSON
are built by :mod:`estimator.app.results`. ``estimate-tension`` and ``tension-server`` both go
through :func:`estimate_paths`.
"""

from __future__ import annotations

import logging
import math
import os
import re
import time
import zlib
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from estimator.app.pipeline import EstimateOptions, SignalEstimate, estimate_file
from estimator.app.results import (
    RESULTS_COLUMNS,
    results_json,
    results_table,
    write_results_csv,
)
from estimator.app.sequences import (
    SIGNAL_EXTENSIONS,
    SignalSequence,
    discover_sequences,
    natural_key,
)
from estimator.constants import N_PER_KN
from estimator.exceptions import BoltTensionError

__all__ = ["SIGNAL_EXTENSIONS", "RESULTS_COLUMNS", "SignalSequence", "SequenceResult",
           "FileTask", "discover_sequences", "estimate_paths", "run_sequences",
           "results_json", "results_table", "write_results_csv", "combine_measurements",
           "default_increment_scale", "file_rng", "run_file_task", "track_sequence",
           "track_plot_path", "natural_key"]

logger = logging.getLogger(__name__)

#: Seconds between two rewrites of the partial results CSV during a batch.
PARTIAL_WRITE_INTERVAL_S = 5.0
_NOT_ONE_BOLT = ("the files do not look like one bolt being tightened: {n} of {m} measured "
                 "steps are inconsistent with the monotone tracking model; estimate them as "
                 "independent files (no step column, no --sequences), or give each bolt its "
                 "own sequence (a 'bolt' column in the manifest)")
_TRACKER_STEP_WARNING = re.compile(r"^step \d+\b")


def file_rng(seed: int, name: str) -> np.random.Generator:
    """The random stream of one file: from the base seed and the file's display name.

    Parameters
    ----------
    seed : int
        Base seed of the run.
    name : str
        The file's name as reported (relative to the working folder of the caller).

    Returns
    -------
    numpy.random.Generator
        The same stream whichever process or machine runs the file.
    """
    return np.random.default_rng([seed, zlib.crc32(name.encode("utf-8"))])


@dataclass(frozen=True)
class FileTask:
    """One file to estimate: what a worker needs, and nothing large (no samples).

    Attributes
    ----------
    key : tuple of int
        (sequence index, file index) in the batch.
    path : str
        Absolute path of the recording (workers share the filesystem).
    display : str
        The name reported in the results (and hashed into the file's seed).
    plot_path : str or None
        Where to write the file's spectrum plot (PNG), or None.
    """

    key: tuple[int, int]
    path: str
    display: str
    plot_path: str | None = None


def run_file_task(task: FileTask, bolt, options: EstimateOptions, seed: int, *,
                  keep_recording: bool = False) -> SignalEstimate:
    """Estimate one file (and write its spectrum plot): the work of every backend.

    Parameters
    ----------
    task : FileTask
        The file.
    bolt : BoltModel
        The bolt type.
    options : EstimateOptions
        Pipeline options.
    seed : int
        Base seed (see :func:`file_rng`).
    keep_recording : bool
        Keep the samples in the estimate (a caller in the same process that draws them);
        by default they are dropped, so that results travel between processes small.

    Returns
    -------
    SignalEstimate
        A failure of the file itself is a ``status="error"`` estimate, never an exception.
    """
    try:
        est = estimate_file(task.path, bolt, rng=file_rng(seed, task.display),
                            options=options, display_name=task.display)
    except Exception as exc:  # noqa: BLE001 - a batch reports the failed file and carries on
        logger.debug("unexpected failure on %s", task.display, exc_info=True)
        return SignalEstimate(file=task.display, bolt=bolt.name, status="error",
                              message=f"{task.display}: internal error "
                                      f"({type(exc).__name__}: {exc})")
    if task.plot_path is not None and est.ok:
        from estimator.app.plots import plot_spectrum

        try:
            plot_spectrum(est, task.plot_path)
        except (OSError, ValueError) as exc:  # a plot never costs the result
            est.warnings.append(f"spectrum plot not written: {exc}")
    if not keep_recording:
        est.recording = None  # keep results small across processes
    return est


# --- local process pool ----------------------------------------------------------------------
_WORKER: dict = {}


def _init_worker(bolt_source, options, seed):
    """Pool initializer: load the bolt once per worker process."""
    from estimator.model.bolt import load_bolt

    _WORKER.update(bolt=load_bolt(bolt_source), options=options, seed=seed)
    logging.getLogger("estimator").setLevel(logging.ERROR)


def _pool_work(task: FileTask):
    """Pool task: one file in a worker process."""
    return task.key, run_file_task(task, _WORKER["bolt"], _WORKER["options"], _WORKER["seed"])


def _pool_track(res, increment_scale_N, monotone):
    """Pool task: track one finished sequence in a worker process (tracking is
    deterministic, so where it runs does not change the result)."""
    track_sequence(res, _WORKER["bolt"], options=_WORKER["options"],
                   increment_scale_N=increment_scale_N, monotone=monotone)
    return res


def _local_pool(bolt_source, options, seed, jobs):
    """A pool of ``jobs`` worker processes, each with the bolt loaded once."""
    from concurrent.futures import ProcessPoolExecutor

    return ProcessPoolExecutor(max_workers=jobs, initializer=_init_worker,
                               initargs=(bolt_source, options, seed))


def _run_local(tasks, bolt, options, seed, pool=None) -> Iterator[tuple]:
    """Yield ``(key, estimate)`` from a process pool, or this process, as files finish.

    The pool gets paths (:class:`FileTask`) and returns estimates without their samples."""
    if pool is not None:
        yield from pool.map(_pool_work, tasks, chunksize=1)
    else:
        for task in tasks:
            yield task.key, run_file_task(task, bolt, options, seed)


# --- tracking --------------------------------------------------------------------------------
def combine_measurements(measurements):
    """Inverse-variance combination of repeated measurements of the same mode.

    The measurement variances shrink; the model discrepancy, added later by the tracker,
    does not (it is common to all taps of one state).

    Parameters
    ----------
    measurements : sequence of ModalMeasurement
        Modes identified on the taps of one step (frequency in Hz, damping dimensionless).

    Returns
    -------
    list of ModalMeasurement
        One per mode, in mode order.
    """
    from estimator.inference.inversion import ModalMeasurement

    by_mode: dict[int, list] = {}
    for m in measurements:
        by_mode.setdefault(m.mode, []).append(m)
    out = []
    for mode, group in sorted(by_mode.items()):
        if len(group) == 1:
            out.append(group[0])
            continue
        w = np.array([1 / m.frequency_std_hz**2 for m in group])
        f = float(np.sum(w * [m.frequency_hz for m in group]) / w.sum())
        f_std = float(1 / math.sqrt(w.sum()))
        damped = [m for m in group if m.damping_ratio is not None and m.damping_ratio > 0
                  and m.damping_ratio_std]
        zeta = zeta_std = None
        if damped:
            lw = np.array([(m.damping_ratio / m.damping_ratio_std) ** 2 for m in damped])
            ln = float(np.sum(lw * [math.log(m.damping_ratio) for m in damped]) / lw.sum())
            zeta = math.exp(ln)
            zeta_std = zeta / math.sqrt(lw.sum())
        out.append(ModalMeasurement(mode=mode, frequency_hz=f, frequency_std_hz=f_std,
                                    damping_ratio=zeta, damping_ratio_std=zeta_std))
    return out


def default_increment_scale(estimates: list[SignalEstimate], tension_range_N) -> float:
    """Tracker increment scale from a sequence's successful per-step estimates.

    Parameters
    ----------
    estimates : list of SignalEstimate
        The sequence's estimates (errors are skipped).
    tension_range_N : (float, float)
        The bolt's calibrated range, N.

    Returns
    -------
    float
        Scale s of the half-normal increment prior, N; see
        :func:`estimator.inference.tracking.increment_scale_from_estimates`.
    """
    from estimator.inference.tracking import increment_scale_from_estimates

    ok = [e for e in estimates if e.ok]
    return increment_scale_from_estimates([e.posterior.median_N for e in ok],
                                          [e.posterior.std_N for e in ok], tension_range_N,
                                          steps=[e.step for e in ok])


@dataclass
class SequenceResult:
    """Estimates of one sequence (or group of independent files), with its track.

    Attributes
    ----------
    sequence : SignalSequence
        What was estimated.
    estimates : list of SignalEstimate
        One per file, in the sequence's order, then the manifest's missing files.
    track : TrackResult or None
        The tracked tension, for a tracked sequence with two or more measured steps.
    track_steps : list of int
        The step number of each of the track's steps.
    warnings : list of str
        Sequence-wide tracking warnings.
    step_warnings : dict
        Step number -> warnings about that step (an inconsistent innovation).
    """

    sequence: SignalSequence
    estimates: list[SignalEstimate]
    track: object = None
    track_steps: list[int] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)
    step_warnings: dict = field(default_factory=dict)

    def warnings_for(self, step) -> list[str]:
        """Tracking warnings that concern one step: its own, then the sequence-wide ones.

        Parameters
        ----------
        step : int
            The step number (the manifest's ``step``, or the position in the sequence).

        Returns
        -------
        list of str
            Each prefixed ``tracking: ``.
        """
        own = [f"tracking: {w}" for w in self.step_warnings.get(step, [])]
        return own + [f"tracking: {w}" for w in self.warnings]

    def all_warnings(self) -> list[str]:
        """Every tracking warning of the sequence, step warnings first.

        Returns
        -------
        list of str
            The step warnings in step order, then the sequence-wide ones.
        """
        return [w for s in self.track_steps for w in self.step_warnings.get(s, [])] + \
            list(self.warnings)


def _step_checks(res: SequenceResult) -> None:
    """Per-step warnings from the tracker's innovation check, naming the step and its files."""
    track = res.track
    status = getattr(track, "step_status", None)
    nis = getattr(track, "nis", None)
    threshold = getattr(track, "nis_threshold", None)
    if status is None or len(status) != len(res.track_steps):  # no check from the tracker
        res.warnings.extend(track.warnings)
        return
    # The tracker names steps by position; these warnings name the step and its files.
    others = [w for w in track.warnings if not _TRACKER_STEP_WARNING.match(w)]
    n_bad = 0
    for i, step in enumerate(res.track_steps):
        if status[i] != "inconsistent":
            continue
        n_bad += 1
        names = ", ".join(Path(e.file).name for e in res.estimates if e.step == step)
        text = f"step {step} ({names}): innovation"
        if nis is not None and threshold is not None:
            text += f" NIS {float(nis[i]):.1f} > {float(threshold[i]):.1f} (99.9 %)"
        text += ": implausible under the monotone tightening model"
        res.step_warnings.setdefault(step, []).append(text)
    n_measured = sum(1 for s in status if s)
    res.warnings.extend(others)
    if n_measured and n_bad > n_measured / 2 and not any("one bolt" in w for w in others):
        res.warnings.append(_NOT_ONE_BOLT.format(n=n_bad, m=n_measured))


def track_sequence(res: SequenceResult, bolt, *, options: EstimateOptions | None = None,
                   increment_scale_N: float | None = None, monotone: bool = True) -> None:
    """Track one sequence's finished estimates and attach the track to them, in place.

    Taps that share a step are combined (:func:`combine_measurements`); a sequence with
    fewer than two measured steps is left untracked. Sets ``res.track``, ``res.track_steps``,
    the per-step and sequence warnings (an inconsistent innovation names its step and files)
    and each estimate's ``tracked`` tensions (kN).

    Parameters
    ----------
    res : SequenceResult
        A sequence's estimates, steps set.
    bolt : BoltModel
        The bolt type.
    options : EstimateOptions, optional
        Pipeline options (``use_damping``).
    increment_scale_N : float, optional
        Tracker increment scale, N (default: :func:`default_increment_scale`).
    monotone : bool
        Tightening-only tracker prior.
    """
    from estimator.inference.tracking import track_tension

    options = options or EstimateOptions()
    ests = [e for e in res.estimates if e.step is not None]
    steps = sorted({e.step for e in ests})
    items = []
    for s in steps:
        meas = [m for e in ests if e.step == s and e.ok for m in e.measurements]
        items.append(combine_measurements(meas) if meas else None)
    if sum(it is not None for it in items) < 2:
        return
    scale = (increment_scale_N if increment_scale_N is not None
             else default_increment_scale(ests, bolt.tension_range_N))
    track = track_tension(bolt, items, increment_scale_N=scale, monotone=monotone,
                          use_damping=options.use_damping)
    res.track = track
    res.track_steps = steps
    _step_checks(res)
    for e in ests:
        i = steps.index(e.step)
        e.tracked = {"mean": track.smoothed_mean_N[i] / N_PER_KN,
                     "std": track.smoothed_std_N[i] / N_PER_KN,
                     "filtered_mean": track.filtered_mean_N[i] / N_PER_KN,
                     "filtered_std": track.filtered_std_N[i] / N_PER_KN}


# --- the batch -------------------------------------------------------------------------------
def _display_name(path: Path) -> str:
    """The name reported for ``path``: relative to the working folder when possible."""
    try:
        return os.path.relpath(path)
    except ValueError:
        return str(path)


def _plot_paths(sequences: list[SignalSequence], plot_dir) -> dict:
    """Spectrum plot path of every file: ``<plot_dir>/<folder>/spectrum_<file name>.png``.

    The recording's own name (``step_06.csv`` -> ``spectrum_step_06.csv.png``) in a sub-folder
    mirroring the input folder; named files from different folders that share a name get
    ``-2``, ``-3``...
    """
    out, used = {}, set()
    for si, seq in enumerate(sequences):
        for fi, path in enumerate(seq.files):
            base = Path(plot_dir) / seq.folder / f"spectrum_{Path(path).name}"
            target, k = base.with_name(base.name + ".png"), 2
            while target in used:
                target = base.with_name(f"{base.name}-{k}.png")
                k += 1
            used.add(target)
            out[(si, fi)] = str(target)
    return out


def track_plot_path(seq: SignalSequence, plot_dir) -> Path:
    """Track plot of a sequence: ``<plot_dir>/<folder>/track_<bolt or folder>.png``.

    Parameters
    ----------
    seq : SignalSequence
        A tracked sequence.
    plot_dir : str or path
        The plot folder.

    Returns
    -------
    Path
        The PNG's path.
    """
    label = seq.name.rsplit("/", 1)[-1] if seq.folder else seq.name
    label = re.sub(r"[^A-Za-z0-9._-]+", "_", label).strip("_") or "sequence"
    return Path(plot_dir) / seq.folder / f"track_{label}.png"


def _assemble_one(seq, si: int, done: dict, bolt_name: str) -> SequenceResult:
    """Result of sequence ``si`` from the files finished so far, steps set, not tracked."""
    ests = []
    for fi, step in enumerate(seq.steps):
        est = done.get((si, fi))
        if est is not None:
            est.step = step
            ests.append(est)
    for path in seq.missing:
        name = _display_name(Path(path))
        ests.append(SignalEstimate(file=name, bolt=bolt_name, status="error",
                                   message=f"{name}: listed in the manifest but missing"))
    return SequenceResult(seq, ests)


def _assemble(sequences, done: dict, bolt_name: str) -> list[SequenceResult]:
    """Results of the files finished so far, in batch order, steps set, not tracked."""
    return [_assemble_one(seq, si, done, bolt_name) for si, seq in enumerate(sequences)]


def _needs_tracking(seq: SignalSequence) -> bool:
    """A sequence is tracked when it is one (not independent files) of two or more files."""
    return bool(seq.tracked) and len(seq.files) > 1


def run_sequences(sequences: list[SignalSequence], bolt_source, *, options: EstimateOptions,
                  seed: int = 0, jobs: int = 1, plot_dir=None, progress=None,
                  increment_scale_N=None, monotone: bool = True, scheduler=None,
                  on_partial: Callable | None = None,
                  partial_interval_s: float | None = None) -> list[SequenceResult]:
    """Estimate every recording of every sequence, then track each tracked sequence.

    Parameters
    ----------
    sequences : list of SignalSequence
        From :func:`discover_sequences`.
    bolt_source : str, path or BoltConfig
        What :func:`estimator.load_bolt` takes (workers load it themselves).
    options : EstimateOptions
        Pipeline options.
    seed : int
        Base seed; each file's stream is derived from it and the file's name.
    jobs : int
        Worker processes (1: in this process); with ``scheduler="local"``, the number of
        Dask workers.
    plot_dir : path, optional
        Write a spectrum plot per signal and a track plot per sequence there.
    progress : callable, optional
        ``progress(iterable, total) -> iterable`` wrapper (a progress bar), fed as files
        finish.
    increment_scale_N : float, optional
        Tracker increment scale (N); default from each sequence (see
        :func:`default_increment_scale`).
    monotone : bool
        Use the tightening-only (half-normal increment) prior in the tracker.
    scheduler : str, optional
        A Dask scheduler address (``tcp://host:8786``) or ``"local"``; see
        :mod:`estimator.app.cluster`. None: ``jobs`` local processes.
    on_partial : callable, optional
        Called as ``on_partial(results)`` with the (untracked) results of the files finished
        so far, at most every ``partial_interval_s`` seconds during the batch.
    partial_interval_s : float, optional
        Seconds between two ``on_partial`` calls (default
        :data:`PARTIAL_WRITE_INTERVAL_S`).

    Returns
    -------
    list of SequenceResult
        In the order of ``sequences``.

    Raises
    ------
    BoltTensionError
        When the bolt cannot be loaded or the scheduler cannot be reached.
    """
    from estimator.model.bolt import load_bolt

    bolt = load_bolt(bolt_source)
    plots = _plot_paths(sequences, plot_dir) if plot_dir is not None else {}
    tasks = [FileTask((si, fi), str(Path(path).resolve()), _display_name(Path(path)),
                      plots.get((si, fi)))
             for si, seq in enumerate(sequences) for fi, path in enumerate(seq.files)]
    pool = None
    if scheduler is not None:
        from estimator.app.cluster import run_on_cluster

        stream = run_on_cluster(tasks, bolt_source, options, seed, scheduler=scheduler,
                                n_workers=jobs, bolt_name=bolt.name)
    else:
        if jobs > 1 and len(tasks) > 1:
            pool = _local_pool(bolt_source, options, seed, jobs)
        stream = _run_local(tasks, bolt, options, seed, pool)
    wrap = progress or (lambda it, total: it)
    interval = PARTIAL_WRITE_INTERVAL_S if partial_interval_s is None else partial_interval_s
    done: dict = {}
    left = [len(seq.files) for seq in sequences]
    tracking: dict = {}  # sequence index -> future of its track, in the pool
    last = time.monotonic()
    try:
        for key, est in wrap(stream, len(tasks)):
            done[key] = est
            si = key[0]
            left[si] -= 1
            if pool is not None and left[si] == 0 and _needs_tracking(sequences[si]):
                # The sequence is complete: track it in a worker while files still run,
                # rather than all sequences one after another here at the end.
                res = _assemble_one(sequences[si], si, done, bolt.name)
                tracking[si] = pool.submit(_pool_track, res, increment_scale_N, monotone)
            if on_partial is not None and time.monotonic() - last >= interval \
                    and len(done) < len(tasks):
                on_partial(_assemble(sequences, done, bolt.name))
                last = time.monotonic()

        out = _assemble(sequences, done, bolt.name)
        for si, res in enumerate(out):
            if si in tracking:
                out[si] = res = tracking[si].result()
            elif _needs_tracking(res.sequence):
                track_sequence(res, bolt, options=options, increment_scale_N=increment_scale_N,
                               monotone=monotone)
            if plot_dir is not None and res.track is not None:
                from estimator.app.plots import plot_track

                plot_track(res, track_plot_path(res.sequence, plot_dir))
    finally:
        if pool is not None:
            pool.shutdown(cancel_futures=True)
    return out


def estimate_paths(paths, bolt_source, *, options: EstimateOptions, seed: int = 0,
                   sequence: bool | None = None, jobs: int = 1, progress=None,
                   scheduler=None, plot_dir=None, increment_scale_N=None,
                   monotone: bool = True, partial_csv=None) -> list[SequenceResult]:
    """Estimate recordings and folders of recordings: the one entry point of CLI and service.

    Parameters
    ----------
    paths : sequence of str or path
        Files (several files named together are one sequence, in the order given) and
        folders (a sequence only with a manifest ``step`` column or ``sequence=True``; see
        :mod:`estimator.app.sequences`).
    bolt_source : str, path or BoltConfig
        The bolt type: shipped name, config path or config.
    options : EstimateOptions
        Pipeline options.
    seed : int
        Base seed (each file's stream comes from it and the file's name).
    sequence : bool or None
        None: the rules above. True: folders without steps are sequences too. False: every
        file is independent (no tracking).
    jobs : int
        Local worker processes, or Dask workers with ``scheduler="local"``.
    progress : callable, optional
        ``progress(iterable, total) -> iterable`` progress-bar wrapper.
    scheduler : str, optional
        Dask scheduler address or ``"local"`` (see :func:`run_sequences`).
    plot_dir : path, optional
        Folder for spectrum and track plots (PNG).
    increment_scale_N : float, optional
        Tracker increment scale, N.
    monotone : bool
        Tightening-only tracker prior.
    partial_csv : path, optional
        Rewrite this CSV atomically with the rows finished so far while the batch runs (the
        caller writes the final table). It must not be one of the inputs.

    Returns
    -------
    list of SequenceResult
        Feed to :func:`results_table`, :func:`results_json`.

    Raises
    ------
    BoltTensionError
        For a missing path, a folder without recordings, a bad manifest, an unknown bolt,
        an unreachable scheduler, or a ``partial_csv`` that is an input.
    """
    sequences = discover_sequences(paths, sequences=sequence)
    on_partial = None
    if partial_csv is not None:
        from estimator.atomic import guard_not_input

        guard_not_input(partial_csv, [f for s in sequences for f in s.files],
                        error=BoltTensionError)

        def on_partial(results):
            """Rewrite the partial CSV with the rows finished so far."""
            write_results_csv(results_table(results), partial_csv)
    return run_sequences(sequences, bolt_source, options=options, seed=seed, jobs=jobs,
                         plot_dir=plot_dir, progress=progress,
                         increment_scale_N=increment_scale_N, monotone=monotone,
                         scheduler=scheduler, on_partial=on_partial)
