"""Training data for calibrating a bolt type: measured (tension, frequency, damping) points.

Two forms are read:

- a CSV with columns ``tension_kN, frequency_hz, damping_ratio`` and optional ``test``,
  ``hit`` (one row per measurement of the bolt's lowest bending mode; lines starting
  with ``#`` are comments; other columns are ignored);
- a folder of tap recordings with a ``manifest.csv`` holding at least ``file`` and
  ``tension_kN`` (optional ``test``, ``hit``; other columns, e.g. the true frequencies of a
  synthetic set, are ignored). Each recording is read with
  :func:`estimator.signal.recording.read_recording` and its modes identified with
  :func:`estimator.signal.modal.identify`; the bolt's lowest bending mode is picked inside the
  band the bolt model predicts (:func:`estimator.signal.modal.select_bolt_mode`).

Bad data raise :class:`~estimator.exceptions.CalibrationError` naming the file, the row
(line number in the file, 1-based) and the column.
"""

from __future__ import annotations

import csv
import hashlib
import logging
import math
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from estimator.exceptions import CalibrationError, IdentificationError, SignalError

__all__ = ["TrainingData", "read_training_csv", "read_training_folder",
           "load_training_data", "MANIFEST_NAME"]

log = logging.getLogger(__name__)

REQUIRED_COLUMNS = ("tension_kN", "frequency_hz", "damping_ratio")
MANIFEST_NAME = "manifest.csv"


@dataclass(frozen=True)
class TrainingData:
    """Measured lowest-mode frequency and damping of one bolt type at known tensions.

    Attributes
    ----------
    tension_N : ndarray, shape (n,)
        Known tension (N), >= 0.
    frequency_hz : ndarray, shape (n,)
        Measured natural frequency of the lowest bending mode (Hz), > 0.
    damping_ratio : ndarray, shape (n,)
        Measured damping ratio (dimensionless), > 0.
    test : ndarray of str, shape (n,)
        Test (tightening sequence) label of each point; ``"1"`` when not given.
    hit : ndarray of str, shape (n,)
        Hit label; ``""`` when not given.
    source : Path or None
        The CSV file or the recordings folder.
    sha256 : str
        SHA-256 of the CSV file, or of the manifest plus every recording (hex).
    kind : str
        ``"csv"``, ``"recordings"`` or ``"arrays"``.
    rows : ndarray of int, shape (n,)
        Line number of each point in its file (for error messages), 0 when unknown.
    """

    tension_N: np.ndarray
    frequency_hz: np.ndarray
    damping_ratio: np.ndarray
    test: np.ndarray
    hit: np.ndarray
    source: Path | None = None
    sha256: str = ""
    kind: str = "arrays"
    rows: np.ndarray = field(default=None, repr=False)

    def __post_init__(self):
        n = np.size(self.tension_N)
        for name in ("tension_N", "frequency_hz", "damping_ratio"):
            object.__setattr__(self, name, np.asarray(getattr(self, name), dtype=float).ravel())
        for name, default in (("test", "1"), ("hit", "")):
            val = getattr(self, name)
            arr = np.full(n, default, dtype=object) if val is None else np.asarray(val, object)
            object.__setattr__(self, name, arr.astype(str))
        rows = np.zeros(n, int) if self.rows is None else np.asarray(self.rows, int)
        object.__setattr__(self, "rows", rows)
        if not (self.frequency_hz.size == self.damping_ratio.size == n == self.test.size
                == self.hit.size == rows.size):
            raise CalibrationError(f"{self._where()}: tension, frequency, damping, test and "
                                   "hit must have the same length")

    def _where(self) -> str:
        return str(self.source) if self.source is not None else "<training data>"

    @property
    def n_points(self) -> int:
        return int(self.tension_N.size)

    @property
    def tests(self) -> list[str]:
        """The distinct test labels in order of appearance."""
        return list(dict.fromkeys(self.test.tolist()))

    @classmethod
    def from_arrays(cls, tension_N, frequency_hz, damping_ratio, test=None, hit=None
                    ) -> TrainingData:
        """Training data from arrays (tension in N, frequency in Hz, damping ratio), checked."""
        data = cls(tension_N, frequency_hz, damping_ratio, test, hit)
        data.check()
        return data

    def check(self, n_free: int = 0) -> None:
        """Validate the values; raise :class:`CalibrationError` naming file, row and column.

        Parameters
        ----------
        n_free : int
            Number of free parameters the fit will estimate; fewer points is an error.
        """
        where = self._where()
        for col, arr, strict in (("tension_kN", self.tension_N, False),
                                 ("frequency_hz", self.frequency_hz, True),
                                 ("damping_ratio", self.damping_ratio, True)):
            bad = ~np.isfinite(arr) | ((arr <= 0) if strict else (arr < 0))
            if bad.any():
                i = int(np.argmax(bad))
                val = arr[i] / (1e3 if col == "tension_kN" else 1)
                what = ("negative tension" if col == "tension_kN" and val < 0 else
                        "must be > 0" if strict else "must be finite")
                raise CalibrationError(f"{where}: row {self._row(i)}: column '{col}': "
                                       f"{val!r} ({what})")
        if self.n_points == 0:
            raise CalibrationError(f"{where}: no data rows")
        if n_free and self.n_points < n_free:
            raise CalibrationError(f"{where}: {self.n_points} data rows but {n_free} free "
                                   "parameters; need at least as many points as parameters")
        if np.ptp(self.tension_N) == 0:
            raise CalibrationError(f"{where}: column 'tension_kN': every tension is the same "
                                   f"({self.tension_N[0] / 1e3:g} kN); the fit needs a range "
                                   "of tensions")

    def _row(self, i: int) -> int | str:
        return int(self.rows[i]) if self.rows[i] else i + 1

    def to_pandas(self):
        """One row per point: tension_kN, frequency_hz, damping_ratio, test, hit."""
        import pandas as pd

        return pd.DataFrame({"tension_kN": self.tension_N / 1e3,
                             "frequency_hz": self.frequency_hz,
                             "damping_ratio": self.damping_ratio,
                             "test": self.test, "hit": self.hit})


