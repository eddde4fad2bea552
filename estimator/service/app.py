"""The estimation service: a FastAPI application over :mod:`estimator.service.engine`.

``create_app(Settings(...))`` builds the app; ``tension-server`` (estimator/cli/tension_server.py)
serves it with uvicorn. Endpoints (see ``/docs``): ``GET /v1/health``, ``GET /v1/bolts``,
``POST /v1/estimate``, ``POST /v1/jobs``, ``GET /v1/jobs/{id}``,
``GET /v1/jobs/{id}/results.csv``, ``GET /v1/results``, ``GET /v1/results/{id}``; the page at
``/``.

Every error is ``{"error": "<one line>"}``: 400/422 bad input, 401 missing or wrong token,
404 unknown bolt, job or result, 413 over a size limit, 503 (with ``Retry-After``) when the
bounded queue is full, 500 for a bug (logged, the server keeps serving).
"""

from __future__ import annotations

import asyncio
import concurrent.futures
import datetime as dt
import logging
import math
import multiprocessing
import os
import secrets
import time
import uuid
from concurrent.futures.process import BrokenProcessPool
from contextlib import asynccontextmanager
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Annotated

from fastapi import FastAPI, File, Form, Query, Request, UploadFile
from fastapi.exceptions import RequestValidationError
from fastapi.openapi.docs import get_swagger_ui_html
from fastapi.responses import FileResponse, JSONResponse, Response
from fastapi.staticfiles import StaticFiles
from starlette.exceptions import HTTPException as StarletteHTTPException

from estimator import __version__
from estimator.exceptions import BoltTensionError
from estimator.service import engine
from estimator.service.store import Store
from estimator.service.uploads import (
    TooLargeError,
    UploadError,
    display_name,
    extract_zip,
    is_zip,
    save_stream,
)

__all__ = ["Settings", "create_app", "ApiError"]

logger = logging.getLogger(__name__)

STATIC_DIR = Path(__file__).resolve().parent / "static"
MB = 1_000_000
# multipart framing and the small form fields on top of the files themselves
_FORM_OVERHEAD_BYTES = 1 * MB


@dataclass
class Settings:
    """Server settings (the options of ``tension-server``).

    Attributes
    ----------
    data_dir : path
        Database, stored inputs, job folders and extra configs (``DIR/configs/*.yaml``).
    token : str or None
        When set, every endpoint but ``GET /v1/health``, the page and the docs needs
        ``Authorization: Bearer <token>``.
    workers : int
        Worker processes for the numerical work; 0 runs it in one thread of the server
        process (tests).
    max_upload_mb : float
        Size limit of one request's uploads, MB (413 beyond).
    max_unzipped_mb : float
        Limit of a zip's total uncompressed size, MB (413 beyond: a zip bomb).
    max_zip_members : int
        Limit of a zip's number of entries (413 beyond).
    queue_size : int
        Estimates and jobs admitted at once (running or waiting); 503 beyond.
    retry_after_s : int
        The ``Retry-After`` of a 503, seconds.
    scheduler : str or None
        Dask scheduler address for ``/v1/jobs`` (``--scheduler``).
    """

    data_dir: str | os.PathLike = "tension-data"
    token: str | None = None
    workers: int = 1
    max_upload_mb: float = 50.0
    max_unzipped_mb: float = 500.0
    max_zip_members: int = 10_000
    queue_size: int = 32
    retry_after_s: int = 2
    scheduler: str | None = None


class ApiError(Exception):
    """An error answered as ``{"error": message}`` with ``status``."""

    def __init__(self, status: int, message: str, headers: dict | None = None):
        super().__init__(message)
        self.status = status
        self.message = " ".join(str(message).split())
        self.headers = headers


def _error(status: int, message: str, headers: dict | None = None) -> JSONResponse:
    """The JSON error response ``{"error": message}`` (message on one line)."""
    return JSONResponse({"error": " ".join(str(message).split())}, status_code=status,
                        headers=headers)


