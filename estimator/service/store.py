"""SQLite persistence of the service: stored inputs, every estimate, and the jobs.

Layout of ``--data-dir``::

    DIR/service.sqlite3      this database (WAL mode: worker processes update job progress)
    DIR/inputs/<sha256><ext> every uploaded recording, content-addressed (kept for recomputing)
    DIR/jobs/<id>/           a job's inputs (``files/`` or the checked ``unzipped/`` tree) and
                             its ``results.csv``
    DIR/configs/*.yaml       extra bolt configs served beside the shipped ones

Uploaded names are stored as data (columns), never used as paths.
"""

from __future__ import annotations

import json
import sqlite3
import threading
import time
from pathlib import Path

from estimator.exceptions import ArgumentError

__all__ = ["Store", "JOB_STATES"]

JOB_STATES = ("queued", "running", "done", "failed")

_SCHEMA = """
CREATE TABLE IF NOT EXISTS inputs (
    sha256 TEXT PRIMARY KEY, size_bytes INTEGER NOT NULL, ext TEXT NOT NULL,
    created REAL NOT NULL);
CREATE TABLE IF NOT EXISTS results (
    id INTEGER PRIMARY KEY AUTOINCREMENT, created REAL NOT NULL, sha256 TEXT, name TEXT,
    bolt TEXT NOT NULL, options TEXT NOT NULL, status TEXT, model_check TEXT,
    job_id TEXT, result TEXT NOT NULL, plot TEXT);
CREATE INDEX IF NOT EXISTS results_bolt ON results (bolt, id);
CREATE INDEX IF NOT EXISTS results_created ON results (created);
CREATE TABLE IF NOT EXISTS jobs (
    id TEXT PRIMARY KEY, created REAL NOT NULL, updated REAL NOT NULL, status TEXT NOT NULL,
    bolt TEXT NOT NULL, options TEXT NOT NULL, kind TEXT NOT NULL, inputs TEXT NOT NULL,
    done INTEGER NOT NULL DEFAULT 0, total INTEGER NOT NULL DEFAULT 0, error TEXT);
"""


def connect(db_path: str | Path) -> sqlite3.Connection:
    """A connection with the settings every user of the database shares.

    Parameters
    ----------
    db_path : str or Path
        The SQLite database file.

    Returns
    -------
    sqlite3.Connection
        Rows as :class:`sqlite3.Row`, WAL journal, a 30 s busy timeout, usable from any
        thread.
    """
    conn = sqlite3.connect(str(db_path), timeout=30.0, check_same_thread=False)
    conn.row_factory = sqlite3.Row
    conn.execute("PRAGMA journal_mode=WAL")
    conn.execute("PRAGMA synchronous=NORMAL")
    return conn


def set_job_progress(db_path: str | Path, job_id: str, done: int, total: int) -> None:
    """Update a job's progress and mark it running (called from the worker that runs it,
    with its own connection).

    Parameters
    ----------
    db_path : str or Path
        The SQLite database file.
    job_id : str
        The job's id.
    done, total : int
        Files estimated so far, and files in the job.
    """
    conn = connect(db_path)
    try:
        with conn:
            conn.execute("UPDATE jobs SET status='running', done=?, total=?, updated=? "
                         "WHERE id=?", (int(done), int(total), time.time(), job_id))
    finally:
        conn.close()


