"""Write ``docs/section5.md``: the measured tables of paper Section 5 and what they show.

Every number in the generated file is measured by this script on the contact-chain model
(:mod:`estimator.contact`); the prose around the tables lives here, next to the code that
measures what it states, so that the two cannot drift apart. Rerun it after any change to
:mod:`estimator.contact`::

    python scripts/make_section5_docs.py                 # writes docs/section5.md
    python scripts/make_section5_docs.py --out FILE      # somewhere else

It takes a few minutes (about 150 simulations, most of them the coupling sweeps, run in
``--jobs`` worker processes; each table's chain counts are one batched integration) and
shows its progress on stderr. The output is written
atomically and is deterministic: running it twice gives the same file.
``tests/test_make_section5_docs.py`` checks that the committed file still holds the tables
the current code computes.
"""

from __future__ import annotations

import argparse
import logging
import math
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from estimator.atomic import write_text_atomic
from estimator.cli.chains_command import format_sweep, format_table
from estimator.cli.common import progress
from estimator.contact.backbone import (
    MIN_DETUNING_2TO1,
    backbone_k3_many,
    small_amplitude_table,
)
from estimator.contact.model import (
    DEFAULT_COUPLING_N_PER_M,
    ChainParameters,
    chain_system,
    linear_modes,
    static_equilibrium,
)
from estimator.contact.reduction import BAND_HIGH_CAP, correction_force, fit_correction_force
from estimator.contact.simulation import DEFAULT_DURATION_S, ChainRun, simulate_oscillators
from estimator.contact.table import (
    PAPER_TABLE_1,
    REPORTED_DIGITS,
    SWEEP_COUPLINGS_N_PER_M,
    ChainTable,
    CouplingSweep,
    analyse_chain,
    analyse_chains,
    chain_table,
)

logger = logging.getLogger(__name__)

DEFAULT_OUT = Path(__file__).resolve().parents[1] / "docs" / "section5.md"
CHAINS = (1, 2, 3, 4)
PRESETS = ("fig7", "fig8")
#: Couplings (N/m) of the small-amplitude table, and the fine grid scanned for 2:1 windows.
LIMIT_COUPLINGS_N_PER_M = (400.0, 1000.0, 2500.0, 5000.0, 10000.0, 20000.0)
LIMIT_SCAN_N_PER_M = np.geomspace(100.0, 20000.0, 1201)
#: Modal velocities (m kg^1/2 / s) of the first-mode-only runs against the limit.
FIRST_MODE_VELOCITIES = (6.0, 4.0)
#: Modal velocities of the band-cap check (large and small first-mode amplitude).
BAND_CHECK_VELOCITIES = (6.0, 1.0)
#: Duffing ground truth: (k2 N/m², k3 N/m³, initial velocity m/s); k1 = DUFFING_K1_N_PER_M.
DUFFING_CASES = ((0.0, 100.0, 20.0), (0.0, 100.0, 5.0), (0.0, -50.0, 5.0), (300.0, 100.0, 5.0))
DUFFING_K1_N_PER_M = -700.0
#: The Duffing case whose k2 is identified with a band widened past 2 ω1.
WIDENED_BAND_CASE = (300.0, 100.0, 5.0)
RECORD_LENGTHS_S = (40.0, DEFAULT_DURATION_S, 80.0)


def _g(value: float, digits: int = REPORTED_DIGITS) -> str:
    """``value`` to ``digits`` significant digits; "–" for NaN."""
    return "–" if value is None or math.isnan(value) else f"{value:.{digits}g}"


def _pct(value: float, reference: float) -> str:
    """Signed relative difference of ``value`` from ``reference`` in percent."""
    return f"{100.0 * (value / reference - 1.0):+.1f} %"


def _md_table(header: list[str], rows: list[list[str]]) -> str:
    """A markdown table."""
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(row) + " |" for row in rows]
    return "\n".join(lines)


def _block(command: str, text: str) -> str:
    """A shell command and its output as a fenced block."""
    return f"```text\n$ {command}\n{text}\n```"


def _ranges(values: np.ndarray, mask: np.ndarray) -> list[tuple[float, float]]:
    """Contiguous runs of ``values`` where ``mask`` holds, as (first, last) pairs."""
    runs, start = [], None
    for i, flag in enumerate(mask):
        if flag and start is None:
            start = i
        if start is not None and (not flag or i == len(mask) - 1):
            end = i if flag else i - 1
            runs.append((float(values[start]), float(values[end])))
            start = None
    return runs


