"""The front end on hostile SYNTHETIC recordings, and long records' memory and time.

For each case of :data:`estimator.sim.hostile.HOSTILE_CASES` (clipping, no pre-trigger, mains
hum, a fixture mode beside the band, pink noise, a DC drift, low SNR) and for doublets split
0.05-1 % at SNR 20-50 dB, a seeded Monte Carlo reports the RMS error of f and zeta over the
Cramér-Rao bound of the usable data, and the ratio of the reported std to the actual RMS error
(1 is honest). Lossy codecs (OGG Vorbis, MP3) report the shift of the damping.

Memory and time: a 10 min and a 1 h, 48 kHz, 16-bit SYNTHETIC WAV with one tap are written to a
temporary directory (never committed) and identified in a fresh subprocess, which reports its
peak resident memory (VmHWM) and its wall and CPU time; the 10 min file is also read whole, as
before streaming, for comparison. Targets: <= 200 MB and <= 10 s for 1 h.

Low SNR (``--snr-sweep``, not part of the default run): three single modes (800 Hz at zeta
1.8e-3, 3 kHz at 1.27e-4, 2 kHz at 1e-2), hits found from the hammer channel, 40 seeds a level,
identified with the low-SNR screen off: reported std over actual RMSE per peak SNR, the modes
lost, and the SNR integrated over the decay; where the ratios leave 0.8-1.25 sets
``LOW_SNR_ERROR_DB`` and ``LOW_DECAY_SNR_ERROR_DB`` (``estimator.signal.modal``).

Run as a script (``python benchmarks/bench_frontend.py``; ``--quick`` runs the hostile cases
only, ``--cases hum,pink`` only the cases whose names contain those words); :func:`main`
returns the numbers.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import json  # noqa: E402
import logging  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

from estimator.signal.modal import identify  # noqa: E402
from estimator.sim.hostile import HOSTILE_CASES, hostile_case, two_mode_doublet, write_long_wav  # noqa: E402,E501

SEED = 20261216
N_SEEDS = 16  # the honesty ratios carry ~18 % sampling error (8 seeds: 25 %)
N_DOUBLET_SEEDS = 12  # was 5 (+-30 % of sampling error on the honesty ratios)
#: The 50 Hz hum row again over more seeds (its own stream): 16 seeds had given zeta RMSE/CRB
#: 2.07 and std/actual 0.60, but the same 16 records without the hum give 1.47 already.
N_HUM_SEEDS = 64
HUM_CASE = "mains hum 50 Hz + 19 harmonics"
TARGET_RSS_MB = 200.0
TARGET_TIME_1H_S = 10.0

_CHILD = r"""
import json, os, resource, sys, time
t0 = time.perf_counter()
from estimator.signal.modal import identify
from estimator.signal.recording import read_recording
path, stream = sys.argv[1], sys.argv[2] == "1"
rec = read_recording(path, stream_min_duration_s=None if stream else 1e12)
ident = identify(rec.samples, rec.fs_hz, (2500.0, 3500.0))
wall = time.perf_counter() - t0
hwm = 0.0
with open("/proc/self/status") as f:
    for line in f:
        if line.startswith("VmHWM:"):
            hwm = float(line.split()[1]) / 1024
ru = resource.getrusage(resource.RUSAGE_SELF)
m = ident[0]
print(json.dumps({"wall_s": wall, "cpu_s": ru.ru_utime + ru.ru_stime, "peak_rss_mb": hwm,
                  "frequency_hz": m.frequency_hz, "damping_ratio": m.damping_ratio,
                  "kept_s": rec.n_samples / rec.fs_hz}))
