"""Benchmark: the whole Table 1 of paper Section 5 (target <= 30 s on the project machine).

Times Table 1 (Fig. 7 preset, 1-4 chains) with and without the linearised control run, the
Fig. 8 (Eq. 30) table, and both tables as one batched integration; then the small-amplitude
limit of k3 (normal form) and its check against the simulated first-mode backbone.
Run: ``.venv/bin/python benchmarks/bench_chains.py``.
"""

from __future__ import annotations

import time

from estimator.contact.backbone import backbone_k3_many, small_amplitude_table
from estimator.contact.table import chain_table, chain_tables


def main() -> dict:
    """Time the tables and print them; returns the timings (s) and the tables."""
    from estimator.cli.chains_command import format_table

    results = {}
    for label, preset, control in (("table1", "fig7", False), ("table1_control", "fig7", True),
                                   ("fig8", "fig8", False)):
        start = time.perf_counter()
        table = chain_table((1, 2, 3, 4), preset=preset, control=control)
        results[f"{label}_seconds"] = time.perf_counter() - start
        results[f"{label}_table"] = table.to_dict()
        print(format_table(table))
        print(f"{label}: {results[f'{label}_seconds']:.2f} s")
    print(f"Table 1: {results['table1_seconds']:.2f} s, with control "
          f"{results['table1_control_seconds']:.2f} s (target <= 30 s)")
    start = time.perf_counter()
    chain_tables([{"preset": "fig7", "control": True}, {"preset": "fig8"}])
    results["both_tables_seconds"] = time.perf_counter() - start
    print(f"Table 1 with control and the Fig. 8 table in one batch: "
          f"{results['both_tables_seconds']:.2f} s")

    start = time.perf_counter()
    limits = small_amplitude_table((1, 2, 3, 4))
    results["small_amplitude_seconds"] = time.perf_counter() - start
    start = time.perf_counter()
    simulated = backbone_k3_many([(lim.n_chains, None) for lim in limits])   # one batch
    results["backbone_check_seconds"] = time.perf_counter() - start
    errors = [abs(s / lim.k3 - 1.0) for s, lim in zip(simulated, limits, strict=True)]
    results["small_amplitude_k3"] = [lim.k3 for lim in limits]
    results["backbone_max_relative_error"] = max(errors)
    print("small-amplitude limit k3 (N/m^3), 1-4 chains: "
          + ", ".join(f"{lim.k3:.3g}" for lim in limits)
          + f"  ({results['small_amplitude_seconds'] * 1e3:.1f} ms); simulated backbone "
          + ", ".join(f"{v:.3g}" for v in simulated)
          + f", max relative difference {max(errors):.1e} "
          + f"({results['backbone_check_seconds']:.1f} s)")
    return results


if __name__ == "__main__":
    main()
