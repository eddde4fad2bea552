"""``calibrate-bolt``: calibrate a bolt type's config from training data.

Usage::

    calibrate-bolt configs/M12x260.yaml [--data CSV|DIR] [--out calibrated.yaml] [--bayes]
                   [--plot DIR] [--in-place] [--seed N] [--debug] [--quiet]

- ``--data`` defaults to the config's ``calibration.training_data`` (relative to the
  config file). A folder is read as tap recordings plus ``manifest.csv``.
- The output defaults to ``<config stem>.calibrated.yaml`` beside the input config. The
  input is never overwritten unless ``--in-place`` is given. Writes are atomic.
- ``--bayes`` also samples the posterior with emcee and writes
  ``<output stem>.posterior.npz`` (samples) and ``<output stem>.predictive.npz`` (posterior
  predictive spread of f(N), zeta(N), read by ``BoltModel.model_uncertainty``) beside the
  output config.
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
    p = ArgumentParser(prog=PROG, description="Calibrate a bolt type's config from "
                       "training data (tension, frequency, damping) by least squares and, "
                       "optionally, Bayesian sampling.")
    p.add_argument("config", help="bolt config YAML (or a shipped bolt name)")
    p.add_argument("--data", help="training CSV or recordings folder (default: the config's "
                   "calibration.training_data)")
    p.add_argument("--out", help="calibrated config to write (default: <stem>.calibrated.yaml "
                   "beside the input)")
    p.add_argument("--in-place", action="store_true", help="overwrite the input config")
    p.add_argument("--bayes", action="store_true", help="also sample the posterior (emcee)")
    p.add_argument("--plot", metavar="DIR", help="write frequency, damping and residual PNGs")
    p.add_argument("--seed", type=int, help="random seed (default: calibration.seed or 0)")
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


def _progress_printer(enabled: bool):
    def show(done, total, message):
        if enabled:
            print(f"{PROG}: emcee {done}/{total} steps ({message})", file=sys.stderr,
                  flush=True)
    return show


def _body(argv: list[str] | None) -> int:
    args = _parser().parse_args(argv)
    configure_logging(args.debug, args.quiet)
    from .bayes import predictive_spread, sample_posterior, save_predictive, save_samples
    from .data import load_training_data
    from .fit import calibrate
    from .report import write_plots

    config = load_config(args.config)
    src = config.source
    section = dict(config.calibration or {})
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

    from estimator.model.bolt import BoltModel

    data = load_training_data(data_path, BoltModel(config))
    seed = args.seed if args.seed is not None else int(section.get("seed", 0))
    rng = np.random.default_rng(seed)
    if not args.quiet:
        print(f"{PROG}: fitting {config.name} to {data.n_points} points from {data_path}",
              file=sys.stderr, flush=True)
    result = calibrate(config, data, rng=rng)

    posterior = None
    stem = out.name[:-5] if out.name.endswith(".yaml") else out.stem
    if args.bayes:
        bayes = sample_posterior(result, rng=rng, progress=_progress_printer(not args.quiet))
        result.bayes = bayes
        samples_file = f"{stem}.posterior.npz"
        predictive_file = f"{stem}.predictive.npz"
        for f in (samples_file, predictive_file):
            guard_not_input(out.parent / f, inputs, error=CalibrationError)
        save_samples(bayes, out.parent / samples_file)
        spread = predictive_spread(result.problem, bayes.names, bayes.samples, result.values,
                                   result.config, rng)
        save_predictive(spread, out.parent / predictive_file)
        posterior = {"samples_file": samples_file, "predictive_file": predictive_file,
                     "n_samples": int(bayes.n_samples), "converged": bool(bayes.converged)}

    # Calibration section: same settings, data path relative to the output config.
    try:
        rel = os.path.relpath(Path(data_path).resolve(), out.resolve().parent)
    except ValueError:  # different drive (Windows)
        rel = str(Path(data_path).resolve())
    section["training_data"] = Path(rel).as_posix()
    section.setdefault("free_parameters", {f.name: {"initial": float(f.initial),
                                                    "bounds": [float(f.lower), float(f.upper)]}
                                           for f in result.free})
    section["seed"] = int(seed)
    synthetic = bool(config.synthetic or _is_synthetic(Path(data_path)))
    info = result.to_dict()
    provenance = {
        "tool": f"{PROG} (bolt-tension {__version__})",
        "date": _dt.datetime.now(_dt.UTC).replace(microsecond=0).isoformat(),
        "data_file": section["training_data"], "data_sha256": data.sha256,
        "data_kind": data.kind, "n_points": int(data.n_points),
        "synthetic_data": synthetic,
        "method": result.method + (" + emcee posterior" if args.bayes else ""),
        "loss": result.loss,
        "sigma_f": info["sigma_f"], "sigma_zeta": info["sigma_zeta"],
        "rmse_frequency_hz": info["rmse_frequency_hz"], "rmse_damping": info["rmse_damping"],
        "estimated": list(result.corr_names),
        "not_identified": [n for n, ok in result.identified.items() if not ok],
        "log_std": {k: v["log_std"] for k, v in info["parameters"].items()},
        "notes": list(result.notes),
    }
    if args.bayes:
        b = result.bayes
        provenance["bayes"] = {"walkers": int(b.n_walkers), "steps": int(b.n_steps),
                               "tau_max_steps": float(np.max(b.tau)),
                               "acceptance": round(float(b.acceptance), 3),
                               "converged": bool(b.converged), "messages": list(b.messages)}
    calibrated = dataclasses.replace(result.config, calibration=section, posterior=posterior,
                                     provenance=provenance, synthetic=synthetic)
    header = (f"Bolt type {config.name}: calibrated by {PROG} on {provenance['date']}\n"
              f"from {section['training_data']} (sha256 {data.sha256[:16]}...).")
    if synthetic:
        header += ("\nCalibrated on SYNTHETIC training data (not measurements); "
                   "see provenance.")
    dump_config(calibrated, out, header=header)
    load_config(out)  # the written config must load
    result.config = calibrated
    if args.plot:
        paths = write_plots(result, args.plot, rng=np.random.default_rng(seed))
        if not args.quiet:
            print(f"{PROG}: wrote {', '.join(str(p) for p in paths)}", file=sys.stderr)
    print(result.summary())
    print(f"\nwrote {out}" + (f" (+ {posterior['samples_file']}, {posterior['predictive_file']})"
                            if posterior else ""))
    return 0


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``calibrate-bolt``; returns the exit code."""
    return run_main(PROG, _body, argv)


if __name__ == "__main__":
    sys.exit(main())
