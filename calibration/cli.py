"""``calibrate-bolt``: calibrate a bolt type's config from training data.

Usage::

    calibrate-bolt configs/M12x260.yaml [--data CSV|DIR] [--out calibrated.yaml] [--bayes]
                   [--keep-outliers] [--plot DIR] [--in-place] [--seed N]
                   [--cross-validate | --no-cross-validate] [--debug] [--quiet]

The fit is the hierarchical population calibration (:mod:`calibration.population`): the
type's mean coefficients, the bolt-to-bolt spread across modes and the tap scatter; the
output config carries the ``population`` section. Training cells beyond 5 robust sigma are
flagged (file, row, column) and left out unless ``--keep-outliers``.

- ``--data`` defaults to the config's ``calibration.training_data`` (relative to the
  config file). A folder is read as tap recordings plus ``manifest.csv``.
- The output defaults to ``<config stem>.calibrated.yaml`` beside the input config. The
  input is never overwritten unless ``--in-place`` is given. Writes are atomic.
- ``<output stem>.posterior.npz`` holds draws of the type's coefficients from the population
  fit's Gaussian posterior (for Monte Carlo over the calibration uncertainty).
- ``--bayes`` instead samples the pooled mode-1 least-squares posterior with emcee (the
  single-curve model of the earlier releases) and also writes ``<output stem>.predictive.npz``
  (its predictive spread, read by ``BoltModel.model_uncertainty``).
- With 3 or more bolts and higher modes, the fit is cross-validated by default
  (:mod:`calibration.cross_validation`: up to 5 leave-bolts-out refits). Below the lowest
  tension at which the held-out bolts' all-mode tension is as honest as mode 1's, the
  signal pipeline then uses mode 1 alone (``population.higher_modes_from_kN``).
  ``--no-cross-validate`` skips it; ``--cross-validate`` makes fewer bolts an error.
- The calibrated config records its provenance: data file and SHA-256, date, method and
  fit statistics. It loads anywhere a config does (``estimator.load_bolt(PATH)``).

Exit codes: 0 success, 1 error (one line on stderr; ``--debug`` for the traceback),
2 usage error.
"""

from __future__ import annotations

import dataclasses
import datetime as _dt
import os
import sys
from pathlib import Path

import numpy as np

from estimator import __version__
from estimator.atomic import guard_not_input
from estimator.cli.common import (
    ArgumentParser,
    add_common_options,
    configure_logging,
    run_main,
)
from estimator.exceptions import CalibrationError
from estimator.model.config import dump_config, load_config

PROG = "calibrate-bolt"


def _parser() -> ArgumentParser:
    """The ``calibrate-bolt`` argument parser (raises UsageError on bad usage)."""
    p = ArgumentParser(prog=PROG, description="Calibrate a bolt type's config from "
                       "training data (tension, frequency, damping) by least squares and, "
                       "optionally, Bayesian sampling.")
    p.add_argument("config", help="bolt config YAML (or a shipped bolt name)")
    p.add_argument("--data", help="training CSV or recordings folder (default: the config's "
                   "calibration.training_data)")
    p.add_argument("--out", help="calibrated config to write (default: <stem>.calibrated.yaml "
                   "beside the input)")
    p.add_argument("--in-place", action="store_true", help="overwrite the input config")
    p.add_argument("--bayes", action="store_true", help="also sample the pooled mode-1 "
                   "posterior with emcee (legacy single-curve model, NOT the population "
                   "model; the population section is unchanged)")
    p.add_argument("--keep-outliers", action="store_true", help="flag training cells beyond "
                   "5 robust sigma but keep them in the fit")
    p.add_argument("--plot", metavar="DIR", help="write frequency, damping and residual PNGs")
    p.add_argument("--seed", type=int, help="random seed (default: calibration.seed or 0)")
    cv = p.add_mutually_exclusive_group()
    cv.add_argument("--cross-validate", dest="cross_validate", action="store_true",
                    default=None, help="recalibrate without each fold of bolts (up to 5 "
                    "more fits) and report, per tension band, whether the all-mode tension "
                    "of held-out bolts is as honest as mode 1's (calibration."
                    "cross_validation; in the provenance). Below the lowest tension it "
                    "validates, the signal pipeline then uses mode 1 alone (population."
                    "higher_modes_from_kN). The default whenever the data hold 3 or more "
                    "bolts and higher modes; given explicitly, fewer bolts are an error")
    cv.add_argument("--no-cross-validate", dest="cross_validate", action="store_false",
                    help="skip the cross-validation: the higher modes then join at every "
                    "tension (about 45-60 s faster for 5 bolts)")
    add_common_options(p)
    return p