def _k_list(ks) -> str:
    """Couplings as "1000, 1500 and 2000 N/m" (or "none")."""
    items = [f"{k:g}" for k in ks]
    if not items:
        return "none"
    return (", ".join(items[:-1]) + " and " + items[-1] if len(items) > 1 else items[0]) + " N/m"


# ---------------------------------------------------------------------------------------
# Small-amplitude limit (milliseconds; checked against the committed file by a fast test)
# ---------------------------------------------------------------------------------------

@dataclass(frozen=True)
class SmallAmplitudeResults:
    """What the scan of the A -> 0 limit over k shows, per preset."""

    windows: dict        # preset -> {chains: [(k_low, k_high), ...]}
    ratio_range: dict    # preset -> (min, max) of |k3(4)/k3(1)| over the scan
    fall_from: dict      # preset -> largest scanned k where the signed k3 does not fall, or None
    cubic_falls: dict    # preset -> whether the cubic-only part falls strictly at every k


def measure_small_amplitude() -> SmallAmplitudeResults:
    """Scan the small-amplitude limit over k: 2:1 windows and where the trends hold."""
    windows, ratio_range, fall_from, cubic_falls = {}, {}, {}, {}
    for preset in PRESETS:
        base = ChainParameters.preset(preset)
        scan = [small_amplitude_table(CHAINS, base.with_coupling(k)) for k in LIMIT_SCAN_N_PER_M]
        resonant = np.array([[lim.resonant for lim in limits] for limits in scan])
        windows[preset] = {n: _ranges(LIMIT_SCAN_N_PER_M, resonant[:, j])
                           for j, n in enumerate(CHAINS)}
        ok = ~resonant.any(axis=1)
        k3 = np.array([[lim.k3 for lim in limits] for limits in scan])
        cubic = np.array([[lim.k3_cubic_only for lim in limits] for limits in scan])
        falls = np.all(np.diff(k3, axis=1) < 0, axis=1)
        failing = LIMIT_SCAN_N_PER_M[ok & ~falls]
        fall_from[preset] = float(failing.max()) if failing.size else None
        cubic_falls[preset] = bool(np.all(np.diff(cubic, axis=1) < 0))
        ratio = np.abs(k3[ok, -1] / k3[ok, 0])
        ratio_range[preset] = (float(ratio.min()), float(ratio.max()))
    return SmallAmplitudeResults(windows, ratio_range, fall_from, cubic_falls)


def limit_table_markdown(preset: str) -> str:
    """The A -> 0 limit of k3 on the documented couplings, as a markdown table (milliseconds).

    ``tests/test_make_section5_docs.py`` checks that the committed document holds it.

    Parameters
    ----------
    preset : {"fig7", "fig8"}
        Caption whose preloads are used.

    Returns
    -------
    str
        Markdown table of k3 and its cubic-only part (N/m³) per coupling k (N/m).
    """
    base = ChainParameters.preset(preset)
    rows = []
    for k in LIMIT_COUPLINGS_N_PER_M:
        limits = small_amplitude_table(CHAINS, base.with_coupling(k))
        k3 = [lim.k3 for lim in limits]
        cubic = [lim.k3_cubic_only for lim in limits]
        finite = not any(math.isnan(v) for v in k3)
        rows.append([f"{k:g}", *(_g(v) for v in k3), *(_g(v) for v in cubic),
                     ("yes" if np.all(np.diff(k3) < 0) else "no") if finite else "–",
                     _g(abs(k3[-1] / k3[0]), 2) if finite else "–"])
    header = ["k N/m", *(f"k3, n={n}" for n in CHAINS), *(f"cubic only, n={n}" for n in CHAINS),
              "k3 falls", "abs(k3(4)/k3(1))"]
    return _md_table(header, rows)


