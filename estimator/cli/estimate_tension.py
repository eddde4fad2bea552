"""``estimate-tension``: bolt tension from tap-test recordings.

    estimate-tension signal.wav --bolt M12x260           one file: a readable summary
    estimate-tension s1.wav s2.wav s3.wav --bolt M12x260  one tightening sequence, tracked
    estimate-tension campaign/ --bolt M12x260 --jobs 2    a batch folder -> results CSV

The exit code is 0 when at least one input gave a tension, 1 when every input failed, and
2 for a usage error.
"""

from __future__ import annotations

import json
import logging
import math
import sys
from pathlib import Path

from estimator.cli.common import (
    ArgumentParser,
    UsageError,
    add_common_options,
    configure_logging,
    progress,
    run_main,
)

PROG = "estimate-tension"


def build_parser() -> ArgumentParser:
    p = ArgumentParser(prog=PROG, description="Estimate bolt tension (preload) from tap-test "
                       "recordings (WAV, CSV, UFF 58), with credible intervals.")
    p.add_argument("inputs", nargs="+", help="recordings, or folders of recordings")
    src = p.add_argument_group("bolt type")
    src.add_argument("--bolt", help="shipped bolt type, e.g. M12x260")
    src.add_argument("--config", help="path of a bolt config YAML (instead of --bolt)")
    sig = p.add_argument_group("signal")
    sig.add_argument("--channel", help="response channel (index, or CSV column name)")
    sig.add_argument("--force-channel", help="hammer force channel used to find the hits")
    sig.add_argument("--fs-hz", type=float, help="sampling rate (Hz) for CSV without one")
    sig.add_argument("--method", default="auto",
                     choices=["auto", "esprit", "pencil", "halfpower"],
                     help="identification method (default auto)")
    inv = p.add_argument_group("inversion and tracking")
    inv.add_argument("--inversion", default="auto", choices=["auto", "emcee", "grid"],
                     help="posterior: emcee (MCMC) or grid (deterministic, 50x faster, equal "
                          "within Monte Carlo error); auto = emcee for files, grid for "
                          "folders (batch throughput)")
    inv.add_argument("--no-damping", action="store_true",
                     help="use only the frequencies, not the damping ratios")
    inv.add_argument("--lowest-mode-only", action="store_true",
                     help="do not add identified higher bending modes to the likelihood")
    inv.add_argument("--prior-kN", nargs=2, type=float, metavar=("MEAN", "STD"),
                     help="Gaussian prior on the tension, kN (default: uniform over the "
                          "config's range)")
    inv.add_argument("--increment-kN", type=float,
                     help="tracker: typical tension increase per step, kN (default: from "
                          "the sequence)")
    inv.add_argument("--not-monotone", action="store_true",
                     help="tracker: allow the tension to fall between steps")
    inv.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    out = p.add_argument_group("output")
    out.add_argument("--json", action="store_true", help="print JSON instead of text")
    out.add_argument("--out", help="results CSV (default for a folder: "
                                   "./<folder>_tension_results.csv)")
    out.add_argument("--plot", metavar="DIR", help="write spectra and tension tracks as PNG")
    out.add_argument("--jobs", type=int, default=1, help="parallel worker processes")
    add_common_options(p)
    return p


def _channel(value):
    if value is None:
        return None
    return int(value) if value.lstrip("-").isdigit() else value


def _fmt(x, spec, unit=""):
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "n/a"
    return f"{x:{spec}}{unit}"


def _print_single(e, out):
    if not e.ok:
        return
    m, p = e.mode, e.posterior
    hits = f"{m.n_hits} hit" + ("s" if m.n_hits != 1 else "")
    out.write(f"{e.file}  (bolt {e.bolt})\n")
    out.write(f"  frequency  {m.frequency_hz:.3f} +- {m.frequency_std_hz:.2g} Hz"
              f"   (lowest bending mode, {m.method}, SNR {m.snr_db:.1f} dB, {hits})\n")
    if m.doublet is not None:
        a, b = m.doublet
        out.write(f"             doublet: {a.frequency_hz:.3f} and {b.frequency_hz:.3f} Hz\n")
    out.write(f"  damping    {m.damping_ratio:.3e} +- {m.damping_ratio_std:.2g}\n")
    out.write(f"  tension    {p.median_N / 1e3:.2f} kN   90 % interval "
              f"[{p.ci90_N[0] / 1e3:.2f}, {p.ci90_N[1] / 1e3:.2f}] kN   "
              f"(mean {p.mean_N / 1e3:.2f}, std {p.std_N / 1e3:.2f}, "
              f"MAP {p.map_N / 1e3:.2f} kN)\n")
    used = [x.mode for x in e.measurements]
    if len(used) > 1:
        out.write(f"  modes used: {', '.join(map(str, used))} (joint likelihood)\n")
    if e.tracked is not None:
        out.write(f"  tracked    {e.tracked['mean']:.2f} +- {e.tracked['std']:.2f} kN "
                  f"(smoothed)\n")
    out.write("  warnings:  " + ("; ".join(e.warnings) if e.warnings else "none") + "\n")