def _is_synthetic(path: Path) -> bool:
    """True when the training file's comment header says SYNTHETIC."""
    try:
        with open(path, encoding="utf-8", errors="replace") as fh:
            for line in fh:
                if not line.startswith("#"):
                    break
                if "SYNTHETIC" in line.upper():
                    return True
    except OSError:
        return False
    return False


def _progress_printer(enabled: bool, what: str):
    """A ``progress(done, total, message)`` callback printing one line per stage."""
    def show(done, total, message):
        if enabled:
            print(f"{PROG}: {what} {done}/{total} ({message})", file=sys.stderr, flush=True)
    return show


def _posterior_draws(result, path, rng, n: int = 4000) -> int:
    """Write draws of the fitted coefficients from the population fit's Gaussian posterior
    (ln coefficients ~ N(fit, cov)) in the layout of :func:`calibration.bayes.save_samples`."""
    import io

    from estimator.atomic import write_bytes_atomic

    names = list(result.extras["all_names"])
    cov = result.extras["cov_log"]
    params = result.config.parameters()
    mean = np.log([params[k] for k in names])
    draws = np.exp(rng.multivariate_normal(mean, cov, size=n, method="eigh"))
    fixed = {k: v for k, v in params.items() if k not in names}
    buf = io.BytesIO()
    np.savez_compressed(buf, names=np.array(names), samples=draws,
                        log_prob=np.zeros(n), tau=np.zeros(len(names)),
                        fixed_names=np.array(list(fixed)),
                        fixed_values=np.array(list(fixed.values()), dtype=float),
                        acceptance=np.nan, n_steps=0, converged=True)
    write_bytes_atomic(path, buf.getvalue())
    return n


def _body(argv: list[str] | None) -> int:
    """Run ``calibrate-bolt``: fit, sample, write the calibrated config; exit code 0."""
    args = _parser().parse_args(argv)
    configure_logging(args.debug, args.quiet)
    from .data import load_training_data
    from .plots import write_plots
    from .population import calibrate_population

    config = load_config(args.config)
    section = dict(config.calibration or {})
    data_path, out, inputs = _paths(args, config, section)

    from estimator.model.bolt import BoltModel

    data = load_training_data(data_path, BoltModel(config))
    if args.cross_validate:  # before any fit or output: a fold's fit needs 2 bolts
        from .cross_validation import check_bolts

        check_bolts(data)
    seed = args.seed if args.seed is not None else int(section.get("seed", 0))
    rng = np.random.default_rng(seed)
    if not args.quiet:
        print(f"{PROG}: fitting {config.name} to {data.n_points} rows ({len(data.tests)} "
              f"bolt(s)) from {data_path}", file=sys.stderr, flush=True)
    result = calibrate_population(config, data, rng=rng,
                                  loss=section.get("loss", "soft_l1"),
                                  keep_outliers=args.keep_outliers,
                                  progress=_progress_printer(not args.quiet, "stage"))
    posterior = _posterior(args, result, out, inputs, rng)
    cv = None
    if _cross_validates(args.cross_validate, data, result, quiet=args.quiet):
        from .cross_validation import cross_validate

        try:
            cv = cross_validate(config, data, rng=rng, loss=section.get("loss", "soft_l1"),
                                keep_outliers=args.keep_outliers,
                                progress=_progress_printer(not args.quiet,
                                                           "cross-validation fold"))
        except CalibrationError as exc:
            if args.cross_validate:  # asked for: its failure is the run's
                raise
            # By default a failed check must not cost the calibration itself.
            print(f"{PROG}: cross-validation skipped: {exc}", file=sys.stderr, flush=True)
        if cv is not None:
            # Below this tension the signal pipeline uses mode 1 alone (its verdict).
            result.config = cv.apply(result.config)
            result.population = result.config.population
    _update_section(section, data_path, out, result, seed)
    synthetic = bool(config.synthetic or _is_synthetic(Path(data_path)))
    provenance = _provenance(args, result, data, section, synthetic)
    if cv is not None:
        provenance["cross_validation"] = cv.to_dict()
        provenance["notes"] = provenance["notes"] + list(cv.notes)
    calibrated = dataclasses.replace(result.config, calibration=section, posterior=posterior,
                                     provenance=provenance, synthetic=synthetic)
    dump_config(calibrated, out, header=_header(config, result, data, section, provenance,
                                                synthetic))
    load_config(out)  # the written config must load
    result.config = calibrated
    if args.plot:
        paths = write_plots(result, args.plot)
        if not args.quiet:
            print(f"{PROG}: wrote {', '.join(str(p) for p in paths)}", file=sys.stderr)
    print(result.summary())
    if cv is not None:
        print(cv.summary())
    if args.bayes:
        b = result.least_squares.bayes
        print(f"\n--bayes: emcee sampled the POOLED MODE-1 least-squares model (one curve, "
              f"independent scatter; {b.n_samples} draws, "
              f"{'converged' if b.converged else 'NOT converged'}), not the population model: "
              "the population section is the hierarchical fit's, with its Laplace "
              "uncertainty (see calibration.bayes).")
    print(f"\nwrote {out} (+ {posterior['samples_file']}"
          + (f", {posterior['predictive_file']}" if args.bayes else "") + ")")
    return 0


