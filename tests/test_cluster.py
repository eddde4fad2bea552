"""The Dask backend (estimator.app.cluster): identical results to ``--jobs 1`` on the real
``dask scheduler`` / ``dask worker`` commands and on a LocalCluster with 2 worker processes,
faults (a worker killed mid-batch, an unreachable scheduler). Everything binds to 127.0.0.1
and every wait is bounded."""

from __future__ import annotations

import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from estimator.app import cluster
from estimator.app.batch import estimate_paths, results_table
from estimator.app.pipeline import EstimateOptions
from estimator.cli import estimate_tension
from estimator.exceptions import BoltTensionError

distributed = pytest.importorskip("distributed")

ROOT = Path(__file__).resolve().parents[1]
SAMPLES = ROOT / "sample_signals" / "M12x260"
DASK = Path(sys.executable).parent / "dask"
BOLT = "M12x260"
GRID = EstimateOptions(inversion="grid", use_higher_modes=False)
START_TIMEOUT_S = 120  # a loaded 2-core CI machine imports scipy slowly in each worker
BATCH_TIMEOUT_S = 300


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def campaign(tmp_path_factory) -> Path:
    """A tracked sequence with a broken file, and an inspection folder (SYNTHETIC samples)."""
    root = tmp_path_factory.mktemp("campaign") / "campaign"
    seq = root / "boltA"
    seq.mkdir(parents=True)
    for name in ("step_02.wav", "step_07.wav", "step_09.wav"):
        shutil.copy(SAMPLES / name, seq / name)
    (seq / "step_05.wav").write_bytes(b"RIFF\x00\x00not a wav")
    (seq / "manifest.csv").write_text("file,step\nstep_02.wav,1\nstep_05.wav,2\n"
                                      "step_07.wav,3\nstep_09.wav,4\n")
    insp = root / "inspection"
    insp.mkdir()
    for name in ("step_03.wav", "step_06.csv"):
        shutil.copy(SAMPLES / name, insp / name)
    return root


@pytest.fixture(scope="module")
def reference(campaign) -> str:
    """The results CSV of ``--jobs 1``."""
    return results_table(estimate_paths([campaign], BOLT, options=GRID)).to_csv(index=False)


def _stop(procs, logs):
    for proc in reversed(procs):
        proc.terminate()
    for proc in reversed(procs):
        try:
            proc.wait(timeout=30)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout=30)
    for f in logs:
        f.close()


@pytest.fixture(scope="module")
def dask_cluster(tmp_path_factory):
    """The real ``dask scheduler`` and ``dask worker --nworkers 2`` commands on loopback,
    shared by the module (starting a cluster is most of these tests' time): two
    single-threaded worker processes under nannies, in another working folder than the
    tests (paths travel, not samples)."""
    tmp = tmp_path_factory.mktemp("dask")
    port = free_port()
    address = f"tcp://127.0.0.1:{port}"
    env = dict(os.environ, OMP_NUM_THREADS="1")
    logs = [open(tmp / f"{n}.log", "w") for n in ("scheduler", "worker")]
    procs = [subprocess.Popen([str(DASK), "scheduler", "--host", "127.0.0.1", "--port",
                               str(port), "--no-dashboard"], stdout=logs[0],
                              stderr=subprocess.STDOUT, env=env, cwd=tmp)]
    try:
        procs.append(subprocess.Popen(
            [str(DASK), "worker", address, "--host", "127.0.0.1", "--nworkers", "2",
             "--nthreads", "1", "--no-dashboard"], stdout=logs[1],
            stderr=subprocess.STDOUT, env=env, cwd=tmp))
        client = distributed.Client(address, timeout=START_TIMEOUT_S)
        client.wait_for_workers(2, timeout=START_TIMEOUT_S)
        yield address, client
        client.close()
    finally:
        _stop(procs, logs)


