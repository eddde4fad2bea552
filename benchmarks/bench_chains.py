"""Benchmark: the whole Table 1 of paper Section 5 (target <= 30 s on the project machine)."""

from __future__ import annotations

import time

from estimator.chains import chain_table


def main() -> dict:
    """Time Table 1 (Fig. 7 preset, 1-4 chains) and the Fig. 8 (Eq. 30) table; print them."""
    from estimator.cli.chains_command import format_table

    results = {}
    for preset in ("fig7", "fig8"):
        start = time.perf_counter()
        table = chain_table((1, 2, 3, 4), preset=preset)
        results[f"{preset}_seconds"] = time.perf_counter() - start
        results[f"{preset}_table"] = table.to_dict()
        print(format_table(table))
        print(f"{preset}: {results[f'{preset}_seconds']:.2f} s")
    results["total_seconds"] = results["fig7_seconds"] + results["fig8_seconds"]
    print(f"total: {results['total_seconds']:.2f} s (target: Table 1 <= 30 s)")
    return results


if __name__ == "__main__":
    main()
