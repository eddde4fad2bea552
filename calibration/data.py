"""Training data for calibrating a bolt type: measured (tension, frequencies, damping) points.

Two forms are read:

- a CSV with columns ``tension_kN, frequency_hz, damping_ratio`` (mode 1) and optional
  ``frequency_2_hz``, ``frequency_3_hz`` (modes 2 and 3), ``damping_ratio_2``,
  ``damping_ratio_3``, ``test`` (one physical bolt tightened through its levels) and ``hit``.
  An empty cell of an optional mode column means "not identified". Lines starting with
  ``#`` are comments; other columns are ignored.
- a folder of tap recordings with a ``manifest.csv`` holding at least ``file`` and
  ``tension_kN`` (optional ``test``, ``hit``; other columns, e.g. the true frequencies of a
  synthetic set, are ignored). Each recording is read with
  :func:`estimator.signal.recording.read_recording` and its modes identified with
  :func:`estimator.signal.modal.identify`; the bolt's lowest bending mode is picked inside the
  band the bolt model predicts (:func:`estimator.signal.modal.select_bolt_mode`), and mode k
  is the identified mode nearest ``f1 x f_k/f_1`` of the model at the known tension (the
  ratio cancels the bolt's common frequency scale), within ``HIGHER_MODE_TOLERANCE``.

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

from estimator.constants import BAND_TOP_FRACTION_OF_FS, N_PER_KN
from estimator.exceptions import CalibrationError, IdentificationError, SignalError

__all__ = ["TrainingData", "read_training_csv", "read_training_folder",
           "load_training_data", "MANIFEST_NAME", "MAX_MODES", "frequency_column",
           "damping_column"]

logger = logging.getLogger(__name__)

REQUIRED_COLUMNS = ("tension_kN", "frequency_hz", "damping_ratio")
MANIFEST_NAME = "manifest.csv"
#: Modes a training file can hold (columns frequency_hz, frequency_2_hz, frequency_3_hz).
MAX_MODES = 3
#: A higher mode of a recording is accepted within this fraction of where mode 1 and the
#: model's frequency ratio put it (wider than any bolt-to-bolt ratio change, narrower than
#: the gap between neighbouring modes).
HIGHER_MODE_TOLERANCE = 0.08


def frequency_column(mode: int) -> str:
    """CSV column of mode ``mode``'s frequency (Hz): ``frequency_hz``, ``frequency_2_hz``...

    Parameters
    ----------
    mode : int
        Bending mode number, 1 for the fundamental.

    Returns
    -------
    str
        The column name; the column holds frequencies in Hz.
    """
    return "frequency_hz" if mode == 1 else f"frequency_{mode}_hz"


def damping_column(mode: int) -> str:
    """CSV column of mode ``mode``'s damping ratio: ``damping_ratio``, ``damping_ratio_2``...

    Parameters
    ----------
    mode : int
        Bending mode number, 1 for the fundamental.

    Returns
    -------
    str
        The column name; the column holds damping ratios (dimensionless).
    """
    return "damping_ratio" if mode == 1 else f"damping_ratio_{mode}"


_OPTIONAL = tuple(c for k in range(2, MAX_MODES + 1)
                  for c in (frequency_column(k), damping_column(k)))


@dataclass(frozen=True)
class TrainingData:
    """Measured modal frequencies and damping of one bolt type at known tensions.

    Attributes
    ----------
    tension_N : ndarray, shape (n,)
        Known tension (N), >= 0.
    frequency_hz : ndarray, shape (n,)
        Measured natural frequency of the lowest bending mode (Hz), > 0.
    damping_ratio : ndarray, shape (n,)
        Measured damping ratio of mode 1 (dimensionless), > 0.
    test : ndarray of str, shape (n,)
        Bolt (tightening sequence) label of each point; ``"1"`` when not given.
    hit : ndarray of str, shape (n,)
        Hit label; ``""`` when not given.
    source : Path or None
        The CSV file or the recordings folder's manifest.
    sha256 : str
        SHA-256 of the CSV file, or of the manifest plus every recording (hex).
    kind : str
        ``"csv"``, ``"recordings"`` or ``"arrays"``.
    rows : ndarray of int, shape (n,)
        Line number of each point in its file (for error messages), 0 when unknown.
    frequency_2_hz, frequency_3_hz : ndarray, shape (n,)
        Modes 2 and 3 (Hz); NaN where not identified.
    damping_ratio_2, damping_ratio_3 : ndarray, shape (n,)
        Damping ratios of modes 2 and 3; NaN where not identified.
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
    frequency_2_hz: np.ndarray = field(default=None, repr=False)
    frequency_3_hz: np.ndarray = field(default=None, repr=False)
    damping_ratio_2: np.ndarray = field(default=None, repr=False)
    damping_ratio_3: np.ndarray = field(default=None, repr=False)

    def __post_init__(self):
        n = np.size(self.tension_N)
        for name in ("tension_N", "frequency_hz", "damping_ratio"):
            object.__setattr__(self, name, np.asarray(getattr(self, name), dtype=float).ravel())
        for name in _OPTIONAL:
            val = getattr(self, name)
            arr = (np.full(n, np.nan) if val is None
                   else np.asarray(val, dtype=float).ravel())
            object.__setattr__(self, name, arr)
        for name, default in (("test", "1"), ("hit", "")):
            val = getattr(self, name)
            arr = np.full(n, default, dtype=object) if val is None else np.asarray(val, object)
            object.__setattr__(self, name, arr.astype(str))
        rows = np.zeros(n, int) if self.rows is None else np.asarray(self.rows, int)
        object.__setattr__(self, "rows", rows)
        sizes = {self.frequency_hz.size, self.damping_ratio.size, self.test.size,
                 self.hit.size, rows.size} | {getattr(self, c).size for c in _OPTIONAL}
        if sizes != {n}:
            raise CalibrationError(f"{self.where()}: tension, frequencies, damping, test and "
                                   "hit must have the same length")

    def where(self) -> str:
        """The source file as text for messages.

        Returns
        -------
        str
            The file's path, or ``<training data>`` for arrays.
        """
        return str(self.source) if self.source is not None else "<training data>"

    def row(self, i: int) -> int | str:
        """Line number of a point in its file.

        Parameters
        ----------
        i : int
            Index of the point (0-based).

        Returns
        -------
        int
            Its line in the CSV (or its recording's row), the 1-based index for arrays.
        """
        return int(self.rows[i]) if self.rows[i] else i + 1

    @property
    def n_points(self) -> int:
        """Number of rows."""
        return int(self.tension_N.size)

    @property
    def tests(self) -> list[str]:
        """The distinct test (bolt) labels in order of appearance."""
        return list(dict.fromkeys(self.test.tolist()))

    @property
    def frequencies_hz(self) -> np.ndarray:
        """Frequencies of modes 1..3 (Hz), shape (n, 3), NaN where not identified."""
        return np.column_stack([self.frequency(k) for k in range(1, MAX_MODES + 1)])

    def frequency(self, mode: int) -> np.ndarray:
        """Frequency of one mode at every row.

        Parameters
        ----------
        mode : int
            Mode number, 1..3.

        Returns
        -------
        ndarray, shape (n,)
            Frequencies, Hz, NaN where the mode was not identified.
        """
        return getattr(self, frequency_column(mode))

    def damping(self, mode: int) -> np.ndarray:
        """Damping ratio of one mode at every row.

        Parameters
        ----------
        mode : int
            Mode number (1..3), as in :meth:`frequency`.

        Returns
        -------
        ndarray, shape (n,)
            Damping ratios, dimensionless, NaN where absent.
        """
        return getattr(self, damping_column(mode))

    def modes_present(self, min_rows: int = 1, min_bolts: int = 1) -> list[int]:
        """Modes with at least ``min_rows`` identified rows from ``min_bolts`` bolts.

        Mode 1 is always listed (its column is required).

        Parameters
        ----------
        min_rows : int
            Fewest rows with the mode's frequency.
        min_bolts : int
            Fewest distinct bolts (tests) among them.

        Returns
        -------
        list of int
            Ascending mode numbers, starting with 1.
        """
        out = [1]
        for k in range(2, MAX_MODES + 1):
            ok = np.isfinite(self.frequency(k))
            if ok.sum() >= min_rows and len(set(self.test[ok].tolist())) >= min_bolts:
                out.append(k)
        return out

    @classmethod
    def from_arrays(cls, tension_N, frequency_hz, damping_ratio, test=None, hit=None, *,
                    frequency_2_hz=None, frequency_3_hz=None, damping_ratio_2=None,
                    damping_ratio_3=None) -> TrainingData:
        """Training data from arrays, checked.

        Parameters
        ----------
        tension_N : array_like, shape (n,)
            Tension (N).
        frequency_hz : array_like, shape (n,) or (n, n_modes)
            Mode-1 frequency (Hz), or the frequencies of modes 1..n_modes (n_modes <= 3)
            with NaN where a mode was not identified.
        damping_ratio : array_like, shape (n,) or (n, n_modes)
            Damping ratios, same layout (dimensionless).
        test, hit : array_like of str, optional
            Bolt and hit labels.
        frequency_2_hz, frequency_3_hz, damping_ratio_2, damping_ratio_3 : array_like, optional
            Higher modes (Hz; dimensionless), NaN where absent (when not given as columns of
            a 2-D ``frequency_hz`` / ``damping_ratio``).

        Returns
        -------
        TrainingData
            Checked (:meth:`check`), without a source file.

        Raises
        ------
        CalibrationError
            Mismatched lengths, more than 3 modes, or values out of range.
        """
        extra = {"frequency_2_hz": frequency_2_hz, "frequency_3_hz": frequency_3_hz,
                 "damping_ratio_2": damping_ratio_2, "damping_ratio_3": damping_ratio_3}
        f = np.asarray(frequency_hz, dtype=float)
        z = np.asarray(damping_ratio, dtype=float)
        for arr, col in ((f, frequency_column), (z, damping_column)):
            if arr.ndim == 2:
                if arr.shape[1] > MAX_MODES:
                    raise CalibrationError(f"at most {MAX_MODES} modes, got {arr.shape[1]}")
                for k in range(2, arr.shape[1] + 1):
                    extra[col(k)] = arr[:, k - 1]
        f1 = f[:, 0] if f.ndim == 2 else f
        z1 = z[:, 0] if z.ndim == 2 else z
        data = cls(tension_N, f1, z1, test, hit, **extra)
        data.check()
        return data

    def check(self, n_free: int = 0) -> None:
        """Validate the values; raise :class:`CalibrationError` naming file, row and column.

        Parameters
        ----------
        n_free : int
            Number of free parameters the fit will estimate; fewer points is an error.

        Raises
        ------
        CalibrationError
            A non-finite or non-positive value, no rows, too few rows, one tension only.
        """
        where = self.where()
        checks = [("tension_kN", self.tension_N, False, False),
                  ("frequency_hz", self.frequency_hz, True, False),
                  ("damping_ratio", self.damping_ratio, True, False)]
        checks += [(c, getattr(self, c), True, True) for c in _OPTIONAL]
        for col, arr, strict, optional in checks:
            vals = arr
            bad = ((vals <= 0) if strict else (vals < 0))
            bad = bad | (np.isinf(vals) if optional else ~np.isfinite(vals))
            if bad.any():
                i = int(np.argmax(bad))
                val = arr[i] / (N_PER_KN if col == "tension_kN" else 1)
                what = ("negative tension" if col == "tension_kN" and val < 0 else
                        "must be > 0" if strict else "must be finite")
                raise CalibrationError(f"{where}: row {self.row(i)}: column '{col}': "
                                       f"{val!r} ({what})")
        if self.n_points == 0:
            raise CalibrationError(f"{where}: no data rows")
        if n_free and self.n_points < n_free:
            raise CalibrationError(f"{where}: {self.n_points} data rows but {n_free} free "
                                   "parameters; need at least as many points as parameters")
        if np.ptp(self.tension_N) == 0:
            raise CalibrationError(f"{where}: column 'tension_kN': every tension is the same "
                                   f"({self.tension_N[0] / N_PER_KN:g} kN); the fit needs a "
                                   "range of tensions")

    def subset(self, mask) -> TrainingData:
        """The rows where ``mask`` is true (same source, for messages).

        Parameters
        ----------
        mask : array_like of bool, shape (n,)
            Rows to keep.

        Returns
        -------
        TrainingData
            The kept rows, with their original line numbers.
        """
        m = np.asarray(mask, bool)
        kw = {c: getattr(self, c)[m] for c in _OPTIONAL}
        return TrainingData(self.tension_N[m], self.frequency_hz[m], self.damping_ratio[m],
                            self.test[m], self.hit[m], source=self.source, sha256=self.sha256,
                            kind=self.kind, rows=self.rows[m], **kw)

    def to_pandas(self):
        """One row per point, as in the training CSV.

        Returns
        -------
        pandas.DataFrame
            ``tension_kN`` (kN), ``frequency_hz`` (Hz), ``damping_ratio``, the higher-mode
            columns, ``test`` and ``hit``.
        """
        import pandas as pd

        cols = {"tension_kN": self.tension_N / N_PER_KN, "frequency_hz": self.frequency_hz,
                "damping_ratio": self.damping_ratio}
        cols.update({c: getattr(self, c) for c in _OPTIONAL})
        cols.update({"test": self.test, "hit": self.hit})
        return pd.DataFrame(cols)


