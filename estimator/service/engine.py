"""The numerical work of the service; runs in the ``--workers`` processes.

Everything here is a plain module-level function of picklable arguments, so that it runs in
a :class:`concurrent.futures.ProcessPoolExecutor` worker (or, in tests, a thread). The event
loop of the server never does numerical work.

The results are exactly those of ``estimate-tension --json`` (and the batch CSV): the per-file
work (``run_file_task``, whose random stream comes from the seed and the file's display name),
the tracking (``track_sequence``), the JSON (``results_json``) and the CSV (``results_table``,
``write_results_csv``) all come from :mod:`estimator.app.batch`; nothing is re-implemented
here. The one adapter, :func:`_run_sequences`, stands in for ``batch.estimate_paths`` only
because that takes its display names from the paths, and an uploaded name never becomes a
path here; it goes once ``estimate_paths`` accepts the names.
"""

from __future__ import annotations

import json
import logging
import os
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from estimator.constants import N_PER_KN

__all__ = ["Upload", "RunParams", "init_worker", "estimate_uploads", "run_job"]

logger = logging.getLogger(__name__)

_BOLTS: dict = {}
SPECTRUM_POINTS = 1200
DENSITY_BINS = 60


@dataclass(frozen=True)
class Upload:
    """A stored recording: ``path`` on disk, display ``name`` (the ``file`` of the result)."""

    path: str
    name: str
    sha256: str | None = None


@dataclass(frozen=True)
class RunParams:
    """What the CLI options of ``estimate-tension`` say, for one request.

    Attributes
    ----------
    bolt_source : str
        A shipped bolt name or the path of a config YAML.
    method, inversion : str
        Identification method; ``"emcee"`` or ``"grid"`` (``auto`` resolved by the caller).
    use_damping, use_higher_modes : bool
        ``--no-damping`` and ``--lowest-mode-only`` negated.
    prior_kN : (float, float) or None
        Gaussian prior (mean, std), kN.
    channel, force_channel : int or str or None
        Channels of the recording.
    fs_hz : float or None
        Sampling rate (Hz) for CSV files without one.
    seed : int
        Random seed.
    sequence : bool
        Several files are one tightening sequence, in the order given.
    increment_kN : float or None
        Tracker increment scale, kN.
    monotone : bool
        Tightening-only tracker prior.
    """

    bolt_source: str
    method: str = "auto"
    inversion: str = "emcee"
    use_damping: bool = True
    use_higher_modes: bool = True
    prior_kN: tuple[float, float] | None = None
    channel: int | str | None = None
    force_channel: int | str | None = None
    fs_hz: float | None = None
    seed: int = 0
    sequence: bool = False
    increment_kN: float | None = None
    monotone: bool = True

    def options(self):
        """The pipeline options of these parameters.

        Returns
        -------
        estimator.app.pipeline.EstimateOptions
            Method, inversion, damping and higher-mode use, prior (kN), channels, fs (Hz).
        """
        from estimator.app.pipeline import EstimateOptions

        return EstimateOptions(method=self.method, inversion=self.inversion,
                               use_damping=self.use_damping,
                               use_higher_modes=self.use_higher_modes,
                               prior_kN=self.prior_kN, channel=self.channel,
                               force_channel=self.force_channel, fs_hz=self.fs_hz)


def init_worker(bolt_sources=()) -> None:
    """Process initializer: quiet library logging, one BLAS thread, bolts loaded and warm.

    Parameters
    ----------
    bolt_sources : iterable of str, optional
        Shipped bolt names or config YAML paths to load (surrogates built) in this process; a
        bolt that fails to load is logged as a warning and skipped, never raised.
    """
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(var, "1")
    logging.getLogger("estimator").setLevel(logging.ERROR)
    for src in bolt_sources:
        try:
            _bolt(src)
        except Exception as exc:  # a bad extra config must not stop the workers
            logger.warning("bolt %s not preloaded: %s", src, exc)


def _bolt(source: str):
    """The bolt of a config source, loaded once per worker with its surrogate built."""
    bolt = _BOLTS.get(source)
    if bolt is None:
        from estimator.model.bolt import load_bolt

        bolt = load_bolt(source)
        bolt.surrogate()
        _BOLTS[source] = bolt
    return bolt


def _json_text(payload) -> str:
    """Strict JSON text of ``results_json`` data (NaN already None), as the CLI prints it."""
    return json.dumps(payload, allow_nan=False)


