"""Model figures reproducing the curves of the paper's Figs. 2, 3, 4 and 5.

Only model curves are drawn: the experimental markers of Figs. 3 and 5 (reference [4]) are
not public, and each caption says so.
"""

from __future__ import annotations

import logging
import os
from pathlib import Path

import numpy as np

from estimator.plotting import pyplot, save_png

__all__ = ["write_model_figures"]

log = logging.getLogger(__name__)

_NOTE = "model curves only: the measured data of ref. [4] are not public"


def write_model_figures(out_dir: str | os.PathLike, bolts=("M12x260", "M12x140"),
                        n_points: int = 200) -> list[Path]:
    """Write PNGs of Figs. 2, 3a/b, 4a/b and 5a/b to ``out_dir``; return their paths.

    Parameters
    ----------
    out_dir : path
        Output folder (created if needed).
    bolts : sequence of str or BoltModel
        The long and the short bolt (Figs. a and b).
    n_points : int
        Tension samples per curve.
    """
    from estimator.model.bolt import BoltModel, load_bolt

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
    fig, ax = plt.subplots(figsize=(6, 4))
    ax.plot(t / 1e3, res.frequency_hz[0], "-", label="Eq. (16): root of Eq. (15)")
    every = max(1, n_points // 25)
    ax.plot(t[::every] / 1e3, res.beam["omega_rayleigh"][::every, 0] * scale, "o", mfc="none",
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
        fig, ax = plt.subplots(figsize=(6, 4))
        ax.plot(t / 1e3, res.frequency_hz[0], "-")
        ax.set_xlabel("tension N (kN)")
        ax.set_ylabel("first-mode frequency (Hz)")
        ax.set_title(f"Fig. 3{letter} - {bolt.name}\n({_NOTE})", fontsize=9)
        written.append(save_png(fig, out / f"fig3{letter}_frequency_{bolt.name}.png"))

        fig, ax = plt.subplots(figsize=(6, 4))
        ax.semilogy(t / 1e3, res.damping_ratio[0], "-")
        ax.set_xlabel("tension N (kN)")
        ax.set_ylabel("first-mode damping ratio (-)")
        ax.set_title(f"Fig. 5{letter} - {bolt.name}\n({_NOTE})", fontsize=9)
        written.append(save_png(fig, out / f"fig5{letter}_damping_{bolt.name}.png"))

    # Fig. 4: lowest mode shapes of the long bolt at three tensions, and a zoom at x = 1.
    x = np.linspace(0.0, 1.0, 801)
    tensions = (1.6e3, 10e3, 42e3)
    styles = (":", "--", "-")
    fig_a, ax_a = plt.subplots(figsize=(6, 4))
    fig_b, ax_b = plt.subplots(figsize=(6, 4))
    for tn, st in zip(tensions, styles, strict=True):
        sol = long_bolt.solve(tn, 1)
        phi = sol.shape(x, 1)
        label = f"N = {tn / 1e3:g} kN (p = {sol.p:.2f})"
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
    log.info("wrote %d figures to %s", len(written), out)
    return written