class _Guard:
    """Pure ASGI middleware: the token check and the request size limit, before the body is
    read. A body without Content-Length is counted as it arrives and cut at the limit."""

    def __init__(self, app, *, token: str | None, max_body_bytes: int):
        self.app = app
        self.token = token
        self.max_body = max_body_bytes

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http":
            return await self.app(scope, receive, send)
        path, method = scope["path"], scope["method"]
        if self.token is not None and path.startswith("/v1/") and not (
                path == "/v1/health" and method in ("GET", "HEAD")):
            headers = dict(scope["headers"])
            auth = headers.get(b"authorization", b"").decode("latin-1")
            scheme, _, given = auth.partition(" ")
            if scheme.lower() != "bearer" or not secrets.compare_digest(
                    given.strip().encode(), self.token.encode()):
                msg = ("missing Authorization: Bearer token" if not auth
                       else "wrong token in the Authorization header")
                return await _error(401, msg, {"WWW-Authenticate": "Bearer"})(
                    scope, receive, send)
        if method in ("POST", "PUT"):
            length = dict(scope["headers"]).get(b"content-length")
            if length is not None and length.isdigit() and int(length) > self.max_body:
                return await _error(413, f"request of {int(length) / MB:.3g} MB is over the "
                                    f"upload limit of {self.max_body / MB:.3g} MB")(
                    scope, receive, send)
            seen = 0

            async def counted():
                nonlocal seen
                message = await receive()
                if message["type"] == "http.request":
                    seen += len(message.get("body", b""))
                    if seen > self.max_body:
                        scope.setdefault("state", {})["too_large"] = True
                        return {"type": "http.request", "body": b"", "more_body": False}
                return message

            return await self.app(scope, counted, send)
        return await self.app(scope, receive, send)


