"""Figures of paper Section 5 as PNG, on the shared helper :mod:`estimator.plotting`.

* Fig. 7a: spectra of the observed mass for 1-4 chains (:func:`write_chain_figures`);
* Fig. 7b: the Eq. (29) fits of F_cor(x), Fig. 7 caption;
* Fig. 8: the Eq. (30) fits of F_cor(x), Fig. 8 caption;
* k3 against the coupling stiffness k: the small-amplitude limit of
  :mod:`estimator.contact.backbone`, optionally with a caption-amplitude sweep
  (:func:`write_coupling_figure`).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Iterable
from pathlib import Path

import numpy as np

from estimator.contact.backbone import small_amplitude_table
from estimator.contact.model import ChainParameters
from estimator.contact.table import ChainFit, ChainTable, CouplingSweep, chain_tables
from estimator.exceptions import ModelError
from estimator.plotting import pyplot, save_png
from estimator.validation import as_positive_int, as_range

logger = logging.getLogger(__name__)

__all__ = [
    "CHAIN_FIGURE_SIZE_IN",
    "COUPLING_FIGURE_SIZE_IN",
    "CHAIN_FIGURE_NAMES",
    "write_chain_figures",
    "write_coupling_figure",
]

#: Size (inches) of Figs. 7a, 7b and 8, and of the k3-against-coupling figure.
CHAIN_FIGURE_SIZE_IN = (6.4, 4.2)
COUPLING_FIGURE_SIZE_IN = (6.8, 4.4)
#: File names written by :func:`write_chain_figures`, in order.
CHAIN_FIGURE_NAMES = ("fig7a_spectra.png", "fig7b_eq29.png", "fig8_eq30.png")


def _chains_label(n: int) -> str:
    """Legend text for ``n`` chains: "1 chain", "2 chains", ..."""
    return f"{n} chain{'s' if n > 1 else ''}"


def _plot_spectra(table: ChainTable, path: Path) -> Path:
    """Fig. 7a: spectrum of the observed mass per chain count, first modes dotted."""
    fig, ax = pyplot().subplots(figsize=CHAIN_FIGURE_SIZE_IN)
    top = 0.0
    for f in table.fits:
        line, = ax.semilogy(f.spectrum_rad_s, f.spectrum_m,
                            label=f"{_chains_label(f.n_chains)}: "
                                  f"{100 * f.first_mode_share:.0f} % in first-mode band")
        ax.axvline(f.first_mode_rad_s, color=line.get_color(), ls=":", lw=0.8)
        top = max(top, f.highest_mode_rad_s)
    ax.set_xlim(0, 1.1 * top)
    ax.set_xlabel("angular frequency ω (rad/s)  (dotted: linearised first mode ω1)")
    observed = table.fits[0].observed_mass
    ax.set_ylabel(f"|x̄{observed + 1}(ω)| (m)")
    ax.set_title(f"Fig. 7a: spectrum of mass {observed + 1} (chain 1), impact at mass "
                 f"{table.fits[0].impact_mass + 1}, k = "
                 f"{table.parameters.coupling_stiffness_N_per_m:g} N/m")
    ax.legend()
    return save_png(fig, path)


def _fitted_curve(f: ChainFit, equation: int, grid: np.ndarray) -> tuple[np.ndarray, str]:
    """Normalised F_cor/(k_c A) of Eq. (29) or (30) on ``grid`` (x/A) and its legend label."""
    if equation == 29:
        model = f.k1_eq29_norm * grid + f.k3_eq29_norm * grid**3
        return model, f"{f.n_chains}: k1={f.k1_eq29_norm:.4f}, k3={f.k3_eq29_norm:.4f}"
    k2 = f.k2_eq30_norm
    k2_known = not math.isnan(k2)       # NaN: k2 not identifiable from the band
    model = (f.k1_eq30_norm * grid + (k2 if k2_known else 0.0) * grid**2
             + f.k3_eq30_norm * grid**3)
    k2_text = f"{k2:.4f}" if k2_known else "n/a"
    return model, (f"{f.n_chains}: k1={f.k1_eq30_norm:.4f}, k2={k2_text}, "
                   f"k3={f.k3_eq30_norm:.4f}")


def _plot_fits(table: ChainTable, equation: int, path: Path) -> Path:
    """Fig. 7b (Eq. 29) or Fig. 8 (Eq. 30): normalised F_cor points and fitted curves."""
    fig, ax = pyplot().subplots(figsize=CHAIN_FIGURE_SIZE_IN)
    grid = np.linspace(-1, 1, 201)
    for f in table.fits:
        a = f.amplitude_m
        xs = f.x_m / a
        fs = f.correction_force_N / (f.contact_stiffness_N_per_m * a)
        line, = ax.plot(xs[::4], fs[::4], ".", ms=1, alpha=0.3)
        model, label = _fitted_curve(f, equation, grid)
        ax.plot(grid, model, color=line.get_color(), label=label)
    ax.set_xlabel(f"x / A (band-limited displacement of mass "
                  f"{table.fits[0].observed_mass + 1} over its peak envelope)")
    ax.set_ylabel("F_cor / (k_c A)")
    if table.fits and table.fits[0].fit_method == "consistent":
        # The curve is F_cor(x); the points are its band-limited image, which lacks the 3ω
        # part of x³, so they bend less than the curve at the extremes.
        ax.text(0.02, 0.02, "points: band-limited F_cor − c_cor ẋ; curves: fitted F_cor(x)",
                transform=ax.transAxes, fontsize=7)
    eq_text = "k1 x + k3 x³" if equation == 29 else "k1 x + k2 x² + k3 x³"
    fig_name = "Fig. 7b" if equation == 29 else "Fig. 8"
    ax.set_title(f"{fig_name}: F_cor = {eq_text}, Eq. ({equation}), {table.preset} parameters")
    ax.legend(fontsize=7, title="chains (normalised)", title_fontsize=7)
    return save_png(fig, path)


def write_chain_figures(out_dir, chains: Iterable[int] = (1, 2, 3, 4), k: float | None = None,
                        *, table_fig7: ChainTable | None = None,
                        table_fig8: ChainTable | None = None, **options) -> list[Path]:
    """Write Fig. 7a (spectra), Fig. 7b (Eq. (29) fits) and Fig. 8 (Eq. (30) fits) as PNG.

    Parameters
    ----------
    out_dir : path
        Output folder (created if needed).
    chains : iterable of int
        Chain counts to plot (used for the tables not given).
    k : float, optional
        Coupling stiffness (N/m) of the tables not given.
    table_fig7, table_fig8 : ChainTable, optional
        Precomputed tables (Fig. 7 and Fig. 8 presets) to avoid recomputing the fits.
    **options
        Passed to :func:`~estimator.contact.table.chain_table` for the tables not given
        (``duration_s``, ...).

    Returns
    -------
    list of Path
        The files of :data:`CHAIN_FIGURE_NAMES`, in that order.
    """
    out = Path(out_dir)
    counts = tuple(chains)
    given = {"fig7": table_fig7, "fig8": table_fig8}
    missing = [preset for preset, table in given.items() if table is None]
    # The missing tables are simulated as one batch.
    computed = chain_tables([{"chains": counts, "k": k, "preset": preset}
                             for preset in missing], **options) if missing else []
    given.update(zip(missing, computed, strict=True))
    t7, t8 = given["fig7"], given["fig8"]
    spectra, eq29, eq30 = (out / name for name in CHAIN_FIGURE_NAMES)
    return [_plot_spectra(t7, spectra), _plot_fits(t7, 29, eq29), _plot_fits(t8, 30, eq30)]


def write_coupling_figure(out_dir, preset: str = "fig7", *,
                          k_range_N_per_m: tuple[float, float] = (100.0, 20000.0),
                          chains: Iterable[int] = (1, 2, 3, 4),
                          sweep: CouplingSweep | None = None, n_points: int = 200) -> Path:
    """Plot the small-amplitude k3 (and optionally a caption-amplitude sweep) against k.

    Writes ``chains_k3_vs_coupling_<preset>.png``: the A -> 0 limit of k3 (solid) and its
    cubic-only part (dotted) for each chain count over ``k_range_N_per_m`` (log axis), plus
    the Eq. (29) k3 of ``sweep`` as markers.

    Parameters
    ----------
    out_dir : path
        Output folder (created if needed).
    preset : {"fig7", "fig8"}
        Caption whose preloads are used.
    k_range_N_per_m : (float, float)
        Coupling range (N/m, > 0).
    chains : iterable of int
        Chain counts.
    sweep : CouplingSweep, optional
        Caption-amplitude results to overlay.
    n_points : int
        Number of k values on the curves.

    Returns
    -------
    Path

    Raises
    ------
    ModelError
        A non-positive or reversed range, or invalid chain counts or ``n_points``.
    """
    low, high = as_range(k_range_N_per_m, "k_range_N_per_m", error=ModelError)
    if low <= 0:
        raise ModelError("k_range_N_per_m must be positive")
    counts = tuple(as_positive_int(n, "chains", error=ModelError) for n in chains)
    ks = np.geomspace(low, high, as_positive_int(n_points, "n_points", error=ModelError))
    base = ChainParameters.preset(preset)
    curves = np.array([[(lim.k3, lim.k3_cubic_only) for lim in small_amplitude_table(
        counts, base.with_coupling(k))] for k in ks])         # (k, chains, 2)
    fig, ax = pyplot().subplots(figsize=COUPLING_FIGURE_SIZE_IN)
    colours = {}
    for j, n in enumerate(counts):
        line, = ax.plot(ks, curves[:, j, 0], label=f"{_chains_label(n)}: A→0 limit")
        ax.plot(ks, curves[:, j, 1], ls=":", color=line.get_color(), lw=0.9)
        colours[n] = line.get_color()
    if sweep is not None:
        for j, n in enumerate(sweep.chains):
            values = [table.fits[j].k3_eq29 for table in sweep.tables]
            ax.plot(sweep.coupling_N_per_m, values, "o", ms=4, mfc="none",
                    color=colours.get(n, "k"))
        ax.plot([], [], "ko", mfc="none", ms=4, label="Eq. (29) fit at the captions' impulses")
    ax.plot([], [], "k:", lw=0.9, label="cubic term alone (no preload softening)")
    ax.axhline(0.0, color="0.5", lw=0.6)
    ax.set_xscale("log")
    ax.set_yscale("symlog", linthresh=1.0)
    ax.set_xlabel("coupling stiffness k (N/m)")
    ax.set_ylabel("k3 of the reduced system, Eq. (29) (N/m³)")
    ax.set_title(f"Contact chains, {preset} preloads: nonlinear stiffness against coupling")
    ax.legend(fontsize=7)
    return save_png(fig, Path(out_dir) / f"chains_k3_vs_coupling_{preset}.png")
