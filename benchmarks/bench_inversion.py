"""Benchmark of the tension inversion and tracking on the real M12x260 bolt model.

Measures the CPU time of one inversion (emcee and grid, warm: imports and the surrogate's
tabulation excluded), the emcee convergence statistics, the simulation-based coverage of
the 68 % / 90 % intervals with the RMSE, and the tracking Monte Carlo on the real bolts
(RMSE per-step vs filtered vs smoothed, NEES), see :func:`tracking`.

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
    from estimator.sim.coverage import synthetic_measurement

    return synthetic_measurement(bolt, tension_N, rng, frequency_std_hz=F_STD_HZ,
                                 damping_rel_std=ZETA_REL_STD)


def _timeit(fn, repeat):
    """Mean CPU time of ``fn()`` (s; load distorts it far less than wall time) and its
    last result."""
    fn()  # warm-up
    t0 = time.process_time()
    for _ in range(repeat):
        out = fn()
    return (time.process_time() - t0) / repeat, out


def tracking(bolt_name, n_sequences=100, seed=20240501, n_steps=10) -> dict:
    """Tracking Monte Carlo on a real bolt: per-step (grid median) vs filtered vs smoothed.

    See :func:`estimator.sim.coverage.simulate_tracking`. NEES is of the log-tension state,
    averaged over all steps and sequences, with its two-sided 99 % chi-square band.
    """
    from scipy import stats

    import estimator
    from estimator.sim.coverage import simulate_tracking

    bolt = estimator.load_bolt(bolt_name)
    res = simulate_tracking(bolt, n_sequences, rng=np.random.default_rng(seed),
                            n_steps=n_steps, frequency_std_hz=F_STD_HZ,
                            damping_rel_std=ZETA_REL_STD)
    wins = int(np.sum(np.mean(np.square(res.smoothed_error_N), axis=1)
                      < np.mean(np.square(res.step_error_N), axis=1)))
    nees_f, nees_s, t_track = res.nees_filtered, res.nees_smoothed, res.track_seconds
    rmse = res.rmse_kN()
    n_nees = n_sequences * n_steps
    band = (stats.chi2.ppf([0.005, 0.995], n_nees) / n_nees).tolist()
    per_step_band = (stats.chi2.ppf([0.005, 0.995], n_sequences) / n_sequences).tolist()
    anees_f = np.mean(nees_f, axis=0)
    return {
        "sequences": n_sequences, "steps": n_steps,
        "rmse_step_kN": rmse["step"], "rmse_filtered_kN": rmse["filtered"],
        "rmse_smoothed_kN": rmse["smoothed"],
        "smoothed_gain_vs_step_percent": 100 * (1 - rmse["smoothed"] / rmse["step"]),
        "sequences_where_smoothed_beats_step": wins / n_sequences,
        "nees_filtered": float(np.mean(nees_f)), "nees_smoothed": float(np.mean(nees_s)),
        "nees_band99": band,
        "nees_filtered_per_step": anees_f.round(3).tolist(),
        "nees_per_step_band99": per_step_band,
        "time_per_sequence_s": float(np.median(t_track)),
    }


def end_to_end(bolt_name="M12x260", repeat=10, seed=7) -> dict:
    """One SYNTHETIC signal end to end in process (identification + inversion + model check),
    warm, seconds per signal, for the grid and for emcee (issue 11 Performance: <= 0.06 s,
    <= 0.3 s)."""
    import estimator
    from estimator.app.pipeline import EstimateOptions, estimate_signal
    from estimator.sim.taps import bolt_tap

    bolt = estimator.load_bolt(bolt_name)
    rng = np.random.default_rng(seed)
    rec = bolt_tap(bolt, 20e3, rng=rng, snr_db=40.0).to_recording()
    out = {}
    for method in ("grid", "emcee"):
        opts = EstimateOptions(inversion=method)
        t, est = _timeit(lambda o=opts: estimate_signal(rec, bolt, rng=rng, options=o), repeat)
        out[f"signal_{method}_s"] = t
        out[f"observables_{method}"] = list(est.posterior.observables)
    return out


def main(bolt_name="M12x260", n_trials=400, n_emcee_trials=40, seed=20240501,
         tracking_bolts=("M12x260", "M12x140"), n_tracking=100) -> dict:
    """Run the benchmark and return its figures (times in s, tensions in kN)."""
    import estimator
    from estimator.inference.inversion import estimate_tension, grid_posterior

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

    return {
        "bolt": bolt_name,
        "time_grid_s": t_grid,
        "time_emcee_s": t_emcee,
        "emcee_example": {"tau": post.tau, "acceptance": post.acceptance,
                          "chain_length": post.chain_length, "n_walkers": post.n_walkers,
                          "converged": post.converged},
        "coverage_grid": cov_grid,
        "coverage_emcee": cov_emcee,
        "tracking": {name: tracking(name, n_tracking, seed) for name in tracking_bolts},
        "end_to_end": end_to_end(bolt_name),
    }


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--bolt", default="M12x260")
    parser.add_argument("--trials", type=int, default=400)
    parser.add_argument("--emcee-trials", type=int, default=40)
    parser.add_argument("--tracking-sequences", type=int, default=100)
    parser.add_argument("--tracking-only", action="store_true",
                        help="run only the tracking Monte Carlo (both bolts)")
    parser.add_argument("--signal-only", action="store_true",
                        help="time only one signal end to end (grid and emcee)")
    args = parser.parse_args()
    if args.signal_only:
        out = end_to_end(args.bolt)
    elif args.tracking_only:
        out = {name: tracking(name, args.tracking_sequences) for name in ("M12x260", "M12x140")}
    else:
        out = main(args.bolt, args.trials, args.emcee_trials,
                   n_tracking=args.tracking_sequences)
    print(json.dumps(out, indent=2))
