"""``tension-server`` as a real process on a free loopback port: a restart keeps the stored
results and the jobs, and a job cut off by a crash resumes after the restart.

Also the thin CLI: usage errors exit 2 without starting anything.
"""

from __future__ import annotations

import io
import os
import signal
import socket
import subprocess
import sys
import time
import zipfile
from pathlib import Path

import pytest

from estimator.cli import tension_server

httpx = pytest.importorskip("httpx")

SAMPLES = Path(__file__).resolve().parents[1] / "sample_signals" / "M12x260"
START_WAIT_S = 90.0
JOB_WAIT_S = 180.0


class TestCli:
    @pytest.mark.parametrize("argv, fragment", [
        (["--workers", "0"], "--workers"), (["--port", "0"], "--port"),
        (["--queue", "0"], "--queue"), (["--max-upload-mb", "-1"], "--max-upload-mb"),
        (["--token", " "], "--token"), (["--bogus"], "unrecognized")])
    def test_usage_errors_exit_2(self, argv, fragment, capsys):
        assert tension_server.main(argv) == 2
        err = capsys.readouterr().err
        assert err.startswith("tension-server: usage error") and fragment in err


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Server:
    """A ``tension-server`` child process bound to 127.0.0.1."""

    def __init__(self, data_dir: Path, log: Path):
        self.port = _free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        self.log = open(log, "ab")  # noqa: SIM115 - closed in stop()
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "estimator.cli.tension_server", "--host", "127.0.0.1",
             "--port", str(self.port), "--data-dir", str(data_dir), "--workers", "1",
             "--quiet"], stdout=self.log, stderr=subprocess.STDOUT, start_new_session=True)
        deadline = time.monotonic() + START_WAIT_S
        while True:
            if self.proc.poll() is not None:
                raise RuntimeError(f"tension-server exited with {self.proc.returncode}; "
                                   f"see {log}")
            try:
                if httpx.get(self.url + "/v1/health", timeout=2).status_code == 200:
                    return
            except httpx.TransportError:
                pass
            if time.monotonic() > deadline:
                self.stop(signal.SIGKILL)
                raise RuntimeError(f"tension-server did not answer in {START_WAIT_S} s")
            time.sleep(0.2)

    def stop(self, sig=signal.SIGTERM) -> None:
        if self.proc.poll() is None:
            os.killpg(self.proc.pid, sig)  # the server and its worker processes
            try:
                self.proc.wait(timeout=30)
            except subprocess.TimeoutExpired:
                os.killpg(self.proc.pid, signal.SIGKILL)
                self.proc.wait(timeout=30)
        self.log.close()


def _zip(names) -> bytes:
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as zf:
        for n in names:
            zf.write(SAMPLES / n, f"campaign/M12x260/{n}")
    return buf.getvalue()


def _wait_job(url, job_id) -> dict:
    deadline = time.monotonic() + JOB_WAIT_S
    while time.monotonic() < deadline:
        st = httpx.get(f"{url}/v1/jobs/{job_id}", timeout=10).json()
        if st["status"] in ("done", "failed"):
            return st
        time.sleep(0.2)
    raise AssertionError(f"job {job_id} not finished after {JOB_WAIT_S} s: {st}")


@pytest.mark.slow
def test_restart_keeps_results_and_jobs(tmp_path):
    data = tmp_path / "data"
    log = tmp_path / "server.log"
    grid = {"bolt": "M12x260", "inversion": "grid"}
    srv = Server(data, log)
    try:
        r = httpx.post(srv.url + "/v1/estimate", data=grid, timeout=120, files=[
            ("files", ("step_05.wav", (SAMPLES / "step_05.wav").read_bytes()))])
        assert r.status_code == 200, r.text
        first = r.json()
        job = httpx.post(srv.url + "/v1/jobs", data={"bolt": "M12x260"}, timeout=60,
                         files=[("files", ("c.zip", _zip(["step_01.wav", "step_02.wav"])))])
        assert job.status_code == 202
        done_id = job.json()["id"]
        assert _wait_job(srv.url, done_id)["status"] == "done"
        csv_before = httpx.get(f"{srv.url}/v1/jobs/{done_id}/results.csv").text
        # a job the server cannot finish: it crashes (SIGKILL) right after accepting it
        cut = httpx.post(srv.url + "/v1/jobs", data={"bolt": "M12x260"}, timeout=60,
                         files=[("files", ("d.zip", _zip(["step_03.wav", "step_04.wav",
                                                          "step_05.wav"])))])
        assert cut.status_code == 202
        cut_id = cut.json()["id"]
    finally:
        srv.stop(signal.SIGKILL)

    srv = Server(data, log)
    try:
        stored = httpx.get(srv.url + "/v1/results?limit=100").json()
        assert first in [s["result"] for s in stored]
        assert httpx.get(f"{srv.url}/v1/jobs/{done_id}").json()["status"] == "done"
        assert httpx.get(f"{srv.url}/v1/jobs/{done_id}/results.csv").text == csv_before
        st = _wait_job(srv.url, cut_id)  # resumed from its stored inputs
        assert st["status"] == "done", st
        assert st["progress"] == {"done": 3, "total": 3}
        rows = httpx.get(f"{srv.url}/v1/jobs/{cut_id}/results.csv").text.strip().splitlines()
        assert len(rows) == 4
        stored = httpx.get(srv.url + "/v1/results?limit=100").json()
        assert sum(s["job_id"] == cut_id for s in stored) == 3  # once each, not twice
    finally:
        srv.stop()
    assert srv.proc.returncode is not None