def small_amplitude_section(res: SmallAmplitudeResults) -> str:
    """Markdown of the small-amplitude limit: tables, 2:1 windows, trend statements."""
    p = ChainParameters()
    kc, kbar = p.contact_stiffness_N_per_m, p.cubic_stiffness_N_per_m3
    # One base spring alone: Γ = k̄ - 10 (3 k̄ x_s)² / (9 (k_c + 3 k̄ x_s²)) < 0 beyond
    # x_s² = k_c / (7 k̄) (backbone module, one degree of freedom).
    x_soft = math.sqrt(kc / (7.0 * kbar))
    p_soft = kc * x_soft + kbar * x_soft**3
    parts = ["## The small-amplitude limit\n",
             "`estimator.contact.backbone` gives k1 and k3 of Eq. (29) in the limit of small "
             "first-mode amplitude from the normal form of the first mode (no FFT, "
             "milliseconds per table). About the preloaded equilibrium the cubic base spring "
             "has a quadratic part 3 k̄ x_s u², which softens; on its own a base spring is net "
             f"softening once its static deflection exceeds sqrt(k_c/(7 k̄)) = {x_soft:.3f} m, "
             f"that is above a preload of {p_soft:.0f} N. Chain 1 (P = 100 or 50 N) hardens, "
             "the heavily loaded chains soften, so adding chains first cancels chain 1's "
             "hardening and then turns the reduced system softening.\n"]
    for preset in PRESETS:
        parts.append(f"A -> 0 limit, {preset} preloads (N/m³; \"cubic only\": the k̄ u³ term "
                     "without the preload's softening; \"–\": near 2:1 internal resonance):\n")
        parts.append(limit_table_markdown(preset) + "\n")
    for preset in PRESETS:
        spans = "; ".join(f"{n} chains at k = {lo:.0f}-{hi:.0f} N/m"
                          for n, runs in res.windows[preset].items() for lo, hi in runs)
        low, high = res.ratio_range[preset]
        cubic = ("falls strictly at every k" if res.cubic_falls[preset]
                 else "does not always fall")
        last = res.fall_from[preset]
        fall = ("at every scanned k" if last is None
                else f"at every scanned k above {last:.0f} N/m")
        parts.append(
            f"- {preset} preloads: a mode lies within {MIN_DETUNING_2TO1:g} of twice the "
            f"first (2:1 internal resonance, k3 not defined) for {spans or 'no k'} "
            f"(scan over k = {LIMIT_SCAN_N_PER_M[0]:g}-{LIMIT_SCAN_N_PER_M[-1]:g} N/m). "
            f"Outside these windows the signed k3 falls strictly with every chain {fall}; "
            f"the cubic part alone {cubic}; abs(k3(4 chains)/k3(1 chain)) = "
            f"{low:.2f}-{high:.2f}.")
    return "\n".join(parts) + "\n"


# ---------------------------------------------------------------------------------------
# Measurements that simulate
# ---------------------------------------------------------------------------------------

def _duffing_rows() -> tuple[list[list[str]], dict]:
    """Consistent and plain fits on oscillators of known F_cor (simulation.simulate_oscillators)."""
    rows, summary = [], {}
    kt = ChainParameters().contact_stiffness_N_per_m + DUFFING_K1_N_PER_M
    k2s, k3s, v0s = (np.array(column) for column in zip(*DUFFING_CASES, strict=True))
    responses = simulate_oscillators(v0s, linear_N_per_m=DUFFING_K1_N_PER_M,
                                     quadratic_N_per_m2=k2s, cubic_N_per_m3=k3s)  # one batch
    for (k2, k3, v0), response in zip(DUFFING_CASES, responses, strict=True):
        cf = correction_force(response, mass_index=0)
        (_, consistent), _, _ = fit_correction_force(cf, 29, "consistent")
        (_, plain), _, _ = fit_correction_force(cf, 29, "plain")
        expected = k3 - 10.0 * k2**2 / (9.0 * kt)   # effective cubic of k2 + k3 (Nayfeh & Mook)
        case = f"k2 = {k2:g}, k3 = {k3:g}" if k2 else f"k3 = {k3:g}"
        rows.append([case, f"{v0:g}", f"{cf.amplitude_m:.3g}", _g(expected),
                     f"{_g(consistent)} ({_pct(consistent, expected)})",
                     f"{_g(plain)} ({_pct(plain, expected)})"])
        summary[(k2, k3, v0)] = (consistent, plain, expected)
    w1 = math.sqrt(kt)
    response = responses[DUFFING_CASES.index(WIDENED_BAND_CASE)]
    cf = correction_force(response, mass_index=0, band_rad_s=(0.5 * w1, 2.6 * w1))
    (_, k2_fit, _), _, _ = fit_correction_force(cf, 30, "consistent")
    summary["k2_widened"] = k2_fit
    return rows, summary