class Service:
    """State of a running server: store, worker pool, bounded queue, bolt registry."""

    def __init__(self, settings: Settings):
        self.settings = settings
        self.store = Store(settings.data_dir)
        self.pending = 0
        self.executor: concurrent.futures.Executor | None = None
        self.tasks: set[asyncio.Task] = set()
        self._bolts: tuple | None = None

    # --- bolts ---------------------------------------------------------------------------
    def bolts(self) -> dict[str, dict]:
        """Known bolt types: shipped, then ``DIR/configs/*.yaml`` (a clash keeps the
        shipped one). Re-read only when the configs folder changes (names and modification
        times); an invalid extra config is skipped with a warning.

        Returns
        -------
        dict of str to dict
            Name -> description (``tension_range_kN`` in kN, ``n_modes``, ``synthetic``,
            ``origin``) with the ``_source`` the workers load.
        """
        extra = sorted(self.store.configs_dir.glob("*.y*ml"))
        key = tuple((p.name, p.stat().st_mtime_ns) for p in extra if p.is_file())
        if self._bolts is not None and self._bolts[0] == key:
            return self._bolts[1]
        from estimator.model.config import load_config, shipped_bolts, shipped_config_path

        out: dict[str, dict] = {}
        for name in shipped_bolts():
            out[name] = _describe(load_config(shipped_config_path(name)), name, "shipped")
        for path in extra:
            try:
                cfg = load_config(path)
            except BoltTensionError as exc:
                logger.warning("extra config skipped: %s", exc)
                continue
            if cfg.name in out:
                logger.warning("%s: bolt %s is shipped; the shipped config is served", path,
                               cfg.name)
                continue
            out[cfg.name] = _describe(cfg, str(path.resolve()), "data-dir")
        self._bolts = (key, out)
        return out

    def bolt_source(self, name: str) -> str:
        """The config source (shipped name or path) the workers load for a bolt name.

        Parameters
        ----------
        name : str
            A name from :meth:`bolts`.

        Returns
        -------
        str
            The shipped name or the absolute config path.

        Raises
        ------
        ApiError
            404 for an unknown bolt.
        """
        known = self.bolts()
        if name not in known:
            raise ApiError(404, f"field 'bolt': unknown bolt {name!r}; known bolts are "
                           f"{', '.join(known) or 'none'} (GET /v1/bolts)")
        return known[name]["_source"]

    # --- workers -------------------------------------------------------------------------
    def start(self) -> None:
        """Start the worker pool (each worker loads every bolt) and resume unfinished jobs."""
        sources = [b["_source"] for b in self.bolts().values()]
        if self.settings.workers <= 0:
            self.executor = concurrent.futures.ThreadPoolExecutor(1)
            self.executor.submit(engine.init_worker, sources)
        else:
            for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
                os.environ.setdefault(var, "1")
            self.executor = concurrent.futures.ProcessPoolExecutor(
                self.settings.workers, mp_context=multiprocessing.get_context("spawn"),
                initializer=engine.init_worker, initargs=(sources,))
            for _ in range(self.settings.workers):  # start and warm every worker now
                self.executor.submit(os.getpid)
        for job_id in self.store.unfinished_jobs():
            self._resume(job_id)

    def stop(self) -> None:
        """Stop the worker pool without waiting and close the store."""
        if self.executor is not None:
            self.executor.shutdown(wait=False, cancel_futures=True)
        self.store.close()

    def admit(self) -> None:
        """Take a place in the bounded queue.

        Raises
        ------
        ApiError
            503 with ``Retry-After`` when the queue is full.
        """
        if self.pending >= self.settings.queue_size:
            raise ApiError(503, f"the queue is full ({self.pending} estimates and jobs "
                           f"waiting or running); retry later",
                           {"Retry-After": str(self.settings.retry_after_s)})
        self.pending += 1

    async def run(self, fn, *args):
        """Run ``fn(*args)`` in the pool; the caller was admitted and releases its place.

        Parameters
        ----------
        fn : callable
            A picklable function of :mod:`estimator.service.engine`.
        *args
            Its arguments.

        Returns
        -------
        object
            What ``fn`` returns.

        Raises
        ------
        ApiError
            500 when a worker process died (the pool is restarted).
        """
        loop = asyncio.get_running_loop()
        try:
            return await loop.run_in_executor(self.executor, fn, *args)
        except BrokenProcessPool:
            logger.error("a worker process died; restarting the pool")
            self.executor.shutdown(wait=False, cancel_futures=True)
            self.start_pool_only()
            raise ApiError(500, "a worker process died during the estimate; retry") from None

    def start_pool_only(self) -> None:
        """Start a fresh worker pool (after a worker died), without resuming jobs."""
        sources = [b["_source"] for b in self.bolts().values()]
        self.executor = concurrent.futures.ProcessPoolExecutor(
            max(1, self.settings.workers), mp_context=multiprocessing.get_context("spawn"),
            initializer=engine.init_worker, initargs=(sources,))

    # --- jobs ----------------------------------------------------------------------------
    def job_root(self, job_id: str) -> Path:
        """The folder of a job's stored inputs.

        Parameters
        ----------
        job_id : str
            The job's id.

        Returns
        -------
        pathlib.Path
            ``jobs/<job_id>`` under the data folder.
        """
        return self.store.jobs_dir / job_id

    def launch(self, job_id: str) -> None:
        """Run a stored job in the background (the caller has been admitted).

        Parameters
        ----------
        job_id : str
            The stored job's id.
        """
        task = asyncio.get_running_loop().create_task(self._run_job(job_id))
        self.tasks.add(task)
        task.add_done_callback(self.tasks.discard)

    def _resume(self, job_id: str) -> None:
        """Queue again a job left unfinished by a restart, or fail it if its inputs are lost."""
        job = self.store.job(job_id)
        ok = (self.job_root(job_id) / "unzipped").is_dir() if job["kind"] == "zip" else all(
            Path(p).is_file() for p, _, _ in job["inputs"])
        if not ok:
            self.store.set_job_status(job_id, "failed", "the job's stored inputs were lost "
                                      "before a restart")
            return
        logger.info("job %s: resumed after a restart", job_id)
        self.store.set_job_status(job_id, "queued", None, done=0)
        self.pending += 1
        self.launch(job_id)

    async def _run_job(self, job_id: str) -> None:
        """Run a job and release its queue place, whatever happens."""
        try:
            await self._run_job_admitted(job_id)
        finally:
            self.pending -= 1

    async def _run_job_admitted(self, job_id: str) -> None:
        """Run a job in the pool and store its results, or fail it with the reason."""
        job = self.store.job(job_id)  # "running" once a worker takes it (engine.run_job)
        try:
            params = engine.RunParams(**_params_from_json(job["options"]))
            out = await self.run(engine.run_job, job_id, str(self.store.db_path), job["kind"],
                                 job["inputs"], str(self.job_root(job_id) / "unzipped"),
                                 params, self.settings.scheduler)
        except Exception as exc:  # the job fails with a reason; the server keeps serving
            logger.warning("job %s failed", job_id, exc_info=True)
            reason = exc.message if isinstance(exc, ApiError) else _one_line(exc)
            self.store.set_job_status(job_id, "failed", reason)
            return
        self.store.delete_job_results(job_id)
        self.store.add_results(out["rows"], bolt=job["bolt"], options=job["options"],
                               job_id=job_id)
        self.store.set_job_status(job_id, "done", None, done=out["total"])


