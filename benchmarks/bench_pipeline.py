"""The main job end to end: one signal in-process, the CLI from a cold start, batch
throughput, and the coverage of the credible intervals on SYNTHETIC taps.

Targets: one signal (read, identify, invert) <= 0.3 s in-process; the CLI on one file from a
cold start <= 1.3 x the bare import of the numpy and scipy modules that run imports (issue
14); batch >= 20 signals/s on 2 cores with the grid inversion (issue 14; the scaling table is
``bench_batch.py``); 90 % intervals containing the truth 85-95 % of the time.

Cold start: the baseline imports exactly the numpy/scipy modules (``sys.modules``) that the
CLI run ended with, in a fresh interpreter; both are run alternately, several times, and the
ratio of the medians is reported. Bytecode caching is allowed (``PYTHONDONTWRITEBYTECODE`` is
removed, one warm-up run writes ``__pycache__``), as for an installed package.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
SAMPLES = ROOT / "sample_signals"
BIN = Path(sys.executable).parent


def _in_process(out):
    """One signal end to end in this process, CPU time (BLAS single-threaded), and the part
    outside identification (the identification's own CPU time, measured around each call,
    subtracted)."""
    import estimator.signal.modal as modal
    from estimator import load_bolt
    from estimator.app.pipeline import EstimateOptions, estimate_file

    bolt = load_bolt("M12x260")
    bolt.surrogate()
    files = sorted((SAMPLES / "M12x260").glob("step_*.wav"))
    spent = []
    identify = modal.identify

    def timed_identify(*args, **kwargs):
        c0 = time.process_time()
        try:
            return identify(*args, **kwargs)
        finally:
            spent.append(time.process_time() - c0)

    modal.identify = timed_identify
    try:
        for inversion in ("emcee", "grid"):
            opts = EstimateOptions(inversion=inversion)
            estimate_file(files[0], bolt, rng=np.random.default_rng(0), options=opts)  # warm
            times, rest = [], []
            for i, f in enumerate(files):
                spent.clear()
                c0 = time.process_time()
                est = estimate_file(f, bolt, rng=np.random.default_rng(i), options=opts)
                times.append(time.process_time() - c0)
                rest.append(times[-1] - sum(spent))
                assert est.ok, est.message
            out[f"one_signal_cpu_s_{inversion}_median"] = float(np.median(times))
            out[f"one_signal_cpu_s_{inversion}_max"] = float(np.max(times))
            out[f"one_signal_cpu_s_{inversion}_outside_identify_median"] = float(
                np.median(rest))
    finally:
        modal.identify = identify
    from estimator.signal.recording import read_recording

    rec = read_recording(files[4])
    band = bolt.frequency_band_hz(1)
    c0 = time.process_time()
    for _ in range(10):
        identify(rec.samples, rec.fs_hz, f_range_hz=band)
    out["identify_1s_48kHz_mode1_band_cpu_ms"] = 100 * (time.process_time() - c0)


_COLD_REPEATS = 7


def _env():
    """Subprocess environment: one BLAS thread, bytecode caching allowed."""
    env = dict(os.environ, OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1")
    env.pop("PYTHONDONTWRITEBYTECODE", None)
    return env


def _numeric_modules(argv, env) -> list[str]:
    """The numpy and scipy modules loaded at the end of ``estimate-tension argv``."""
    import json

    code = ("import json, sys\nfrom estimator.cli.estimate_tension import main\n"
            f"main({argv!r})\n"
            "print(json.dumps(sorted(m for m in sys.modules "
            "if m.split('.')[0] in ('numpy', 'scipy'))), file=sys.stderr)")
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         env=env, check=True)
    return json.loads(run.stderr.strip().splitlines()[-1])


def _cold_start(out):
    exe = BIN / "estimate-tension"
    sample = str(SAMPLES / "M12x260" / "step_05.wav")
    env = _env()
    for label, extra in (("emcee", []), ("grid", ["--inversion", "grid"])):
        argv = [sample, "--bolt", "M12x260", *extra]
        mods = _numeric_modules(argv, env)  # also the warm-up (pycache, surrogate cache)
        baseline = f"import importlib\nfor m in {mods!r}:\n    importlib.import_module(m)\n"
        cli, base = [], []
        for _ in range(_COLD_REPEATS):
            t0 = time.perf_counter()
            subprocess.run([str(exe), *argv], check=True, capture_output=True, env=env)
            cli.append(time.perf_counter() - t0)
            t0 = time.perf_counter()
            subprocess.run([sys.executable, "-c", baseline], check=True, env=env)
            base.append(time.perf_counter() - t0)
        out[f"cli_one_file_{label}_wall_s_median"] = float(np.median(cli))
        out[f"numpy_scipy_import_{label}_wall_s_median"] = float(np.median(base))
        out[f"cold_start_ratio_{label}"] = float(np.median(cli) / np.median(base))
    out["load_average_1min"] = os.getloadavg()[0]


def _cli(out):
    exe = BIN / "estimate-tension"
    with tempfile.TemporaryDirectory() as tmp:
        # A campaign: both bolts' sequences, 4 copies each (104 signals in 8 folders).
        campaign = Path(tmp) / "campaign"
        for k in range(4):
            for bolt in ("M12x260",):
                shutil.copytree(SAMPLES / bolt, campaign / f"{bolt}_{k}")
        n = sum(1 for _ in campaign.rglob("step_*"))
        for inversion in ("grid", "emcee"):
            t0 = time.perf_counter()
            subprocess.run([str(exe), str(campaign), "--bolt", "M12x260", "--jobs", "2",
                            "--quiet", "--inversion", inversion, "--out",
                            str(Path(tmp) / "r.csv")], check=True, capture_output=True,
                           env=_env())
            wall = time.perf_counter() - t0
            out[f"batch_signals_per_s_jobs2_{inversion}"] = n / wall
        out["batch_n_signals"] = n


def _coverage(out):
    from estimator import load_bolt
    from estimator.sim.coverage import simulate_coverage

    for name in ("M12x260", "M12x140"):
        bolt = load_bolt(name)
        res = simulate_coverage(bolt, 300, rng=np.random.default_rng(11))
        for k, v in res.to_dict().items():
            out[f"coverage_{name}_{k}"] = v
        res = simulate_coverage(bolt, 150, rng=np.random.default_rng(12),
                                calibration_uncertainty=True)
        for k, v in res.to_dict().items():
            out[f"coverage_with_calibration_draws_{name}_{k}"] = v
        res = simulate_coverage(bolt, 40, rng=np.random.default_rng(13), inversion="emcee")
        out[f"coverage_emcee_{name}_coverage90"] = res.coverage90
        out[f"coverage_emcee_{name}_rmse_kN"] = res.to_dict()["rmse_kN"]


def main() -> dict:
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    out: dict = {}
    _in_process(out)
    _cold_start(out)
    _cli(out)
    _coverage(out)
    print("main job (targets: one signal <= 0.3 s, cold start ratio <= 1.3, batch >= 20/s, "
          "coverage90 in 0.85-0.95)")
    for k, v in out.items():
        print(f"  {k:58s} {v:10.4g}" if isinstance(v, float) else f"  {k:58s} {v}")
    return out


if __name__ == "__main__":
    main()