@pytest.mark.slow
class TestRealCluster:
    def test_real_dask_scheduler_and_worker_commands(self, campaign, reference,
                                                     dask_cluster):
        address, _ = dask_cluster
        results = estimate_paths([campaign], BOLT, options=GRID, scheduler=address)
        table = results_table(results)
        assert table.to_csv(index=False) == reference
        # The broken file is its error row; the sequence is tracked, the inspection is not.
        assert (table["status"] == "error").sum() == 1
        # Every step of the sequence has a tracked value (the broken step is predicted).
        assert table.loc[table["sequence"] == "boltA", "tracked_tension_kN"].notna().sum() == 4
        assert table.loc[table["sequence"] == "", "tracked_tension_kN"].isna().all()

    def test_progress_fed_by_completed_futures(self, campaign, dask_cluster):
        address, _ = dask_cluster
        seen = []

        def bar(it, total):
            for item in it:
                seen.append(total)
                yield item

        estimate_paths([campaign], BOLT, options=GRID, scheduler=address, progress=bar)
        assert seen == [6] * 6

    def test_cli_scheduler_option(self, campaign, reference, dask_cluster, tmp_path, capsys):
        address, _ = dask_cluster
        out = tmp_path / "r.csv"
        code = estimate_tension.main([str(campaign), "--bolt", BOLT, "--inversion", "grid",
                                      "--lowest-mode-only", "--scheduler", address,
                                      "--out", str(out), "--quiet"])
        capsys.readouterr()
        assert code == 0 and out.read_text() == reference

    def test_a_worker_killed_mid_batch_loses_nothing(self, campaign, reference, dask_cluster):
        address, client = dask_cluster
        pids = client.run(os.getpid)  # worker address -> pid of a process this test started
        killed = []

        def kill_a_busy_worker(it, total):
            for item in it:
                if not killed:
                    busy = [w for w, tasks in client.processing().items() if tasks]
                    victim = busy[0] if busy else next(iter(pids))
                    os.kill(pids[victim], signal.SIGKILL)
                    killed.append(victim)
                yield item

        results = estimate_paths([campaign], BOLT, options=GRID, scheduler=address,
                                 progress=kill_a_busy_worker)
        assert killed
        assert results_table(results).to_csv(index=False) == reference
        # (The nanny restarts the killed worker; this is the last test of the cluster.)


class TestScheduler:
    def test_error_row_for_a_task_that_never_returns(self):
        from estimator.app.batch import FileTask

        task = FileTask((0, 0), "/x/a.wav", "a.wav")
        est = cluster._error_estimate(task, BOLT, distributed.KilledWorker("k", "w", 3))
        assert est.status == "error" and est.message.startswith("a.wav: ")
        assert "died" in est.message
        other = cluster._error_estimate(task, BOLT, RuntimeError("boom"))
        assert other.message == "a.wav: RuntimeError: boom"

    def test_unreachable_scheduler_is_one_line_naming_the_address(self, capsys):
        address = f"tcp://127.0.0.1:{free_port()}"
        t0 = time.monotonic()
        code = estimate_tension.main([str(SAMPLES / "step_05.wav"), str(SAMPLES /
                                                                         "step_06.wav"),
                                      "--bolt", BOLT, "--scheduler", address])
        err = capsys.readouterr().err
        assert code == 1 and address in err and "cannot reach" in err
        assert len(err.strip().splitlines()) == 1 and "Traceback" not in err
        assert time.monotonic() - t0 < 60  # a short timeout, not a hang

    def test_connect_names_the_address(self):
        address = f"tcp://127.0.0.1:{free_port()}"
        with pytest.raises(BoltTensionError, match=address.replace(".", r"\.")):
            cluster.connect(address, timeout_s=1.0)


@pytest.mark.slow
class TestLocalOption:
    def test_scheduler_local_starts_and_stops_a_cluster(self, campaign, reference):
        # --scheduler local --jobs 2: a LocalCluster with 2 worker processes.
        results = estimate_paths([campaign], BOLT, options=GRID, scheduler="local", jobs=2)
        assert results_table(results).to_csv(index=False) == reference