def _run_sequences(sequences, names, params: RunParams, progress=None, scheduler=None):
    """Adapter over :mod:`estimator.app.batch` with display names that are not paths.

    It does what :func:`estimator.app.batch.run_sequences` does (the same
    :func:`~estimator.app.batch.run_file_task` per file, so the same random stream for the
    same name and seed; the same assembly and tracker), with ``names[path]`` as each file's
    reported name: in this process, or on the Dask cluster at ``scheduler`` (the
    workers must see the data dir at the same path). Returns the results and the page's plot
    data of each file by name (in this process only).
    """
    from estimator.app import batch
    from estimator.app.pipeline import SignalEstimate

    bolt = _bolt(params.bolt_source)
    options = params.options()
    tasks = [batch.FileTask((si, fi), str(Path(path).resolve()), names[str(path)])
             for si, seq in enumerate(sequences) for fi, path in enumerate(seq.files)]
    by_key = {t.key: t for t in tasks}
    done, plots = {}, {}
    if scheduler is not None:
        from estimator.app.cluster import run_on_cluster

        stream = run_on_cluster(tasks, params.bolt_source, options, params.seed,
                                scheduler=scheduler, bolt_name=bolt.name)
    else:
        # In this process: keep each recording for the page's spectrum (no second read).
        stream = ((t.key, batch.run_file_task(t, bolt, options, params.seed,
                                              keep_recording=True)) for t in tasks)
    for i, (key, est) in enumerate(stream):
        task = by_key[key]
        _hide_path(est, task.path, task.display)
        if scheduler is None:
            plots[task.display] = plot_data(est, task.path, options)
        est.recording = None
        done[key] = est
        if progress is not None:
            progress(i + 1, len(tasks))
    out = []
    for si, seq in enumerate(sequences):  # as batch.run_sequences assembles its results
        ests = []
        for fi, step in enumerate(seq.steps):
            est = done[(si, fi)]
            est.step = step
            ests.append(est)
        for path in seq.missing:
            name = names.get(str(path), Path(path).name)
            ests.append(SignalEstimate(file=name, bolt=bolt.name, status="error",
                                       message=f"{name}: listed in the manifest but missing"))
        res = batch.SequenceResult(seq, ests)
        if seq.tracked and len(seq.files) > 1:
            batch.track_sequence(res, bolt, options=options, monotone=params.monotone,
                                 increment_scale_N=(params.increment_kN * N_PER_KN
                                                    if params.increment_kN else None))
        out.append(res)
    return out, plots


def _hide_path(est, path: str, name: str) -> None:
    """Error and warning texts name the upload, never the server's storage path."""
    est.message = est.message.replace(path, name)
    est.warnings = [w.replace(path, name) for w in est.warnings]


def plot_data(est, path: str, options) -> dict | None:
    """What the page draws for one estimate: the spectrum (dB re max, peak-preserving
    reduction to ~1200 points, :func:`estimator.app.plots.spectrum_view`), the identified
    modes, the model band of mode 1 and the tension posterior as a density (kN).

    Parameters
    ----------
    est : SignalEstimate
        The estimate of one recording (:mod:`estimator.app.pipeline`).
    path : str
        The stored recording, read again for the spectrum when ``est.recording`` is None.
    options : EstimateOptions
        Channel options and sampling rate (``fs_hz``, Hz) used to read the recording.

    Returns
    -------
    dict or None
        ``spectrum`` (``frequency_hz``, Hz; ``db``, dB re max), ``band_hz`` ([low, high],
        Hz), ``modes`` (``frequency_hz``, Hz; ``damping_ratio``, dimensionless; ``snr_db``,
        dB; ``bending_mode``, the mode number it was used as, or None) and ``density``
        (``tension_kN``, kN; ``density_per_kN``, 1/kN; None without a spread of samples).
        None when the estimate failed or the recording cannot be read again (logged).
    """
    if not est.ok:
        return None
    from estimator.app.plots import spectrum_view
    from estimator.signal.recording import read_recording

    lo, hi = est.band_hz
    try:  # a batch result has dropped its recording: read it again (a few ms)
        rec = est.recording
        if rec is None:
            rec = read_recording(Path(path), channel=options.channel,
                                 force_channel=options.force_channel, fs_hz=options.fs_hz)
        view = spectrum_view(rec.samples, rec.fs_hz, est.band_hz,
                             [m.frequency_hz for m in est.identification],
                             max_points=SPECTRUM_POINTS, padding=2)
    except (OSError, ValueError) as exc:  # a plot never costs the result
        logger.warning("%s: no spectrum for the page (%s)", est.file, exc)
        return None
    used = {round(x.frequency_hz, 6): x.mode for x in est.measurements}
    modes = [{"frequency_hz": float(md.frequency_hz), "damping_ratio": float(md.damping_ratio),
              "snr_db": float(md.snr_db),
              "bending_mode": used.get(round(md.frequency_hz, 6))}
             for md in est.identification]
    samples = np.asarray(est.posterior.samples_N, dtype=float) / N_PER_KN
    samples = samples[np.isfinite(samples)]
    density = None
    if samples.size > 1 and np.ptp(samples) > 0:
        hist, edges = np.histogram(samples, bins=DENSITY_BINS, density=True)
        density = {"tension_kN": ((edges[:-1] + edges[1:]) / 2).round(5).tolist(),
                   "density_per_kN": hist.round(6).tolist()}
    return {"spectrum": {"frequency_hz": view.frequency_hz.round(3).tolist(),
                         "db": view.level_db.round(2).tolist()},
            "band_hz": [float(lo), float(hi)], "modes": modes, "density": density}


