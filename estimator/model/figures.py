"""Model figures reproducing the curves of the paper's Figs. 2, 3, 4 and 5.

Fig. 2 compares the root of the frequency equation (15) through Eq. (16) with the Rayleigh
quotient of Eq. (18); Figs. 3 and 5 are the first-mode frequency and Eq. (19) damping ratio
against tension; Fig. 4 the lowest mode shape, Eq. (13). Only model curves are drawn: the
experimental markers of Figs. 3 and 5 (reference [4]) are not public, and each caption says
so (docs/assumptions.md#synthetic-data). Drawn with :mod:`estimator.plotting`.
"""

from __future__ import annotations

import logging
import os
from pathlib import Path

import numpy as np

from estimator.constants import N_PER_KN
from estimator.exceptions import ArgumentError
from estimator.plotting import pyplot, save_png
from estimator.validation import as_positive_int

__all__ = ["write_model_figures", "FIG4_TENSIONS_KN"]

logger = logging.getLogger(__name__)

#: Tensions (kN) of the three mode shapes of Fig. 4: near zero, mid-range, the paper's 42 kN.
FIG4_TENSIONS_KN = (1.6, 10.0, 42.0)

_FIGSIZE_IN = (6, 4)
_NOTE = "model curves only: the measured data of ref. [4] are not public"


def write_model_figures(out_dir: str | os.PathLike, bolts=("M12x260", "M12x140"),
                        n_points: int = 200) -> list[Path]:
    """Write PNGs of Figs. 2, 3a/b, 4a/b and 5a/b to ``out_dir``; return their paths.

    Parameters
    ----------
    out_dir : str or os.PathLike
        Output folder (created if needed).
    bolts : sequence of str or BoltModel
        The long and the short bolt (Figs. a and b), by shipped name or config path; the
        first one also draws Figs. 2 and 4. One bolt draws the "a" figures only.
    n_points : int
        Tension samples per curve, over the bolt's ``tension_range_N``.

    Returns
    -------
    list of pathlib.Path
        ``fig2_eq16_vs_eq18.png``; per bolt ``fig3<a|b>_frequency_<bolt>.png`` and
        ``fig5<a|b>_damping_<bolt>.png``; then ``fig4a_mode_shapes.png`` and
        ``fig4b_mode_shapes_zoom.png``. Each is 6 x 4 in at the helper's resolution.

    Raises
    ------
    ArgumentError
        If ``bolts`` holds no bolt or more than two, or ``n_points`` is not a positive
        integer.
    ConfigError
        If a bolt name or config cannot be loaded.
    """
    from estimator.model.bolt import BoltModel, load_bolt

    n_points = as_positive_int(n_points, "n_points")
    if isinstance(bolts, (str, os.PathLike, BoltModel)):
        bolts = (bolts,)
    bolts = tuple(bolts)
    if not 1 <= len(bolts) <= 2:
        raise ArgumentError(f"bolts must name one or two bolts (Figs. a, b), got {len(bolts)}")
    plt = pyplot()
    out = Path(out_dir)
    models = [b if isinstance(b, BoltModel) else load_bolt(b) for b in bolts]
    written: list[Path] = []
    letters = "ab"

    # Fig. 2: Eq. (16) against the Rayleigh quotient Eq. (18), long bolt.
    long_bolt = models[0]
    hi = long_bolt.tension_range_N[1]
    t = np.linspace(hi / n_points, hi, n_points)
    res = long_bolt.modes(t, 1)
    scale = long_bolt.section.omega0_rad_s / (2 * np.pi)
    fig, ax = plt.subplots(figsize=_FIGSIZE_IN)
    ax.plot(t / N_PER_KN, res.frequency_hz[0], "-", label="Eq. (16): root of Eq. (15)")
    every = max(1, n_points // 25)
    ax.plot(t[::every] / N_PER_KN, res.beam["omega_rayleigh"][::every, 0] * scale, "o", mfc="none",
            label="Eq. (18): Rayleigh quotient")
    ax.set_xlabel("tension N (kN)")
    ax.set_ylabel("first-mode frequency (Hz)")
    ax.set_title(f"Fig. 2 - {long_bolt.name}: Eq. (16) vs Eq. (18)")
    ax.legend()
    written.append(save_png(fig, out / "fig2_eq16_vs_eq18.png"))

    for letter, bolt in zip(letters, models, strict=False):
        hi = bolt.tension_range_N[1]
        t = np.linspace(hi / n_points, hi, n_points)
        res = bolt.modes(t, 1)
        for fig_no, values, ylabel, log_y, stem in (
                (3, res.frequency_hz[0], "first-mode frequency (Hz)", False, "frequency"),
                (5, res.damping_ratio[0], "first-mode damping ratio (-)", True, "damping")):
            fig, ax = plt.subplots(figsize=_FIGSIZE_IN)
            ax.plot(t / N_PER_KN, values, "-")
            if log_y:
                ax.set_yscale("log")
            ax.set_xlabel("tension N (kN)")
            ax.set_ylabel(ylabel)
            ax.set_title(f"Fig. {fig_no}{letter} - {bolt.name}\n({_NOTE})", fontsize=9)
            written.append(save_png(fig, out / f"fig{fig_no}{letter}_{stem}_{bolt.name}.png"))

    # Fig. 4: lowest mode shapes of the long bolt at three tensions, and a zoom at x = 1.
    x = np.linspace(0.0, 1.0, 801)
    styles = (":", "--", "-")
    fig_a, ax_a = plt.subplots(figsize=_FIGSIZE_IN)
    fig_b, ax_b = plt.subplots(figsize=_FIGSIZE_IN)
    for tension_kN, st in zip(FIG4_TENSIONS_KN, styles, strict=True):
        sol = long_bolt.solve(tension_kN * N_PER_KN, 1)
        phi = sol.shape(x, 1)  # Eq. (13), normalised
        label = f"N = {tension_kN:g} kN (p = {sol.p:.2f})"
        ax_a.plot(x, phi, st, label=label)
        zoom = x >= 0.9
        ax_b.plot(x[zoom], phi[zoom], st, label=label)
    for ax, title in ((ax_a, "Fig. 4a"), (ax_b, "Fig. 4b - zoom near x = 1")):
        ax.set_xlabel("axial coordinate x = x~/l (-)")
        ax.set_ylabel("mode shape phi (normalised, int phi^2 dx = 1)")
        ax.set_title(f"{title}: lowest mode, {long_bolt.name}")
        ax.axhline(0.0, color="0.7", lw=0.5)
        ax.legend()
    written.append(save_png(fig_a, out / "fig4a_mode_shapes.png"))
    written.append(save_png(fig_b, out / "fig4b_mode_shapes_zoom.png"))
    logger.info("wrote %d figures to %s", len(written), out)
    return written