def _describe(cfg, source: str, origin: str) -> dict:
    """The ``GET /v1/bolts`` description of a config, with the source workers load."""
    return {"name": cfg.name, "tension_range_kN": [float(v) for v in cfg.tension_range_kN],
            "n_modes": int(cfg.n_modes), "synthetic": bool(cfg.synthetic),
            "description": cfg.description,
            "population": getattr(cfg, "population", None) is not None, "origin": origin,
            "_source": source}


def _finite(obj):
    """``obj`` with NaN and infinities as None: strict JSON for stored records."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: _finite(v) for k, v in obj.items()}
    if isinstance(obj, list):
        return [_finite(v) for v in obj]
    return obj


def _one_line(exc: BaseException) -> str:
    """The error message on one line (the class name when it has none)."""
    return " ".join(str(exc).split()) or exc.__class__.__name__


# --- options: the form fields mirror the CLI options --------------------------------------
_METHODS = ("auto", "esprit", "pencil", "halfpower")
_INVERSIONS = ("auto", "emcee", "grid")


def _channel(value: str | None):
    """A form's channel field: None when empty, an int index, or the text as given."""
    if value is None or value == "":
        return None
    return int(value) if value.lstrip("-").isdigit() else value


def _prior(text: str | None):
    """A form's ``prior_kN`` field ``"MEAN STD"`` (kN) as a pair, None when empty (422 if bad)."""
    if text is None or text.strip() == "":
        return None
    parts = text.replace(",", " ").split()
    try:
        vals = [float(p) for p in parts]
    except ValueError:
        vals = []
    if len(vals) != 2 or not all(math.isfinite(v) for v in vals):
        raise ApiError(422, f"field 'prior_kN': expected 'MEAN STD' in kN, got {text!r}")
    if not vals[1] > 0:
        raise ApiError(422, "field 'prior_kN': STD must be > 0")
    return (vals[0], vals[1])


def _params(bolt_source: str, *, method, inversion, no_damping, lowest_mode_only, prior_kN,
            increment_kN, not_monotone, seed, channel, force_channel, fs_hz, sequence,
            folder: bool) -> engine.RunParams:
    """The run's parameters from the form fields, checked as the CLI checks them (422)."""
    if method not in _METHODS:
        raise ApiError(422, f"field 'method': must be one of {', '.join(_METHODS)}, got "
                       f"{method!r}")
    if inversion not in _INVERSIONS:
        raise ApiError(422, f"field 'inversion': must be one of {', '.join(_INVERSIONS)}, "
                       f"got {inversion!r}")
    if inversion == "auto":  # as the CLI: grid for folders (batch throughput), else emcee
        inversion = "grid" if folder else "emcee"
    if increment_kN is not None and not increment_kN > 0:
        raise ApiError(422, "field 'increment_kN': must be > 0")
    if fs_hz is not None and not (math.isfinite(fs_hz) and fs_hz > 0):
        raise ApiError(422, "field 'fs_hz': must be > 0")
    return engine.RunParams(
        bolt_source=bolt_source, method=method, inversion=inversion,
        use_damping=not no_damping, use_higher_modes=not lowest_mode_only,
        prior_kN=_prior(prior_kN), channel=_channel(channel),
        force_channel=_channel(force_channel), fs_hz=fs_hz, seed=seed, sequence=sequence,
        increment_kN=increment_kN, monotone=not not_monotone)