def _band_cap_rows() -> list[list[str]]:
    """One chain started on its first mode: k3 with the capped and the uncapped band."""
    p = ChainParameters()
    system = chain_system(1, p)
    omega, _ = linear_modes(system, static_equilibrium(system))
    uncapped = (0.5 * omega[0], 0.5 * (omega[0] + omega[1]))
    limit = small_amplitude_table((1,), p)[0].k3
    rows = []
    for v in BAND_CHECK_VELOCITIES:
        capped = analyse_chain(1, p, first_mode_velocity=v)
        wide = analyse_chain(1, p, first_mode_velocity=v, band_rad_s=uncapped)
        rows.append([f"{v:g}", f"{capped.amplitude_m:.3g}", _g(limit),
                     f"{_g(capped.k3_eq29)} ({_pct(capped.k3_eq29, limit)})",
                     f"{_g(wide.k3_eq29)} ({_pct(wide.k3_eq29, limit)})"])
    return rows


@dataclass(frozen=True)
class Results:
    """Everything the document reports."""

    tables: dict                  # preset -> ChainTable (with control)
    limits: dict                  # preset -> small-amplitude limits at the default k
    sweeps: dict                  # preset -> CouplingSweep
    small: SmallAmplitudeResults
    duffing_rows: list
    duffing: dict
    linear_k3: float              # Eq. (29) k3 of one chain with k̄ = 0
    band_rows: list
    mass1_table: ChainTable       # struck and observed at mass 1 (Eq. (26)'s impact)
    backbone: list                # simulated backbone k3, 1-4 chains
    first_mode: dict              # modal velocity -> list of ChainFit
    scaled: ChainTable            # impulses x 0.1
    tiny: ChainTable              # impulses x 0.01
    record: dict                  # record length s -> k3 of one chain


def measure(show_progress: bool = True, jobs: int = 1) -> Results:
    """Run every measurement of the document (several minutes).

    The chain tables (Table 1, the sweeps and the other 1-4 chain tables) run in ``jobs``
    worker processes while this one measures the rest; each table is computed exactly as in
    a single process, so the numbers do not depend on ``jobs``.

    Parameters
    ----------
    show_progress : bool
        Draw progress bars on stderr.
    jobs : int
        Worker processes for the chain tables (>= 1).

    Returns
    -------
    Results
    """
    from concurrent.futures import ProcessPoolExecutor

    def bar(items, label, total=None):
        """A progress bar over ``items``."""
        return progress(items, total=total, label=label, enabled=show_progress)

    requests = {("table", preset): {"preset": preset, "control": True} for preset in PRESETS}
    requests |= {("sweep", preset, k): {"preset": preset, "k": k}
                 for preset in PRESETS for k in SWEEP_COUPLINGS_N_PER_M}
    requests |= {("mass1",): {"impact_mass": 0, "observed_mass": 0},
                 ("scaled",): {"impulse_scale": 0.1}, ("tiny",): {"impulse_scale": 0.01}}
    with ProcessPoolExecutor(max_workers=jobs) as pool:
        futures = {key: pool.submit(chain_table, CHAINS, **kw) for key, kw in requests.items()}
        logger.info("method checks (while %d chain tables run in %d processes)",
                    len(futures), jobs)
        duffing_rows, duffing = _duffing_rows()
        linear = analyse_chain(1, ChainParameters(cubic_stiffness_N_per_m3=0.0))
        band_rows = _band_cap_rows()
        logger.info("simulated backbones and first-mode runs (two batches)")
        backbone = list(backbone_k3_many([(n, None) for n in CHAINS]))
        runs = [ChainRun(n, first_mode_velocity=v) for v in FIRST_MODE_VELOCITIES
                for n in CHAINS]
        fits = iter(analyse_chains(runs))
        first_mode = {v: [next(fits) for _ in CHAINS] for v in FIRST_MODE_VELOCITIES}
        record = {t: analyse_chain(1, duration_s=t).k3_eq29
                  for t in RECORD_LENGTHS_S if t != DEFAULT_DURATION_S}
        small = measure_small_amplitude()
        done = {}
        for key in bar(list(futures), "chain tables", total=len(futures)):
            done[key] = futures[key].result()
    tables = {preset: done[("table", preset)] for preset in PRESETS}
    limits = {preset: small_amplitude_table(CHAINS, tables[preset].parameters)
              for preset in PRESETS}
    sweeps = {preset: CouplingSweep(
        coupling_N_per_m=np.array(SWEEP_COUPLINGS_N_PER_M), chains=CHAINS,
        tables=tuple(done[("sweep", preset, k)] for k in SWEEP_COUPLINGS_N_PER_M))
        for preset in PRESETS}
    record[DEFAULT_DURATION_S] = tables["fig7"].fits[0].k3_eq29
    record = {t: record[t] for t in RECORD_LENGTHS_S}
    return Results(tables, limits, sweeps, small, duffing_rows, duffing, linear.k3_eq29,
                   band_rows, done[("mass1",)], backbone, first_mode, done[("scaled",)],
                   done[("tiny",)], record)


