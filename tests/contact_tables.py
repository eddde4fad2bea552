"""Table 1 of paper Section 5, computed once per test process and shared by the test modules.

Both captions' tables (Fig. 7 with its linearised control run, Fig. 8) are one batched
integration (:func:`estimator.contact.table.chain_tables`), a few seconds; the modules that
need one wrap these in a fixture.
"""

from __future__ import annotations

import functools

from estimator.contact.table import ChainTable, chain_tables


@functools.cache
def tables() -> tuple[ChainTable, ChainTable]:
    """Fig. 7 (with the control run) and Fig. 8 tables, 1-4 chains, default k and record."""
    fig7, fig8 = chain_tables([{"chains": (1, 2, 3, 4), "preset": "fig7", "control": True},
                               {"chains": (1, 2, 3, 4), "preset": "fig8"}])
    return fig7, fig8


def table_fig7() -> ChainTable:
    """Fig. 7 caption, 1-4 chains, default k, with the linearised control run."""
    return tables()[0]


def table_fig8() -> ChainTable:
    """Fig. 8 caption, 1-4 chains, default k."""
    return tables()[1]
