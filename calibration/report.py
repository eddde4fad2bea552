"""Calibration output: parameter table, JSON-ready dict, text summary, figures.

The figures follow the paper's Figs. 3 and 5 (measured points, the calibrated model and a
90 % predictive band: parameter uncertainty plus the fitted discrepancy) and add a
residual plot. matplotlib's Agg backend is selected inside :func:`write_plots` only.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

__all__ = ["parameters_table", "result_dict", "summary_text", "predictive_band",
           "write_plots"]


def parameters_table(result):
    """One row per free parameter (pandas DataFrame)."""
    import pandas as pd

    rows = []
    for f in result.free:
        ls = result.log_std.get(f.name, math.nan)
        rows.append({"name": f.name, "value": result.values[f.name], "initial": f.initial,
                     "lower": f.lower, "upper": f.upper,
                     "std_error": result.values[f.name] * ls if math.isfinite(ls) else math.nan,
                     "log_std": ls, "identified": bool(result.identified[f.name])})
    return pd.DataFrame(rows)


def result_dict(result) -> dict:
    """JSON/YAML-ready summary of a calibration (plain floats, lists and strings)."""
    stages = {k: {"parameters": list(s.names), "fixed_unconstrained": list(s.fixed),
                  "cost": float(s.cost), "starts": int(s.n_starts),
                  "starts_converged": int(s.n_converged), "nfev": int(s.nfev)}
              for k, s in result.stages.items()}
    out = {
        "method": result.method, "loss": result.loss,
        "n_points": int(result.data.n_points),
        "parameters": {f.name: {"value": float(result.values[f.name]),
                                "log_std": _f(result.log_std[f.name]),
                                "identified": bool(result.identified[f.name])}
                       for f in result.free},
        "correlation": {"names": list(result.corr_names),
                        "matrix": [[round(float(v), 4) for v in row]
                                   for row in np.nan_to_num(result.correlation)]},
        "sigma_f": float(result.sigma_f), "sigma_zeta": float(result.sigma_zeta),
        "scatter_by_tension": result.scatter_by_tension,
        "rmse_frequency_hz": float(result.rmse_frequency_hz),
        "rmse_damping": float(result.rmse_damping),
        "stages": stages, "notes": list(result.notes),
        "elapsed_s": round(float(result.elapsed_s), 3),
    }
    if result.bayes is not None:
        out["bayes"] = result.bayes.to_dict()
    return out


def _f(v):
    return None if v is None or not math.isfinite(v) else float(v)


def summary_text(result) -> str:
    """Readable multi-line summary of a calibration."""
    d = result.data
    lines = [f"Calibration of {result.config.name}: {d.n_points} points from "
             f"{d.source if d.source else 'arrays'} ({d.kind}), tests {', '.join(d.tests)}, "
             f"{d.tension_N.min() / 1e3:.2f}-{d.tension_N.max() / 1e3:.2f} kN",
             f"method: {result.method}, loss {result.loss}, {result.elapsed_s:.1f} s"]
    for key, st in result.stages.items():
        lines.append(f"  {key} stage: {st.n_converged}/{st.n_starts} starts reached the best "
                     f"cost {st.cost:.4g} ({st.nfev} evaluations)")
    lines.append("")
    lines.append(f"  {'parameter':<11}{'value':>13}{'rel. s.e.':>11}{'initial':>13}  status")
    for f in result.free:
        ls = result.log_std[f.name]
        se = f"{ls:.1%}" if math.isfinite(ls) else "-"
        status = "estimated" if result.identified[f.name] else "NOT IDENTIFIED (fixed)"
        lines.append(f"  {f.name:<11}{result.values[f.name]:>13.6g}{se:>11}"
                     f"{f.initial:>13.6g}  {status}")
    if result.corr_names:
        lines.append("")
        lines.append("  correlations: " + ", ".join(
            f"{a}-{b} {result.correlation[i, j]:+.2f}"
            for i, a in enumerate(result.corr_names) for j, b in enumerate(result.corr_names)
            if j > i and abs(result.correlation[i, j]) >= 0.5) or "  correlations: none >= 0.5")
    lines.append("")
    lines.append(f"  residual scatter: sigma_f = {result.sigma_f:.3g} (relative), sigma_zeta = "
                 f"{result.sigma_zeta:.3g} (log)  ->  config discrepancy")
    for b in result.scatter_by_tension:
        lines.append(f"    {b['tension_low_kN']:6.2f}-{b['tension_high_kN']:6.2f} kN "
                     f"(n={b['n']}): sigma_f {b['sigma_f']:.3g}, sigma_zeta "
                     f"{b['sigma_zeta']:.3g}")
    lines.append(f"  RMSE: frequency {result.rmse_frequency_hz:.3g} Hz, damping ratio "
                 f"{result.rmse_damping:.3g}")
    for note in result.notes:
        lines.append(f"  note: {note}")
    b = result.bayes
    if b is not None:
        lines.append("")
        lines.append(f"Bayesian (emcee): {b.n_walkers} walkers x {b.n_steps} steps, tau max "
                     f"{np.max(b.tau):.0f} steps ({b.n_steps / np.max(b.tau):.0f} tau), "
                     f"acceptance {b.acceptance:.2f}, {b.n_samples} samples, "
                     f"{b.elapsed_s:.1f} s: {'converged' if b.converged else 'NOT CONVERGED'}")
        for msg in b.messages:
            lines.append(f"  warning: {msg}")
        tab = b.summary_table()
        for _, row in tab.iterrows():
            lines.append(f"  {row['name']:<11} median {row['median']:.5g}  90 % "
                         f"[{row['p05']:.5g}, {row['p95']:.5g}]")
    return "\n".join(lines)


def predictive_band(result, tension_N, rng, n_draws: int = 300):
    """Median and 90 % predictive band of mode-1 f (Hz) and zeta at ``tension_N`` (N).

    Parameter draws come from the posterior samples when the result has them, else from
    the least-squares covariance (Gaussian in the log-parameters); each draw gets the
    fitted discrepancy noise, so the band is where a new measurement should fall.

    Returns
    -------
    dict with ``frequency_hz`` and ``damping_ratio``, each (3, n): 5 %, 50 %, 95 %.
    """
    from .bayes import posterior_predictive

    problem = result.problem
    if result.bayes is not None:
        b = result.bayes
        idx = rng.choice(b.n_samples, size=min(n_draws, b.n_samples), replace=False)
        names = b.names[:-2]
        samples = b.samples[idx]
        sf, sz = samples[:, -2], samples[:, -1]
    else:
        names = list(result.corr_names)
        x = np.array([math.log(result.values[n]) for n in names])
        cov = np.nan_to_num(result.correlation) * np.outer(
            [result.log_std[n] for n in names], [result.log_std[n] for n in names])
        samples = (np.exp(rng.multivariate_normal(x, cov, size=n_draws, method="eigh"))
                   if names else np.zeros((n_draws, 0)))
        sf = np.full(n_draws, result.sigma_f)
        sz = np.full(n_draws, result.sigma_zeta)
    f, z = posterior_predictive(problem, names, samples, result.values, tension_N, 1)
    f = f[..., 0] * np.exp(sf[:, None] * rng.standard_normal(f.shape[:2]))
    z = z[..., 0] * np.exp(sz[:, None] * rng.standard_normal(z.shape[:2]))
    q = [5, 50, 95]
    return {"frequency_hz": np.percentile(f, q, axis=0),
            "damping_ratio": np.percentile(z, q, axis=0)}


def write_plots(result, folder, rng=None) -> list[Path]:
    """Write ``<name>_frequency.png``, ``<name>_damping.png`` and ``<name>_residuals.png``.

    Parameters
    ----------
    result : calibration.fit.CalibrationResult
    folder : path
        Output folder (created).
    rng : numpy.random.Generator, optional
        For the predictive band draws (default seeded 0).
    """
    from estimator.plotting import pyplot, save_png

    plt = pyplot()

    rng = rng or np.random.default_rng(0)
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    d = result.data
    lo, hi = d.tension_N.min(), d.tension_N.max()
    grid = np.geomspace(lo, hi, 120)
    band = predictive_band(result, grid, rng)
    name = result.config.name
    paths = []
    tests = d.tests
    markers = "os^vD"

    def save(fig, fname):
        paths.append(save_png(fig, folder / fname))

    for key, ylabel, fname, logy in (
            ("frequency_hz", "first-mode frequency (Hz)", f"{name}_frequency.png", False),
            ("damping_ratio", "damping ratio", f"{name}_damping.png", True)):
        fig, ax = plt.subplots(figsize=(6.4, 4.4))
        ax.fill_between(grid / 1e3, band[key][0], band[key][2], color="tab:blue", alpha=0.2,
                        label="90 % predictive band")
        ax.plot(grid / 1e3, band[key][1], color="tab:blue", label="calibrated model")
        vals = getattr(d, key)
        for i, t in enumerate(tests):
            sel = d.test == t
            ax.plot(d.tension_N[sel] / 1e3, vals[sel], markers[i % len(markers)],
                    mfc="none", color="k", label=f"test {t}")
        ax.set_xlabel("tension N (kN)")
        ax.set_ylabel(ylabel)
        if logy:
            ax.set_yscale("log")
        ax.set_title(f"{name}" + (" (SYNTHETIC data)" if result.config.synthetic else ""))
        ax.legend(fontsize=8)
        fig.tight_layout()
        save(fig, fname)

    fig, axes = plt.subplots(2, 1, figsize=(6.4, 5.6), sharex=True)
    for ax, res, sig, label in ((axes[0], result.residual_log_f, result.sigma_f,
                                 "ln(f model / f measured)"),
                                (axes[1], result.residual_log_zeta, result.sigma_zeta,
                                 "ln(zeta model / zeta measured)")):
        for i, t in enumerate(tests):
            sel = d.test == t
            ax.plot(d.tension_N[sel] / 1e3, res[sel], markers[i % len(markers)], mfc="none",
                    color="k", label=f"test {t}")
        for s in (-sig, sig):
            ax.axhline(s, color="tab:red", ls="--", lw=0.8)
        ax.axhline(0, color="0.5", lw=0.8)
        ax.set_ylabel(label, fontsize=8)
    axes[0].legend(fontsize=8)
    axes[1].set_xlabel("tension N (kN)")
    axes[0].set_title(f"{name}: residuals (dashed: +/- fitted sigma)")
    fig.tight_layout()
    save(fig, f"{name}_residuals.png")
    return paths


# --------------------------------------------------------------------------- population


def _observable_label(name: str) -> str:
    return {"ln_zeta1": "zeta1"}.get(name, name.replace("ln_", ""))


def covariance_tables(population, tensions_kN=None):
    """Stds and correlation matrices of a new bolt at a few tensions.

    Parameters
    ----------
    population : estimator.model.config.Population
    tensions_kN : sequence of float, optional
        Tensions (kN); default four points spread over the grid.

    Returns
    -------
    list of dict
        ``{tension_kN, between_std, mean_std, correlation}`` (stds in log units, i.e.
        relative; the correlation of between-bolt plus mean-curve covariance).
    """
    grid = population.tension_kN
    if tensions_kN is None:
        idx = np.unique(np.round(np.linspace(0, grid.size - 1, 4)).astype(int))
        tensions_kN = grid[idx]
    out = []
    for t in tensions_kN:
        between, mean = population.covariance_at(float(t) * 1e3)
        total = between + mean
        sd = np.sqrt(np.maximum(np.diag(total), 0))
        with np.errstate(invalid="ignore", divide="ignore"):
            corr = np.nan_to_num(total / np.outer(sd, sd))
        out.append({"tension_kN": float(t),
                    "between_std": np.sqrt(np.maximum(np.diag(between), 0)),
                    "mean_std": np.sqrt(np.maximum(np.diag(mean), 0)), "correlation": corr})
    return out


def population_dict(result) -> dict:
    """JSON/YAML-ready summary of a population calibration (plain data)."""
    params = result.config.parameters()
    return {
        "n_points": int(result.data.n_points), "n_bolts": int(result.n_bolts),
        "bolts": list(result.bolts), "modes": list(result.modes), "loss": result.loss,
        "keep_outliers": bool(result.keep_outliers), "passes": int(result.passes),
        "default_between_bolt": bool(result.default_between_bolt),
        "parameters": {n: {"value": float(params[n]),
                           "log_std": _f(result.log_std.get(n, math.nan)),
                           "identified": n in result.names}
                       for n in result.names + result.not_identified},
        "random_effects_std": {k: float(v) for k, v in result.random_effects.items()},
        "tap_std": {k: float(v) for k, v in result.tap_std.items()},
        "outliers": [o.to_dict() for o in result.outliers],
        "notes": list(result.notes), "nll": float(result.nll),
        "elapsed_s": round(float(result.elapsed_s), 2),
    }


def population_summary(result) -> str:
    """Readable summary of a population calibration, with the cross-mode covariance."""
    d = result.data
    pop = result.population
    lines = [f"Population calibration of {result.config.name}: {d.n_points} rows from "
             f"{d.source if d.source else 'arrays'} ({d.kind}), {result.n_bolts} bolt(s) "
             f"({', '.join(result.bolts)}), modes {', '.join(map(str, result.modes))}, "
             f"{d.tension_N.min() / 1e3:.2f}-{d.tension_N.max() / 1e3:.2f} kN",
             f"method: {pop.method}; {result.passes} pass(es), {result.elapsed_s:.1f} s"]
    if result.default_between_bolt:
        lines.append("  WARNING: ONE BOLT ONLY - the bolt-to-bolt spread is NOT estimated; the "
                     "conservative default from tolerances is used (default_between_bolt: true)")
    lines += ["", f"  {'type coefficient':<17}{'value':>13}{'rel. s.e.':>11}  status"]
    params = result.config.parameters()
    for n in result.names + result.not_identified:
        ls = result.log_std.get(n, math.nan)
        se = f"{ls:.1%}" if math.isfinite(ls) else "-"
        status = "estimated" if n in result.names else "NOT IDENTIFIED (prior spread)"
        lines.append(f"  {n:<17}{params[n]:>13.6g}{se:>11}  {status}")
    lines += ["", "  between-bolt random effects (std, log units):  " + ", ".join(
        f"{k} {v:.3g}" for k, v in result.random_effects.items())]
    lines.append("  tap-to-tap std (log units):  " + ", ".join(
        f"{_observable_label(k)} {v:.3g}" for k, v in result.tap_std.items()))
    labels = [_observable_label(o) for o in pop.observables]
    lines += ["", "  a NEW bolt about the type's curves: std (%) between bolts + of the mean "
              "curve, and correlation (between + mean):"]
    for tab in covariance_tables(pop):
        lines.append(f"    at {tab['tension_kN']:.2f} kN:  " + ", ".join(
            f"{lab} {100 * b:.2f}+{100 * m:.2f}" for lab, b, m in
            zip(labels, tab["between_std"], tab["mean_std"], strict=True)))
        lines.append("      " + "".join(f"{lab:>8}" for lab in labels))
        for lab, row in zip(labels, tab["correlation"], strict=True):
            lines.append(f"      {lab:<6}" + "".join(f"{v:>8.3f}" for v in row)[2:])
    disc = result.config.discrepancy
    lines.append("")
    lines.append(f"  discrepancy (mode-1 tap + bolt scatter, for single-curve consumers): "
                 f"sigma_f {disc.frequency_rel_std:.3g}, sigma_zeta {disc.damping_log_std:.3g}")
    if result.outliers:
        lines.append("")
        lines.append(f"  outliers (> 5 robust sigma, "
                     f"{'kept' if result.keep_outliers else 'left out of the fit'}):")
        lines += [f"    {o}" for o in result.outliers]
    for note in result.notes:
        lines.append(f"  note: {note}")
    return "\n".join(lines)
