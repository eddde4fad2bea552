"""``bolt-model chains``: the contact-chain model of paper Section 5 (Table 1, Figs. 7-8)."""

from __future__ import annotations

import argparse
import json
import logging

from ..chains import (
    DEFAULT_COUPLING_N_PER_M,
    REPORTED_DIGITS,
    REPORTED_K2_DIGITS,
    chain_table,
    write_chain_figures,
)

logger = logging.getLogger(__name__)

PAPER_TABLE_1 = {1: (0.0649, 0.0158), 2: (0.0541, 0.0034), 3: (0.0508, 0.0010),
                 4: (0.0460, 0.0005)}


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Add the ``chains`` subcommand to ``subparsers`` (sets ``func=run``)."""
    parser = subparsers.add_parser(
        "chains", help="contact-chain model of Section 5: Table 1, Figs. 7 and 8",
        description="Simulate n coupled contact chains (paper Eq. 24) struck at mass 3, reduce "
                    "the mass the first mode moves most (mass 3) to a one-degree-of-freedom "
                    "system (Eqs. 27-28) and fit Fcor(x) with Eq. (29) and Eq. (30). Raw "
                    "coefficients are SI; 'norm' ones are k1/kc, k2 A/kc, k3 A^2/kc; 'ctrl "
                    "k3' is the k3 of the system linearised at its equilibrium through the "
                    "same pipeline (~0: the k3 is the system's, not the method's). Table 1's "
                    "digits are not reproducible (the paper gives neither k nor its "
                    "normalisation); the trend is.")
    parser.add_argument("--chains", type=int, nargs="+", default=[1, 2, 3, 4], metavar="N",
                        help="chain counts, 1 to 4 (default: 1 2 3 4)")
    parser.add_argument("--k", type=float, default=DEFAULT_COUPLING_N_PER_M,
                        help=f"coupling stiffness k in N/m (default {DEFAULT_COUPLING_N_PER_M:g})")
    parser.add_argument("--preset", choices=("fig7", "fig8"), default="fig7",
                        help="caption whose preloads P and impulses f0 are used")
    parser.add_argument("--json", action="store_true", help="print the table as JSON")
    parser.add_argument("--no-control", dest="control", action="store_false",
                        help="skip the linearised control run (its k3 is then null)")
    parser.add_argument("--plot", metavar="DIR", help="write Figs. 7a, 7b and 8 as PNG to DIR")
    parser.set_defaults(func=run)
    return parser


def _validate(args) -> None:
    chains = list(args.chains)
    if not chains or any(n < 1 or n > 4 for n in chains):
        raise ValueError(f"--chains must be integers between 1 and 4, got {chains}")
    if not (args.k >= 0 and args.k < float("inf")):
        raise ValueError(f"--k must be a finite coupling stiffness >= 0 N/m, got {args.k}")


def _fmt(value: float) -> str:
    return f"{value:.{REPORTED_DIGITS}g}"


def format_table(table) -> str:
    """Readable text table of :class:`estimator.chains.ChainTable` beside the paper's."""
    k = table.parameters.coupling_stiffness_N_per_m
    lines = [f"Contact chains, preset {table.preset or 'custom'}, k = {k:g} N/m "
             "(raw SI: k1 N/m, k2 N/m^2, k3 N/m^3; norm: k1/kc, k3 A^2/kc)",
             f"{'chains':>6} | {'Eq29 k1':>9} {'Eq29 k3':>9} | {'Eq30 k1':>9} {'Eq30 k2':>9} "
             f"{'Eq30 k3':>9} | {'norm k1':>8} {'norm k3':>9} | {'ctrl k3':>9} | "
             f"{'paper |k1|':>10} {'paper |k3|':>10}"]
    for f in table.fits:
        paper = PAPER_TABLE_1.get(f.n_chains) if table.preset == "fig7" else None
        paper_txt = f"{paper[0]:>10.4f} {paper[1]:>10.4f}" if paper else f"{'-':>10} {'-':>10}"
        lines.append(f"{f.n_chains:>6} | {_fmt(f.k1_eq29):>9} {_fmt(f.k3_eq29):>9} | "
                     f"{_fmt(f.k1_eq30):>9} {f.k2_eq30:>9.{REPORTED_K2_DIGITS}g} "
                     f"{_fmt(f.k3_eq30):>9} | "
                     f"{_fmt(f.k1_eq29_norm):>8} {_fmt(f.k3_eq29_norm):>9} | "
                     f"{f.k3_eq29_control:>9.2g} | {paper_txt}")
    return "\n".join(lines)


def run(args) -> int:
    """Run ``bolt-model chains``; print the table and optionally write the figures."""
    _validate(args)
    control = getattr(args, "control", True)
    table = chain_table(tuple(args.chains), k=args.k, preset=args.preset, control=control)
    if args.json:
        print(json.dumps(table.to_dict(), indent=2))
    else:
        print(format_table(table))
    if args.plot:
        other = "fig8" if args.preset == "fig7" else "fig7"
        logger.info("contact chains: computing the %s table for the figures", other)
        other_table = chain_table(tuple(args.chains), k=args.k, preset=other)
        tables = {args.preset: table, other: other_table}
        paths = write_chain_figures(args.plot, tuple(args.chains), k=args.k,
                                    table_fig7=tables["fig7"], table_fig8=tables["fig8"])
        if not args.json:
            for path in paths:
                print(f"wrote {path}")
    return 0