def _rows(payload, plots, shas) -> list[dict]:
    """Store rows (name, sha256, result, plot) of each file's JSON object."""
    items = payload if isinstance(payload, list) else [payload]
    return [{"name": it.get("file"), "sha256": shas.get(it.get("file")), "result": it,
             "plot": plots.get(it.get("file"))} for it in items]


def _upload_sequences(uploads: list[Upload], sequence: bool):
    """Uploaded files as the CLI groups named files: one tracked sequence in the
    order given with ``sequence``, else independent files."""
    from estimator.app.batch import SignalSequence

    paths = [Path(u.path) for u in uploads]
    if sequence and len(uploads) > 1:
        return [SignalSequence("files", paths, list(range(1, len(paths) + 1)))]
    name = "files" if len(uploads) > 1 else Path(uploads[0].name).stem
    return [SignalSequence(name, paths, [None] * len(paths), tracked=False)]


def estimate_uploads(uploads: list[Upload], params: RunParams) -> dict:
    """Estimate uploaded recordings, as ``estimate-tension FILES --json`` does.

    Several files are one sequence only with ``params.sequence``; otherwise each
    file is estimated on its own.

    Parameters
    ----------
    uploads : list of Upload
        Stored recordings (``path``) and their display names (``name``, the ``file`` of the
        result), with their ``sha256``.
    params : RunParams
        The CLI options of the request (prior and increment in kN, ``fs_hz`` in Hz).

    Returns
    -------
    dict
        ``json``: the JSON text the CLI prints; ``rows``: one dict per file (``name``,
        ``sha256``, ``result``, ``plot``) for the store; ``compute_s``: the time spent here, s.

    Raises
    ------
    ConfigError
        ``params.bolt_source`` is neither a shipped bolt nor a valid config YAML
        (:func:`estimator.model.bolt.load_bolt`). A recording that fails is a result with
        status ``error``, not an exception.
    """
    from estimator.app.batch import results_json

    t0 = time.perf_counter()
    names = {u.path: u.name for u in uploads}
    results, plots = _run_sequences(_upload_sequences(uploads, params.sequence), names, params)
    text = _json_text(results_json(results))
    return {"json": text, "rows": _rows(json.loads(text), plots,
                                        {u.name: u.sha256 for u in uploads}),
            "compute_s": time.perf_counter() - t0}


def _sha256(path) -> str:
    """Hex SHA-256 of a file's bytes, read in 1 MiB blocks."""
    import hashlib

    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def run_job(job_id: str, db_path: str, kind: str, inputs: list, root: str,
            params: RunParams, scheduler: str | None = None) -> dict:
    """Run a batch job and write its ``results.csv`` beside its inputs.

    Parameters
    ----------
    job_id : str
        The job's id; its progress is written to the store as files finish.
    db_path : str
        The store's SQLite file.
    kind : str
        ``"zip"``: ``root`` is the checked extraction of a campaign folder, estimated as
        ``estimate-tension FOLDER`` does (folders follow the batch rules); ``"files"``:
        ``inputs`` are ``[path, name, sha256]`` triples.
    inputs : list
        The stored uploads (``"files"`` jobs).
    root : str
        The extraction folder (``"zip"`` jobs); ``results.csv`` goes beside it.
    params : RunParams
        The run's parameters.
    scheduler : str, optional
        Dask scheduler address: the files run there (``--scheduler`` of the server).

    Returns
    -------
    dict
        ``rows`` (store rows: each file's JSON object, tensions in kN) and ``total`` (the
        number of files).
    """
    from estimator.app.batch import (
        discover_sequences,
        results_json,
        results_table,
        write_results_csv,
    )
    from estimator.service.store import set_job_progress

    root_path = Path(root)
    if kind == "zip":
        entries = sorted(root_path.iterdir())
        folders = [p for p in entries if p.is_dir()]
        given = folders if folders and len(folders) == len(entries) else [root_path]
        seqs = discover_sequences([str(p) for p in given],
                                  sequences=True if params.sequence else None)
        names = {str(f): os.path.relpath(f, root_path)
                 for s in seqs for f in [*s.files, *s.missing]}
        shas = {names[str(f)]: _sha256(f) for s in seqs for f in s.files}
    else:
        ups = [Upload(*item) for item in inputs]
        names = {u.path: u.name for u in ups}
        shas = {u.name: u.sha256 for u in ups}
        seqs = _upload_sequences(ups, params.sequence)

    def progress(done, total):
        set_job_progress(db_path, job_id, done, total)

    progress(0, sum(len(s.files) for s in seqs))  # a worker has it: running
    results, _ = _run_sequences(seqs, names, params, progress=progress, scheduler=scheduler)
    write_results_csv(results_table(results), root_path.parent / "results.csv")
    rows = _rows(json.loads(_json_text(results_json(results))), {}, shas)
    return {"rows": rows, "total": sum(len(s.files) for s in seqs)}
