"""Cross-validate a calibrated config with the calibration code of the commit that made it.

Why
---
``calibrate-bolt --cross-validate`` judges the all-mode tension of a fit by leave-bolts-out
refits of the same method (:mod:`calibration.cross_validation`), and the verdict becomes the
config's ``population.higher_modes_from_kN``. A config made by an earlier version of the
calibration (the shipped M12x260: commit cca92de; the current code fits its training set
differently, docs/population.md "Session 7") must be judged by the fits of THAT version, or
the gate would not belong to the config. This script:

1. extracts the calibration code of ``COMMIT`` (``git archive``) into a temporary folder;
2. refits the whole training set with it and checks that it reproduces ``CONFIG`` (type
   coefficients and between-bolt covariance within ``--tolerance``);
3. runs :func:`calibration.cross_validation.cross_validate` of the current code, whose fold
   fits are that version's (one subprocess per fold) and whose held-out inversions are the
   current signal pipeline's (the one that applies the gate);
4. prints the band table, and with ``--out`` writes ``CONFIG`` with the verdict and the table
   in its provenance (atomically; never over an input).

All training data shipped with the project are SYNTHETIC.

Run: ``python scripts/cross_validate_at_commit.py cca92de configs/M12x260.yaml --data
configs/training/M12x260.csv [--out PATH] [--seed N] [--debug]`` (about 2 min).
"""

from __future__ import annotations

import argparse
import dataclasses
import io
import json
import logging
import os
import subprocess
import sys
import tarfile
import tempfile
from pathlib import Path
from types import SimpleNamespace

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

#: Largest relative difference of the refit from CONFIG that still counts as "made by COMMIT".
TOLERANCE = 0.01

# Runs under the old code: fit the bolts named in argv[3] and write the config to argv[7].
_FIT = """
import json, sys
import numpy as np
from calibration.data import load_training_data
from calibration.population import calibrate_population
from estimator.model.config import dump_config, load_config
cfg_path, data_path, bolts, seed, loss, keep, out = sys.argv[1:8]
data = load_training_data(data_path)
data = data.subset(np.isin(data.test, json.loads(bolts)))
cal = calibrate_population(load_config(cfg_path), data, rng=np.random.default_rng(int(seed)),
                           loss=loss, keep_outliers=keep == "1")
dump_config(cal.config, out)
"""


class _OldFits:
    """Fold fits by the calibration code extracted to ``code`` (a callable for
    ``cross_validate(calibrate=...)``)."""

    def __init__(self, code: Path, config_path: Path, data_path: Path, work: Path):
        self.code, self.config_path, self.data_path, self.work = code, config_path, data_path, work
        self.n = 0

    def fit(self, bolts, seed: int, loss: str, keep_outliers: bool):
        """Fit ``bolts`` (test labels) with the old code; the fitted config (current code)."""
        from estimator.exceptions import CalibrationError
        from estimator.model.config import load_config

        out = self.work / f"fit{self.n}.yaml"
        self.n += 1
        env = dict(os.environ, PYTHONPATH=str(self.code))
        run = subprocess.run(
            [sys.executable, "-c", _FIT, str(self.config_path), str(self.data_path),
             json.dumps(list(bolts)), str(int(seed)), loss, "1" if keep_outliers else "0",
             str(out)], env=env, capture_output=True, text=True, cwd=self.work)
        logging.debug("old-code fit of %s: %s", bolts, run.stderr.strip())
        if run.returncode != 0:
            last = (run.stderr.strip().splitlines() or ["(no message)"])[-1]
            raise CalibrationError(f"the calibration code at the commit failed: {last}")
        return load_config(out)

    def __call__(self, config, data, *, rng, loss, keep_outliers):
        cfg = self.fit(data.tests, int(rng.integers(2**32)), loss, keep_outliers)
        return SimpleNamespace(config=cfg, modes=list(cfg.population.modes))


def _extract(commit: str, dest: Path) -> None:
    """The repository's files at ``commit`` into ``dest`` (git archive)."""
    from estimator.exceptions import ArgumentError

    run = subprocess.run(["git", "archive", "--format=tar", commit], cwd=ROOT,
                         capture_output=True)
    if run.returncode != 0:
        msg = run.stderr.decode(errors="replace").strip().splitlines()
        raise ArgumentError(f"commit {commit!r}: git archive failed: "
                            f"{msg[-1] if msg else 'no message'}")
    with tarfile.open(fileobj=io.BytesIO(run.stdout)) as tar:
        tar.extractall(dest, filter="data")


def _input_for_old_code(config_path: Path, dest: Path) -> Path:
    """``config_path`` without the fields the cross-validation itself added (older code does
    not know them)."""
    import yaml

    raw = yaml.safe_load(config_path.read_text())
    (raw.get("population") or {}).pop("higher_modes_from_kN", None)
    (raw.get("provenance") or {}).pop("cross_validation", None)
    dest.write_text(yaml.safe_dump(raw, sort_keys=False))
    return dest