def _params_json(p: engine.RunParams) -> dict:
    """Run parameters as JSON-ready data (the prior as a list)."""
    d = asdict(p)
    d["prior_kN"] = list(p.prior_kN) if p.prior_kN else None
    return d


def _params_from_json(d: dict) -> dict:
    """Keyword arguments of :class:`engine.RunParams` from :func:`_params_json` data."""
    d = dict(d)
    if d.get("prior_kN"):
        d["prior_kN"] = tuple(d["prior_kN"])
    return d


def _public_options(p: engine.RunParams) -> dict:
    """The options a result shows (without the server-side config source)."""
    d = _params_json(p)
    d.pop("bolt_source")
    return d


def _since(text: str | None) -> float | None:
    """A ``since`` query (ISO 8601, UTC by default, or Unix seconds) as Unix time, s (422)."""
    if text is None or text == "":
        return None
    try:
        return float(text)
    except ValueError:
        pass
    try:
        t = dt.datetime.fromisoformat(text.replace("Z", "+00:00"))
    except ValueError:
        raise ApiError(422, f"field 'since': expected an ISO 8601 time or Unix seconds, got "
                       f"{text!r}") from None
    if t.tzinfo is None:
        t = t.replace(tzinfo=dt.UTC)
    return t.timestamp()


# --- the application ---------------------------------------------------------------------
# Module level: with postponed annotations FastAPI resolves these names in the module.
Files = Annotated[list[UploadFile], File(description="recordings (WAV, CSV, UFF)")]
BoltF = Annotated[str, Form(description="a bolt name from GET /v1/bolts")]


def create_app(settings: Settings | None = None) -> FastAPI:
    """Build the service. Workers start (and stored jobs resume) at application start-up.

    Parameters
    ----------
    settings : Settings, optional
        Server settings (upload limits in MB, ``retry_after_s`` in s); the defaults when None.

    Returns
    -------
    FastAPI
        The application; errors are answered as ``{"error": message}`` with a status code.
    """
    settings = settings or Settings()
    service = Service(settings)
    max_bytes = int(settings.max_upload_mb * MB)

    @asynccontextmanager
    async def lifespan(app):
        service.start()
        try:
            yield
        finally:
            service.stop()

    app = FastAPI(title="bolt-tension", version=__version__, docs_url=None, redoc_url=None,
                  lifespan=lifespan,
                  description="Bolt tension (preload) from tap-test recordings, with "
                              "credible intervals. Results equal `estimate-tension --json`.")
    app.state.service = service
    app.add_middleware(_Guard, token=settings.token,
                       max_body_bytes=max_bytes + _FORM_OVERHEAD_BYTES)
    app.mount("/static", StaticFiles(directory=STATIC_DIR), name="static")
    _add_error_handlers(app, settings)
    _add_page(app)
    _add_estimation_routes(app, service, settings, max_bytes)
    _add_job_route(app, service, settings, max_bytes)
    _add_result_routes(app, service)
    return app