def _cross_validates(requested, data, result, *, quiet: bool) -> bool:
    """Whether to cross-validate: as requested (True / False), else (None, the default)
    whenever the data hold 3 or more bolts and the fit covers a higher mode."""
    if requested is not None:
        return bool(requested)
    n, modes = len(data.tests), list(result.modes)
    if n >= 3 and len(modes) >= 2:
        return True
    if not quiet:
        why = (f"{n} bolt(s) (a fold's fit needs 2 others)" if n < 3 else
               "only mode 1 is calibrated (nothing to validate)")
        print(f"{PROG}: cross-validation skipped: {why}", file=sys.stderr, flush=True)
    return False


def _paths(args, config, section) -> tuple[Path, Path, list]:
    """The training data, the output config, and the inputs it must not overwrite."""
    src = config.source
    if args.data:
        data_path = Path(args.data)
    elif section.get("training_data"):
        data_path = config.resolve(section["training_data"])
    else:
        raise CalibrationError(f"{src}: no training data: give --data or set "
                               "calibration.training_data in the config")
    if args.in_place and args.out:
        raise CalibrationError("give either --out or --in-place, not both")
    if args.in_place:
        out = Path(src)
    elif args.out:
        out = Path(args.out)
    else:
        out = Path(src).with_name(f"{Path(src).stem}.calibrated.yaml")
    inputs = [data_path] + ([] if args.in_place else [src])
    guard_not_input(out, inputs, error=CalibrationError)
    return data_path, out, inputs


def _posterior(args, result, out: Path, inputs, rng) -> dict:
    """Write the posterior samples (emcee with ``--bayes``, else Gaussian draws of the
    population fit) beside ``out``; returns the config's ``posterior`` section."""
    from .bayes import predictive_spread, sample_posterior, save_predictive, save_samples

    stem = out.name[:-5] if out.name.endswith(".yaml") else out.stem
    samples_file = f"{stem}.posterior.npz"
    guard_not_input(out.parent / samples_file, inputs, error=CalibrationError)
    posterior = {"samples_file": samples_file}
    if args.bayes:
        ls = result.least_squares
        bayes = sample_posterior(ls, rng=rng,
                                 progress=_progress_printer(not args.quiet, "emcee steps"))
        ls.bayes = bayes
        predictive_file = f"{stem}.predictive.npz"
        guard_not_input(out.parent / predictive_file, inputs, error=CalibrationError)
        save_samples(bayes, out.parent / samples_file)
        spread = predictive_spread(ls.problem, bayes.names, bayes.samples, ls.values,
                                   ls.config, rng)
        save_predictive(spread, out.parent / predictive_file)
        posterior.update(predictive_file=predictive_file, n_samples=int(bayes.n_samples),
                         converged=bool(bayes.converged))
    else:
        n = _posterior_draws(result, out.parent / samples_file, rng)
        posterior.update(n_samples=n, converged=True)
    return posterior


