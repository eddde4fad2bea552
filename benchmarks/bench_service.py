"""The estimation service under load, against 127.0.0.1 only (bounded: a fixed number of
requests, each with a timeout).

Targets (issue 13): a warm single-file ``POST /v1/estimate`` with the grid inversion, median
<= 100 ms; with emcee <= 350 ms; ``--workers 2`` on 2 cores >= 8 estimates/s under the load
test, with no errors, and as many stored results as requests. The in-process pipeline time of
the same file is measured beside it, so the service's own overhead is visible.

Usage: ``python benchmarks/bench_service.py [--requests 200] [--clients 8]`` (or via
``make bench``).
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
SAMPLES = ROOT / "sample_signals" / "M12x260"
FILES = [f"step_{i:02d}.wav" for i in range(1, 11)]
START_WAIT_S = 120.0
REQUEST_TIMEOUT_S = 120.0


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class _Server:
    def __init__(self, data_dir: str, workers: int, queue: int):
        import httpx

        self.url = f"http://127.0.0.1:{_free_port()}"
        port = self.url.rsplit(":", 1)[1]
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "estimator.cli.tension_server", "--host", "127.0.0.1",
             "--port", port, "--data-dir", data_dir, "--workers", str(workers),
             "--queue", str(queue), "--quiet"],
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
        deadline = time.monotonic() + START_WAIT_S
        while True:
            if self.proc.poll() is not None:
                raise RuntimeError(f"tension-server exited with {self.proc.returncode}")
            try:
                if httpx.get(self.url + "/v1/health", timeout=2).status_code == 200:
                    break
            except httpx.TransportError:
                pass
            if time.monotonic() > deadline:
                self.stop()
                raise RuntimeError("tension-server did not start")
            time.sleep(0.2)

    def stop(self):
        if self.proc.poll() is None:
            os.killpg(self.proc.pid, signal.SIGTERM)
            try:
                self.proc.wait(timeout=30)
            except subprocess.TimeoutExpired:
                os.killpg(self.proc.pid, signal.SIGKILL)
                self.proc.wait(timeout=30)


def _cpu_s(pid: int) -> float:
    """CPU time (user + system, s) of process ``pid`` so far (Linux /proc; NaN elsewhere)."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return float("nan")
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _children(pid: int) -> list[int]:
    try:
        text = Path(f"/proc/{pid}/task/{pid}/children").read_text()
    except OSError:
        return []
    return [int(x) for x in text.split()]


def _server_cpu(pid: int) -> tuple[float, float]:
    """CPU time (s) of the server's own process (event loop, uploads, SQLite, JSON) and of
    its worker processes (the numerical work)."""
    return _cpu_s(pid), sum(_cpu_s(c) for c in _children(pid))


def _post(client, url, name, inversion):
    data = (SAMPLES / name).read_bytes()
    t0 = time.perf_counter()
    r = client.post(url + "/v1/estimate", data={"bolt": "M12x260", "inversion": inversion},
                    files=[("files", (name, data))], timeout=REQUEST_TIMEOUT_S)
    return time.perf_counter() - t0, r.status_code, _compute_s(r)


def _compute_s(response) -> float:
    """The worker's compute time from the ``Server-Timing`` header, s (NaN if absent)."""
    for part in response.headers.get("server-timing", "").split(","):
        name, _, dur = part.strip().partition(";dur=")
        if name == "compute":
            return float(dur) / 1e3
    return float("nan")


def _pipeline_s(inversion: str, n: int) -> float:
    from estimator import load_bolt
    from estimator.app.pipeline import EstimateOptions, estimate_file

    bolt = load_bolt("M12x260")
    bolt.surrogate()
    opts = EstimateOptions(inversion=inversion)
    times = []
    for i in range(n + 1):
        t0 = time.perf_counter()
        estimate_file(SAMPLES / FILES[i % len(FILES)], bolt, rng=np.random.default_rng(i),
                      options=opts)
        times.append(time.perf_counter() - t0)
    return float(np.median(times[1:]))


