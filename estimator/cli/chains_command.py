"""``bolt-model chains``: the contact-chain model of paper Section 5 (Table 1, Figs. 7-8)."""

from __future__ import annotations

import argparse
import json
import logging
import math

from estimator.cli.common import add_common_options, progress
from estimator.contact.backbone import small_amplitude_table
from estimator.contact.figures import write_chain_figures, write_coupling_figure
from estimator.contact.model import DEFAULT_COUPLING_N_PER_M
from estimator.contact.reduction import DEFAULT_FIT_METHOD, FIT_METHODS
from estimator.contact.simulation import DEFAULT_DURATION_S
from estimator.contact.table import (
    PAPER_TABLE_1,
    REPORTED_DIGITS,
    REPORTED_K2_DIGITS,
    SWEEP_COUPLINGS_N_PER_M,
    chain_tables,
    coupling_sweep,
)
from estimator.exceptions import ArgumentError

#: Bounds of the CLI's --impulse-scale: outside them the response is either far beyond the
#: model's range (integration overflows) or below the method's resolution floor.
IMPULSE_SCALE_RANGE = (1e-3, 10.0)
#: Smallest coupling the CLI accepts (N/m): below it the first mode is too slow for the
#: 60 s record to hold enough periods.
MIN_COUPLING_N_PER_M = 10.0
#: Shortest record the CLI accepts (s): about a dozen first-mode periods at the default k.
MIN_DURATION_S = 5.0

