"""What the signal pipeline should do when the joint and the mode-1 intervals disagree.

Diagnostic (docs/population.md, "Session 7", section 5). SYNTHETIC taps of new bolts of the
type's physical population (:func:`estimator.sim.bolt_sequences.physical_sequence`, 30
one-bolt sequences x 10 steps per seed), modes 1-3 through the config's higher-mode gate
(:func:`estimator.sim.bolt_sequences.gated_measurements`). For each rule, the 90 % coverage
and the RMSE of the reported tension over the 300 taps:

- ``none``: the joint posterior as it is;
- ``mode1``: mode 1 alone where the intervals miss each other (the rule until 2026-12-21);
- ``union``: the joint median with the union of both intervals
  (:func:`estimator.app.pipeline.reconcile_with_mode1`, the current rule).

Run: ``python scripts/modes_disagree_rule.py CONFIG_OR_BOLT [--seeds 20261216 7 11]``.
"""

from __future__ import annotations

import argparse
import logging
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

N_SEQUENCES, N_STEPS = 30, 10


def main(argv=None) -> int:
    """Print one line per seed and rule; returns the exit code."""
    import estimator
    from estimator.app.pipeline import reconcile_with_mode1
    from estimator.inference.inversion import grid_posterior
    from estimator.sim.bolt_sequences import gated_measurements, physical_sequence
    from estimator.sim.coverage import tightening_path

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("bolt", help="shipped bolt name or config path")
    p.add_argument("--seeds", type=int, nargs="+", default=[20261216, 7, 11])
    args = p.parse_args(argv)
    logging.basicConfig(level=logging.ERROR)
    bolt = estimator.load_bolt(args.bolt)
    for seed in args.seeds:
        rng = np.random.default_rng(seed)
        truth, rows = [], {"none": [], "mode1": [], "union": []}
        for _ in range(N_SEQUENCES):
            path = tightening_path(rng, N_STEPS)
            for k, meas in enumerate(physical_sequence(bolt, path, rng, n_modes=3)):
                used = gated_measurements(bolt, meas)
                one = grid_posterior(bolt, meas[:1])
                joint = grid_posterior(bolt, used) if len(used) > 1 else one
                union, disagree = reconcile_with_mode1(joint, one)
                truth.append(path[k])
                for name, post in (("none", joint), ("mode1", one if disagree else joint),
                                   ("union", union)):
                    rows[name].append((post.median_N, *post.ci90_N))
        t = np.asarray(truth)
        for name, v in rows.items():
            v = np.asarray(v)
            cover = np.mean((v[:, 1] <= t) & (t <= v[:, 2]))
            rmse = np.sqrt(np.mean((v[:, 0] - t) ** 2)) / 1e3
            print(f"{args.bolt} seed {seed} {name:6s} coverage {100 * cover:5.1f} %  "
                  f"RMSE {rmse:.3f} kN")
    return 0


if __name__ == "__main__":
    sys.exit(main())
