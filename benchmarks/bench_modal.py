"""Accuracy and speed benchmark of the modal identification against the exact Cramér–Rao bound.

Seeded Monte Carlo over f 300-6000 Hz, zeta 1e-4..5e-3, SNR (peak amplitude over noise std)
10-60 dB, record length 0.5-4 s and fs 25.6-96 kHz. For each method it reports the RMS error
and the bias of f and zeta in units of the exact bound (:mod:`estimator.signal.crb`), split at
SNR 20 dB, plus the ratio of the reported std to the actual RMS error (std honesty), a doublet
case, a two-hit case and the time to identify one 1 s record at 48 kHz.

Run as a script (``python benchmarks/bench_modal.py``); :func:`main` returns the numbers.
"""

from __future__ import annotations

import os

# One BLAS thread: the decimated fits are small, and threads only contend on a busy machine.
for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import time  # noqa: E402

import numpy as np  # noqa: E402

from estimator.signal import crb  # noqa: E402
from estimator.signal.modal import identify  # noqa: E402

SEED = 20240611
N_CASES = 18
N_TRIALS = 8
PRE_TRIGGER_S = 0.05
FS_CHOICES = (25_600.0, 48_000.0, 96_000.0)
METHODS = {  # label: (method, refine)
    "esprit": ("esprit", True),
    "pencil": ("pencil", True),
    "esprit-raw": ("esprit", False),
    "pencil-raw": ("pencil", False),
    "prony": ("prony", False),
    "halfpower": ("halfpower", False),
}
TARGET_RMS_RATIO = 1.2
TARGET_BIAS = 0.5


def _record(rng, fs, duration_s, f, z, a, sigma, phases, onsets_s=(0.0,)):
    n = int(round(duration_s * fs))
    npre = int(round(PRE_TRIGGER_S * fs))
    x = rng.normal(0.0, sigma, npre + n) + 0.05  # DC offset, removed by the segmentation
    for o in onsets_s:
        i = npre + int(round(o * fs))
        x[i:] += crb.damped_sinusoids(x.size - i, fs, f, z, a, phases)
    return x


def _nearest(ident, f):
    modes = []
    for m in ident:
        modes.extend(m.doublet if m.doublet else (m,))
    return min(modes, key=lambda q: abs(q.frequency_hz - f))


def _accuracy(rng):
    rows = []
    for _ in range(N_CASES):
        f = float(np.exp(rng.uniform(np.log(300.0), np.log(6000.0))))
        z = float(np.exp(rng.uniform(np.log(1e-4), np.log(5e-3))))
        snr = float(rng.uniform(10.0, 60.0))
        T = float(rng.uniform(0.5, 4.0))
        fs = float(rng.choice(FS_CHOICES))
        sigma = 10 ** (-snr / 20)
        n = int(round(T * fs))
        bound = crb.cramer_rao_bound(n, fs, f, z, 1.0, sigma)
        bf, bz = bound.frequency_std_hz[0], bound.damping_ratio_std[0]
        band = (0.8 * f, min(1.2 * f, 0.45 * fs))
        errs = {k: [] for k in METHODS}
        for _t in range(N_TRIALS):
            x = _record(rng, fs, T, f, z, 1.0, sigma, rng.uniform(-np.pi, np.pi))
            for label, (method, refine) in METHODS.items():
                try:
                    ident = identify(x, fs, f_range_hz=band, method=method, refine=refine,
                                     n_bootstrap=3, rng=rng)
                    m = _nearest(ident, f)
                    errs[label].append(((m.frequency_hz - f) / bf, (m.damping_ratio - z) / bz,
                                        m.frequency_std_hz / bf, m.damping_ratio_std / bz))
                except ValueError:
                    errs[label].append((np.nan,) * 4)
        rows.append({"f": f, "zeta": z, "snr_db": snr, "T": T, "fs": fs, "errs": errs})
    return rows


def _summarise(rows, hi_snr):
    out = {}
    sel = [r for r in rows if (r["snr_db"] >= 20) == hi_snr]
    for label in METHODS:
        e = np.array([t for r in sel for t in r["errs"][label]], float)
        if e.size == 0:
            continue
        fail = float(np.mean(np.isnan(e[:, 0])))
        e = e[~np.isnan(e[:, 0])]
        out[label] = {
            "f_rms_over_crb": float(np.sqrt(np.mean(e[:, 0] ** 2))),
            "f_bias_over_crb": float(np.mean(e[:, 0])),
            "zeta_rms_over_crb": float(np.sqrt(np.mean(e[:, 1] ** 2))),
            "zeta_bias_over_crb": float(np.mean(e[:, 1])),
            # reported std over actual RMS error: 1 is honest
            "f_std_honesty": float(np.mean(e[:, 2]) / np.sqrt(np.mean(e[:, 0] ** 2))),
            "zeta_std_honesty": float(np.mean(e[:, 3]) / np.sqrt(np.mean(e[:, 1] ** 2))),
            "failures": fail,
        }
    return out


def _doublet(rng, n_trials=12):
    fs, T, sigma = 48_000.0, 1.0, 1e-2
    f, z, a = np.array([1500.0, 1509.0]), np.array([1e-3, 1.3e-3]), np.array([1.0, 0.6])
    n = int(T * fs)
    bound = crb.cramer_rao_bound(n, fs, f, z, a, sigma, [0.3, 1.1])
    res = {}
    for label in ("esprit", "pencil", "halfpower"):
        method, refine = METHODS[label]
        ef, ez = [[], []], [[], []]
        for _ in range(n_trials):
            x = _record(rng, fs, T, f, z, a, sigma, [0.3, 1.1])
            ident = identify(x, fs, f_range_hz=(1300.0, 1700.0), method=method, refine=refine,
                             n_bootstrap=3, rng=rng)
            for k in range(2):
                m = _nearest(ident, f[k])
                ef[k].append((m.frequency_hz - f[k]) / bound.frequency_std_hz[k])
                ez[k].append((m.damping_ratio - z[k]) / bound.damping_ratio_std[k])
        res[label] = {
            f"peak{k + 1}": {"f_rms_over_crb": float(np.sqrt(np.mean(np.square(ef[k])))),
                             "zeta_rms_over_crb": float(np.sqrt(np.mean(np.square(ez[k]))))}
            for k in range(2)}
    return res