def _update_section(section: dict, data_path, out: Path, result, seed: int) -> None:
    """The calibration section written out: same settings, the data path relative to the
    output config, the free parameters used and the seed."""
    try:
        rel = os.path.relpath(Path(data_path).resolve(), out.resolve().parent)
    except ValueError:  # different drive (Windows)
        rel = str(Path(data_path).resolve())
    section["training_data"] = Path(rel).as_posix()
    section.setdefault("free_parameters", {f.name: {"initial": float(f.initial),
                                                    "bounds": [float(f.lower), float(f.upper)]}
                                           for f in result.least_squares.free})
    section["seed"] = int(seed)


def _provenance(args, result, data, section: dict, synthetic: bool) -> dict:
    """The config's ``provenance`` section: tool, date, data hash, method and fit summary."""
    info = result.to_dict()
    provenance = {
        "tool": f"{PROG} (bolt-tension {__version__})",
        "date": _dt.datetime.now(_dt.UTC).replace(microsecond=0).isoformat(),
        "data_file": section["training_data"], "data_sha256": data.sha256,
        "data_kind": data.kind, "n_points": int(data.n_points),
        "n_bolts": int(result.n_bolts), "modes": list(result.modes),
        "synthetic_data": synthetic,
        "method": result.population.method + (
            "; posterior samples: emcee on the pooled mode-1 least squares" if args.bayes
            else "; posterior samples: Gaussian draws of the population fit"),
        "loss": result.loss, "keep_outliers": bool(args.keep_outliers),
        "default_between_bolt": bool(result.default_between_bolt),
        "random_effects_std": info["random_effects_std"], "tap_std": info["tap_std"],
        "estimated": list(result.names), "not_identified": list(result.not_identified),
        "log_std": {k: v["log_std"] for k, v in info["parameters"].items()},
        "outliers": [{"row": o.row, "column": o.column, "robust_z": round(o.robust_z, 2),
                      "excluded": o.excluded} for o in result.outliers],
        "notes": list(result.notes),
    }
    if args.bayes:
        b = result.least_squares.bayes
        provenance["bayes"] = {"model": "pooled mode-1 least squares (not the population "
                                        "model; see calibration.bayes)",
                               "walkers": int(b.n_walkers), "steps": int(b.n_steps),
                               "tau_max_steps": float(np.max(b.tau)),
                               "acceptance": round(float(b.acceptance), 3),
                               "converged": bool(b.converged), "messages": list(b.messages)}
    return provenance


def _header(config, result, data, section: dict, provenance: dict, synthetic: bool) -> str:
    """The comment lines at the top of the calibrated config."""
    header = (f"Bolt type {config.name}: calibrated by {PROG} on {provenance['date']}\n"
              f"from {section['training_data']} (sha256 {data.sha256[:16]}...), "
              f"{result.n_bolts} bolt(s), modes {result.modes}.")
    if result.default_between_bolt:
        header += ("\nONE BOLT ONLY: the population section's between-bolt spread is the "
                   "conservative default from tolerances, not estimated.")
    if synthetic:
        header += ("\nCalibrated on SYNTHETIC training data (not measurements); "
                   "see provenance.")
    return header


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``calibrate-bolt``; returns the exit code.

    Parameters
    ----------
    argv : list of str, optional
        Command-line arguments (``calibrate-bolt --help`` lists them); None reads ``sys.argv[1:]``.

    Returns
    -------
    int
        Exit code: 0 on success, 1 on an error, 2 on a usage error, 130 when interrupted
        (:func:`estimator.cli.common.run_main`).
    """
    return run_main(PROG, _body, argv)


if __name__ == "__main__":
    sys.exit(main())
