"""``estimate-tension``: bolt tension from tap-test recordings.

    estimate-tension signal.wav --bolt M12x260           one file: a readable summary
    estimate-tension s1.wav s2.wav s3.wav --bolt M12x260  one tightening sequence, tracked
    estimate-tension campaign/ --bolt M12x260 --jobs 2    a batch folder -> results CSV
    estimate-tension campaign/ --bolt M12x260 --scheduler tcp://10.0.0.5:8786   on Dask

The exit code is 0 when at least one input gave a tension, 1 when every input failed, and
2 for a usage error.
"""

from __future__ import annotations

import json
import logging
import math
import sys
from argparse import RawDescriptionHelpFormatter
from pathlib import Path

from estimator.cli.common import (
    ArgumentParser,
    UsageError,
    add_bolt_options,
    add_common_options,
    add_parallel_options,
    bolt_source,
    configure_logging,
    progress,
    run_main,
)
from estimator.constants import N_PER_KN

PROG = "estimate-tension"

EPILOG = """\
which recordings are one tightening sequence (tracked across steps):
  - several files named on the command line are one sequence, in the order given;
  - a folder (searched recursively) is a sequence only when its manifest.csv has a 'step'
    column, or --sequences is given; otherwise every file in it is independent (empty
    'sequence' and tracked cells in the results);
  - a manifest with a 'bolt' (or 'sequence') column holds several bolts: one track per
    bolt, steps ordered by 'step'.
  The 'tracking' column flags a step whose innovation is implausible under the monotone
  tightening model (NIS beyond its 99.9 % chi-square point).

on a Dask cluster (--scheduler): workers need the same filesystem paths (a shared mount)
and the same bolt-tension version; the results CSV is identical to --jobs 1.
"""


def build_parser() -> ArgumentParser:
    """The ``estimate-tension`` argument parser (its ``--help`` documents the sequence rules).

    Returns
    -------
    ArgumentParser
        Raises :class:`~estimator.cli.common.UsageError` on bad usage instead of exiting.
    """
    p = ArgumentParser(prog=PROG, description="Estimate bolt tension (preload) from tap-test "
                       "recordings (WAV, CSV, UFF 58), with credible intervals.",
                       epilog=EPILOG, formatter_class=RawDescriptionHelpFormatter)
    p.add_argument("inputs", nargs="+", help="recordings, or folders of recordings")
    add_bolt_options(p)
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
    inv.add_argument("--lossy-damping", action="store_true",
                     help="use the damping of lossy recordings (OGG, MP3) too; by default "
                          "it stays out of the tension, since the codec can shift it")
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
    inv.add_argument("--sequences", action="store_true",
                     help="treat every folder as one tightening sequence (in manifest or "
                          "natural-sort order) even without a manifest 'step' column")
    inv.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    out = p.add_argument_group("output")
    out.add_argument("--json", action="store_true", help="print JSON instead of text")
    out.add_argument("--out", help="results CSV (default for a folder: "
                                   "./<folder>_tension_results.csv)")
    out.add_argument("--plot", metavar="DIR", help="write spectra and tension tracks as PNG")
    add_parallel_options(p)
    add_common_options(p)
    return p


def _channel(value):
    """A channel option as an int index, or a CSV column name."""
    if value is None:
        return None
    return int(value) if value.lstrip("-").isdigit() else value


def _fmt(x, spec, unit=""):
    """Format a number, or ``n/a`` for None and non-finite values."""
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "n/a"
    return f"{x:{spec}}{unit}"


def _model_check_line(e, out):
    """Print the per-signal model check's message when it says inconsistent."""
    check = getattr(e, "model_check", None)
    if isinstance(check, dict) and check.get("status") == "inconsistent":
        text = str(check.get("message") or "inconsistent")
        if not text.lower().startswith("model check"):
            text = f"model check: {text}"
        out.write(f"  {text}\n")


def _print_single(e, out):
    """The readable summary of one recording."""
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
    out.write(f"  tension    {p.median_N / N_PER_KN:.2f} kN   90 % interval "
              f"[{p.ci90_N[0] / N_PER_KN:.2f}, {p.ci90_N[1] / N_PER_KN:.2f}] kN   "
              f"(mean {p.mean_N / N_PER_KN:.2f}, std {p.std_N / N_PER_KN:.2f}, "
              f"MAP {p.map_N / N_PER_KN:.2f} kN)\n")
    used = [x.mode for x in e.measurements]
    if len(used) > 1:
        out.write(f"  modes used: {', '.join(map(str, used))} (joint likelihood)\n")
    elif "modes_not_validated" in p.flags:
        out.write("  modes used: 1 (the calibration's cross-validation did not validate the "
                  "higher modes at this tension)\n")
    if e.tracked is not None:
        out.write(f"  tracked    {e.tracked['mean']:.2f} +- {e.tracked['std']:.2f} kN "
                  f"(smoothed)\n")
    _model_check_line(e, out)
    out.write("  warnings:  " + ("; ".join(e.warnings) if e.warnings else "none") + "\n")


