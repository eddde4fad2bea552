"""Forward-model speed: direct solve, surrogate build, vectorised surrogate evaluation.

Targets (issue: forward model): direct solve of 3 modes plus zeta at one tension <= 2 ms;
surrogate build per bolt <= 1 s; vectorised surrogate evaluation <= 1 us per tension value.
Run: ``python benchmarks/bench_forward.py`` (prints and returns a dict; ``make bench`` runs it
with the others and writes docs/benchmarks.md).
"""

from __future__ import annotations

import os
import tempfile
import time

import numpy as np


def _best_of(fn, repeat=5, number=1):
    """Best wall time (s) per call of ``fn`` over ``repeat`` rounds of ``number`` calls."""
    best = np.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        for _ in range(number):
            fn()
        best = min(best, (time.perf_counter() - t0) / number)
    return best


def main() -> dict:
    """Time the forward model; return the figures (ms, s, us per value, node counts)."""
    from estimator.model.beam import solve_modes
    from estimator.model.bolt import BoltModel
    from estimator.model.config import load_config

    out = {}
    # One tension of M12x260 at 10 kN: p = 3.05, k = 2.0e3 (Eqs. 6, 20, 21, 23).
    out["direct_solve_3_modes_ms"] = 1e3 * _best_of(
        lambda: solve_modes(3.05, 2.0e3, 2.0e3, 2.4, 2.4, 5e-3, 0.0, 3), repeat=5, number=50)
    saved_cache = os.environ.get("BOLT_TENSION_CACHE")
    for name in ("M12x260", "M12x140"):
        with tempfile.TemporaryDirectory() as tmp:
            os.environ["BOLT_TENSION_CACHE"] = tmp  # force a fresh build
            try:
                bolt = BoltModel(load_config(name))
                t0 = time.perf_counter()
                sur = bolt.surrogate()
                out[f"surrogate_build_s_{name}"] = time.perf_counter() - t0
                out[f"surrogate_nodes_{name}"] = int(sur.u_nodes.size)
                t0 = time.perf_counter()
                BoltModel(load_config(name)).surrogate()
                out[f"surrogate_load_from_disk_s_{name}"] = time.perf_counter() - t0
            finally:  # leave the caller's cache setting as it was
                if saved_cache is None:
                    os.environ.pop("BOLT_TENSION_CACHE", None)
                else:
                    os.environ["BOLT_TENSION_CACHE"] = saved_cache
        tension = np.linspace(0.0, 45e3, 100_000)
        out[f"surrogate_eval_us_per_value_{name}"] = 1e6 * _best_of(
            lambda sur=sur, tension=tension: sur.evaluate(tension), repeat=5) / tension.size
    print("forward model (targets: solve <= 2 ms, build <= 1 s, eval <= 1 us/value)")
    for k, v in out.items():
        print(f"  {k:42s} {v:10.4g}")
    return out


if __name__ == "__main__":
    main()