# ---------------------------------------------------------------------------------------
# The document
# ---------------------------------------------------------------------------------------

def table1_section(res: Results) -> str:
    """Table 1 at the default k for both captions, beside the paper's."""
    t7 = res.tables["fig7"]
    k3 = [abs(f.k3_eq29) for f in t7]
    rows = [[str(f.n_chains), f"{PAPER_TABLE_1[f.n_chains][0]:.4f}", _g(abs(f.k1_eq29_norm)),
             f"{PAPER_TABLE_1[f.n_chains][1]:.4f}", _g(abs(f.k3_eq29_norm)),
             _g(abs(f.k3_eq29)), f"{f.amplitude_m:.3g}"] for f in t7]
    control = max(abs(f.k3_eq29_control / f.k3_eq29) for f in t7)
    paper_fall = PAPER_TABLE_1[1][1] / PAPER_TABLE_1[4][1]
    return "\n".join([
        "## Table 1\n",
        f"Coupling k = {DEFAULT_COUPLING_N_PER_M:g} N/m, the captions' preloads and impulses, "
        "impact and observation at mass 3 of chain 1, consistent fit. Raw coefficients are SI "
        "(k1 N/m, k2 N/m², k3 N/m³); \"norm\" are k1/k_c and k3 A²/k_c with A the peak "
        "envelope of the band-limited displacement; \"ctrl k3\" is the k3 of the system "
        "linearised at its equilibrium through the same pipeline; \"A->0 k3\" is the "
        "small-amplitude limit. Eq. (30)'s k2 is not identifiable from the first-mode band "
        "(\"-\"), so its k1 and k3 are Eq. (29)'s.\n",
        _block("bolt-model chains", format_table(t7, res.limits["fig7"])),
        "",
        _block("bolt-model chains --preset fig8", format_table(res.tables["fig8"],
                                                               res.limits["fig8"])),
        "",
        "Against the paper (Fig. 7 caption; the paper does not say how it normalised F_cor "
        "and x, so the normalised columns are one plausible reading):\n",
        _md_table(["chains", "paper abs(k1)", "abs(k1/k_c)", "paper abs(k3)", "abs(k3 A²/k_c)",
                   "abs(k3) N/m³", "A (m)"], rows),
        "",
        f"abs(k3) falls {k3[0] / k3[-1]:.1f}x from 1 to 4 chains (the paper: "
        f"{paper_fall:.0f}x). The control run's k3 is at most {control:.1e} of the system's: "
        "the reported k3 is the system's nonlinearity, not the method's.\n",
    ])