logger = logging.getLogger(__name__)


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Add the ``chains`` subcommand to ``subparsers`` (sets ``func=run``).

    Parameters
    ----------
    subparsers : argparse._SubParsersAction
        The ``bolt-model`` subcommands.

    Returns
    -------
    argparse.ArgumentParser
        The ``chains`` parser.
    """
    parser = subparsers.add_parser(
        "chains", help="contact-chain model of Section 5: Table 1, Figs. 7 and 8",
        description=(
            'Simulate n coupled contact chains (paper Eq. 24) struck at mass 3, reduce '
            'the mass the first mode moves most (mass 3) to a one-degree-of-freedom '
            'system (Eqs. 27-28) and fit Fcor(x) with Eq. (29) and Eq. (30). Raw '
            "coefficients are SI; 'norm' ones are k1/kc, k3 A^2/kc (JSON also k2 A/kc);"
            " 'ctrl k3' is the k3 of the system linearised at its equilibrium through "
            "the same pipeline (~0: the k3 is the system's, not the method's); 'A->0 "
            "k3' is the exact small-amplitude limit of k3 (normal form of the first "
            "mode). Table 1's digits are not reproducible (the paper gives neither k "
            'nor its normalisation); the trend is, within the coupling range the sweep '
            'shows.'
        ))
    parser.add_argument("--chains", type=int, nargs="+", default=[1, 2, 3, 4], metavar="N",
                        help="chain counts, 1 to 4 (default: 1 2 3 4)")
    parser.add_argument("--k", type=float, default=None,
                        help=f"coupling stiffness k in N/m (default {DEFAULT_COUPLING_N_PER_M:g}; "
                             "not with --sweep)")
    parser.add_argument("--preset", choices=("fig7", "fig8"), default="fig7",
                        help="caption whose preloads P and impulses f0 are used")
    parser.add_argument("--impulse-scale", type=float, default=1.0, metavar="S",
                        help="multiply the captions' impulses f0 by S (default 1; smaller "
                             "impacts, smaller amplitudes)")
    parser.add_argument("--sweep", type=float, nargs="*", metavar="K",
                        help="instead of one table, sweep the coupling k over these values "
                             "in N/m (no values: "
                             f"{' '.join(f'{k:g}' for k in SWEEP_COUPLINGS_N_PER_M)}; seconds "
                             "per value, no control run) and print |k3| per chain count "
                             "and whether it falls strictly")
    parser.add_argument("--fit", choices=FIT_METHODS, default=DEFAULT_FIT_METHOD,
                        help="least-squares fit of Fcor(x): 'consistent' (default) passes x^2 "
                             "and x^3 through the band filter of the force and adds a "
                             "damping term; 'plain' regresses on the powers of the "
                             "band-limited x (attenuates k3; docs/section5.md)")
    parser.add_argument("--duration-s", type=float, default=DEFAULT_DURATION_S, metavar="T",
                        help=f"simulated record length in s (default {DEFAULT_DURATION_S:g}, "
                             "the length the documented tables use; at least "
                             f"{MIN_DURATION_S:g}; shorter is faster, with a coarser "
                             "frequency grid)")
    parser.add_argument("--json", action="store_true", help="print the table as JSON")
    parser.add_argument("--no-control", dest="control", action="store_false",
                        help="skip the linearised control run (its k3 is then '-', or null "
                             "in JSON)")
    parser.add_argument("--plot", metavar="DIR",
                        help="write Figs. 7a, 7b and 8, and k3 against k, as PNG to DIR")
    add_common_options(parser)
    parser.set_defaults(func=run)
    return parser


def _validate(args) -> None:
    """Check the options (ValueError naming the option); sort ``args.chains`` in place."""
    chains = list(args.chains)
    if not chains or any(n < 1 or n > 4 for n in chains):
        raise ArgumentError(f"--chains must be integers between 1 and 4, got {chains}")
    if len(set(chains)) != len(chains):
        raise ArgumentError(f"--chains must not repeat a count, got {chains}")
    args.chains = sorted(chains)
    sweep = getattr(args, "sweep", None)
    if sweep is not None and args.k is not None:
        raise ArgumentError("--k and --sweep exclude each other: --sweep K [K ...] sets the "
                         "couplings")
    if args.k is not None and not (MIN_COUPLING_N_PER_M <= args.k < float("inf")):
        raise ArgumentError(f"--k must be a finite coupling stiffness >= "
                         f"{MIN_COUPLING_N_PER_M:g} N/m, got {args.k}")
    duration = getattr(args, "duration_s", DEFAULT_DURATION_S)
    if not (MIN_DURATION_S <= duration < float("inf")):
        raise ArgumentError(f"--duration-s must be a finite record length >= {MIN_DURATION_S:g} "
                         f"s, got {duration}")
    low, high = IMPULSE_SCALE_RANGE
    scale = getattr(args, "impulse_scale", 1.0)
    if not (low <= scale <= high):
        raise ArgumentError(f"--impulse-scale must be between {low:g} and {high:g}, got {scale}")
    for k in sweep or ():
        if not (MIN_COUPLING_N_PER_M <= k < float("inf")):
            raise ArgumentError(f"--sweep values must be finite coupling stiffnesses >= "
                             f"{MIN_COUPLING_N_PER_M:g} N/m, got {k}")


def _fmt(value: float) -> str:
    """A fitted coefficient to :data:`REPORTED_DIGITS` significant digits."""
    return f"{value:.{REPORTED_DIGITS}g}"


def _fmt_control(value: float) -> str:
    """A control-run k3 to two digits; "-" when it was not computed."""
    return "-" if math.isnan(value) else f"{value:.2g}"


def _fmt_k2(value: float) -> str:
    """Eq. (30) k2 to :data:`REPORTED_K2_DIGITS` digits; "-" when not identifiable (NaN)."""
    return "-" if math.isnan(value) else f"{value:.{REPORTED_K2_DIGITS}g}"


def format_table(table, limits=None) -> str:
    """Readable text table of a Table 1 beside the paper's.

    Parameters
    ----------
    table : estimator.contact.table.ChainTable
        Fitted coefficients (SI: k1 N/m, k2 N/m², k3 N/m³).
    limits : sequence of estimator.contact.backbone.SmallAmplitudeLimit, optional
        Small-amplitude limits for the same chain counts (k3 in N/m³), shown beside.

    Returns
    -------
    str
        One header line, one column line and one line per chain count.
    """
    k = table.parameters.coupling_stiffness_N_per_m
    limit_k3 = {lim.n_chains: lim.k3 for lim in limits or ()}
    lines = [f"Contact chains, preset {table.preset or 'custom'}, k = {k:g} N/m "
             "(raw SI: k1 N/m, k2 N/m^2, k3 N/m^3; norm: k1/kc, k3 A^2/kc)",
             f"{'chains':>6} | {'Eq29 k1':>9} {'Eq29 k3':>9} | {'Eq30 k1':>9} {'Eq30 k2':>9} "
             f"{'Eq30 k3':>9} | {'norm k1':>8} {'norm k3':>9} | {'ctrl k3':>9} | "
             f"{'A->0 k3':>9} | {'paper |k1|':>10} {'paper |k3|':>10}"]
    for f in table.fits:
        paper = PAPER_TABLE_1.get(f.n_chains) if table.preset == "fig7" else None
        paper_txt = f"{paper[0]:>10.4f} {paper[1]:>10.4f}" if paper else f"{'-':>10} {'-':>10}"
        limit = limit_k3.get(f.n_chains)
        # NaN: near 2:1 internal resonance, where the small-amplitude limit does not exist.
        limit_txt = "-" if limit is None or math.isnan(limit) else _fmt(limit)
        lines.append(f"{f.n_chains:>6} | {_fmt(f.k1_eq29):>9} {_fmt(f.k3_eq29):>9} | "
                     f"{_fmt(f.k1_eq30):>9} {_fmt_k2(f.k2_eq30):>9} "
                     f"{_fmt(f.k3_eq30):>9} | "
                     f"{_fmt(f.k1_eq29_norm):>8} {_fmt(f.k3_eq29_norm):>9} | "
                     f"{_fmt_control(f.k3_eq29_control):>9} | {limit_txt:>9} | {paper_txt}")
    return "\n".join(lines)


def format_sweep(sweep) -> str:
    """Text table of a coupling sweep: |k3| per chain count and whether it falls strictly.

    Parameters
    ----------
    sweep : estimator.contact.table.CouplingSweep
        Tables per coupling k (N/m).

    Returns
    -------
    str
        One line per coupling; |k3| of Eq. (29) in N/m³.
    """
    head = " ".join(f"{f'n={n}':>8}" for n in sweep.chains)
    lines = ["Coupling sweep: |k3| of Eq. (29) (N/m^3) per chain count; 'falls' = strictly "
             "falling with every added chain",
             f"{'k N/m':>8} | {head} | {'Eq29 falls':>10} {'Eq30 falls':>10}"]
    mono29, mono30 = sweep.monotone("k3_eq29"), sweep.monotone("k3_eq30")
    for k, table, m29, m30 in zip(sweep.coupling_N_per_m, sweep.tables, mono29, mono30,
                                  strict=True):
        values = " ".join(f"{_fmt(abs(f.k3_eq29)):>8}" for f in table.fits)
        lines.append(f"{k:>8g} | {values} | {'yes' if m29 else 'no':>10} "
                     f"{'yes' if m30 else 'no':>10}")
    return "\n".join(lines)


def _sweep_dict(sweep) -> list[dict]:
    """JSON-ready rows of a coupling sweep, one per k, with the strict-fall flags."""
    mono29, mono30 = sweep.monotone("k3_eq29"), sweep.monotone("k3_eq30")
    return [{"k": float(k), "chains": table.to_dict(), "falls_eq29": bool(m29),
             "falls_eq30": bool(m30)}
            for k, table, m29, m30 in zip(sweep.coupling_N_per_m, sweep.tables, mono29,
                                          mono30, strict=True)]


def run(args) -> int:
    """Run ``bolt-model chains``; print the table (or sweep), optionally write figures.

    Parameters
    ----------
    args : argparse.Namespace
        Parsed options of :func:`add_parser`.

    Returns
    -------
    int
        Exit code 0.

    Raises
    ------
    ValueError
        An option out of range, naming the option.
    """
    _validate(args)
    control = getattr(args, "control", True)
    scale = getattr(args, "impulse_scale", 1.0)
    sweep_values = getattr(args, "sweep", None)
    fit = getattr(args, "fit", DEFAULT_FIT_METHOD)
    duration = getattr(args, "duration_s", DEFAULT_DURATION_S)
    if sweep_values is not None:
        ks = tuple(sweep_values) or SWEEP_COUPLINGS_N_PER_M
        def bar(items):
            """The CLI progress bar over the couplings."""
            return progress(items, label="coupling sweep",
                            enabled=not getattr(args, "quiet", False))

        sweep = coupling_sweep(ks, tuple(args.chains), preset=args.preset,
                               impulse_scale=scale, fit_method=fit, duration_s=duration,
                               iterate=bar)
        print(json.dumps(_sweep_dict(sweep), indent=2) if args.json else format_sweep(sweep))
        if args.plot:
            path = write_coupling_figure(args.plot, args.preset, chains=tuple(args.chains),
                                         sweep=sweep)
            if not args.json:
                print(f"wrote {path}")
        return 0
    k = DEFAULT_COUPLING_N_PER_M if args.k is None else args.k
    other = "fig8" if args.preset == "fig7" else "fig7"
    specs = [{"chains": tuple(args.chains), "k": k, "preset": args.preset,
              "control": control, "impulse_scale": scale}]
    if args.plot:   # the figures need the other caption's table too: one batch for both
        logger.info("contact chains: computing the %s table too, for the figures", other)
        specs.append({"chains": tuple(args.chains), "k": k, "preset": other,
                      "impulse_scale": scale})
    computed = chain_tables(specs, fit_method=fit, duration_s=duration)
    table = computed[0]
    limits = small_amplitude_table(tuple(args.chains), table.parameters)
    if args.json:
        rows = table.to_dict()
        for row, limit in zip(rows, limits, strict=True):
            row["small_amplitude"] = limit.to_dict()
        print(json.dumps(rows, indent=2))
    else:
        print(format_table(table, limits))
    if args.plot:
        tables = {args.preset: table, other: computed[1]}
        paths = write_chain_figures(args.plot, tuple(args.chains), k=k,
                                    table_fig7=tables["fig7"], table_fig8=tables["fig8"])
        paths.append(write_coupling_figure(args.plot, args.preset, chains=tuple(args.chains)))
        if not args.json:
            for path in paths:
                print(f"wrote {path}")
    return 0