def _difference(a, b) -> tuple[float, str]:
    """Largest relative difference of two configs' Eq. (20) coefficients and between-bolt
    covariance, and what it is."""
    worst = []
    for k in ("c1", "c2", "c3", "c4"):
        x, y = getattr(a.boundary, k), getattr(b.boundary, k)
        worst.append((abs(x - y) / abs(y), k))
    ca, cb = np.asarray(a.population.between_bolt_cov), np.asarray(b.population.between_bolt_cov)
    worst.append((float(np.max(np.abs(ca - cb)) / np.max(np.abs(cb))), "between_bolt_cov"))
    return max(worst)


def _header(path: Path) -> str:
    """The leading comment lines of a YAML file, without their '# '."""
    lines = []
    for line in path.read_text().splitlines():
        if not line.startswith("#"):
            break
        lines.append(line[1:].lstrip())
    return "\n".join(lines)


def main(argv=None) -> int:
    """Run the cross-validation; returns the exit code."""
    from estimator.exceptions import BoltTensionError

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("commit", help="the commit whose calibration code made CONFIG")
    p.add_argument("config", type=Path, help="the calibrated config (YAML)")
    p.add_argument("--data", type=Path, required=True, help="its training data (CSV)")
    p.add_argument("--out", type=Path, help="write CONFIG with the verdict here")
    p.add_argument("--seed", type=int, help="default: the config's calibration.seed or 0")
    p.add_argument("--tolerance", type=float, default=TOLERANCE,
                   help="largest relative difference of the refit from CONFIG (default 0.01)")
    p.add_argument("--debug", action="store_true")
    args = p.parse_args(argv)
    logging.basicConfig(level=logging.DEBUG if args.debug else logging.WARNING,
                        format="%(message)s")
    try:
        return _run(args)
    except (BoltTensionError, OSError) as exc:
        if args.debug:
            raise
        print(f"cross_validate_at_commit: error: {exc}", file=sys.stderr)
        return 2


def _run(args) -> int:
    """The work of :func:`main` (errors propagate)."""
    from calibration.cross_validation import cross_validate
    from calibration.data import load_training_data
    from estimator.atomic import guard_not_input
    from estimator.exceptions import CalibrationError
    from estimator.model.bolt import BoltModel
    from estimator.model.config import dump_config, load_config

    config = load_config(args.config)
    section = dict(config.calibration or {})
    if args.out is not None:
        guard_not_input(args.out, [args.config, args.data], error=CalibrationError)
    data = load_training_data(args.data, BoltModel(config))
    seed = args.seed if args.seed is not None else int(section.get("seed", 0))
    loss = section.get("loss", "soft_l1")
    with tempfile.TemporaryDirectory(prefix="cv-at-commit-") as tmp:
        tmp = Path(tmp)
        code = tmp / "code"
        code.mkdir()
        _extract(args.commit, code)
        fits = _OldFits(code, _input_for_old_code(args.config, tmp / "input.yaml"),
                        args.data.resolve(), tmp)
        print(f"refitting {args.config} with the calibration code at {args.commit} ...",
              file=sys.stderr, flush=True)
        diff, what = _difference(fits.fit(data.tests, seed, loss, False), config)
        print(f"  the code at {args.commit} reproduces {args.config} to {100 * diff:.2g} % "
              f"(largest: {what})", file=sys.stderr)
        if diff > args.tolerance:
            raise CalibrationError(
                f"{args.config}: the calibration code at {args.commit} does not reproduce it "
                f"({what} differs by {100 * diff:.3g} %, tolerance {100 * args.tolerance:g} %)")
        cv = cross_validate(
            config, data, rng=np.random.default_rng(seed), loss=loss, calibrate=fits,
            progress=lambda d, t, m: print(f"  cross-validation {m}", file=sys.stderr,
                                           flush=True))
    print(cv.summary())
    if args.out is not None:
        provenance = dict(config.provenance or {})
        provenance["cross_validation"] = {**cv.to_dict(), "calibration_code": args.commit}
        provenance["notes"] = list(provenance.get("notes", [])) + list(cv.notes) + [
            f"cross-validated with the fold fits of the calibration code at {args.commit}, "
            f"which reproduces this config to {100 * diff:.2g} % "
            "(scripts/cross_validate_at_commit.py)"]
        out = dataclasses.replace(cv.apply(config), provenance=provenance)
        dump_config(out, args.out, header=_header(args.config))
        load_config(args.out)  # the written config must load
        print(f"wrote {args.out} (higher_modes_from_kN: {cv.higher_modes_from_kN})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