def method_section(res: Results) -> str:
    """Checks of the reduction on known ground truth, and the choices they justify."""
    t7 = res.tables["fig7"]
    k2_widened = res.duffing["k2_widened"]
    mass1 = [f.k3_eq29 for f in res.mass1_table]
    mass3 = [f.k3_eq29 for f in t7]
    system = chain_system(1, t7.parameters)
    _, modes = linear_modes(system, static_equilibrium(system))
    share = abs(modes[0, 0] / modes[2, 0])
    return "\n".join([
        "## The reduction on known ground truth\n",
        "A single oscillator m ẍ + c ẋ + k_c x + F_cor(x) = 0 with the captions' m, c, k_c "
        f"and F_cor = {DUFFING_K1_N_PER_M:g} x + k2 x² + k3 x³ "
        "(`estimator.contact.simulation.simulate_oscillator`), through the same Eq. (28) "
        "correction force and Eq. (29) fit. \"expected\" is k3, or for the quadratic case "
        "the effective cubic k3 - 10 k2²/(9 (k_c + k1)) that Eq. (29) measures at small "
        "amplitude.\n",
        _md_table(["oscillator (N/m², N/m³)", "v0 (m/s)", "A (m)", "expected k3",
                   "consistent fit", "plain fit"], res.duffing_rows),
        "",
        "The band-limited force cannot hold the 3ω part of x³, so regressing it on the plain "
        "cube of the band-limited x (the *plain* fit, `--fit plain`) attenuates k3; the "
        "*consistent* fit passes x² and x³ through the same band filter as the force and adds "
        "a nuisance damping term c_cor ẋ (the first mode's damping is not the reduced "
        f"model's c). With the band widened past 2 ω1, Eq. (30) identifies k2 = "
        f"{_g(k2_widened)} N/m² (true 300); with the default band it cannot, and k2 is "
        "reported as null.\n",
        f"A linear chain (k̄ = 0, one chain) gives k3 = {_g(res.linear_k3)} N/m³ against "
        f"{_g(t7.fits[0].k3_eq29)} N/m³ with k̄ = 1000 N/m³.\n",
        f"**Band cap.** The first-mode band is [ω1/2, min((ω1+ω2)/2, {BAND_HIGH_CAP:g} ω1)]. "
        "Without the cap its raised-cosine flank passes the second harmonic 2 ω1, for which "
        "Eq. (29) has no term. One chain started on its first mode (modal velocity b), "
        "against the small-amplitude limit:\n",
        _md_table(["b", "A (m)", "A->0 k3", "capped band (default)", "uncapped band"],
                  res.band_rows),
        "",
        "**Impact and observed mass.** Eq. (26) puts the impulse on mass 1, the caption of "
        "Fig. 7 on mass 3 (\"any mass\" may be observed by Eq. (28)). In the first mode of one "
        f"chain mass 1 moves {share:.2f} times as much as mass 3, so observing it lets the "
        "other modes into the first-mode band. Eq. (29) k3 (N/m³) for 1-4 chains:\n",
        _md_table(["impact and observed mass", *(f"n={n}" for n in CHAINS)],
                  [["mass 1 (Eq. 26)", *(_g(v) for v in mass1)],
                   ["mass 3 (Fig. 7 caption, default)", *(_g(v) for v in mass3)]]),
        "",
    ])


def sweep_section(res: Results) -> str:
    """The coupling sweep for both captions, with what holds where."""
    parts = ["## The coupling stiffness k\n",
             "The paper does not give k. Eq. (29) abs(k3) at the captions' impulses, per chain "
             "count (no control run); \"falls\" = strictly falling with every added chain:\n"]
    for preset in PRESETS:
        flag = "" if preset == "fig7" else " --preset fig8"
        parts.append(_block(f"bolt-model chains --sweep{flag}", format_sweep(res.sweeps[preset])))
        parts.append("")
    for preset in PRESETS:
        sweep = res.sweeps[preset]
        falls = sweep.monotone("k3_eq29")
        k3 = np.array([[abs(f.k3_eq29) for f in table] for table in sweep.tables])
        weak = k3[:, -1] < k3[:, 0]
        breaks = [float(np.max(np.diff(row) / row[:-1])) for row in k3[~falls]]
        parts.append(
            f"- {preset}: the strict fall holds at k = {_k_list(sweep.coupling_N_per_m[falls])}; "
            f"it fails at {_k_list(sweep.coupling_N_per_m[~falls])}"
            + (f", where the largest rise from one chain count to the next is "
               f"{100 * max(breaks):.0f} %" if breaks else "")
            + f". abs(k3(4 chains)) < abs(k3(1 chain)) holds at "
            f"{'every sampled k' if weak.all() else _k_list(sweep.coupling_N_per_m[weak])}.")
    return "\n".join(parts) + "\n"


