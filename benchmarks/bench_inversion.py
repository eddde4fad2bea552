"""Benchmark of the tension inversion and tracking on the real M12x260 bolt model.

Measures the time of one inversion (emcee and grid, warm: imports and the surrogate's
tabulation excluded), the emcee convergence statistics, the simulation-based coverage of
the 68 % / 90 % intervals with the RMSE, and the tracking RMSE (per-step vs smoothed).

Synthetic measurements use a model discrepancy equal to the calibration scatter::

    f_meas = f_model(N) * (1 + sigma_rel * e1) + sigma_meas * e2
    ln zeta_meas = ln zeta_model(N) + sigma_lnzeta * e3 + (sigma_zeta / zeta) * e4

Run: ``python benchmarks/bench_inversion.py [--bolt M12x260] [--trials 400]``.
"""

from __future__ import annotations

import argparse
import json
import math
import time

import numpy as np

F_STD_HZ = 0.05  # identification std of f used in the synthetic data, Hz
ZETA_REL_STD = 0.05  # identification std of zeta, relative


def _synthetic(bolt, tension_N, rng):
    from estimator.inversion import ModalMeasurement

    rel, lnstd = (float(np.ravel(v)[0]) for v in bolt.model_uncertainty(
        np.array([tension_N]), mode=1))
    f_model = float(np.ravel(bolt.frequency_hz(tension_N))[0])
    zeta = float(np.ravel(bolt.damping_ratio(tension_N))[0])
    e = rng.standard_normal(4)
    f = f_model * (1 + rel * e[0]) + F_STD_HZ * e[1]
    zeta_meas = zeta * math.exp(lnstd * e[2] + ZETA_REL_STD * e[3])
    return ModalMeasurement(frequency_hz=f, frequency_std_hz=F_STD_HZ, damping_ratio=zeta_meas,
                            damping_ratio_std=ZETA_REL_STD * zeta_meas)


def _timeit(fn, repeat):
    fn()  # warm-up
    t0 = time.perf_counter()
    for _ in range(repeat):
        out = fn()
    return (time.perf_counter() - t0) / repeat, out


def main(bolt_name="M12x260", n_trials=400, n_emcee_trials=40, seed=20240501) -> dict:
    """Run the benchmark and return its figures (times in s, tensions in kN)."""
    import estimator
    from estimator.inversion import estimate_tension, grid_posterior
    from estimator.tracking import track_tension

    bolt = estimator.load_bolt(bolt_name)
    low, high = bolt.tension_range_N
    rng = np.random.default_rng(seed)
    m = _synthetic(bolt, 0.5 * (low + high), rng)

    t_grid, _ = _timeit(lambda: grid_posterior(bolt, m), 20)
    t_emcee, post = _timeit(lambda: estimate_tension(bolt, m, rng=rng), 10)

    def coverage(method, n):
        in68 = in90 = 0
        err2, taus, acc, lengths, conv = [], [], [], [], 0
        for n_true in rng.uniform(low, high, n):
            p = estimate_tension(bolt, _synthetic(bolt, n_true, rng), rng=rng, method=method)
            in68 += p.ci68_N[0] <= n_true <= p.ci68_N[1]
            in90 += p.ci90_N[0] <= n_true <= p.ci90_N[1]
            err2.append((p.median_N - n_true) ** 2)
            taus.append(p.tau)
            acc.append(p.acceptance)
            lengths.append(p.chain_length)
            conv += p.converged
        out = {"trials": n, "coverage68": in68 / n, "coverage90": in90 / n,
               "rmse_kN": math.sqrt(np.mean(err2)) * 1e-3}
        if method == "emcee":
            out.update(tau_mean=float(np.mean(taus)), acceptance_mean=float(np.mean(acc)),
                       chain_length_mean=float(np.mean(lengths)), converged_fraction=conv / n)
        return out

    cov_grid = coverage("grid", n_trials)
    cov_emcee = coverage("emcee", n_emcee_trials)

    # Tracking: 20 sequences of 10 steps from the half-normal tightening prior.
    scale = 0.05 * (high - low)
    e_step, e_smooth, t_track = [], [], []
    for _ in range(20):
        truth = rng.uniform(low, low + 0.3 * (high - low)) + np.concatenate(
            [[0.0], np.cumsum(np.abs(rng.normal(0, scale, 9)))])
        meas = [_synthetic(bolt, n, rng) for n in truth]
        t0 = time.perf_counter()
        tr = track_tension(bolt, meas, increment_scale_N=scale)
        t_track.append(time.perf_counter() - t0)
        e_step.extend(grid_posterior(bolt, mm).median_N - n for mm, n in zip(meas, truth,
                                                                             strict=True))
        e_smooth.extend(tr.smoothed_mean_N - truth)
    return {
        "bolt": bolt_name,
        "time_grid_s": t_grid,
        "time_emcee_s": t_emcee,
        "emcee_example": {"tau": post.tau, "acceptance": post.acceptance,
                          "chain_length": post.chain_length, "n_walkers": post.n_walkers,
                          "converged": post.converged},
        "coverage_grid": cov_grid,
        "coverage_emcee": cov_emcee,
        "tracking": {"rmse_step_kN": math.sqrt(np.mean(np.square(e_step))) * 1e-3,
                     "rmse_smoothed_kN": math.sqrt(np.mean(np.square(e_smooth))) * 1e-3,
                     "time_per_sequence_s": float(np.median(t_track[1:]))},
    }


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--bolt", default="M12x260")
    parser.add_argument("--trials", type=int, default=400)
    parser.add_argument("--emcee-trials", type=int, default=40)
    args = parser.parse_args()
    print(json.dumps(main(args.bolt, args.trials, args.emcee_trials), indent=2))