def _sha256_file(path: Path, h=None):
    """SHA-256 hash object of a file's bytes (updating ``h`` when given)."""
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


def _number(text: str, path: Path, lineno: int, column: str, *, empty_ok: bool = False
            ) -> float:
    """A finite number from a cell, or NaN for an empty optional cell."""
    if empty_ok and text == "":
        return math.nan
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
        ``damping_ratio`` (dimensionless), optional ``frequency_2_hz``, ``frequency_3_hz``
        (Hz), ``damping_ratio_2``, ``damping_ratio_3`` (empty = not identified), ``test``
        and ``hit``.

    Returns
    -------
    TrainingData

    Raises
    ------
    CalibrationError
        Naming the file, row and column of the first bad cell.
    """
    path = Path(path)
    header, rows = _read_csv_rows(path, REQUIRED_COLUMNS)
    optional = [c for c in _OPTIONAL if c in header]
    cols: dict[str, list] = {c: [] for c in REQUIRED_COLUMNS + tuple(optional)}
    tests, hits, linenos = [], [], []
    for lineno, row in rows:
        for c in REQUIRED_COLUMNS:
            cols[c].append(_number(row[c], path, lineno, c))
        for c in optional:
            cols[c].append(_number(row[c], path, lineno, c, empty_ok=True))
        tests.append(row.get("test", "1") or "1")
        hits.append(row.get("hit", ""))
        linenos.append(lineno)
    data = TrainingData(np.array(cols["tension_kN"]) * N_PER_KN, cols["frequency_hz"],
                        cols["damping_ratio"], tests, hits, source=path,
                        sha256=_sha256_file(path).hexdigest(), kind="csv", rows=linenos,
                        **{c: cols[c] for c in optional})
    data.check()
    return data


def _higher_modes(ident, mode1, model, tension_N, n_modes):
    """Identified modes 2..n_modes nearest f1 x (f_k / f_1 of the model), or None each."""
    out = []
    pred = model.modes(np.array([tension_N]), n_modes=n_modes)
    f_model = pred.frequency_hz[:, 0]
    for k in range(2, n_modes + 1):
        target = mode1.frequency_hz * f_model[k - 1] / f_model[0]
        near = [m for m in ident
                if abs(m.frequency_hz / target - 1) <= HIGHER_MODE_TOLERANCE]
        out.append(min(near, key=lambda m: abs(m.frequency_hz - target)) if near else None)
    return out


def read_training_folder(path: str | os.PathLike, model, *, method: str = "auto",
                         margin: float = 0.25, n_modes: int | None = None) -> TrainingData:
    """Identify the bending modes of every recording listed in ``path/manifest.csv``.

    Parameters
    ----------
    path : path
        Folder with ``manifest.csv`` (columns ``file``, ``tension_kN`` in kN, optional
        ``test``, ``hit``) and the recordings it lists (any format
        :func:`estimator.signal.recording.read_recording` reads).
    model : estimator.model.bolt.BoltModel
        The bolt model whose predicted band (widened by ``margin``) selects mode 1, and whose
        frequency ratios f_k/f_1 at the known tension locate modes 2..n_modes.
    method : str
        Identification method for :func:`estimator.signal.modal.identify`.
    margin : float
        Fractional widening of the predicted first-mode band (dimensionless); wide,
        because an uncalibrated model can be off.
    n_modes : int, optional
        Modes to look for (default: the model's ``n_modes``, at most 3).

    Returns
    -------
    TrainingData

    Raises
    ------
    CalibrationError
        Naming the manifest, row and column (``file``) of a recording that cannot be read
        or holds no mode in the band.
    """
    from estimator.signal.modal import identify, select_bolt_mode
    from estimator.signal.recording import read_recording

    folder = Path(path)
    manifest = folder / MANIFEST_NAME
    if not manifest.is_file():
        raise CalibrationError(f"{folder}: no {MANIFEST_NAME} (a recordings folder needs a "
                               "manifest with columns file, tension_kN)")
    _, rows = _read_csv_rows(manifest, ("file", "tension_kN"))
    n_modes = min(MAX_MODES, int(n_modes or model.config.n_modes))
    band = model.frequency_band_hz(mode=1, margin=margin)
    top = model.frequency_band_hz(mode=n_modes, margin=margin)[1] if n_modes > 1 else band[1]
    h = _sha256_file(manifest)
    cols: dict[str, list] = {c: [] for c in ("tension_N",) + REQUIRED_COLUMNS[1:] + _OPTIONAL}
    tests, hits, linenos = [], [], []
    for lineno, row in rows:
        t_kN = _number(row["tension_kN"], manifest, lineno, "tension_kN")
        rec_path = folder / row["file"]
        if not rec_path.is_file():
            raise CalibrationError(f"{manifest}: row {lineno}: column 'file': "
                                   f"{row['file']!r} not found in {folder}")
        h.update(row["file"].encode())
        h = _sha256_file(rec_path, h)
        try:
            rec = read_recording(rec_path)
            f_hi = min(2 * max(band[1], top), BAND_TOP_FRACTION_OF_FS * rec.fs_hz)
            ident = identify(rec.samples, rec.fs_hz, f_range_hz=(0.5 * band[0], f_hi),
                             method=method, force=getattr(rec, "force", None))
            mode = select_bolt_mode(ident, band)
        except (SignalError, IdentificationError) as exc:
            raise CalibrationError(f"{manifest}: row {lineno}: column 'file': {row['file']}: "
                                   f"{exc}") from None
        higher = _higher_modes(ident, mode, model, t_kN * N_PER_KN, n_modes)
        logger.info("%s: %.3f kN -> %s Hz, zeta %.3e", row["file"], t_kN,
                    ", ".join(f"{m.frequency_hz:.3f}" if m else "-" for m in [mode] + higher),
                    mode.damping_ratio)
        cols["tension_N"].append(t_kN * N_PER_KN)
        cols["frequency_hz"].append(mode.frequency_hz)
        cols["damping_ratio"].append(mode.damping_ratio)
        for k in range(2, MAX_MODES + 1):
            m = higher[k - 2] if k - 2 < len(higher) else None
            cols[frequency_column(k)].append(m.frequency_hz if m else math.nan)
            cols[damping_column(k)].append(m.damping_ratio if m else math.nan)
        tests.append(row.get("test", "1") or "1")
        hits.append(row.get("hit", ""))
        linenos.append(lineno)
    data = TrainingData(cols["tension_N"], cols["frequency_hz"], cols["damping_ratio"], tests,
                        hits, source=manifest, sha256=h.hexdigest(), kind="recordings",
                        rows=linenos, **{c: cols[c] for c in _OPTIONAL})
    data.check()
    return data


def load_training_data(path: str | os.PathLike, model=None, **kwargs) -> TrainingData:
    """Read training data from a CSV file or a recordings folder (see module docstring).

    Parameters
    ----------
    path : path
        CSV file or folder with ``manifest.csv``.
    model : estimator.model.bolt.BoltModel, optional
        Needed for a recordings folder (it predicts where the bolt's modes are).
    **kwargs
        Passed to :func:`read_training_folder`.

    Returns
    -------
    TrainingData

    Raises
    ------
    CalibrationError
        Bad or missing data, naming file, row and column.
    """
    p = Path(path)
    if p.is_dir():
        if model is None:
            raise CalibrationError(f"{p}: a recordings folder needs the bolt model")
        return read_training_folder(p, model, **kwargs)
    return read_training_csv(p)