def _print_table(res, out):
    out.write(f"\nsequence {res.sequence.name}: {len(res.estimates)} recordings\n")
    out.write(f"{'step':>4}  {'file':<34} {'f_hz':>10} {'zeta':>9} {'tension_kN':>10} "
              f"{'ci90_kN':>15} {'filtered_kN':>13} {'smoothed_kN':>13}  status\n")
    for e in res.estimates:
        name = e.file if len(e.file) <= 34 else "..." + e.file[-31:]
        if e.ok:
            p = e.posterior
            ci = f"[{p.ci90_N[0] / 1e3:5.2f},{p.ci90_N[1] / 1e3:6.2f}]"
            filt = smooth = ""
            if e.tracked is not None:
                filt = f"{e.tracked['filtered_mean']:6.2f}+-{e.tracked['filtered_std']:.2f}"
                smooth = f"{e.tracked['mean']:6.2f}+-{e.tracked['std']:.2f}"
            out.write(f"{_fmt(e.step, '4d')}  {name:<34} {e.mode.frequency_hz:10.2f} "
                      f"{e.mode.damping_ratio:9.2e} {p.median_N / 1e3:10.2f} {ci:>15} "
                      f"{filt:>13} {smooth:>13}  {e.status}\n")
        else:
            out.write(f"{_fmt(e.step, '4d')}  {name:<34} {'':>10} {'':>9} {'':>10} {'':>15} "
                      f"{'':>13} {'':>13}  error: {e.message}\n")
    for w in res.warnings:
        out.write(f"  tracking: {w}\n")


def _body(argv) -> int:
    args = build_parser().parse_args(argv)
    configure_logging(args.debug, args.quiet)
    if not args.debug:
        # Flags are part of every result; do not repeat them as log lines.
        for name in ("estimator.inference.inversion", "estimator.inference.tracking",
                     "estimator.signal.modal", "estimator.signal.hits",
                     "estimator.signal.recording"):
            logging.getLogger(name).setLevel(logging.ERROR)
    if args.bolt and args.config:
        raise UsageError("give either --bolt NAME or --config PATH, not both")
    if not (args.bolt or args.config):
        raise UsageError("the bolt type is required: --bolt NAME or --config PATH")
    if args.jobs < 1:
        raise UsageError(f"--jobs must be >= 1, got {args.jobs}")
    if args.prior_kN is not None and not args.prior_kN[1] > 0:
        raise UsageError("--prior-kN STD must be > 0")
    if args.increment_kN is not None and not args.increment_kN > 0:
        raise UsageError("--increment-kN must be > 0")

    from estimator.app.batch import discover_sequences, results_table, run_sequences
    from estimator.app.pipeline import EstimateOptions
    from estimator.atomic import guard_not_input, write_text_atomic
    from estimator.model.bolt import load_bolt

    bolt_source = args.config or args.bolt
    bolt = load_bolt(bolt_source)  # validates the config before any work
    folders = [Path(p) for p in args.inputs if Path(p).is_dir()]
    inversion = args.inversion
    if inversion == "auto":
        inversion = "grid" if folders else "emcee"
    options = EstimateOptions(
        method=args.method, inversion=inversion, use_damping=not args.no_damping,
        use_higher_modes=not args.lowest_mode_only,
        prior_kN=tuple(args.prior_kN) if args.prior_kN else None,
        channel=_channel(args.channel), force_channel=_channel(args.force_channel),
        fs_hz=args.fs_hz)
    sequences = discover_sequences(args.inputs)
    all_files = [f for s in sequences for f in s.files]
    csv_path = args.out
    if csv_path is None and folders:
        csv_path = f"{folders[0].resolve().name}_tension_results.csv"
    if csv_path is not None:
        guard_not_input(csv_path, all_files + ([bolt.config.source] if bolt.config.source
                                               else []))
    plot_dir = Path(args.plot) if args.plot else None
    show = not args.quiet and not args.json and len(all_files) > 1

    def bar(it, total):
        return progress(it, total=total, label="estimating", enabled=show)

    bolt.surrogate()  # build (or load) once, before workers need it from the disk cache
    results = run_sequences(
        sequences, bolt_source if args.config is None else str(Path(args.config).resolve()),
        options=options, seed=args.seed, jobs=args.jobs, plot_dir=plot_dir, progress=bar,
        increment_scale_N=args.increment_kN * 1e3 if args.increment_kN else None,
        monotone=not args.not_monotone)
    estimates = [e for r in results for e in r.estimates]

    if plot_dir is not None:
        from estimator.app.plots import plot_track

        for r in results:
            if r.track is not None:
                plot_track(r, plot_dir / f"track_{r.sequence.name.replace('/', '_')}.png")
    if csv_path is not None:
        table = results_table(results)
        write_text_atomic(csv_path, table.to_csv(index=False))

    out = sys.stdout
    if args.json:
        payload = [e.to_dict() for e in estimates]
        json.dump(payload[0] if len(payload) == 1 else payload, out, indent=2,
                  default=_json_default)
        out.write("\n")
    elif len(estimates) == 1:
        _print_single(estimates[0], out)
    else:
        for r in results:
            _print_table(r, out)
    failed = [e for e in estimates if not e.ok]
    for e in failed:
        print(f"{PROG}: error: {e.message}", file=sys.stderr)
    if not args.json and len(estimates) > 1:
        out.write(f"\n{len(estimates) - len(failed)} of {len(estimates)} recordings gave a "
                  f"tension; {len(failed)} failed.\n")
    if csv_path is not None and not args.json:
        out.write(f"results written to {csv_path}\n")
    if plot_dir is not None and not args.json:
        out.write(f"plots written to {plot_dir}/\n")
    return 1 if len(failed) == len(estimates) else 0


def _json_default(obj):
    import numpy as np

    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, Path):
        return str(obj)
    raise TypeError(f"not JSON serialisable: {type(obj).__name__}")


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``estimate-tension``; returns the exit code."""
    return run_main(PROG, _body, argv)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