class Store:
    """The service's database and its folders under ``data_dir``."""

    def __init__(self, data_dir: str | Path):
        self.root = Path(data_dir).resolve()
        self.inputs_dir = self.root / "inputs"
        self.jobs_dir = self.root / "jobs"
        self.configs_dir = self.root / "configs"
        self.tmp_dir = self.root / "tmp"
        for d in (self.inputs_dir, self.jobs_dir, self.configs_dir, self.tmp_dir):
            d.mkdir(parents=True, exist_ok=True)
        self.db_path = self.root / "service.sqlite3"
        self._lock = threading.Lock()
        self._conn = connect(self.db_path)
        with self._lock, self._conn:
            self._conn.executescript(_SCHEMA)

    def close(self) -> None:
        """Close the database connection."""
        with self._lock:
            self._conn.close()

    # --- inputs --------------------------------------------------------------------------
    def input_path(self, sha256: str, ext: str) -> Path:
        """Where an input with this content hash and (validated) extension is kept.

        Parameters
        ----------
        sha256 : str
            Hex SHA-256 of the file's bytes.
        ext : str
            Its extension, dot included (``".wav"``), already checked against the readers.

        Returns
        -------
        pathlib.Path
            ``inputs/<sha256><ext>`` under the data folder.
        """
        return self.inputs_dir / f"{sha256}{ext}"

    def add_input(self, sha256: str, size_bytes: int, ext: str) -> None:
        """Record a stored input file (once per content hash).

        Parameters
        ----------
        sha256 : str
            Hex SHA-256 of the file's bytes.
        size_bytes : int
            Its size, bytes.
        ext : str
            Its extension, dot included.
        """
        with self._lock, self._conn:
            self._conn.execute("INSERT OR IGNORE INTO inputs VALUES (?, ?, ?, ?)",
                               (sha256, int(size_bytes), ext, time.time()))

    # --- results -------------------------------------------------------------------------
    def add_results(self, rows: list[dict], *, bolt: str, options: dict,
                    job_id: str | None = None) -> list[int]:
        """Store one row per estimated file.

        Parameters
        ----------
        rows : list of dict
            Each holds ``sha256``, ``name``, ``result`` (the file's JSON object, as the CLI
            prints it; tensions in kN) and optionally ``plot`` (spectrum and density for the
            page).
        bolt : str
            The bolt type's name.
        options : dict
            The run's public options (JSON-ready).
        job_id : str, optional
            The job that produced them, None for a synchronous estimate.

        Returns
        -------
        list of int
            The new result ids, in the order of ``rows``.
        """
        now = time.time()
        ids = []
        with self._lock, self._conn:
            for row in rows:
                res = row["result"]
                check = res.get("model_check")
                cur = self._conn.execute(
                    "INSERT INTO results (created, sha256, name, bolt, options, status, "
                    "model_check, job_id, result, plot) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
                    (now, row.get("sha256"), row.get("name"), bolt, json.dumps(options),
                     res.get("status"), check.get("status") if isinstance(check, dict) else None,
                     job_id, json.dumps(res), json.dumps(row.get("plot"))))
                ids.append(int(cur.lastrowid))
        return ids

    @staticmethod
    def _result_record(r: sqlite3.Row, with_plot: bool = False) -> dict:
        """A results row as the API's JSON object (the plot data only when asked)."""
        out = {"id": r["id"], "time": _iso(r["created"]), "name": r["name"],
               "sha256": r["sha256"], "bolt": r["bolt"], "options": json.loads(r["options"]),
               "status": r["status"], "model_check": r["model_check"], "job_id": r["job_id"],
               "result": json.loads(r["result"])}
        if with_plot:
            out["plot"] = json.loads(r["plot"]) if r["plot"] else None
        return out

    def list_results(self, *, limit: int = 50, bolt: str | None = None,
                     since: float | None = None) -> list[dict]:
        """Stored results, newest first.

        Parameters
        ----------
        limit : int
            At most this many.
        bolt : str, optional
            Only this bolt type's.
        since : float, optional
            Only those stored at or after this Unix time (s).

        Returns
        -------
        list of dict
            Result records (``id, time, name, sha256, bolt, options, status, model_check,
            job_id, result``), without plot data.
        """
        sql, args = "SELECT * FROM results WHERE 1=1", []
        if bolt is not None:
            sql += " AND bolt = ?"
            args.append(bolt)
        if since is not None:
            sql += " AND created >= ?"
            args.append(since)
        sql += " ORDER BY id DESC LIMIT ?"
        args.append(int(limit))
        with self._lock:
            rows = self._conn.execute(sql, args).fetchall()
        return [self._result_record(r) for r in rows]

    def get_result(self, result_id: int) -> dict | None:
        """One stored result with its plot data.

        Parameters
        ----------
        result_id : int
            Its id.

        Returns
        -------
        dict or None
            The record as :meth:`list_results` gives it plus ``plot``; None if unknown.
        """
        with self._lock:
            r = self._conn.execute("SELECT * FROM results WHERE id=?", (result_id,)).fetchone()
        return None if r is None else self._result_record(r, with_plot=True)

    def count_results(self) -> int:
        """Number of stored results.

        Returns
        -------
        int
            Rows in the results table.
        """
        with self._lock:
            return int(self._conn.execute("SELECT COUNT(*) FROM results").fetchone()[0])

    # --- jobs ----------------------------------------------------------------------------
    def add_job(self, job_id: str, *, bolt: str, options: dict, kind: str, inputs: list,
                total: int) -> None:
        """Record a new job, status ``queued``.

        Parameters
        ----------
        job_id : str
            Its id.
        bolt : str
            The bolt type's name.
        options : dict
            The run's options (JSON-ready).
        kind : str
            ``"files"`` (uploaded recordings) or ``"zip"`` (an uploaded archive).
        inputs : list
            The stored inputs (JSON-ready).
        total : int
            Number of files it will estimate.
        """
        now = time.time()
        with self._lock, self._conn:
            self._conn.execute(
                "INSERT INTO jobs (id, created, updated, status, bolt, options, kind, inputs, "
                "done, total) VALUES (?, ?, ?, 'queued', ?, ?, ?, ?, 0, ?)",
                (job_id, now, now, bolt, json.dumps(options), kind, json.dumps(inputs), total))

    def job(self, job_id: str) -> dict | None:
        """A job's state.

        Parameters
        ----------
        job_id : str
            Its id.

        Returns
        -------
        dict or None
            ``id, status, bolt, options, kind, inputs, done, total, error, created,
            updated`` (ISO times, UTC); None if unknown.
        """
        with self._lock:
            r = self._conn.execute("SELECT * FROM jobs WHERE id=?", (job_id,)).fetchone()
        if r is None:
            return None
        return {"id": r["id"], "status": r["status"], "bolt": r["bolt"],
                "options": json.loads(r["options"]), "kind": r["kind"],
                "inputs": json.loads(r["inputs"]), "done": r["done"], "total": r["total"],
                "error": r["error"], "created": _iso(r["created"]),
                "updated": _iso(r["updated"])}

    def set_job_status(self, job_id: str, status: str, error: str | None = None,
                       done: int | None = None) -> None:
        """Update a job's status, error message and progress.

        Parameters
        ----------
        job_id : str
            Its id.
        status : {"queued", "running", "done", "failed"}
            The new status.
        error : str, optional
            The failure's one-line message.
        done : int, optional
            Files finished so far; unchanged when None.

        Raises
        ------
        ArgumentError
            For a status not in :data:`JOB_STATES`.
        """
        if status not in JOB_STATES:
            raise ArgumentError(f"job status must be one of {JOB_STATES}, got {status!r}")
        with self._lock, self._conn:
            if done is None:
                self._conn.execute("UPDATE jobs SET status=?, error=?, updated=? WHERE id=?",
                                   (status, error, time.time(), job_id))
            else:
                self._conn.execute(
                    "UPDATE jobs SET status=?, error=?, done=?, updated=? WHERE id=?",
                    (status, error, done, time.time(), job_id))

    def unfinished_jobs(self) -> list[str]:
        """Ids of the jobs a previous run left queued or running, oldest first.

        Returns
        -------
        list of str
            Job ids.
        """
        with self._lock:
            rows = self._conn.execute("SELECT id FROM jobs WHERE status IN ('queued', "
                                      "'running') ORDER BY created").fetchall()
        return [r["id"] for r in rows]

    def delete_job_results(self, job_id: str) -> None:
        """Delete the results a job stored (before it is run again).

        Parameters
        ----------
        job_id : str
            Its id.
        """
        with self._lock, self._conn:
            self._conn.execute("DELETE FROM results WHERE job_id=?", (job_id,))


def _iso(t: float) -> str:
    """Unix time (s) as ISO 8601 UTC with milliseconds (``2026-01-02T03:04:05.678Z``)."""
    return time.strftime("%Y-%m-%dT%H:%M:%S", time.gmtime(t)) + f".{int(t % 1 * 1000):03d}Z"
