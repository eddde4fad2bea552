"""The command-line toolkit shared by ``estimate-tension``, ``bolt-model``, ``calibrate-bolt``
and ``tension-server``.

Every command is ``main(argv=None) -> int`` around a ``body(argv)`` that raises on failure:

- :func:`run_main` turns expected errors into one line on stderr and an exit code (2 for a
  :class:`UsageError`, 1 for a :class:`~estimator.exceptions.BoltTensionError`, ``OSError``
  or ``ValueError``), re-raising with ``--debug``; it also asks BLAS for one thread;
- :class:`ArgumentParser` raises :class:`UsageError` instead of exiting;
- :func:`add_common_options` (``--debug``, ``--quiet``), :func:`add_bolt_options`
  (``--bolt`` / ``--config``, read back with :func:`bolt_source`) and
  :func:`add_parallel_options` (``--jobs``, ``--scheduler``) keep the options alike;
- :func:`configure_logging` routes library logging to stderr;
- :func:`progress` draws the progress bar of anything that takes more than a few seconds.

Example
-------
>>> def body(argv):
...     args = build_parser().parse_args(argv)
...     configure_logging(args.debug, args.quiet)
...     return 0
>>> def main(argv=None):
...     return run_main("my-command", body, argv)
"""

from __future__ import annotations

import argparse
import logging
import os
import sys
from collections.abc import Callable, Iterable, Iterator
from typing import TypeVar

from estimator.exceptions import BoltTensionError

__all__ = ["EXIT_FAILURE", "EXIT_USAGE", "ArgumentParser", "UsageError", "add_common_options",
           "add_bolt_options", "bolt_source", "add_parallel_options", "configure_logging",
           "single_threaded_blas", "run_main", "progress"]

T = TypeVar("T")

EXIT_FAILURE = 1
EXIT_USAGE = 2


class ArgumentParser(argparse.ArgumentParser):
    """argparse parser that raises instead of calling ``sys.exit`` on a usage error."""

    def error(self, message: str):  # noqa: D401 - argparse API
        """Raise :class:`UsageError` instead of printing usage and exiting.

        Parameters
        ----------
        message : str
            argparse's description of the usage error.

        Raises
        ------
        UsageError
            Always.
        """
        raise UsageError(message)


class UsageError(BoltTensionError):
    """Bad command-line usage (exit code 2); a :class:`BoltTensionError` like every error a
    user can trigger."""


def add_common_options(parser: argparse.ArgumentParser) -> None:
    """Add ``--debug`` and ``--quiet`` to ``parser``.

    Parameters
    ----------
    parser : argparse.ArgumentParser
        Parser of a command; modified in place.
    """
    parser.add_argument("--debug", action="store_true",
                        help="show full tracebacks and debug logging")
    parser.add_argument("--quiet", action="store_true", help="no progress output")


def add_bolt_options(parser: argparse.ArgumentParser, *, required: bool = True) -> None:
    """Add the bolt-type options ``--bolt NAME`` and ``--config PATH`` to ``parser``.

    Parameters
    ----------
    parser : argparse.ArgumentParser
        The command's parser.
    required : bool
        Whether :func:`bolt_source` insists on one of them.
    """
    group = parser.add_argument_group("bolt type")
    group.add_argument("--bolt", help="shipped bolt type, e.g. M12x260")
    group.add_argument("--config", help="path of a bolt config YAML (instead of --bolt)")
    parser.set_defaults(_bolt_required=required)


def bolt_source(args: argparse.Namespace) -> str | None:
    """What :func:`estimator.load_bolt` takes, from ``--bolt`` / ``--config``.

    Parameters
    ----------
    args : argparse.Namespace
        Parsed arguments of a parser given :func:`add_bolt_options`.

    Returns
    -------
    str or None
        The shipped name, or the config's absolute path (workers in other folders can read
        it); None when neither is given and they are optional.

    Raises
    ------
    UsageError
        When both are given, or neither and one is required.
    """
    if args.bolt and args.config:
        raise UsageError("give either --bolt NAME or --config PATH, not both")
    if args.config:
        return os.path.abspath(args.config)
    if args.bolt:
        return args.bolt
    if getattr(args, "_bolt_required", True):
        raise UsageError("the bolt type is required: --bolt NAME or --config PATH")
    return None


