"""Atomic file output: write to a temporary file beside the target, then rename.

An exception, a killed process or a full disk never leaves a half-written result: the target
is either the old file or the complete new one (``os.replace`` is atomic within a folder).
There is no ``fsync``, so this is not a durability guarantee against power loss. The result
gets the permissions a plain ``open(target, "w")`` would give it. :func:`guard_not_input`
refuses to overwrite a file that the run is reading.
"""

from __future__ import annotations

import contextlib
import functools
import os
import stat
import tempfile
import threading
from collections.abc import Iterable, Iterator
from pathlib import Path

from estimator.exceptions import ArgumentError

__all__ = ["atomic_path", "write_text_atomic", "write_bytes_atomic", "guard_not_input"]

_UMASK_LOCK = threading.Lock()


@functools.lru_cache(maxsize=1)
def _umask() -> int:
    """The process umask, read once (from /proc where possible: os.umask must set it)."""
    try:
        with open("/proc/self/status", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError):
        pass
    with _UMASK_LOCK:  # set-and-restore; the lock keeps two threads from racing on it
        mask = os.umask(0o022)
        os.umask(mask)
    return mask


def _final_mode(target: Path) -> int:
    """Mode a plain write would leave: the existing file's, else 0o666 minus the umask."""
    try:
        return stat.S_IMODE(target.stat().st_mode)
    except FileNotFoundError:
        return 0o666 & ~_umask()


@contextlib.contextmanager
def atomic_path(target: str | os.PathLike) -> Iterator[Path]:
    """Yield a temporary path in the target's folder; rename it onto ``target`` on success.

    Write the whole result to the yielded path inside the ``with`` block. If the block
    raises, the temporary file is removed, ``target`` is left as it was and the exception
    propagates.

    Parameters
    ----------
    target : str or os.PathLike
        Final file path. Its parent folder is created if needed.

    Yields
    ------
    pathlib.Path
        A fresh, empty temporary file (``.<name>.<random>.tmp``) beside ``target``.

    Raises
    ------
    OSError
        If the folder cannot be created or written, or the rename fails (e.g. ``target``
        is a folder).
    """
    target = Path(target)
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp", dir=target.parent)
    os.close(fd)
    tmp_path = Path(tmp)
    try:
        yield tmp_path
        # mkstemp creates 0600; give the result the permissions a normal write would have.
        os.chmod(tmp_path, _final_mode(target))
        os.replace(tmp_path, target)
    finally:
        if tmp_path.exists():
            tmp_path.unlink()


def write_text_atomic(target: str | os.PathLike, text: str) -> Path:
    """Write ``text`` to ``target`` atomically, UTF-8 encoded.

    Parameters
    ----------
    target : str or os.PathLike
        Output file (its folder is created if needed).
    text : str
        The whole content.

    Returns
    -------
    pathlib.Path
        ``target``.

    Raises
    ------
    OSError
        As :func:`atomic_path`.
    """
    with atomic_path(target) as tmp:
        tmp.write_text(text, encoding="utf-8")
    return Path(target)


def write_bytes_atomic(target: str | os.PathLike, data: bytes) -> Path:
    """Write ``data`` to ``target`` atomically.

    Parameters
    ----------
    target : str or os.PathLike
        Output file (its folder is created if needed).
    data : bytes
        The whole content.

    Returns
    -------
    pathlib.Path
        ``target``.

    Raises
    ------
    OSError
        As :func:`atomic_path`.
    """
    with atomic_path(target) as tmp:
        tmp.write_bytes(data)
    return Path(target)


def guard_not_input(target: str | os.PathLike, inputs: Iterable[str | os.PathLike],
                    *, error: type[Exception] = ArgumentError) -> None:
    """Refuse to write ``target`` if it is one of ``inputs`` (never overwrite an input).

    Paths are compared after resolving symbolic links and ``..``; an existing target is
    also compared by identity (``os.path.samefile``), which catches hard links.

    Parameters
    ----------
    target : str or os.PathLike
        The output about to be written.
    inputs : iterable of str or os.PathLike
        Files the run reads.
    error : type of Exception
        Class raised (default :class:`~estimator.exceptions.ArgumentError`).

    Raises
    ------
    error
        If ``target`` is one of ``inputs``; the message names ``target``.
    """
    t = Path(target).resolve()
    t_exists = t.exists()
    for item in inputs:
        p = Path(item).resolve()
        same = p == t or (t_exists and p.exists() and os.path.samefile(p, t))
        if same:
            raise error(f"{target}: refusing to overwrite an input file")
