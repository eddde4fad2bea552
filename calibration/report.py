"""Calibration output: parameter tables, JSON-ready dicts and text summaries.

For the pooled least-squares fit (:mod:`calibration.fit`) and for the population fit
(:mod:`calibration.population`), whose summary prints the cross-mode covariance of a new bolt
(stds and a correlation matrix at a few tensions). Figures are in :mod:`calibration.plots`.
"""

from __future__ import annotations

import math

import numpy as np

from estimator.constants import N_PER_KN

__all__ = ["parameters_table", "result_dict", "summary_text", "covariance_tables",
           "population_dict", "population_summary", "geometric_correlation"]


def parameters_table(result):
    """One row per free parameter (pandas DataFrame).

    Parameters
    ----------
    result : calibration.fit.CalibrationResult

    Returns
    -------
    pandas.DataFrame
        Columns ``name``, ``value``, ``initial``, ``lower``, ``upper`` (the coefficient's
        natural units, dimensionless for c1..c4 and the ratios), ``std_error`` (same units,
        value x log_std), ``log_std`` (std of the log, dimensionless) and ``identified``.
    """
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
    """JSON/YAML-ready summary of a calibration (plain floats, lists and strings).

    Parameters
    ----------
    result : calibration.fit.CalibrationResult

    Returns
    -------
    dict
        Method, loss, parameters (value, ``log_std``, identified), correlation, the residual
        scatter ``sigma_f`` (relative) and ``sigma_zeta`` (log), its bins by tension (kN),
        ``rmse_frequency_hz`` (Hz), ``rmse_damping`` (dimensionless), stages, notes,
        ``elapsed_s`` (s), and ``bayes`` when the calibration was Bayesian.
    """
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
    """A finite float, or None (JSON null) for NaN/None."""
    return None if v is None or not math.isfinite(v) else float(v)


def summary_text(result) -> str:
    """Readable multi-line summary of a calibration.

    Parameters
    ----------
    result : calibration.fit.CalibrationResult

    Returns
    -------
    str
        Data (tension range in kN), stages, parameter table, correlations >= 0.5, residual
        scatter, RMSE (Hz; damping ratio), notes and, if present, the Bayesian posterior.
    """
    d = result.data
    lines = [f"Calibration of {result.config.name}: {d.n_points} points from "
             f"{d.source if d.source else 'arrays'} ({d.kind}), tests {', '.join(d.tests)}, "
             f"{d.tension_N.min() / N_PER_KN:.2f}-{d.tension_N.max() / N_PER_KN:.2f} kN",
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


# --------------------------------------------------------------------------- population


def _observable_label(name: str) -> str:
    """Short label of an observable axis (``f1``, ``zeta1``)."""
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
        between, mean = population.covariance_at(float(t) * N_PER_KN)
        total = between + mean
        sd = np.sqrt(np.maximum(np.diag(total), 0))
        with np.errstate(invalid="ignore", divide="ignore"):
            corr = np.nan_to_num(total / np.outer(sd, sd))
        out.append({"tension_kN": float(t),
                    "between_std": np.sqrt(np.maximum(np.diag(between), 0)),
                    "mean_std": np.sqrt(np.maximum(np.diag(mean), 0)), "correlation": corr})
    return out


def population_dict(result) -> dict:
    """JSON/YAML-ready summary of a population calibration (plain data).

    Parameters
    ----------
    result : calibration.population.PopulationCalibration

    Returns
    -------
    dict
        Points, bolts, modes, loss, passes, type parameters (value, ``log_std``,
        identified), ``random_effects_std`` (most likely) and ``tap_std`` (log units),
        ``spread_posterior`` (:meth:`SpreadPosterior.to_dict`, None with one bolt), outliers, notes,
        ``nll`` and ``elapsed_s`` (s).
    """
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
        "spread_posterior": None if result.spread is None else result.spread.to_dict(),
        "geometric_correlation": _f(geometric_correlation(result)),
        "tap_std": {k: float(v) for k, v in result.tap_std.items()},
        "outliers": [o.to_dict() for o in result.outliers],
        "notes": list(result.notes), "nll": float(result.nll),
        "elapsed_s": round(float(result.elapsed_s), 2),
    }


def geometric_correlation(result):
    """Correlation of the ``ln_w0_scale`` and ``ln_tension_scale`` random effects in the
    stored Sigma (the posterior mean a new bolt's spread uses).

    Parameters
    ----------
    result : calibration.population.PopulationCalibration

    Returns
    -------
    float or None
        Dimensionless, in [-1, 1]; None when the fit has not both effects.
    """
    pop = result.population
    names = list(pop.random_effects or ())
    if pop.random_effects_cov is None or not {"ln_w0_scale", "ln_tension_scale"} <= set(names):
        return None
    c = np.asarray(pop.random_effects_cov, dtype=float)
    i, j = names.index("ln_w0_scale"), names.index("ln_tension_scale")
    den = math.sqrt(c[i, i] * c[j, j])
    return float(c[i, j] / den) if den > 0 else 0.0


def population_summary(result) -> str:
    """Readable summary of a population calibration, with the cross-mode covariance.

    Parameters
    ----------
    result : calibration.population.PopulationCalibration

    Returns
    -------
    str
        Data (tension range in kN), type coefficients, between-bolt and tap-to-tap std (log
        units), the std (%) and correlation of a new bolt's curves at tensions in kN, the
        single-curve discrepancy, outliers and notes.
    """
    d = result.data
    pop = result.population
    lines = [f"Population calibration of {result.config.name}: {d.n_points} rows from "
             f"{d.source if d.source else 'arrays'} ({d.kind}), {result.n_bolts} bolt(s) "
             f"({', '.join(result.bolts)}), modes {', '.join(map(str, result.modes))}, "
             f"{d.tension_N.min() / N_PER_KN:.2f}-{d.tension_N.max() / N_PER_KN:.2f} kN",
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
    lines += ["", "  between-bolt random effects (std, log units), most likely:  " + ", ".join(
        f"{k} {v:.3g}" for k, v in result.random_effects.items())]
    if result.spread is not None:
        sp = result.spread
        lines.append("  ... and their posterior mean, which a new bolt's spread uses "
                     f"({sp.draws} draws, autocorrelation {sp.autocorr_steps:.0f} steps):  "
                     + ", ".join(f"{k} {v:.3g}" for k, v in
                                 zip(sp.effects, sp.sigma_mean, strict=True)))
    rho = geometric_correlation(result)
    if rho is not None:
        lines.append(f"  correlation of ln_w0_scale and ln_tension_scale (E, l, d move both): "
                     f"{rho:+.2f}")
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
