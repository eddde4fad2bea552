"""Figures of a population calibration (``calibrate-bolt --plot DIR``).

- ``<name>_frequency.png``: measured f_k of every training bolt against tension, one panel per
  mode, with the type's mean curve and the 90 % band where a NEW bolt's tap should fall
  (between-bolt + mean-curve + tap covariance of the ``population`` section);
- ``<name>_damping.png``: the same for the mode-1 damping ratio (log axis);
- ``<name>_residuals.png``: conditional residuals (each bolt's own random effect removed) of
  every observable, with the fitted tap std and the outliers marked;
- ``<name>_correlation.png``: cross-mode correlation of a new bolt against tension.

All drawing goes through :mod:`estimator.plotting` (headless backend, atomic PNG).
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np

from estimator.constants import N_PER_KN
from estimator.model.bolt import BoltModel
from estimator.plotting import pyplot, save_png

__all__ = ["write_plots", "plot_frequency", "plot_damping", "plot_residuals",
           "plot_correlation", "Z90"]

logger = logging.getLogger(__name__)

Z90 = 1.6449  # two-sided 90 % point of the standard normal
_MARKERS = "os^vDPX*<>"


def _title(result, what):
    """Figure title: the bolt type, what is drawn, and SYNTHETIC when the data are."""
    return (f"{result.config.name}: {what}"
            + (" (SYNTHETIC data)" if result.config.synthetic else ""))


def _band(result):
    """Grid (kN), mean observables (m, d) and total std (m, d) of a new bolt's tap."""
    pop = result.population
    grid = pop.tension_N
    model = BoltModel(result.config)
    modes = model.modes(grid, n_modes=max(pop.observable_modes))
    mean = np.column_stack([np.log(modes.frequency_hz[k - 1]) for k in pop.observable_modes]
                           + [np.log(modes.damping_ratio[0])])
    total = pop.between_bolt_cov + pop.mean_cov + pop.tap_cov[None]
    return grid / N_PER_KN, mean, np.sqrt(np.einsum("nii->ni", total))


def _draw_band_and_bolts(ax, grid_kN, mean, std, data, values):
    """One observable: the new-bolt 90 % band of exp(mean +- Z90 std), the type mean, and the
    measured ``values`` of every training bolt (its own marker) against tension in kN."""
    ax.fill_between(grid_kN, np.exp(mean - Z90 * std), np.exp(mean + Z90 * std),
                    color="tab:blue", alpha=0.2, label="90 % band, new bolt")
    ax.plot(grid_kN, np.exp(mean), color="tab:blue", label="type mean")
    for i, t in enumerate(data.tests):
        sel = data.test == t
        ax.plot(data.tension_N[sel] / N_PER_KN, values[sel], _MARKERS[i % len(_MARKERS)],
                mfc="none", ms=4, label=f"bolt {t}")


def plot_frequency(result, path) -> Path:
    """Measured frequencies of every mode with the new-bolt 90 % band; returns the path.

    Parameters
    ----------
    result : calibration.population.PopulationCalibration
        The calibration (its data, population section and residuals).
    path : str or os.PathLike
        PNG to write (atomic).

    Returns
    -------
    pathlib.Path
        ``path``.
    """
    plt = pyplot()
    d = result.data
    grid, mean, std = _band(result)
    modes = list(result.population.observable_modes)
    fig, axes = plt.subplots(1, len(modes), figsize=(4.2 * len(modes), 4.0), squeeze=False)
    for j, (k, ax) in enumerate(zip(modes, axes[0], strict=True)):
        _draw_band_and_bolts(ax, grid, mean[:, j], std[:, j], d, d.frequency(k))
        ax.set_xlabel("tension N (kN)")
        ax.set_ylabel(f"mode-{k} frequency (Hz)")
    axes[0][0].legend(fontsize=7)
    fig.suptitle(_title(result, "frequencies"))
    fig.tight_layout()
    return save_png(fig, path)


