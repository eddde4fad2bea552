"""The Dask backend of a batch: the same per-file work on a ``dask.distributed`` cluster.

``estimate-tension FOLDER --bolt NAME --scheduler tcp://host:8786`` (an existing scheduler) or
``--scheduler local`` (a :class:`distributed.LocalCluster` on this machine).

- **Unit of work.** One task per file (read, identify, invert), the same function as the local
  backends (:func:`estimator.app.batch.run_file_task`); tracking runs on the client on each
  sequence's finished estimates, so a sequence's track is whole and the results CSV is the
  one of ``--jobs 1``, row for row. Seeds come from the file's name and the options.
- **What travels.** A task holds the file's absolute path, its display name and the options,
  never samples: the workers must see the same filesystem (a shared mount) and run the same
  package version, which is checked on connecting.
- **Faults.** A worker that dies loses nothing: the scheduler reruns its tasks on another
  worker (``retries=`` covers errors raised outside the file's own work). A file that fails
  for a reason of its own is an error row from the worker, never a retry. A task that kills
  worker after worker becomes an error row naming the file.
- An unreachable scheduler is a :class:`~estimator.exceptions.BoltTensionError` naming the
  address, after a short timeout.
"""

from __future__ import annotations

import logging
import uuid
import warnings
from collections.abc import Iterator

from estimator.exceptions import BoltTensionError

__all__ = ["CONNECT_TIMEOUT_S", "WORKER_WAIT_S", "TASK_RETRIES", "connect", "run_on_cluster"]

logger = logging.getLogger(__name__)

#: Seconds to wait for a scheduler before giving up with a one-line error.
CONNECT_TIMEOUT_S = 5.0
#: Seconds to wait for the first worker of a scheduler that has none yet.
WORKER_WAIT_S = 60.0
#: Retries of a task that raised outside the file's own work (e.g. a lost connection).
TASK_RETRIES = 2


def _worker_version() -> str:
    """The package version a worker runs (compared with the client's)."""
    import estimator

    return estimator.__version__


def _cluster_task(task, bolt_source, options, seed):
    """One file on a worker; the bolt is loaded (and cached) once per worker process."""
    from estimator.app.batch import run_file_task
    from estimator.model.bolt import load_bolt

    logging.getLogger("estimator").setLevel(logging.ERROR)
    return run_file_task(task, load_bolt(bolt_source), options, seed)


def connect(scheduler: str, *, n_workers: int | None = None, timeout_s: float | None = None):
    """A Dask client for ``scheduler``, and the local cluster it started (or None).

    Parameters
    ----------
    scheduler : str
        ``"local"`` (start a LocalCluster of ``n_workers`` single-threaded worker processes)
        or a scheduler address such as ``tcp://10.0.0.5:8786``.
    n_workers : int, optional
        Workers of a local cluster (default: the number of cores).
    timeout_s : float, optional
        Seconds to wait for the scheduler (default :data:`CONNECT_TIMEOUT_S`).

    Returns
    -------
    (distributed.Client, distributed.LocalCluster or None)

    Raises
    ------
    BoltTensionError
        When the scheduler cannot be reached, has no worker within ``WORKER_WAIT_S``, or a
        worker runs another version of this package.
    """
    import estimator

    timeout_s = CONNECT_TIMEOUT_S if timeout_s is None else float(timeout_s)
    try:
        from distributed import Client, LocalCluster
    except ImportError:  # pragma: no cover - a dependency of the package
        raise BoltTensionError("--scheduler needs dask.distributed: pip install "
                               "'dask[distributed]'") from None
    if not logger.isEnabledFor(logging.DEBUG):
        # distributed sets its loggers to INFO on import: worker start/stop chatter is not
        # what a batch user asked for (--debug shows it).
        for name in ("distributed", "distributed.nanny", "distributed.scheduler"):
            logging.getLogger(name).setLevel(logging.ERROR)
    cluster = None
    if scheduler == "local":
        with warnings.catch_warnings():  # "port 8787 in use": it takes another, say nothing
            warnings.simplefilter("ignore", UserWarning)
            cluster = LocalCluster(n_workers=n_workers, threads_per_worker=1,
                                   processes=True, dashboard_address=None,
                                   silence_logs=logging.ERROR)
        address = cluster.scheduler_address
    else:
        address = scheduler
    try:
        client = Client(cluster if cluster is not None else address, timeout=timeout_s,
                        set_as_default=False)
    except (OSError, TimeoutError, ValueError) as exc:
        if cluster is not None:
            cluster.close()
        reason = " ".join(str(exc).split()) or type(exc).__name__
        raise BoltTensionError(f"cannot reach the Dask scheduler at {address} within "
                               f"{timeout_s:g} s ({reason})") from None
    try:
        client.wait_for_workers(1, timeout=max(WORKER_WAIT_S, timeout_s))
        versions = client.run(_worker_version)
    except (OSError, TimeoutError) as exc:
        _close(client, cluster)
        raise BoltTensionError(f"the Dask scheduler at {address} has no worker "
                               f"({' '.join(str(exc).split())})") from None
    other = sorted(w for w, v in versions.items() if v != estimator.__version__)
    if other:
        _close(client, cluster)
        raise BoltTensionError(
            f"Dask workers {', '.join(other)} of {address} run bolt-tension "
            f"{versions[other[0]]}, this client {estimator.__version__}: install the same "
            "version on every worker")
    return client, cluster


