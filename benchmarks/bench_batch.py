"""Batch throughput and how it scales: ``--jobs 1, 2, 4`` and a Dask LocalCluster with 2
workers, on the same SYNTHETIC campaign, and the workers 100 000 files an hour would take.

The campaign is copies of the shipped SYNTHETIC sample WAVs (``sample_signals/M12x260``), 10
files per folder with a ``step`` manifest (tracked sequences), in a temporary folder. Every
copy has its own name, hence its own seed. Each configuration runs the real command line
(``estimate-tension FOLDER --bolt M12x260 --inversion grid``), so start-up, the process pool
or the cluster, tracking and the CSV are all in the wall time. The CSVs of all
configurations are compared: they must be identical.

Target (issue 14): >= 20 signals/s on 2 cores with the grid inversion.

``BENCH_BATCH_FILES`` (default 500) sets the campaign size; ``BENCH_BATCH_CONFIGS`` a
comma-separated subset of ``jobs1,jobs2,jobs4,dask2``.
"""

from __future__ import annotations

import math
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SAMPLES = ROOT / "sample_signals" / "M12x260"
BIN = Path(sys.executable).parent
FILES_PER_FOLDER = 10
FILES_PER_HOUR = 100_000
CONFIGS = {
    "jobs1": ["--jobs", "1"],
    "jobs2": ["--jobs", "2"],
    "jobs4": ["--jobs", "4"],
    "dask2": ["--scheduler", "local", "--jobs", "2"],
}


def make_campaign(root: Path, n_files: int) -> Path:
    """``n_files`` SYNTHETIC recordings in folders of 10 with a step manifest."""
    sources = sorted(SAMPLES.glob("step_[0-9][0-9].wav"))
    campaign = root / "campaign"
    for k in range(math.ceil(n_files / FILES_PER_FOLDER)):
        folder = campaign / f"bolt_{k:04d}"
        folder.mkdir(parents=True)
        rows = ["# SYNTHETIC copies of sample_signals/M12x260 for the batch benchmark",
                "file,step"]
        for i in range(min(FILES_PER_FOLDER, n_files - k * FILES_PER_FOLDER)):
            src = sources[i % len(sources)]
            shutil.copy(src, folder / src.name)
            rows.append(f"{src.name},{i + 1}")
        (folder / "manifest.csv").write_text("\n".join(rows) + "\n")
    return campaign


def _children_cpu_s() -> float:
    """CPU time (user + system, s) of the finished child processes and their descendants."""
    import resource

    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def run_config(name: str, campaign: Path, out_csv: Path) -> tuple[float, float]:
    """Wall time and CPU time (s; the command, its pool or cluster workers) of one
    configuration on the campaign."""
    exe = BIN / "estimate-tension"
    env = dict(os.environ, OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1")
    c0, t0 = _children_cpu_s(), time.perf_counter()
    subprocess.run([str(exe), str(campaign), "--bolt", "M12x260", "--inversion", "grid",
                    "--quiet", "--out", str(out_csv)] + CONFIGS[name], check=True,
                   capture_output=True, env=env, cwd=campaign.parent, timeout=7200)
    return time.perf_counter() - t0, _children_cpu_s() - c0


def workers_for(rate_per_worker: float, files: int = FILES_PER_HOUR,
                seconds: float = 3600.0) -> int:
    """Workers needed for ``files`` in ``seconds`` at ``rate_per_worker`` signals/s each."""
    return math.ceil(files / seconds / rate_per_worker)


def main() -> dict:
    n_files = int(os.environ.get("BENCH_BATCH_FILES", "500"))
    names = [c for c in os.environ.get("BENCH_BATCH_CONFIGS", ",".join(CONFIGS)).split(",")
             if c]
    out: dict = {"n_files": n_files, "cpu_count": os.cpu_count(),
                 "load_average_1min_before": os.getloadavg()[0]}
    with tempfile.TemporaryDirectory() as tmp:
        campaign = make_campaign(Path(tmp), n_files)
        csvs = {}
        for name in names:
            csv = Path(tmp) / f"{name}.csv"
            wall, cpu = run_config(name, campaign, csv)
            csvs[name] = csv.read_text()
            out[f"{name}_wall_s"] = wall
            out[f"{name}_signals_per_s"] = n_files / wall
            out[f"{name}_cpu_s"] = cpu
            out[f"{name}_cpu_ms_per_signal"] = 1e3 * cpu / n_files
            # On a shared machine the wall rate says more about the others than the code:
            # the rate 2 idle cores would give at the measured CPU per signal.
            out[f"{name}_cpu_bound_signals_per_s_2_cores"] = 2 * n_files / cpu
            print(f"  {name:6s} {wall:8.1f} s  {n_files / wall:6.1f} signals/s  "
                  f"CPU {1e3 * cpu / n_files:6.1f} ms/signal", flush=True)
        out["identical_csv"] = len(set(csvs.values())) == 1
    base = out.get("jobs1_signals_per_s")
    for name in names:
        if base:
            out[f"{name}_speedup"] = out[f"{name}_signals_per_s"] / base
    if "dask2_signals_per_s" in out:
        per_worker = out["dask2_signals_per_s"] / 2
        out["dask_signals_per_s_per_worker"] = per_worker
        out["workers_for_100k_files_per_hour"] = workers_for(per_worker)
    out["load_average_1min_after"] = os.getloadavg()[0]
    print("batch scaling (target: >= 20 signals/s on 2 cores, grid inversion)")
    for k, v in out.items():
        print(f"  {k:40s} {v:10.4g}" if isinstance(v, float) else f"  {k:40s} {v}")
    return out


if __name__ == "__main__":
    main()
