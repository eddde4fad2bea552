"""Uploads: streamed to disk and content-addressed; zip archives checked before extraction.

An uploaded file name is only ever data: it is cleaned into a display name (the ``file``
field of a result) and its extension is matched against the known recording formats. The
bytes are written under their sha256. A zip's member paths are checked (no absolute paths,
no ``..``, no links, bounded count and total size) before anything is written, and the
extraction counts the bytes it writes, so an archive whose headers lie is stopped too.
"""

from __future__ import annotations

import hashlib
import os
import re
import shutil
import stat
import tempfile
import zipfile
from dataclasses import dataclass
from pathlib import Path, PurePosixPath

from estimator.app.batch import SIGNAL_EXTENSIONS
from estimator.exceptions import BoltTensionError

__all__ = ["UploadError", "TooLargeError", "SavedUpload", "display_name", "save_stream",
           "check_zip", "extract_zip", "is_zip"]

CHUNK_BYTES = 1 << 20
_UNSAFE = re.compile(r"[\x00-\x1f\x7f]")
_PART_OK = re.compile(r"^[A-Za-z0-9._ ()+,=@-]+$")


class UploadError(BoltTensionError, ValueError):
    """An upload is malformed (answered 400/422)."""


class TooLargeError(UploadError):
    """An upload, or an archive's content, is over a size limit (answered 413)."""


@dataclass(frozen=True)
class SavedUpload:
    """A stored upload: ``path`` (under the data dir), display ``name``, ``sha256``, size."""

    path: str
    name: str
    sha256: str
    size_bytes: int
    ext: str


def display_name(raw: str | None, fallback: str = "upload") -> str:
    """The last component of an uploaded name, without control characters (<= 200 chars).

    Browsers send a bare name, other clients may send ``C:\\x\\y.wav`` or ``../../y.wav``:
    only ``y.wav`` is kept, and it is never used as a path.

    Parameters
    ----------
    raw : str or None
        The name the client sent (may be None or empty).
    fallback : str, optional
        Returned when nothing usable is left (empty, ``.`` or ``..``).

    Returns
    -------
    str
        The cleaned name, its last 200 characters at most.
    """
    text = _UNSAFE.sub("", raw or "").replace("\\", "/").split("/")[-1].strip()
    if text in ("", ".", ".."):
        return fallback
    return text[-200:]


def recording_ext(name: str) -> str:
    """The recording format extension of ``name`` (lower case), or ``".bin"`` if unknown.

    Parameters
    ----------
    name : str
        A file name (only its extension is read).

    Returns
    -------
    str
        One of :data:`estimator.app.batch.SIGNAL_EXTENSIONS`, or ``".bin"``.
    """
    ext = os.path.splitext(name)[1].lower()
    return ext if ext in SIGNAL_EXTENSIONS else ".bin"


def save_stream(fileobj, dest_dir: Path, tmp_dir: Path, *, name: str,
                max_bytes: int) -> SavedUpload:
    """Copy a readable binary stream to ``dest_dir/<sha256><ext>`` in 1 MB chunks.

    Parameters
    ----------
    fileobj : binary file-like
        The stream, read to its end.
    dest_dir : Path
        Folder of the stored file.
    tmp_dir : Path
        Folder of the partial file (same file system as ``dest_dir``); removed on failure.
    name : str
        Display name: its extension (:func:`recording_ext`) and the error message.
    max_bytes : int
        Size limit, bytes.

    Returns
    -------
    SavedUpload
        Stored path, ``name``, sha256 (hex), size (bytes) and extension.

    Raises
    ------
    TooLargeError
        When the stream holds more than ``max_bytes``.
    """
    digest = hashlib.sha256()
    size = 0
    fd, tmp = tempfile.mkstemp(dir=tmp_dir, suffix=".part")
    try:
        with os.fdopen(fd, "wb") as out:
            while True:
                chunk = fileobj.read(CHUNK_BYTES)
                if not chunk:
                    break
                size += len(chunk)
                if size > max_bytes:
                    raise TooLargeError(f"{name}: file is over the size limit of "
                                        f"{_mb(max_bytes)}")
                digest.update(chunk)
                out.write(chunk)
        sha = digest.hexdigest()
        ext = recording_ext(name)
        target = dest_dir / f"{sha}{ext}"
        os.replace(tmp, target)
        return SavedUpload(str(target), name, sha, size, ext)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def is_zip(path: str | Path) -> bool:
    """Whether the file at ``path`` starts with the zip local-header signature ``PK\\x03\\x04``.

    Parameters
    ----------
    path : str or Path
        The file (its first 4 bytes are read).

    Returns
    -------
    bool
    """
    with open(path, "rb") as f:
        return f.read(4) == b"PK\x03\x04"