def _add_error_handlers(app: FastAPI, settings: Settings) -> None:
    """Every error answered as ``{"error": message}``: API errors, validation (422, or 413
    for a body cut at the upload limit), HTTP errors and bugs (500, logged)."""
    @app.exception_handler(ApiError)
    async def _api_error(request: Request, exc: ApiError):
        return _error(exc.status, exc.message, exc.headers)

    @app.exception_handler(RequestValidationError)
    async def _validation(request: Request, exc: RequestValidationError):
        if request.scope.get("state", {}).get("too_large"):
            return _error(413, f"request body is over the upload limit of "
                               f"{settings.max_upload_mb:g} MB")
        errs = exc.errors()
        if not errs:
            return _error(422, "invalid request")
        e = errs[0]
        loc = [str(x) for x in e.get("loc", ()) if x not in ("body", "query", "path")]
        field = loc[0] if loc else "request"
        msg = "is required" if e.get("type") == "missing" else e.get("msg", "is invalid")
        return _error(422, f"field '{field}': {msg}")

    @app.exception_handler(StarletteHTTPException)
    async def _http(request: Request, exc: StarletteHTTPException):
        if request.scope.get("state", {}).get("too_large"):
            return _error(413, f"request body is over the upload limit of "
                               f"{settings.max_upload_mb:g} MB")
        return _error(exc.status_code, str(exc.detail), getattr(exc, "headers", None))

    @app.exception_handler(Exception)
    async def _bug(request: Request, exc: Exception):
        logger.error("internal error on %s %s", request.method, request.url.path, exc_info=exc)
        return _error(500, f"internal error: {_one_line(exc)}")


def _add_page(app: FastAPI) -> None:
    """The web page (``/``) and the offline Swagger UI (``/docs``)."""
    @app.get("/", include_in_schema=False)
    async def page():
        return FileResponse(STATIC_DIR / "index.html", media_type="text/html")

    @app.get("/docs", include_in_schema=False)
    async def docs():
        # Swagger UI is vendored under static/swagger-ui (Apache-2.0): /docs works offline.
        return get_swagger_ui_html(openapi_url=app.openapi_url, title="bolt-tension API",
                                   swagger_js_url="/static/swagger-ui/swagger-ui-bundle.js",
                                   swagger_css_url="/static/swagger-ui/swagger-ui.css",
                                   swagger_favicon_url="/static/swagger-ui/favicon-32x32.png")


async def _save(service: Service, files: list[UploadFile], max_bytes: int,
                dest: Path | None = None) -> list:
    """Stream uploads to the store (content-addressed inputs, or ``dest``), checked against
    the upload limit (413); returns the saved uploads in order."""
    saved = []
    for i, f in enumerate(files):
        name = display_name(f.filename, fallback=f"upload_{i + 1}")
        try:
            up = await asyncio.to_thread(
                save_stream, f.file, dest or service.store.inputs_dir,
                service.store.tmp_dir, name=name, max_bytes=max_bytes)
        except TooLargeError as exc:
            raise ApiError(413, str(exc)) from None
        finally:
            await f.close()
        service.store.add_input(up.sha256, up.size_bytes, up.ext)
        saved.append(up)
    return saved


def _unique_names(saved):
    """Engine uploads with distinct display names (``a.wav``, ``a.wav (2)``, ...)."""
    seen: dict[str, int] = {}
    out = []
    for up in saved:
        n = seen.get(up.name, 0)
        seen[up.name] = n + 1
        name = up.name if n == 0 else f"{up.name} ({n + 1})"
        out.append(engine.Upload(up.path, name, up.sha256))
    return out