def add_parallel_options(parser: argparse.ArgumentParser) -> None:
    """Add ``--jobs N`` and ``--scheduler ADDRESS|local`` (a dask.distributed cluster).

    Parameters
    ----------
    parser : argparse.ArgumentParser
        The command's parser. ``--jobs`` defaults to None (the caller decides: 1 locally,
        the number of cores for ``--scheduler local``).
    """
    group = parser.add_argument_group("parallel runs")
    group.add_argument("--jobs", type=int,
                       help="parallel worker processes (default 1; with --scheduler local: "
                            "Dask workers, default the number of cores)")
    group.add_argument("--scheduler", metavar="ADDRESS",
                       help="run the files on a dask.distributed cluster: a scheduler "
                            "address (tcp://host:8786), or 'local' to start one on this "
                            "machine")


def configure_logging(debug: bool = False, quiet: bool = False) -> None:
    """Route library logging to stderr: warnings by default, everything with ``--debug``.

    Parameters
    ----------
    debug : bool, optional
        Log everything (DEBUG level); takes precedence over ``quiet``.
    quiet : bool, optional
        Log errors only (ERROR level).
    """
    level = logging.DEBUG if debug else (logging.ERROR if quiet else logging.WARNING)
    logging.basicConfig(level=level, format="%(levelname)s: %(message)s", stream=sys.stderr,
                        force=True)


def single_threaded_blas() -> None:
    """Ask BLAS for one thread unless the user chose otherwise.

    The numerical work here is on small matrices, where BLAS threads only contend (10-50x
    slower on a loaded machine); parallelism comes from ``--jobs`` instead. Takes effect only
    before numpy is first imported, which the CLIs ensure by importing it lazily.
    """
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(var, "1")


def run_main(prog: str, body: Callable[[list[str] | None], int],
             argv: list[str] | None) -> int:
    """Run ``body(argv)`` and turn expected errors into one-line messages and exit codes.

    A :class:`UsageError` exits 2; a :class:`BoltTensionError` or ``OSError`` exits 1 with
    ``prog: error: message`` on stderr. With ``--debug`` in ``argv`` the traceback is re-raised.

    Parameters
    ----------
    prog : str
        Command name, the prefix of the error messages.
    body : callable
        ``body(args) -> int``, the command itself; it gets the argument list.
    argv : list of str or None
        Command-line arguments; None reads ``sys.argv[1:]``.

    Returns
    -------
    int
        The exit code: ``body``'s, 2 on a usage error, 1 on a :class:`BoltTensionError`,
        ``OSError`` or ``ValueError``, 130 on Ctrl-C.

    Raises
    ------
    BoltTensionError
        Only with ``--debug`` in ``argv`` (likewise ``OSError`` and ``ValueError``), so that the
        traceback is shown.
    """
    single_threaded_blas()
    args = list(sys.argv[1:] if argv is None else argv)
    debug = "--debug" in args
    try:
        return int(body(args))
    except UsageError as exc:
        print(f"{prog}: usage error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except (BoltTensionError, OSError, ValueError) as exc:
        if debug:
            raise
        print(f"{prog}: error: {_one_line(exc)}", file=sys.stderr)
        return EXIT_FAILURE
    except KeyboardInterrupt:
        print(f"{prog}: interrupted", file=sys.stderr)
        return 130


def _one_line(exc: BaseException) -> str:
    """The error message on one line, with the file name of an OSError."""
    text = str(exc) or exc.__class__.__name__
    if isinstance(exc, OSError) and exc.filename and str(exc.filename) not in text:
        text = f"{exc.filename}: {text}"
    return " ".join(text.split())


def progress(items: Iterable[T], total: int | None = None, label: str = "",
             enabled: bool = True, stream=None) -> Iterator[T]:
    """Yield ``items`` while drawing a text progress bar on stderr.

    On a terminal the bar redraws in place after every item; otherwise (a log file, CI) it
    prints about ten lines. Nothing is drawn when ``enabled`` is false.

    Parameters
    ----------
    items : iterable
        What to iterate over.
    total : int, optional
        Number of items, when ``items`` has no length (e.g. a generator of results).
    label : str
        Text before the bar.
    enabled : bool
        Draw the bar at all.
    stream : file, optional
        Where to draw (default stderr).

    Yields
    ------
    object
        Each item of ``items``, in order.
    """
    stream = sys.stderr if stream is None else stream
    if total is None:
        try:
            total = len(items)  # type: ignore[arg-type]
        except TypeError:
            items = list(items)
            total = len(items)
    if not enabled or total == 0:
        yield from items
        return
    tty = bool(getattr(stream, "isatty", lambda: False)())
    every = 1 if tty else max(1, total // 10)
    width = 30
    for i, item in enumerate(items, 1):
        yield item
        if tty or i % every == 0 or i == total:
            filled = int(width * i / total)
            end = "\r" if tty and i < total else "\n"
            stream.write(f"{label} [{'#' * filled}{'-' * (width - filled)}] {i}/{total}{end}")
            stream.flush()