def _close(client, cluster) -> None:
    """Close the client and the local cluster it started."""
    try:
        client.close()
    finally:
        if cluster is not None:
            cluster.close()


def _error_estimate(task, bolt_name, exc):
    """The error row of a task that did not return (its worker died, or an unexpected error)."""
    from distributed import KilledWorker

    from estimator.app.pipeline import SignalEstimate

    if isinstance(exc, KilledWorker):
        text = f"{task.display}: the Dask workers running this file died repeatedly"
    else:
        text = f"{task.display}: {type(exc).__name__}: {' '.join(str(exc).split())}"
    return SignalEstimate(file=task.display, bolt=bolt_name, status="error", message=text)


def run_on_cluster(tasks, bolt_source, options, seed, *, scheduler: str,
                   n_workers: int | None = None, bolt_name: str = "",
                   timeout_s: float | None = None) -> Iterator[tuple]:
    """Run :class:`~estimator.app.batch.FileTask` s on Dask; yield ``(key, estimate)`` as
    they complete.

    Parameters
    ----------
    tasks : list of FileTask
        The files (absolute paths on the shared filesystem).
    bolt_source : str, path or BoltConfig
        The bolt type (a config path must be visible to the workers).
    options : EstimateOptions
        Pipeline options.
    seed : int
        Base seed.
    scheduler : str
        ``"local"`` or a scheduler address (see :func:`connect`).
    n_workers : int, optional
        Workers of a local cluster.
    bolt_name : str
        Bolt type written into an error row.
    timeout_s : float, optional
        Connection timeout, s (default :data:`CONNECT_TIMEOUT_S`).

    Yields
    ------
    (tuple, SignalEstimate)
        The task's key and its estimate (an error row when the task failed).

    Raises
    ------
    BoltTensionError
        From :func:`connect`.
    """
    client, cluster = connect(scheduler, n_workers=n_workers, timeout_s=timeout_s)
    pending: set = set()
    try:
        from distributed import as_completed

        batch = uuid.uuid4().hex[:12]
        futures = client.map(_cluster_task, tasks, bolt_source=bolt_source, options=options,
                             seed=seed, key=[f"estimate-{batch}-{i}" for i in range(len(tasks))],
                             retries=TASK_RETRIES, pure=False)
        by_key = {f.key: t for f, t in zip(futures, tasks, strict=True)}
        pending = set(futures)
        for fut in as_completed(futures, loop=client.loop):
            task = by_key[fut.key]
            if fut.status == "finished":
                est = fut.result()
            else:
                est = _error_estimate(task, bolt_name, fut.exception())
                logger.debug("task %s failed", task.display, exc_info=fut.exception())
            pending.discard(fut)
            fut.release()  # the client holds each result once, in the batch
            yield task.key, est
    finally:
        if pending:
            client.cancel(list(pending))
        _close(client, cluster)