def amplitude_section(res: Results) -> str:
    """Amplitude: the captions' impacts, first-mode runs, smaller impacts, the limit."""
    limits = res.limits["fig7"]
    backbone_rows = [[str(lim.n_chains), _g(lim.k3, 4), _g(b, 4), _pct(b, lim.k3)]
                     for lim, b in zip(limits, res.backbone, strict=True)]
    fm_rows = []
    for v, fits in res.first_mode.items():
        amps = [f.amplitude_m for f in fits]
        fm_rows.append([f"first mode only, b = {v:g}", f"{min(amps):.2g}-{max(amps):.2g}",
                        *(f"{_g(f.k3_eq29)} ({_pct(f.k3_eq29, lim.k3)})"
                          for f, lim in zip(fits, limits, strict=True))])
    for label, table in (("impulses x 0.1", res.scaled),
                         ("captions' impulses", res.tables["fig7"])):
        amps = [f.amplitude_m for f in table]
        fm_rows.append([label, f"{min(amps):.2g}-{max(amps):.2g}",
                        *(_g(f.k3_eq29) for f in table)])
    fm_rows.append(["A -> 0 limit", "0", *(_g(lim.k3) for lim in limits)])
    systems = [chain_system(n, res.tables["fig7"].parameters) for n in CHAINS]
    base = np.concatenate([static_equilibrium(s)[s.base_index] for s in systems])
    return "\n".join([
        "## Amplitude\n",
        "The captions' impulses, read as momentum f0 on a 1 kg mass (50-200 m/s), drive mass 3 "
        f"through the amplitudes A of Table 1, beyond the base masses' static deflections "
        f"({base.min():.2g}-{base.max():.2g} m): Table 1 measures a strongly nonlinear "
        "response. The paper's conclusion is about small amplitudes.\n",
        "The small-amplitude limit against the undamped Eq. (24) started on mode 1, whose "
        "frequency is timed from zero crossings (`backbone_k3`, no perturbation theory), "
        "Fig. 7 preloads, default k (N/m³):\n",
        _md_table(["chains", "normal form", "simulated backbone", "difference"], backbone_rows),
        "",
        "The Eq. (28)-(29) pipeline against that limit (Eq. (29) k3 in N/m³, difference from "
        "the limit in brackets; A = first-mode amplitude range over 1-4 chains). Started on "
        "the first mode alone it approaches the limit; scaling the impacts down does not, "
        "because an impact rings every mode, and the other modes modulate the first through "
        "the same nonlinear terms:\n",
        _md_table(["run", "A (m)", *(f"n={n}" for n in CHAINS)], fm_rows),
        "",
        _block("bolt-model chains --impulse-scale 0.1 --no-control",
               format_table(res.scaled, limits)),
        "",
    ])


def spectrum_section(res: Results) -> str:
    """Fig. 7a: how much of the observed mass's spectrum the first-mode band holds."""
    rows = [[label, *(f"{f.first_mode_share:.2f}" for f in table)]
            for label, table in (("captions' impulses", res.tables["fig7"]),
                                 ("impulses x 0.01", res.tiny))]
    return "\n".join([
        "## Fig. 7a\n",
        "Share of mass 3's spectral energy inside the first-mode band (`first_mode_share`):\n",
        _md_table(["impulses", *(f"n={n}" for n in CHAINS)], rows),
        "",
        "The paper reads Fig. 7a as the spectrum approaching a single component with 4 chains. "
        "Here the share falls as chains are added, at the captions' impulses and at small "
        "ones: even the linear response has a peak for each mode the struck mass excites, and "
        "a single component is only what the first-mode band of Eq. (28) keeps.\n",
    ])


def numerics_section(res: Results) -> str:
    """Record length and reported digits."""
    rows = [[f"{t:g}", _g(k3)] for t, k3 in res.record.items()]
    return "\n".join([
        "## Numerics\n",
        "Records are sampled every 0.01 s, the last 10 % tapered. Halving the integrator "
        "tolerances or the sampling interval changes no reported digit (3 significant digits; "
        "tested). The record length is a method parameter; Eq. (29) k3 of one chain "
        "(N/m³):\n",
        _md_table(["record (s)", "k3"], rows),
        "",
    ])