def _two_hits(rng, n_trials=12):
    fs, sigma, f, z = 48_000.0, 10 ** (-30 / 20), 1000.0, 2e-3
    n = int(0.5 * fs)
    one = crb.cramer_rao_bound(n, fs, f, z, 1.0, sigma)
    bf, bz = one.frequency_std_hz[0] / np.sqrt(2), one.damping_ratio_std[0] / np.sqrt(2)
    ef, ez, sf, nh = [], [], [], []
    for _ in range(n_trials):
        x = _record(rng, fs, 1.0, f, z, 1.0, sigma, rng.uniform(-np.pi, np.pi),
                    onsets_s=(0.0, 0.5))
        m = _nearest(identify(x, fs, f_range_hz=(800.0, 1200.0)), f)
        ef.append((m.frequency_hz - f) / bf)
        ez.append((m.damping_ratio - z) / bz)
        sf.append(m.frequency_std_hz / bf)
        nh.append(m.n_hits)
    return {"f_rms_over_crb": float(np.sqrt(np.mean(np.square(ef)))),
            "zeta_rms_over_crb": float(np.sqrt(np.mean(np.square(ez)))),
            "f_std_over_crb": float(np.mean(sf)), "n_hits": float(np.mean(nh))}


def _speed(rng):
    fs = 48_000.0
    x = _record(rng, fs, 1.0 - PRE_TRIGGER_S, 1500.0, 2e-3, 1.0, 1e-2, 0.4)
    out = {}
    for label, kw in (("auto, full band", {}),
                      ("auto, f_range 1-2 kHz", {"f_range_hz": (1000.0, 2000.0)})):
        identify(x, fs, **kw)
        times = []
        for _ in range(15):
            t0 = time.perf_counter()
            identify(x, fs, **kw)
            times.append(time.perf_counter() - t0)
        out[label] = {"median_ms": 1e3 * float(np.median(times)),
                      "min_ms": 1e3 * float(np.min(times))}
    return out


def main() -> dict:
    """Run the benchmark; return the numbers (and print a table)."""
    rng = np.random.default_rng(SEED)
    t0 = time.perf_counter()
    rows = _accuracy(rng)
    result = {
        "snr_ge_20dB": _summarise(rows, True),
        "snr_lt_20dB": _summarise(rows, False),
        "doublet": _doublet(rng),
        "two_hits": _two_hits(rng),
        "speed_1s_48kHz": _speed(rng),
        "n_cases": N_CASES, "n_trials": N_TRIALS,
    }
    result["elapsed_s"] = time.perf_counter() - t0
    for key in ("snr_ge_20dB", "snr_lt_20dB"):
        print(f"\n{key}: RMS and bias in units of the exact CRB std; honesty = std / RMS")
        print(f"{'method':<12}{'f rms':>8}{'f bias':>8}{'z rms':>8}{'z bias':>8}"
              f"{'f hon.':>8}{'z hon.':>8}{'fail':>6}")
        for label, s in result[key].items():
            print(f"{label:<12}{s['f_rms_over_crb']:8.2f}{s['f_bias_over_crb']:8.2f}"
                  f"{s['zeta_rms_over_crb']:8.2f}{s['zeta_bias_over_crb']:8.2f}"
                  f"{s['f_std_honesty']:8.2f}{s['zeta_std_honesty']:8.2f}{s['failures']:6.2f}")
    print("\ndoublet 1500/1509 Hz, SNR 40 dB (RMS / CRB):")
    for label, s in result["doublet"].items():
        print(f"  {label:<10} " + "  ".join(
            f"{p}: f {v['f_rms_over_crb']:.2f} z {v['zeta_rms_over_crb']:.2f}"
            for p, v in s.items()))
    th = result["two_hits"]
    print(f"\ntwo hits (combined, vs CRB of both): f rms {th['f_rms_over_crb']:.2f}, "
          f"zeta rms {th['zeta_rms_over_crb']:.2f}, reported f std {th['f_std_over_crb']:.2f}, "
          f"n_hits {th['n_hits']:.1f}")
    for label, s in result["speed_1s_48kHz"].items():
        print(f"speed, 1 s at 48 kHz, {label}: median {s['median_ms']:.1f} ms "
              f"(min {s['min_ms']:.1f} ms; target 50 ms)")
    hi = result["snr_ge_20dB"]["esprit"]
    ok = (hi["f_rms_over_crb"] <= TARGET_RMS_RATIO and abs(hi["f_bias_over_crb"]) <= TARGET_BIAS
          and hi["zeta_rms_over_crb"] <= TARGET_RMS_RATIO
          and abs(hi["zeta_bias_over_crb"]) <= TARGET_BIAS)
    result["target_met"] = bool(ok)
    print(f"\ntarget (esprit, SNR >= 20 dB: RMS <= {TARGET_RMS_RATIO} CRB, |bias| <= "
          f"{TARGET_BIAS}): {'met' if ok else 'NOT met'}; elapsed {result['elapsed_s']:.0f} s")
    return result


if __name__ == "__main__":
    main()