"""


def _stats(errs):
    """RMS/CRB and std honesty from rows (f err/crb, z err/crb, f std/crb, z std/crb)."""
    e = np.asarray(errs, float)
    rf, rz = np.sqrt(np.mean(e[:, 0] ** 2)), np.sqrt(np.mean(e[:, 1] ** 2))
    return {"f_rmse_over_crb": float(rf), "zeta_rmse_over_crb": float(rz),
            "f_std_over_actual": float(np.mean(e[:, 2]) / rf),
            "zeta_std_over_actual": float(np.mean(e[:, 3]) / rz)}


def _hostile(rng, only=None):
    out = {}
    for name in HOSTILE_CASES:
        if only and not any(w in name for w in only):
            # Keep the seed stream of the full run: each case draws N_SEEDS seeds.
            rng.integers(2**32, size=N_SEEDS)
            continue
        errs, misses = [], 0
        for _ in range(N_SEEDS):
            c = hostile_case(name, np.random.default_rng(rng.integers(2**32)))
            try:
                ident = identify(c.samples, c.fs_hz, c.band_hz, force=c.force)
            except ValueError:
                misses += 1
                continue
            m = min(ident, key=lambda q: abs(q.frequency_hz - c.frequency_hz))
            bf, bz = c.crb_frequency_std_hz, c.crb_damping_std
            errs.append(((m.frequency_hz - c.frequency_hz) / bf,
                         (m.damping_ratio - c.damping_ratio) / bz,
                         m.frequency_std_hz / bf, m.damping_ratio_std / bz))
        out[name] = {**(_stats(errs) if errs else {}), "misses": misses, "n": N_SEEDS}
    if not only or any(w in HUM_CASE for w in only):
        errs = []
        for i in range(N_HUM_SEEDS):
            c = hostile_case(HUM_CASE, np.random.default_rng([SEED, 50, i]))
            m = min(identify(c.samples, c.fs_hz, c.band_hz),
                    key=lambda q: abs(q.frequency_hz - c.frequency_hz))
            bf, bz = c.crb_frequency_std_hz, c.crb_damping_std
            errs.append(((m.frequency_hz - c.frequency_hz) / bf,
                         (m.damping_ratio - c.damping_ratio) / bz,
                         m.frequency_std_hz / bf, m.damping_ratio_std / bz))
        out[f"{HUM_CASE} ({N_HUM_SEEDS} seeds)"] = {**_stats(errs), "misses": 0,
                                                     "n": N_HUM_SEEDS}
    return out


def _doublets(rng):
    # Each trial has its own seed [99, i] (the same records in every cell); the draws the
    # former 5-seed stream took are still taken, so the codec rows keep their seeds.
    rng.integers(2**32, size=2 * 3 * 3 * 5)
    out = {}
    for zeta in (1.27e-4, 1e-3):
        tau = 1 / (2 * np.pi * 3000.0 * zeta)
        for split in (5e-4, 2e-3, 1e-2):
            for snr in (20.0, 35.0, 50.0):
                errs, split_seen = [], 0
                for i in range(N_DOUBLET_SEEDS):
                    x, tr = two_mode_doublet(48_000.0, min(8 * tau, 3.0) + 0.05, 3000.0, split,
                                             zeta, snr, rng=np.random.default_rng([99, i]))
                    m = min(identify(x, 48_000.0, (2700.0, 3300.0)),
                            key=lambda q: abs(q.frequency_hz - 3000.0))
                    split_seen += m.is_doublet
                    bf, bz = tr["crb_mean_frequency_std_hz"], tr["crb_mean_damping_std"]
                    errs.append(((m.frequency_hz - 3000.0) / bf, (m.damping_ratio - zeta) / bz,
                                 m.frequency_std_hz / bf, m.damping_ratio_std / bz))
                out[f"zeta {zeta:g}, split {100 * split:g} %, SNR {snr:g} dB"] = {
                    **_stats(errs), "doublets": split_seen, "n": N_DOUBLET_SEEDS}
    return out


#: The low-SNR sweep's modes: (frequency Hz, damping ratio, record s) and peak SNRs, dB.
SNR_SWEEP_MODES = {"800 Hz, zeta 1.8e-3": (800.0, 1.8e-3, 1.0),
                   "3 kHz, zeta 1.27e-4": (3000.0, 1.27e-4, 1.5),
                   "2 kHz, zeta 1e-2": (2000.0, 1e-2, 0.3)}
SNR_SWEEP_DB = (0.0, 0.5, 1.0, 2.0, 3.0, 6.0, 9.0, 10.0, 11.0, 12.0, 15.0)
N_SNR_SEEDS = 40


def _snr_sweep(levels=SNR_SWEEP_DB, n_seeds=N_SNR_SEEDS, screen=False):
    """Reported std over actual RMSE per peak SNR (low-SNR screen off unless ``screen``)."""
    from estimator.signal import modal
    from estimator.signal.modal import decay_snr_db
    from estimator.sim import hostile

    saved = modal.LOW_SNR_ERROR_DB, modal.LOW_DECAY_SNR_ERROR_DB
    if not screen:
        modal.LOW_SNR_ERROR_DB = modal.LOW_DECAY_SNR_ERROR_DB = -np.inf
    out = {}
    try:
        for label, (f0, z0, dur) in SNR_SWEEP_MODES.items():
            for snr in levels:
                rows, lost = [], 0
                for s in range(n_seeds):
                    rng = np.random.default_rng([SEED, int(f0), int(10 * snr) + 1000, s])
                    tap = hostile._tap(rng, f0, z0, duration_s=dur, snr_db=snr)
                    bf, bz = hostile._bound(tap)
                    try:
                        ident = identify(tap.samples, tap.fs_hz, (0.9 * f0, 1.1 * f0),
                                         force=tap.force)
                        m = min(ident, key=lambda q: abs(q.frequency_hz - f0))
                    except ValueError:
                        lost += 1
                        continue
                    rows.append((m.frequency_hz - f0, m.damping_ratio - z0, m.frequency_std_hz,
                                 m.damping_ratio_std, bf, bz,
                                 decay_snr_db(m, tap.fs_hz, dur - 0.05)))
                r = np.array(rows, float).reshape(-1, 7)
                cell = {"lost": lost, "n": n_seeds}
                if r.shape[0] > 2:
                    rf, rz = np.sqrt(np.mean(r[:, 0] ** 2)), np.sqrt(np.mean(r[:, 1] ** 2))
                    cell.update(f_rmse_over_crb=float(rf / np.mean(r[:, 4])),
                                zeta_rmse_over_crb=float(rz / np.mean(r[:, 5])),
                                f_std_over_actual=float(np.mean(r[:, 2]) / rf),
                                zeta_std_over_actual=float(np.mean(r[:, 3]) / rz),
                                decay_snr_db=float(np.median(r[:, 6])))
                out[f"{label}, {snr:g} dB"] = cell
    finally:
        modal.LOW_SNR_ERROR_DB, modal.LOW_DECAY_SNR_ERROR_DB = saved
    return out


def _print_snr_sweep(sweep):
    print("\nlow SNR (force trigger): RMSE / CRB, reported std / actual, lost, decay SNR")
    for name, c in sweep.items():
        if "f_rmse_over_crb" in c:
            print(f"{name:<32}{c['f_rmse_over_crb']:8.2f}{c['zeta_rmse_over_crb']:8.2f}"
                  f"{c['f_std_over_actual']:8.2f}{c['zeta_std_over_actual']:8.2f}"
                  f"{c['lost']:4d}/{c['n']}{c['decay_snr_db']:8.1f}")
        else:
            print(f"{name:<32}{'':32}{c['lost']:4d}/{c['n']}")


def _lossy(rng, tmp):
    import soundfile as sf

    from estimator.signal.recording import read_recording
    from estimator.sim.taps import tap_response

    out = {}
    for ext, fmt, sub in (("flac", "FLAC", "PCM_16"), ("ogg", "OGG", "VORBIS"),
                          ("mp3", "MP3", "MPEG_LAYER_III")):
        dz, df = [], []
        for _ in range(N_SEEDS // 2):
            tap = tap_response([2500.0], [5e-4], [1.0], fs_hz=48_000.0, duration_s=1.0,
                               rng=np.random.default_rng(rng.integers(2**32)), snr_db=50.0)
            path = Path(tmp) / f"tap.{ext}"
            sf.write(str(path), tap.samples, 48_000, format=fmt, subtype=sub)
            rec = read_recording(path)
            m = min(identify(rec.samples, rec.fs_hz, (2000.0, 3000.0)),
                    key=lambda q: abs(q.frequency_hz - 2500.0))
            dz.append(m.damping_ratio / 5e-4 - 1)
            df.append(m.frequency_hz / 2500.0 - 1)
        out[fmt] = {"zeta_shift_rel_mean": float(np.mean(dz)),
                    "zeta_shift_rel_max": float(np.max(np.abs(dz))),
                    "f_shift_rel_max": float(np.max(np.abs(df)))}
    return out


def _child(path, stream):
    res = subprocess.run([sys.executable, "-c", _CHILD, str(path), "1" if stream else "0"],
                         capture_output=True, text=True, check=True,
                         env={**os.environ, "OMP_NUM_THREADS": "1"})
    return json.loads(res.stdout.strip().splitlines()[-1])


def _long_records(tmp):
    out = {}
    for label, dur in (("10 min", 600.0), ("1 h", 3600.0)):
        path = Path(tmp) / f"long_{dur:.0f}.wav"
        t0 = time.perf_counter()
        write_long_wav(path, dur, hit_times_s=(dur / 3,), rng=np.random.default_rng(SEED))
        gen = time.perf_counter() - t0
        r = _child(path, stream=True)
        r["file_mb"] = path.stat().st_size / 2**20
        r["generate_s"] = gen
        out[f"{label}, streamed"] = r
        if dur == 600.0:
            out[f"{label}, read whole (before)"] = _child(path, stream=False)
        path.unlink()
    return out


def main(argv=None) -> dict:
    """Run the benchmark; return the numbers (and print the tables).

    ``argv``: ``--quick`` (hostile cases only), ``--cases WORD[,WORD]`` (hostile cases whose
    names contain a word; implies ``--quick``).
    """
    import argparse

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="hostile cases only")
    ap.add_argument("--cases", default="", help="comma-separated words of case names")
    ap.add_argument("--snr-sweep", action="store_true",
                    help="only the low-SNR Monte Carlo (screen off; --screen: on)")
    ap.add_argument("--screen", action="store_true", help="the sweep with the low-SNR screen")
    args = ap.parse_args(argv or [])  # run_all calls main() with no arguments
    if args.snr_sweep:
        logging.disable(logging.WARNING)
        sweep = _snr_sweep(screen=args.screen)
        logging.disable(logging.NOTSET)
        _print_snr_sweep(sweep)
        return {"snr_sweep": sweep}
    only = [w.strip() for w in args.cases.split(",") if w.strip()]
    quick = args.quick or bool(only)
    logging.disable(logging.WARNING)  # the hostile cases warn by design
    rng = np.random.default_rng(SEED)
    t0 = time.perf_counter()
    if quick:
        result = {"hostile": _hostile(rng, only)}
        logging.disable(logging.NOTSET)
        _print_hostile(result)
        result["elapsed_s"] = time.perf_counter() - t0
        print(f"elapsed {result['elapsed_s']:.0f} s")
        return result
    with tempfile.TemporaryDirectory(prefix="bench_frontend_") as tmp:
        result = {"hostile": _hostile(rng), "doublets": _doublets(rng),
                  "lossy": _lossy(rng, tmp), "long_records": _long_records(tmp)}
    logging.disable(logging.NOTSET)
    _print_hostile(result)
    print("\ndoublets: mean of the pair, RMSE / two-mode CRB and std / actual")
    for name, s in result["doublets"].items():
        print(f"{name:<40}{s['f_rmse_over_crb']:8.2f}{s['zeta_rmse_over_crb']:8.2f}"
              f"{s['f_std_over_actual']:8.2f}{s['zeta_std_over_actual']:8.2f}"
              f"{s['doublets']:4d}/{s['n']} split")
    print("\ncodecs: relative shift of zeta (mean, max) and of f (max)")
    for fmt, s in result["lossy"].items():
        print(f"{fmt:<8}{s['zeta_shift_rel_mean']:+9.3f}{s['zeta_shift_rel_max']:9.3f}"
              f"{s['f_shift_rel_max']:10.2e}")
    print("\nlong records (one tap, 48 kHz 16-bit WAV), fresh subprocess:")
    for label, r in result["long_records"].items():
        print(f"{label:<28} peak RSS {r['peak_rss_mb']:7.0f} MB  wall {r['wall_s']:6.2f} s  "
              f"cpu {r['cpu_s']:6.2f} s  kept {r['kept_s']:7.1f} s  "
              f"f {r['frequency_hz']:.4f} Hz  zeta {r['damping_ratio']:.4e}")
    one_h = result["long_records"]["1 h, streamed"]
    ok = one_h["peak_rss_mb"] <= TARGET_RSS_MB and one_h["wall_s"] <= TARGET_TIME_1H_S
    result["target_met_1h"] = bool(ok)
    result["elapsed_s"] = time.perf_counter() - t0
    print(f"\ntarget 1 h (<= {TARGET_RSS_MB:.0f} MB, <= {TARGET_TIME_1H_S:.0f} s): "
          f"{'met' if ok else 'NOT met'}; elapsed {result['elapsed_s']:.0f} s")
    return result


def _print_hostile(result):
    print("\nhostile cases: RMSE / CRB (usable data) and reported std / actual RMSE")
    print(f"{'case':<46}{'f rmse':>8}{'z rmse':>8}{'f hon.':>8}{'z hon.':>8}{'miss':>6}")
    for name, s in result["hostile"].items():
        if "f_rmse_over_crb" in s:
            print(f"{name:<46}{s['f_rmse_over_crb']:8.2f}{s['zeta_rmse_over_crb']:8.2f}"
                  f"{s['f_std_over_actual']:8.2f}{s['zeta_std_over_actual']:8.2f}"
                  f"{s['misses']:6d}")


if __name__ == "__main__":
    main(sys.argv[1:])