def findings_section(res: Results) -> str:
    """What reproduces the paper and what does not, and why (each claim measured here)."""
    t7 = res.tables["fig7"]
    k3 = np.array([abs(f.k3_eq29) for f in t7])
    k3_30 = np.array([abs(f.k3_eq30) for f in t7])
    falls = bool(np.all(np.diff(k3) < 0) and np.all(np.diff(k3_30) < 0))
    k1_negative = all(f.k1_eq29 < 0 and f.k1_eq30 < 0 for f in t7)
    limit = np.array([lim.k3 for lim in res.limits["fig7"]])
    signed_falls = bool(np.all(np.diff(limit) < 0))
    smallest = CHAINS[int(np.argmin(np.abs(limit)))]
    weak = all(high < 1.0 for _, high in res.small.ratio_range.values())
    share = [f.first_mode_share for f in t7]
    share_falls = bool(np.all(np.diff(share) < 0))
    return "\n".join([
        "## Findings\n",
        "- **Reproduced:** "
        + ("k1 < 0 for every chain count (each chain as a whole is softer than k_c)"
           if k1_negative else "k1 < 0 does *not* hold for every chain count")
        + ", and, at the captions' impulses and the default k, abs(k3) of Eqs. (29) and (30) "
        + (f"falls strictly from 1 to 4 chains ({k3[0] / k3[-1]:.1f}x)" if falls
           else "does *not* fall strictly from 1 to 4 chains")
        + ". The fall depends on k, which the paper does not give: the sweep shows it holds "
        "over some ranges of k only.",
        "- **Not reproduced: Table 1's digits.** The paper gives neither k nor how F_cor and "
        "x were normalised; our normalised coefficients have the paper's signs and trends but "
        "not its magnitudes, and the paper's fall of abs(k3) is "
        f"{PAPER_TABLE_1[1][1] / PAPER_TABLE_1[4][1]:.0f}x.",
        "- **Not reproduced: the strict fall at small amplitude.** In the exact small-"
        "amplitude limit the preload's softening of the heavily loaded chains cancels chain "
        "1's hardening: the signed k3 "
        + ("falls with every chain" if signed_falls else "does not fall with every chain")
        + (" and changes sign" if limit[0] > 0 > limit[-1] else "")
        + f", so abs(k3) is smallest at {smallest} chains at the default k"
        + ("; abs(k3(4)) < abs(k3(1)) holds at every k scanned outside the 2:1 windows "
           f"({LIMIT_SCAN_N_PER_M[0]:g}-{LIMIT_SCAN_N_PER_M[-1]:g} N/m). The "
           "paper's conclusion, that the system tends to behave more linearly, holds in that "
           "weaker sense." if weak else "."),
        "- **Not reproduced: Fig. 7a's single component.** The first-mode share of the "
        "spectrum " + ("falls" if share_falls else "does not rise") + " as chains are added.",
        "- **Method choices** where the paper is silent or contradictory "
        "(docs/assumptions.md#section-5): impact "
        "and observation at mass 3 (Fig. 7's caption, not Eq. (26)); Eq. (28) with the damping "
        "term; the band capped below 2 ω1; the consistent fit; k2 of Eq. (30) reported as null "
        "because the band carries no information on it; the captions' values read as SI.\n",
    ])


def render(res: Results) -> str:
    """The whole document."""
    return "\n".join([
        "# Section 5: contact chains, measured\n",
        "<!-- Generated by scripts/make_section5_docs.py: do not edit by hand. -->\n",
        "The contact-chain model of paper Section 5 (`estimator.contact`, `bolt-model chains`) "
        "reruns the paper's argument that coupled chains of nonlinear asperity springs act "
        "more and more linearly as chains are added (Eqs. 24-30, Table 1, Figs. 7-8). Every "
        "number below is measured by `python scripts/make_section5_docs.py`, which wrote this "
        "file; the paper's own values are marked as such.\n",
        findings_section(res),
        table1_section(res),
        sweep_section(res),
        method_section(res),
        amplitude_section(res),
        small_amplitude_section(res.small),
        spectrum_section(res),
        numerics_section(res),
    ]).rstrip() + "\n"


def main(argv: list[str] | None = None) -> int:
    """Measure everything and write the document atomically.

    Parameters
    ----------
    argv : list of str, optional
        Command-line arguments (default ``sys.argv[1:]``).

    Returns
    -------
    int
        Exit code 0.
    """
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=DEFAULT_OUT,
                        help=f"output file (default {DEFAULT_OUT})")
    parser.add_argument("--jobs", type=int, default=2,
                        help="worker processes for the chain tables (default 2)")
    parser.add_argument("--quiet", action="store_true", help="no progress bars")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.WARNING if args.quiet else logging.INFO,
                        format="%(message)s")
    if args.jobs < 1:
        parser.error(f"--jobs must be >= 1, got {args.jobs}")
    path = write_text_atomic(args.out, render(measure(not args.quiet, args.jobs)))
    logger.info("wrote %s", path)
    return 0


if __name__ == "__main__":
    sys.exit(main())
