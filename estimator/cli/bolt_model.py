"""``bolt-model``: the forward model from the command line.

Subcommands:

- ``predict``: f and zeta of each mode at given tensions;
- ``figures``: PNGs of the paper's model curves (Figs. 2-5);
- ``chains``: the contact-chain model of Section 5 (Table 1, Figs. 7-8).
"""

from __future__ import annotations

import json
import sys

from estimator.cli.common import (
    ArgumentParser,
    UsageError,
    add_common_options,
    configure_logging,
    run_main,
)
from estimator.exceptions import ArgumentError

PROG = "bolt-model"


def _bolt_source(args):
    """The bolt named by ``--config`` or ``--bolt`` (default M12x260); UsageError for both."""
    if args.config and args.bolt:
        raise UsageError("give either --bolt NAME or --config PATH, not both")
    return args.config or args.bolt or "M12x260"


def _predict(args) -> int:
    """Run ``bolt-model predict``: print f and zeta of each mode at the given tensions."""
    from estimator.constants import N_PER_KN
    from estimator.model.bolt import load_bolt
    from estimator.validation import as_finite_array

    if args.modes < 1:
        raise ArgumentError(f"--modes must be >= 1, got {args.modes}")
    tension_kN = as_finite_array(args.tension_kN, "--tension-kN", nonnegative=True)
    bolt = load_bolt(_bolt_source(args))
    res = bolt.modes(tension_kN * N_PER_KN, args.modes)
    if args.json:
        rows = [{"tension_kN": float(t), "mode": m + 1,
                 "frequency_hz": float(res.frequency_hz[m, i]),
                 "damping_ratio": float(res.damping_ratio[m, i])}
                for i, t in enumerate(tension_kN) for m in range(args.modes)]
        json.dump({"bolt": bolt.name, "predictions": rows}, sys.stdout, indent=2)
        print()
        return 0
    print(f"{bolt.name}: forward model (paper Eqs. 15, 16, 19)"
          + ("  [coefficients calibrated on SYNTHETIC data]" if bolt.config.synthetic else ""))
    header = f"{'tension_kN':>11}" + "".join(
        f"  {'f' + str(m + 1) + '_hz':>11}  {'zeta' + str(m + 1):>10}" for m in range(args.modes))
    print(header)
    for i, t in enumerate(tension_kN):
        cells = "".join(f"  {res.frequency_hz[m, i]:11.2f}  {res.damping_ratio[m, i]:10.3e}"
                        for m in range(args.modes))
        print(f"{t:11.3f}{cells}")
    if (tension_kN == 0).any():
        print("note: at exactly 0 kN the ends are free; the modes shown are the free-free "
              "elastic ones (the rigid-body modes have zero frequency).")
    return 0


def _figures(args) -> int:
    """Run ``bolt-model figures``: write the paper's model figures as PNG."""
    from estimator.model.figures import write_model_figures

    paths = write_model_figures(args.out)
    for p in paths:
        print(p)
    print(f"{len(paths)} figures written to {args.out} (model curves from the caption "
          "parameters; no experimental markers: the data are not public)")
    return 0


def build_parser() -> ArgumentParser:
    """The ``bolt-model`` parser with its ``predict``, ``figures`` and ``chains`` subcommands.

    Returns
    -------
    ArgumentParser
        Raises :class:`~estimator.cli.common.UsageError` on bad usage instead of exiting.
    """
    parser = ArgumentParser(prog=PROG, description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True, parser_class=ArgumentParser)

    p = sub.add_parser("predict", help="frequencies and damping ratios at given tensions")
    p.add_argument("--bolt", help="shipped bolt name (default M12x260)")
    p.add_argument("--config", help="path of a bolt config YAML (instead of --bolt)")
    p.add_argument("--tension-kN", dest="tension_kN", nargs="+", type=float,
                   default=[1, 5, 10, 20, 40], help="tensions in kN")
    p.add_argument("--modes", type=int, default=3, help="number of modes (default 3)")
    p.add_argument("--json", action="store_true", help="print JSON")
    add_common_options(p)
    p.set_defaults(func=_predict)

    f = sub.add_parser("figures", help="write the paper's model figures as PNG")
    f.add_argument("--out", default="figures", help="output folder (default ./figures)")
    add_common_options(f)
    f.set_defaults(func=_figures)

    from . import chains_command

    chains_command.add_parser(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``bolt-model``.

    Parameters
    ----------
    argv : list of str, optional
        Command-line arguments (default ``sys.argv[1:]``).

    Returns
    -------
    int
        Exit code: 0 on success, non-zero with a one-line error on bad input.
    """

    def body(args_list):
        """Parse, configure logging and run the subcommand."""
        parser = build_parser()
        args = parser.parse_args(args_list)
        configure_logging(getattr(args, "debug", False), getattr(args, "quiet", False))
        return args.func(args)

    return run_main(PROG, body, argv)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