def plot_damping(result, path) -> Path:
    """Measured mode-1 damping ratios with the new-bolt 90 % band; returns the path.

    Parameters
    ----------
    result : calibration.population.PopulationCalibration
        The calibration (its data, population section and residuals).
    path : str or os.PathLike
        PNG to write (atomic).

    Returns
    -------
    pathlib.Path
        ``path``.
    """
    plt = pyplot()
    d = result.data
    grid, mean, std = _band(result)
    fig, ax = plt.subplots(figsize=(6.4, 4.4))
    _draw_band_and_bolts(ax, grid, mean[:, -1], std[:, -1], d, d.damping_ratio)
    ax.set_yscale("log")
    ax.set_xlabel("tension N (kN)")
    ax.set_ylabel("mode-1 damping ratio")
    ax.legend(fontsize=7)
    ax.set_title(_title(result, "damping"))
    fig.tight_layout()
    return save_png(fig, path)


def plot_residuals(result, path) -> Path:
    """Conditional residuals of every observable, +/- the tap std, outliers circled.

    Parameters
    ----------
    result : calibration.population.PopulationCalibration
        The calibration (its data, population section and residuals).
    path : str or os.PathLike
        PNG to write (atomic).

    Returns
    -------
    pathlib.Path
        ``path``.
    """
    plt = pyplot()
    d = result.data
    resid = result.extras["conditional_residuals"]
    columns = result.extras["columns"]
    names = list(result.tap_std)
    fig, axes = plt.subplots(len(names), 1, figsize=(6.4, 1.9 * len(names) + 0.8),
                             sharex=True, squeeze=False)
    flagged = {(o.row, o.column) for o in result.outliers}
    rows = np.array([d.row(i) for i in range(d.n_points)])
    for j, (name, ax) in enumerate(zip(names, axes[:, 0], strict=True)):
        for i, t in enumerate(d.tests):
            sel = d.test == t
            ax.plot(d.tension_N[sel] / N_PER_KN, resid[sel, j], _MARKERS[i % len(_MARKERS)],
                    mfc="none", ms=4, color="k")
        bad = np.array([(int(r), columns[j]) in flagged for r in rows])
        if bad.any():
            ax.plot(d.tension_N[bad] / N_PER_KN, resid[bad, j], "o", ms=10, mfc="none",
                    color="tab:red", label="outlier")
            ax.legend(fontsize=7)
        s = result.tap_std[name]
        for v in (-s, s):
            ax.axhline(v, color="tab:red", ls="--", lw=0.8)
        ax.axhline(0, color="0.5", lw=0.8)
        ax.set_ylabel(f"{name} resid.", fontsize=8)
    axes[-1, 0].set_xlabel("tension N (kN)")
    axes[0, 0].set_title(_title(result, "residuals less bolt effect"), fontsize=10)
    fig.tight_layout()
    return save_png(fig, path)


def plot_correlation(result, path) -> Path:
    """Correlation between the observables of a new bolt against tension.

    Parameters
    ----------
    result : calibration.population.PopulationCalibration
        The calibration (its data, population section and residuals).
    path : str or os.PathLike
        PNG to write (atomic).

    Returns
    -------
    pathlib.Path
        ``path``.
    """
    plt = pyplot()
    pop = result.population
    total = pop.between_bolt_cov + pop.mean_cov
    sd = np.sqrt(np.einsum("nii->ni", total))
    corr = total / (sd[:, :, None] * sd[:, None, :])
    fig, ax = plt.subplots(figsize=(6.4, 4.0))
    names = list(pop.observables)
    for i in range(len(names)):
        for j in range(i + 1, len(names)):
            ax.plot(pop.tension_kN, corr[:, i, j], label=f"{names[i]} - {names[j]}")
    ax.set_xscale("log")
    ax.set_ylim(-1.05, 1.05)
    ax.set_xlabel("tension N (kN)")
    ax.set_ylabel("correlation, new bolt")
    ax.legend(fontsize=7)
    ax.set_title(_title(result, "cross-mode correlation"))
    fig.tight_layout()
    return save_png(fig, path)


def write_plots(result, folder) -> list[Path]:
    """Write the four figures of a population calibration into ``folder`` (created).

    Parameters
    ----------
    result : calibration.population.PopulationCalibration
    folder : str or os.PathLike
        Output folder.

    Returns
    -------
    list of pathlib.Path
        The frequency, damping, residual and correlation PNGs, in that order.
    """
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    name = result.config.name
    return [plot_frequency(result, folder / f"{name}_frequency.png"),
            plot_damping(result, folder / f"{name}_damping.png"),
            plot_residuals(result, folder / f"{name}_residuals.png"),
            plot_correlation(result, folder / f"{name}_correlation.png")]