def _sha256_file(path: Path, h=None):
    h = h or hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h


def _read_csv_rows(path: Path, required: tuple[str, ...]):
    """(header, [(line_number, {column: text})]) of a CSV with ``#`` comment lines."""
    try:
        text = path.read_text(encoding="utf-8-sig")
    except FileNotFoundError:
        raise CalibrationError(f"{path}: training data file not found") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise CalibrationError(f"{path}: cannot read training data ({exc})") from None
    lines = [(i + 1, line) for i, line in enumerate(text.splitlines())
             if line.strip() and not line.lstrip().startswith("#")]
    if not lines:
        raise CalibrationError(f"{path}: no header row (expected columns "
                               f"{', '.join(required)})")
    reader = csv.reader([line for _, line in lines], skipinitialspace=True)
    parsed = list(reader)
    header = [h.strip() for h in parsed[0]]
    missing = [c for c in required if c not in header]
    if missing:
        raise CalibrationError(f"{path}: row {lines[0][0]}: missing column '{missing[0]}' "
                               f"(header has: {', '.join(header)}; required: "
                               f"{', '.join(required)})")
    rows = []
    for (lineno, _), cells in zip(lines[1:], parsed[1:], strict=True):
        if len(cells) != len(header):
            raise CalibrationError(f"{path}: row {lineno}: expected {len(header)} columns, "
                                   f"got {len(cells)}")
        rows.append((lineno, dict(zip(header, (c.strip() for c in cells), strict=True))))
    return header, rows


def _number(text: str, path: Path, lineno: int, column: str) -> float:
    try:
        val = float(text)
    except ValueError:
        raise CalibrationError(f"{path}: row {lineno}: column '{column}': {text!r} is not "
                               "a number") from None
    if not math.isfinite(val):
        raise CalibrationError(f"{path}: row {lineno}: column '{column}': {text!r} is not "
                               "finite")
    return val


