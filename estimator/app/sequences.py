"""Which recordings form a tightening sequence: the discovery and manifest rules.

A tracker assumes that its steps are one bolt being tightened. Inspection rounds (one tap on
each of many bolts, in one folder) are as common as tightening campaigns, so a sequence is
never guessed from a folder:

- **Files named together** (``estimate-tension a.wav b.wav c.wav``) are one sequence, in the
  order given: the user listed them.
- **A folder** is searched recursively. A folder that holds recordings is a sequence only when
  the user says so: its ``manifest.csv`` has a ``step`` column, or ``sequences=True``
  (``--sequences``) is given. Otherwise every file in it is independent: no tracking, an
  empty ``sequence`` cell.
- **A manifest** (``manifest.csv``, columns ``file`` and optionally ``step``, ``bolt`` or
  ``sequence``) orders the files. With a ``bolt`` (or ``sequence``) column one folder holds
  several bolts: one track per bolt, its steps ordered by ``step`` (then by manifest order).
  Files that share a step are repeated taps of the same state.
- ``sequences=False`` turns every file independent, named files included.
"""

from __future__ import annotations

import logging
import os
import re
from dataclasses import dataclass, field
from pathlib import Path

from estimator.exceptions import BoltTensionError

__all__ = ["SIGNAL_EXTENSIONS", "MANIFEST_NAME", "SignalSequence", "discover_sequences",
           "natural_key"]

logger = logging.getLogger(__name__)

SIGNAL_EXTENSIONS = (".wav", ".csv", ".txt", ".uff", ".unv")
MANIFEST_NAME = "manifest.csv"
_GROUP_COLUMNS = ("bolt", "sequence")  # either names the bolt of each row


def natural_key(text: str):
    """Sort key that orders ``step_2`` before ``step_10``.

    Parameters
    ----------
    text : str
        A file or folder name.

    Returns
    -------
    list
        Text and integer pieces, compared piecewise.
    """
    return [int(t) if t.isdigit() else t.lower() for t in re.split(r"(\d+)", text)]


@dataclass
class SignalSequence:
    """Recordings of one bolt in tightening order, or a group of independent recordings.

    Attributes
    ----------
    name : str
        The sequence's name (folder, folder/bolt, or ``files``); for independent recordings
        the folder they came from (shown in the text output, not in the table).
    files : list of Path
        The recordings, in order.
    steps : list of int or None
        ``steps[i]`` is the step of ``files[i]``; None for independent recordings.
    missing : list of Path
        Files the manifest lists that do not exist (each becomes an error row).
    tracked : bool
        True for a tightening sequence (tracked across steps); False for independent files.
    folder : str
        The folder relative to the searched root ("" for files named on the command line);
        plots of this group go into that sub-folder of the plot folder.
    """

    name: str
    files: list[Path]
    steps: list[int | None]
    missing: list[Path] = field(default_factory=list)
    tracked: bool = True
    folder: str = ""

    @property
    def table_name(self) -> str:
        """The ``sequence`` cell: the name for a tracked sequence, empty otherwise."""
        return self.name if self.tracked else ""


def _is_signal(path: Path) -> bool:
    """True for a file that looks like a recording (not a manifest or our own output)."""
    name = path.name
    return (path.is_file() and not name.startswith(".") and name.lower() != MANIFEST_NAME
            and path.suffix.lower() in SIGNAL_EXTENSIONS and "tension_results" not in name)


@dataclass
class _Manifest:
    """The rows of one ``manifest.csv``."""

    files: list[str]
    steps: list[int] | None
    groups: list[str] | None


def _read_manifest(folder: Path) -> _Manifest:
    """Parse ``folder/manifest.csv``; errors name the file, row and column."""
    import pandas as pd

    path = folder / MANIFEST_NAME
    try:
        table = pd.read_csv(path, comment="#", skipinitialspace=True, dtype=str,
                            keep_default_na=False)
    except (OSError, ValueError) as exc:
        raise BoltTensionError(f"{path}: cannot read the manifest ({exc})") from None
    table.columns = [str(c).strip().lower() for c in table.columns]
    if "file" not in table.columns:
        raise BoltTensionError(f"{path}: the manifest has no 'file' column")
    files = [str(f).strip() for f in table["file"]]
    steps = None
    if "step" in table.columns:
        steps = []
        for row, value in enumerate(table["step"], start=2):
            try:
                steps.append(int(float(str(value).strip())))
            except ValueError:
                raise BoltTensionError(
                    f"{path}: row {row}, column 'step': not a number ({value!r})") from None
    groups = None
    for col in _GROUP_COLUMNS:
        if col in table.columns:
            groups = [str(g).strip() for g in table[col]]
            empty = [row for row, g in enumerate(groups, start=2) if not g]
            if empty:
                raise BoltTensionError(f"{path}: row {empty[0]}, column '{col}': empty")
            break
    return _Manifest(files, steps, groups)


