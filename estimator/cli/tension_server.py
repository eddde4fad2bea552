"""``tension-server``: the estimation service (HTTP API and web page).

    tension-server                                 http://127.0.0.1:8000/ , data in ./tension-data
    tension-server --data-dir /srv/bolts --workers 2 --token "$TOKEN"

The page is at ``/``, the API under ``/v1/`` and its OpenAPI docs at ``/docs`` (served
offline). Stop it with Ctrl-C; results and jobs are kept in ``--data-dir``.
"""

from __future__ import annotations

import sys

from estimator.cli.common import (
    ArgumentParser,
    UsageError,
    add_common_options,
    configure_logging,
    run_main,
)

PROG = "tension-server"


def build_parser() -> ArgumentParser:
    """The ``tension-server`` argument parser.

    Returns
    -------
    ArgumentParser
        Raises :class:`~estimator.cli.common.UsageError` on bad usage instead of exiting.
    """
    p = ArgumentParser(prog=PROG, description="Serve bolt-tension estimates over HTTP: a JSON "
                       "API (/v1/...), a web page (/) and OpenAPI docs (/docs).")
    p.add_argument("--host", default="127.0.0.1",
                   help="address to bind (default 127.0.0.1: this machine only)")
    p.add_argument("--port", type=int, default=8000, help="TCP port (default 8000)")
    p.add_argument("--data-dir", default="tension-data",
                   help="SQLite database, stored inputs, jobs and extra bolt configs "
                        "(DIR/configs/*.yaml); default ./tension-data")
    p.add_argument("--token", help="require 'Authorization: Bearer TOKEN' on every endpoint "
                                   "but GET /v1/health, the page and /docs")
    p.add_argument("--workers", type=int, default=1,
                   help="worker processes for the numerical work (default 1)")
    p.add_argument("--max-upload-mb", type=float, default=50.0,
                   help="size limit of one request's uploads, MB (default 50)")
    p.add_argument("--max-unzipped-mb", type=float, default=500.0,
                   help="limit of a job zip's uncompressed size, MB (default 500)")
    p.add_argument("--queue", type=int, default=32,
                   help="estimates and jobs admitted at once; more get 503 (default 32)")
    p.add_argument("--scheduler", metavar="ADDRESS",
                   help="Dask scheduler for /v1/jobs (e.g. tcp://10.0.0.5:8786)")
    add_common_options(p)
    return p


def _body(argv) -> int:
    """Check the options and serve until stopped; returns the exit code 0."""
    args = build_parser().parse_args(argv)
    configure_logging(args.debug, args.quiet)
    if not 0 < args.port < 65536:
        raise UsageError(f"--port must be in 1..65535, got {args.port}")
    if args.workers < 1:
        raise UsageError(f"--workers must be >= 1, got {args.workers}")
    if not args.max_upload_mb > 0 or not args.max_unzipped_mb > 0:
        raise UsageError("--max-upload-mb and --max-unzipped-mb must be > 0")
    if args.queue < 1:
        raise UsageError(f"--queue must be >= 1, got {args.queue}")
    if args.token is not None and not args.token.strip():
        raise UsageError("--token must not be empty")

    import uvicorn

    from estimator.service.app import Settings, create_app

    app = create_app(Settings(data_dir=args.data_dir, token=args.token, workers=args.workers,
                              max_upload_mb=args.max_upload_mb,
                              max_unzipped_mb=args.max_unzipped_mb, queue_size=args.queue,
                              scheduler=args.scheduler))
    uvicorn.run(app, host=args.host, port=args.port,
                log_level="debug" if args.debug else ("warning" if args.quiet else "info"))
    return 0


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``tension-server``; returns the exit code.

    Parameters
    ----------
    argv : list of str, optional
        Command-line arguments (``tension-server --help`` lists them); None reads ``sys.argv[1:]``.

    Returns
    -------
    int
        Exit code: 0 on success, 1 on an error, 2 on a usage error, 130 when interrupted
        (:func:`estimator.cli.common.run_main`).
    """
    return run_main(PROG, _body, argv)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