def _safe_member(name: str, archive: str) -> PurePosixPath:
    """A zip member's relative path, or an UploadError if it is absolute or escapes."""
    p = PurePosixPath(name.replace("\\", "/"))
    if name.startswith(("/", "\\")) or re.match(r"^[A-Za-z]:", name) or ".." in p.parts:
        raise UploadError(f"{archive}: member {name!r} escapes the archive folder")
    parts = [x for x in p.parts if x not in ("", ".")]
    if not parts:
        raise UploadError(f"{archive}: member {name!r} has an empty path")
    for part in parts:
        if not _PART_OK.match(part):
            raise UploadError(f"{archive}: member {name!r} has an unsupported character in "
                              f"{part!r}")
    return PurePosixPath(*parts)


def check_zip(path: str | Path, *, archive: str, max_members: int,
              max_total_bytes: int) -> list[tuple[zipfile.ZipInfo, PurePosixPath]]:
    """Check an archive before extraction; returns the members to extract (regular files).

    Parameters
    ----------
    path : str or Path
        The archive on disk.
    archive : str
        Display name of the archive, for the error messages.
    max_members : int
        Limit of the number of entries (folders included).
    max_total_bytes : int
        Limit of the total uncompressed size, bytes (as the headers declare it).

    Returns
    -------
    list of (zipfile.ZipInfo, PurePosixPath)
        Each regular-file member and its cleaned relative path.

    Raises
    ------
    UploadError
        Not a zip, encrypted, a link member, a path that escapes the folder or has an
        unsupported character, or no file at all.
    TooLargeError
        More than ``max_members`` entries or more than ``max_total_bytes`` uncompressed.
    """
    try:
        zf = zipfile.ZipFile(path)
    except (zipfile.BadZipFile, OSError) as exc:
        raise UploadError(f"{archive}: not a readable zip archive ({exc})") from None
    with zf:
        infos = zf.infolist()
        if len(infos) > max_members:
            raise TooLargeError(f"{archive}: {len(infos)} entries, more than the limit of "
                                f"{max_members}")
        total = sum(i.file_size for i in infos)
        if total > max_total_bytes:
            raise TooLargeError(f"{archive}: {_mb(total)} uncompressed, more than the limit "
                                f"of {_mb(max_total_bytes)}")
        out = []
        for info in infos:
            rel = _safe_member(info.filename, archive)
            mode = info.external_attr >> 16
            if stat.S_ISLNK(mode):
                raise UploadError(f"{archive}: member {info.filename!r} is a link")
            if info.flag_bits & 0x1:
                raise UploadError(f"{archive}: member {info.filename!r} is encrypted")
            if info.is_dir():
                continue
            out.append((info, rel))
        if not out:
            raise UploadError(f"{archive}: the archive holds no files")
        return out


def extract_zip(path: str | Path, dest: Path, *, archive: str, max_members: int,
                max_total_bytes: int) -> int:
    """Check and extract an archive into ``dest``; returns the number of files written.

    The bytes actually written are counted against the declared sizes and the limit.

    Parameters
    ----------
    path : str or Path
        The archive on disk.
    dest : Path
        Folder to extract into (created if needed).
    archive : str
        Display name of the archive, for the error messages.
    max_members : int
        Limit of the number of entries.
    max_total_bytes : int
        Limit of the total uncompressed size, bytes: declared, and counted while writing.

    Returns
    -------
    int
        Number of files written.

    Raises
    ------
    UploadError
        As :func:`check_zip`, or a member that resolves outside ``dest``.
    TooLargeError
        As :func:`check_zip`, or a member that inflates beyond its declared size or the
        total beyond ``max_total_bytes``.
    """
    members = check_zip(path, archive=archive, max_members=max_members,
                        max_total_bytes=max_total_bytes)
    dest.mkdir(parents=True, exist_ok=True)
    root = dest.resolve()
    written = 0
    with zipfile.ZipFile(path) as zf:
        for info, rel in members:
            target = (root / rel).resolve()
            if root not in target.parents:  # belt and braces after _safe_member
                raise UploadError(f"{archive}: member {info.filename!r} escapes the folder")
            target.parent.mkdir(parents=True, exist_ok=True)
            n = 0
            with zf.open(info) as src, open(target, "wb") as out:
                while True:
                    chunk = src.read(CHUNK_BYTES)
                    if not chunk:
                        break
                    n += len(chunk)
                    written += len(chunk)
                    if n > info.file_size or written > max_total_bytes:
                        raise TooLargeError(f"{archive}: member {info.filename!r} inflates "
                                            "beyond its declared size or the limit")
                    out.write(chunk)
    return len(members)


def remove_tree(path: Path) -> None:
    """Remove the folder ``path`` and its content; errors (a missing folder) are ignored.

    Parameters
    ----------
    path : Path
        Folder to remove.
    """
    shutil.rmtree(path, ignore_errors=True)


def _mb(n: int) -> str:
    """A byte count in MB (10^6 bytes) for messages."""
    return f"{n / 1e6:.3g} MB"