def _add_estimation_routes(app: FastAPI, service: Service, settings: Settings,
                           max_bytes: int) -> None:
    """Health, bolts and the synchronous ``/v1/estimate``."""
    @app.get("/v1/health", summary="Liveness and version")
    async def health():
        return {"status": "ok", "version": __version__, "workers": settings.workers,
                "queued_or_running": service.pending}

    @app.get("/v1/bolts", summary="Bolt types the server knows")
    async def bolts():
        return [{k: v for k, v in b.items() if not k.startswith("_")}
                for b in service.bolts().values()]

    @app.post("/v1/estimate", summary="Estimate the tension from recordings",
              response_description="exactly what `estimate-tension --json` prints: an object "
                                   "for one file, a list for several (in the order given)")
    async def estimate(
            files: Files, bolt: BoltF,
            method: Annotated[str, Form(description="auto, esprit, pencil or halfpower")]
            = "auto",
            inversion: Annotated[str, Form(description="auto (= emcee), emcee or grid")]
            = "auto",
            no_damping: Annotated[bool, Form()] = False,
            lowest_mode_only: Annotated[bool, Form()] = False,
            prior_kN: Annotated[str | None, Form(description="'MEAN STD', kN")] = None,
            increment_kN: Annotated[float | None, Form(description="tracker, kN")] = None,
            not_monotone: Annotated[bool, Form()] = False,
            seed: Annotated[int, Form()] = 0,
            channel: Annotated[str | None, Form()] = None,
            force_channel: Annotated[str | None, Form()] = None,
            fs_hz: Annotated[float | None, Form(description="for CSV without one, Hz")]
            = None,
            sequence: Annotated[bool, Form(description="several files are one tightening "
                                                       "sequence, in the order given")]
            = False):
        params = _params(service.bolt_source(bolt), method=method, inversion=inversion,
                         no_damping=no_damping, lowest_mode_only=lowest_mode_only,
                         prior_kN=prior_kN, increment_kN=increment_kN,
                         not_monotone=not_monotone, seed=seed, channel=channel,
                         force_channel=force_channel, fs_hz=fs_hz, sequence=sequence,
                         folder=False)
        if not files:
            raise ApiError(422, "field 'files': at least one recording is required")
        service.admit()
        t0 = time.perf_counter()
        try:
            uploads = _unique_names(await _save(service, files, max_bytes))
            out = await service.run(engine.estimate_uploads, uploads, params)
        finally:
            service.pending -= 1
        ids = service.store.add_results(out["rows"], bolt=bolt,
                                        options=_public_options(params))
        results = [r["result"] for r in out["rows"]]
        headers = {"X-Result-Ids": ",".join(map(str, ids)),
                   # the worker's compute time and the handler's total, ms (benchmarks)
                   "Server-Timing": f"compute;dur={1e3 * out['compute_s']:.1f}, "
                                    f"total;dur={1e3 * (time.perf_counter() - t0):.1f}"}
        if all(r.get("status") == "error" for r in results):
            first = results[0].get("error", "no tension could be estimated")
            raise ApiError(422, first if len(results) == 1 else
                           f"every file failed; first: {first}", headers)
        return Response(out["json"], media_type="application/json", headers=headers)


def _add_job_route(app: FastAPI, service: Service, settings: Settings, max_bytes: int) -> None:
    """``POST /v1/jobs``: a batch job from a zip of a campaign folder or many recordings."""
    @app.post("/v1/jobs", status_code=202, summary="Start a batch job",
              response_description='{"id": ...}; poll GET /v1/jobs/{id}')
    async def jobs(
            files: Annotated[list[UploadFile], File(description="a zip of a campaign folder, "
                                                                "or many recordings")],
            bolt: BoltF,
            method: Annotated[str, Form()] = "auto",
            inversion: Annotated[str, Form(description="auto (= grid for a zip), emcee or "
                                                       "grid")] = "auto",
            no_damping: Annotated[bool, Form()] = False,
            lowest_mode_only: Annotated[bool, Form()] = False,
            prior_kN: Annotated[str | None, Form()] = None,
            increment_kN: Annotated[float | None, Form()] = None,
            not_monotone: Annotated[bool, Form()] = False,
            seed: Annotated[int, Form()] = 0,
            channel: Annotated[str | None, Form()] = None,
            force_channel: Annotated[str | None, Form()] = None,
            fs_hz: Annotated[float | None, Form()] = None,
            sequence: Annotated[bool, Form()] = False):
        source = service.bolt_source(bolt)
        if not files:
            raise ApiError(422, "field 'files': a zip or at least one recording is required")
        service.admit()
        job_id = uuid.uuid4().hex[:16]
        root = service.job_root(job_id)
        try:
            kind, inputs, total = await _store_job_inputs(service, settings, files, root,
                                                          max_bytes)
            params = _params(source, method=method, inversion=inversion,
                             no_damping=no_damping, lowest_mode_only=lowest_mode_only,
                             prior_kN=prior_kN, increment_kN=increment_kN,
                             not_monotone=not_monotone, seed=seed, channel=channel,
                             force_channel=force_channel, fs_hz=fs_hz, sequence=sequence,
                             folder=kind == "zip")
        except BaseException:
            service.pending -= 1
            from estimator.service.uploads import remove_tree

            remove_tree(root)
            raise
        service.store.add_job(job_id, bolt=bolt, options=_params_json(params), kind=kind,
                              inputs=inputs, total=total)
        service.launch(job_id)
        return JSONResponse({"id": job_id, "status": "queued"}, status_code=202,
                            headers={"Location": f"/v1/jobs/{job_id}"})


