"""Table 1 of paper Section 5, computed once per test session and shared by the test modules.

Each table takes tens of seconds; the modules that need one wrap these in a fixture.
"""

from __future__ import annotations

import functools

from estimator.contact.table import ChainTable, chain_table


@functools.cache
def table_fig7() -> ChainTable:
    """Fig. 7 caption, 1-4 chains, default k, with the linearised control run."""
    return chain_table((1, 2, 3, 4), preset="fig7", control=True)


@functools.cache
def table_fig8() -> ChainTable:
    """Fig. 8 caption, 1-4 chains, default k."""
    return chain_table((1, 2, 3, 4), preset="fig8")