def _print_table(res, out):
    """One sequence (or group of independent recordings) as a text table."""
    from estimator.app.results import tracking_of

    kind = "sequence" if res.sequence.tracked else "independent recordings in"
    out.write(f"\n{kind} {res.sequence.name}: {len(res.estimates)} recordings\n")
    out.write(f"{'step':>4}  {'file':<34} {'f_hz':>10} {'zeta':>9} {'tension_kN':>10} "
              f"{'ci90_kN':>15} {'filtered_kN':>13} {'smoothed_kN':>13}  status\n")
    for e in res.estimates:
        name = e.file if len(e.file) <= 34 else "..." + e.file[-31:]
        step = _fmt(e.step, "4d") if e.step is not None else ""
        if e.ok:
            p = e.posterior
            ci = f"[{p.ci90_N[0] / N_PER_KN:5.2f},{p.ci90_N[1] / N_PER_KN:6.2f}]"
            filt = smooth = ""
            if e.tracked is not None:
                filt = f"{e.tracked['filtered_mean']:6.2f}+-{e.tracked['filtered_std']:.2f}"
                smooth = f"{e.tracked['mean']:6.2f}+-{e.tracked['std']:.2f}"
            status = e.status
            check = tracking_of(res, e)
            if check is not None and check["status"] == "inconsistent":
                status += ", tracking inconsistent"
            out.write(f"{step:>4}  {name:<34} {e.mode.frequency_hz:10.2f} "
                      f"{e.mode.damping_ratio:9.2e} {p.median_N / N_PER_KN:10.2f} {ci:>15} "
                      f"{filt:>13} {smooth:>13}  {status}\n")
            _model_check_line(e, out)
        else:
            out.write(f"{step:>4}  {name:<34} {'':>10} {'':>9} {'':>10} {'':>15} "
                      f"{'':>13} {'':>13}  error: {e.message}\n")
    for w in res.all_warnings():
        out.write(f"  tracking: {w}\n")


def _quiet_libraries(debug: bool) -> None:
    """Flags are part of every result: do not repeat them as log lines (unless --debug)."""
    if debug:
        return
    for name in ("estimator.inference.inversion", "estimator.inference.tracking",
                 "estimator.signal.modal", "estimator.signal.hits",
                 "estimator.signal.recording", "distributed"):
        logging.getLogger(name).setLevel(logging.ERROR)


def _options(args, folders):
    """Pipeline options from the command line."""
    from estimator.app.pipeline import EstimateOptions

    inversion = args.inversion
    if inversion == "auto":
        inversion = "grid" if folders else "emcee"
    return EstimateOptions(
        method=args.method, inversion=inversion, use_damping=not args.no_damping,
        use_higher_modes=not args.lowest_mode_only,
        prior_kN=tuple(args.prior_kN) if args.prior_kN else None,
        channel=_channel(args.channel), force_channel=_channel(args.force_channel),
        fs_hz=args.fs_hz, lossy_damping=args.lossy_damping)


def _check_usage(args) -> None:
    """Usage errors that argparse cannot see."""
    if args.jobs is not None and args.jobs < 1:
        raise UsageError(f"--jobs must be >= 1, got {args.jobs}")
    if args.prior_kN is not None and not args.prior_kN[1] > 0:
        raise UsageError("--prior-kN STD must be > 0")
    if args.increment_kN is not None and not args.increment_kN > 0:
        raise UsageError("--increment-kN must be > 0")
    if args.scheduler is not None and not args.scheduler.strip():
        raise UsageError("--scheduler needs an address (tcp://host:8786) or 'local'")


def _body(argv) -> int:
    """Parse, estimate, write the CSV and print; the exit code (see the module docstring)."""
    args = build_parser().parse_args(argv)
    configure_logging(args.debug, args.quiet)
    _quiet_libraries(args.debug)
    _check_usage(args)

    from estimator.app.batch import (
        estimate_paths,
        results_json,
        results_table,
        write_results_csv,
    )
    from estimator.atomic import guard_not_input
    from estimator.model.bolt import load_bolt

    source = bolt_source(args)
    bolt = load_bolt(source)  # validates the config before any work
    folders = [Path(p) for p in args.inputs if Path(p).is_dir()]
    options = _options(args, folders)
    csv_path = args.out
    if csv_path is None and folders:
        csv_path = f"{folders[0].resolve().name}_tension_results.csv"
    if csv_path is not None and bolt.config.source:
        guard_not_input(csv_path, [bolt.config.source])
    plot_dir = Path(args.plot) if args.plot else None
    jobs = args.jobs
    if jobs is None:
        jobs = None if args.scheduler == "local" else 1

    def bar(it, total):
        """The progress bar, drawn for more than one file unless --quiet or --json."""
        return progress(it, total=total, label="estimating",
                        enabled=not args.quiet and not args.json and total > 1)

    if args.scheduler is None:
        bolt.surrogate()  # build (or load) once, before workers need it from the disk cache
    results = estimate_paths(
        args.inputs, source, options=options, seed=args.seed,
        sequence=True if args.sequences else None, jobs=jobs, progress=bar,
        scheduler=args.scheduler, plot_dir=plot_dir,
        increment_scale_N=args.increment_kN * N_PER_KN if args.increment_kN else None,
        monotone=not args.not_monotone, partial_csv=csv_path)
    estimates = [e for r in results for e in r.estimates]
    if csv_path is not None:
        write_results_csv(results_table(results), csv_path)

    out = sys.stdout
    if args.json:
        json.dump(results_json(results), out, indent=2)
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


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``estimate-tension``; returns the exit code.

    Parameters
    ----------
    argv : list of str, optional
        Command-line arguments (``estimate-tension --help`` lists them); None reads
        ``sys.argv[1:]``.

    Returns
    -------
    int
        Exit code: 0 when at least one recording gave a tension, 1 when every recording
        failed or on an error, 2 on a usage error, 130 when interrupted
        (:func:`estimator.cli.common.run_main`).
    """
    return run_main(PROG, _body, argv)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