async def _store_job_inputs(service: Service, settings: Settings, files: list[UploadFile],
                            root: Path, max_bytes: int) -> tuple[str, list, int]:
    """Store a job's uploads under ``root``: a zip is extracted (checked: members, total size;
    413 or 400), recordings are kept content-addressed. Returns (kind, inputs, total files)."""
    root.mkdir(parents=True)
    if len(files) == 1:
        (zip_up,) = await _save(service, files, max_bytes, dest=root)
        kind = "zip" if is_zip(zip_up.path) else "files"
    else:
        kind = "files"
    if kind == "zip":
        try:
            n = await asyncio.to_thread(
                extract_zip, zip_up.path, root / "unzipped", archive=zip_up.name,
                max_members=settings.max_zip_members,
                max_total_bytes=int(settings.max_unzipped_mb * MB))
        except TooLargeError as exc:
            raise ApiError(413, str(exc)) from None
        except UploadError as exc:
            raise ApiError(400, str(exc)) from None
        os.unlink(zip_up.path)
        inputs: list = []
        total = n
    else:
        saved = [zip_up] if len(files) == 1 else await _save(service, files, max_bytes)
        if len(files) == 1:  # a single recording: keep it content-addressed
            target = service.store.input_path(zip_up.sha256, zip_up.ext)
            os.replace(zip_up.path, target)
            saved = [type(zip_up)(str(target), zip_up.name, zip_up.sha256,
                                  zip_up.size_bytes, zip_up.ext)]
            service.store.add_input(zip_up.sha256, zip_up.size_bytes, zip_up.ext)
        inputs = [[u.path, u.name, u.sha256] for u in _unique_names(saved)]
        total = len(inputs)
    return kind, inputs, total


def _add_result_routes(app: FastAPI, service: Service) -> None:
    """A job's status and CSV, and the stored results."""
    def _job(job_id: str) -> dict:
        job = service.store.job(job_id)
        if job is None:
            raise ApiError(404, f"unknown job {job_id!r}")
        return job

    @app.get("/v1/jobs/{job_id}", summary="Status and progress of a job")
    async def job_status(job_id: str):
        job = _job(job_id)
        out = {"id": job["id"], "status": job["status"],
               "progress": {"done": job["done"], "total": job["total"]}, "bolt": job["bolt"],
               "created": job["created"], "updated": job["updated"]}
        if job["error"]:
            out["error"] = job["error"]
        if job["status"] == "done":
            out["results_csv"] = f"/v1/jobs/{job_id}/results.csv"
        return out

    @app.get("/v1/jobs/{job_id}/results.csv", summary="The batch CSV of a finished job")
    async def job_csv(job_id: str):
        job = _job(job_id)
        path = service.job_root(job_id) / "results.csv"
        if job["status"] != "done" or not path.is_file():
            raise ApiError(409, f"job {job_id} is {job['status']}; the CSV exists when it "
                           "is done")
        return FileResponse(path, media_type="text/csv",
                            filename=f"job_{job_id}_tension_results.csv")

    @app.get("/v1/results", summary="Stored results, newest first")
    async def results(limit: Annotated[int, Query(ge=1, le=1000)] = 50,
                      bolt: str | None = None,
                      since: Annotated[str | None, Query(description="ISO 8601 or Unix s")]
                      = None):
        return _finite(service.store.list_results(limit=limit, bolt=bolt, since=_since(since)))

    @app.get("/v1/results/{result_id}", summary="One stored result, with what the page plots")
    async def result(result_id: int):
        rec = service.store.get_result(result_id)
        if rec is None:
            raise ApiError(404, f"unknown result {result_id}")
        return _finite(rec)