def _folder_groups(folder: Path, root: Path, declared: bool | None) -> list[SignalSequence]:
    """The sequences (or the independent group) of the recordings directly in ``folder``."""
    signals = sorted((p for p in folder.iterdir() if _is_signal(p)),
                     key=lambda p: natural_key(p.name))
    if not signals:
        return []
    rel = "" if folder == root else str(folder.relative_to(root))
    name = rel or folder.name
    if not (folder / MANIFEST_NAME).is_file():
        if declared:
            return [SignalSequence(name, signals, list(range(1, len(signals) + 1)),
                                   folder=rel)]
        return [SignalSequence(name, signals, [None] * len(signals), tracked=False,
                               folder=rel)]

    man = _read_manifest(folder)
    tracked = man.steps is not None if declared is None else declared
    listed = set(man.files)
    extra = [p for p in signals if p.name not in listed]
    if not tracked:
        files = [folder / f for f in man.files if (folder / f).is_file()]
        missing = [folder / f for f in man.files if not (folder / f).is_file()]
        return [SignalSequence(name, files + extra, [None] * (len(files) + len(extra)),
                               missing, tracked=False, folder=rel)]

    steps = man.steps if man.steps is not None else list(range(1, len(man.files) + 1))
    groups = man.groups if man.groups is not None else [""] * len(man.files)
    out = []
    for group in dict.fromkeys(groups):  # first appearance order
        rows = sorted((i for i, g in enumerate(groups) if g == group),
                      key=lambda i: (steps[i], i))
        files, seq_steps, missing = [], [], []
        for i in rows:
            path = folder / man.files[i]
            if path.is_file():
                files.append(path)
                seq_steps.append(steps[i])
            else:
                missing.append(path)
        seq_name = f"{name}/{group}" if group else name
        out.append(SignalSequence(seq_name, files, seq_steps, missing, folder=rel))
    if extra:
        if man.groups is None:
            logger.warning("%s: %d recordings not in the manifest are appended after it",
                           folder, len(extra))
            last = max(out[0].steps, default=0)
            out[0].files.extend(extra)
            out[0].steps.extend(range(last + 1, last + 1 + len(extra)))
        else:
            logger.warning("%s: %d recordings not in the manifest name no bolt: they are "
                           "estimated as independent files", folder, len(extra))
            out.append(SignalSequence(name, extra, [None] * len(extra), tracked=False,
                                      folder=rel))
    return out


def discover_sequences(paths, *, sequences: bool | None = None) -> list[SignalSequence]:
    """Turn command-line paths into sequences and groups of independent recordings.

    Parameters
    ----------
    paths : sequence of str or path
        Files (one sequence, in the order given) and folders (searched recursively; see
        the module docstring for when a folder is a sequence).
    sequences : bool or None
        None: the rules above. True: also a folder without a ``step`` column is one
        sequence (``--sequences``), in manifest or natural-sort order. False: every file
        is independent, named files and manifests with steps included.

    Returns
    -------
    list of SignalSequence
        Named files first (when any), then the folders in natural order.

    Raises
    ------
    BoltTensionError
        For a path that does not exist, a folder without recordings, or a bad manifest.
    """
    files: list[Path] = []
    out: list[SignalSequence] = []
    for raw in paths:
        path = Path(raw)
        if path.is_dir():
            found = []
            for folder, dirs, _ in os.walk(path):
                dirs[:] = sorted((d for d in dirs if not d.startswith(".")), key=natural_key)
                found.extend(_folder_groups(Path(folder), path, sequences))
            if not found:
                raise BoltTensionError(
                    f"{path}: no recordings found (looked for {', '.join(SIGNAL_EXTENSIONS)} "
                    "files, recursively)")
            out.extend(found)
        elif path.exists():
            files.append(path)
        else:
            raise BoltTensionError(f"{path}: no such file or folder")
    if files:
        if len(files) > 1 and sequences is not False:
            out.insert(0, SignalSequence("files", files, list(range(1, len(files) + 1))))
        else:
            name = "files" if len(files) > 1 else files[0].stem
            out.insert(0, SignalSequence(name, files, [None] * len(files), tracked=False))
    return out
