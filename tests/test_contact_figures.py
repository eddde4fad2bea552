"""Tests of estimator.contact.figures: every Section 5 figure writer writes a real PNG."""

from __future__ import annotations

import numpy as np
import pytest

from estimator.contact.figures import (
    CHAIN_FIGURE_NAMES,
    CHAIN_FIGURE_SIZE_IN,
    COUPLING_FIGURE_SIZE_IN,
    write_chain_figures,
    write_coupling_figure,
)
from estimator.contact.table import ChainTable, CouplingSweep, chain_table
from estimator.exceptions import ModelError

DPI = 120                  # estimator.plotting.save_png's default
# bbox_inches="tight" trims or widens the canvas by the labels: stay within this factor of
# the nominal figure size.
SIZE_RTOL = 0.25
MIN_INKED_FRACTION = 0.02  # share of pixels that are not background
SHORT_S = 10.0             # short records: the figures, not the numbers, are under test


def _assert_png(path, size_in):
    """``path`` is a PNG of about ``size_in`` at DPI, with drawn (non-blank) pixels."""
    from matplotlib.image import imread

    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    pixels = imread(path)
    height, width = pixels.shape[:2]
    assert width == pytest.approx(size_in[0] * DPI, rel=SIZE_RTOL)
    assert height == pytest.approx(size_in[1] * DPI, rel=SIZE_RTOL)
    rgb = pixels[..., :3]
    inked = np.any(np.abs(rgb - rgb[0, 0]) > 0.05, axis=-1)
    assert inked.mean() > MIN_INKED_FRACTION
    # Distinct colours (8 bits per channel, packed into one integer): lines and text, not
    # a fill.
    levels = np.rint(rgb.reshape(-1, 3) * 255).astype(np.int64)
    assert np.unique(levels @ np.array([1 << 16, 1 << 8, 1])).size > 10


@pytest.fixture(scope="module")
def tables() -> tuple[ChainTable, ChainTable]:
    """Fig. 7 (consistent fit) and Fig. 8 (plain fit, finite k2) tables for 1-2 chains, of the
    linearised system: stepped exactly, it takes milliseconds, and the plots are the same."""
    return (chain_table((1, 2), preset="fig7", linearised=True),
            chain_table((1, 2), preset="fig8", fit_method="plain", linearised=True))


class TestChainFigures:
    def test_writes_three_pngs(self, tmp_path, tables):
        t7, t8 = tables
        paths = write_chain_figures(tmp_path / "new", table_fig7=t7, table_fig8=t8)
        assert [p.name for p in paths] == list(CHAIN_FIGURE_NAMES)
        for path in paths:
            assert path.parent == tmp_path / "new"
            _assert_png(path, CHAIN_FIGURE_SIZE_IN)

    @pytest.mark.slow
    def test_computes_missing_tables(self, tmp_path):
        paths = write_chain_figures(tmp_path, chains=(1,), duration_s=SHORT_S)
        for path in paths:
            _assert_png(path, CHAIN_FIGURE_SIZE_IN)


class TestCouplingFigure:
    def test_writes_png(self, tmp_path):
        path = write_coupling_figure(tmp_path, "fig8", n_points=20)
        assert path.name == "chains_k3_vs_coupling_fig8.png"
        assert path.read_bytes()[:4] == b"\x89PNG"
        _assert_png(path, COUPLING_FIGURE_SIZE_IN)

    def test_sweep_overlay(self, tmp_path, tables):
        t7, _ = tables
        sweep = CouplingSweep(coupling_N_per_m=np.array([2500.0]), chains=(1,), tables=(t7,))
        path = write_coupling_figure(tmp_path, "fig7", chains=(1,), sweep=sweep, n_points=10)
        assert path.read_bytes()[:4] == b"\x89PNG"
        _assert_png(path, COUPLING_FIGURE_SIZE_IN)

    def test_bad_range(self, tmp_path):
        with pytest.raises(ModelError, match="k_range"):
            write_coupling_figure(tmp_path, k_range_N_per_m=(0.0, 10.0))
        with pytest.raises(ModelError, match="k_range"):
            write_coupling_figure(tmp_path, k_range_N_per_m=(100.0, 10.0))