def _single(out: dict, n_grid: int, n_emcee: int) -> None:
    import httpx

    with tempfile.TemporaryDirectory() as d:
        srv = _Server(d, workers=1, queue=8)
        try:
            with httpx.Client() as c:
                for inv in ("grid", "emcee"):
                    _post(c, srv.url, FILES[4], inv)  # warm the worker
                for inv, n in (("grid", n_grid), ("emcee", n_emcee)):
                    times, codes, computes = [], [], []
                    cpu0 = _server_cpu(srv.proc.pid)
                    for i in range(n):
                        t, code, comp = _post(c, srv.url, FILES[i % len(FILES)], inv)
                        times.append(t)
                        codes.append(code)
                        computes.append(comp)
                    cpu1 = _server_cpu(srv.proc.pid)
                    # CPU per request (load distorts it far less than wall time): the
                    # server's own process is what the service adds; the worker's, the work.
                    out[f"single_{inv}_server_cpu_ms"] = 1e3 * (cpu1[0] - cpu0[0]) / n
                    out[f"single_{inv}_worker_cpu_ms"] = 1e3 * (cpu1[1] - cpu0[1]) / n
                    out[f"single_{inv}_median_ms"] = 1e3 * float(np.median(times))
                    out[f"single_{inv}_p90_ms"] = 1e3 * float(np.percentile(times, 90))
                    # the worker's own time (pipeline + plot data), and what the service adds
                    out[f"single_{inv}_compute_median_ms"] = 1e3 * float(np.median(computes))
                    out[f"single_{inv}_overhead_median_ms"] = 1e3 * float(
                        np.median(np.subtract(times, computes)))
                    out[f"single_{inv}_errors"] = sum(c != 200 for c in codes)
                t0 = time.perf_counter()
                for _ in range(20):
                    c.get(srv.url + "/v1/health")
                out["health_ms"] = 1e3 * (time.perf_counter() - t0) / 20
        finally:
            srv.stop()
    out["pipeline_grid_median_ms"] = 1e3 * _pipeline_s("grid", n_grid)
    out["pipeline_emcee_median_ms"] = 1e3 * _pipeline_s("emcee", n_emcee)


def _load(out: dict, requests: int, clients: int, workers: int) -> None:
    import httpx

    lat: list[float] = []
    codes: list[int] = []
    lock = threading.Lock()
    counter = iter(range(requests))
    health: list[float] = []

    def client_loop():
        with httpx.Client() as c:
            while True:
                with lock:
                    i = next(counter, None)
                if i is None:
                    return
                try:
                    t, code, _ = _post(c, srv.url, FILES[i % len(FILES)], "grid")
                except httpx.HTTPError:
                    t, code = float("nan"), -1
                with lock:
                    lat.append(t)
                    codes.append(code)

    with tempfile.TemporaryDirectory() as d:
        srv = _Server(d, workers=workers, queue=4 * clients)
        try:
            with httpx.Client() as c:
                for i in range(2 * workers):  # warm every worker
                    _post(c, srv.url, FILES[i % len(FILES)], "grid")
                before = len(c.get(srv.url + "/v1/results?limit=1000").json())
            threads = [threading.Thread(target=client_loop) for _ in range(clients)]
            cpu0 = _server_cpu(srv.proc.pid)
            t0 = time.perf_counter()
            for t in threads:
                t.start()
            with httpx.Client() as c:  # /v1/health keeps answering during the load
                while any(t.is_alive() for t in threads):
                    h0 = time.perf_counter()
                    c.get(srv.url + "/v1/health", timeout=REQUEST_TIMEOUT_S)
                    health.append(time.perf_counter() - h0)
                    time.sleep(0.25)
            for t in threads:
                t.join()
            wall = time.perf_counter() - t0
            cpu1 = _server_cpu(srv.proc.pid)
            with httpx.Client() as c:
                after = len(c.get(srv.url + "/v1/results?limit=1000").json())
        finally:
            srv.stop()
    ok = np.array([t for t, c in zip(lat, codes, strict=True) if c == 200])
    out[f"load_workers{workers}_requests"] = requests
    out[f"load_workers{workers}_clients"] = clients
    out[f"load_workers{workers}_throughput_per_s"] = requests / wall
    server_cpu, worker_cpu = (b - a for a, b in zip(cpu0, cpu1, strict=True))
    out[f"load_workers{workers}_server_cpu_ms_per_request"] = 1e3 * server_cpu / requests
    out[f"load_workers{workers}_worker_cpu_ms_per_request"] = 1e3 * worker_cpu / requests
    # What 2 cores could serve from the measured CPU per request, if nothing else ran.
    out[f"load_workers{workers}_cpu_bound_per_s"] = (
        min(os.cpu_count() or 1, workers + 1) * requests / (server_cpu + worker_cpu))
    out[f"load_workers{workers}_p50_ms"] = 1e3 * float(np.median(ok)) if ok.size else None
    out[f"load_workers{workers}_p99_ms"] = (1e3 * float(np.percentile(ok, 99))
                                            if ok.size else None)
    out[f"load_workers{workers}_errors"] = sum(c != 200 for c in codes)
    out[f"load_workers{workers}_stored_equals_requests"] = (after - before) == requests
    out[f"load_workers{workers}_health_max_ms"] = 1e3 * max(health) if health else None


def main(requests: int = 200, clients: int = 8) -> dict:
    """Run the service benchmarks; returns the figures (latencies in ms)."""
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(var, "1")
    logging.getLogger("estimator").setLevel(logging.ERROR)  # quality flags are in results
    out: dict = {"cores": os.cpu_count()}
    _single(out, n_grid=15, n_emcee=10)
    _load(out, requests, clients, workers=2)
    out["targets"] = "grid median <= 100 ms, emcee <= 350 ms, workers 2 >= 8/s, no errors"
    return out


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--requests", type=int, default=200)
    ap.add_argument("--clients", type=int, default=8)
    a = ap.parse_args()
    print(json.dumps(main(a.requests, a.clients), indent=2))