def read_training_csv(path: str | os.PathLike) -> TrainingData:
    """Read a training CSV (see the module docstring) and validate it.

    Parameters
    ----------
    path : path
        CSV file with columns ``tension_kN`` (kN), ``frequency_hz`` (Hz),
        ``damping_ratio`` (dimensionless), optional ``test`` and ``hit``.
    """
    path = Path(path)
    header, rows = _read_csv_rows(path, REQUIRED_COLUMNS)
    cols: dict[str, list] = {c: [] for c in REQUIRED_COLUMNS}
    tests, hits, linenos = [], [], []
    for lineno, row in rows:
        for c in REQUIRED_COLUMNS:
            cols[c].append(_number(row[c], path, lineno, c))
        tests.append(row.get("test", "1") or "1")
        hits.append(row.get("hit", ""))
        linenos.append(lineno)
    data = TrainingData(np.array(cols["tension_kN"]) * 1e3, cols["frequency_hz"],
                        cols["damping_ratio"], tests, hits, source=path,
                        sha256=_sha256_file(path).hexdigest(), kind="csv", rows=linenos)
    data.check()
    return data


def read_training_folder(path: str | os.PathLike, model, *, method: str = "auto",
                         margin: float = 0.25) -> TrainingData:
    """Identify the lowest bending mode of every recording listed in ``path/manifest.csv``.

    Parameters
    ----------
    path : path
        Folder with ``manifest.csv`` (columns ``file``, ``tension_kN`` in kN, optional
        ``test``, ``hit``) and the recordings it lists (any format
        :func:`estimator.signal.recording.read_recording` reads).
    model : estimator.model.bolt.BoltModel
        The bolt model whose predicted band (widened by ``margin``) selects the mode.
    method : str
        Identification method for :func:`estimator.signal.modal.identify`.
    margin : float
        Fractional widening of the predicted first-mode band (dimensionless); wide,
        because an uncalibrated model can be off.
    """
    from estimator.signal.modal import identify, select_bolt_mode
    from estimator.signal.recording import read_recording

    folder = Path(path)
    manifest = folder / MANIFEST_NAME
    if not manifest.is_file():
        raise CalibrationError(f"{folder}: no {MANIFEST_NAME} (a recordings folder needs a "
                               "manifest with columns file, tension_kN)")
    _, rows = _read_csv_rows(manifest, ("file", "tension_kN"))
    band = model.frequency_band_hz(mode=1, margin=margin)
    h = _sha256_file(manifest)
    tension, freq, damp, tests, hits, linenos = [], [], [], [], [], []
    for lineno, row in rows:
        t_kn = _number(row["tension_kN"], manifest, lineno, "tension_kN")
        rec_path = folder / row["file"]
        if not rec_path.is_file():
            raise CalibrationError(f"{manifest}: row {lineno}: column 'file': "
                                   f"{row['file']!r} not found in {folder}")
        h.update(row["file"].encode())
        h = _sha256_file(rec_path, h)
        try:
            rec = read_recording(rec_path)
            ident = identify(rec.samples, rec.fs_hz, f_range_hz=(0.5 * band[0],
                                                                  min(2 * band[1],
                                                                      0.45 * rec.fs_hz)),
                             method=method, force=getattr(rec, "force", None))
            mode = select_bolt_mode(ident, band)
        except (SignalError, IdentificationError) as exc:
            raise CalibrationError(f"{manifest}: row {lineno}: column 'file': {row['file']}: "
                                   f"{exc}") from None
        log.info("%s: %.3f kN -> %.3f Hz, zeta %.3e", row["file"], t_kn,
                 mode.frequency_hz, mode.damping_ratio)
        tension.append(t_kn * 1e3)
        freq.append(mode.frequency_hz)
        damp.append(mode.damping_ratio)
        tests.append(row.get("test", "1") or "1")
        hits.append(row.get("hit", ""))
        linenos.append(lineno)
    data = TrainingData(tension, freq, damp, tests, hits, source=manifest,
                        sha256=h.hexdigest(), kind="recordings", rows=linenos)
    data.check()
    return data


def load_training_data(path: str | os.PathLike, model=None, **kwargs) -> TrainingData:
    """Read training data from a CSV file or a recordings folder (see module docstring).

    Parameters
    ----------
    path : path
        CSV file or folder with ``manifest.csv``.
    model : estimator.model.bolt.BoltModel, optional
        Needed for a recordings folder (it predicts where the bolt's mode is).
    """
    p = Path(path)
    if p.is_dir():
        if model is None:
            raise CalibrationError(f"{p}: a recordings folder needs the bolt model")
        return read_training_folder(p, model, **kwargs)
    return read_training_csv(p)
