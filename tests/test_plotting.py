"""estimator.plotting: the one figure helper (headless backend, atomic PNG, closed figures)."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
from pngcheck import PNG_SIGNATURE, assert_png, colour_pixels

from estimator.plotting import DEFAULT_DPI, pyplot, save_png


class TestPyplot:
    def test_agg_backend(self):
        plt = pyplot()
        assert plt.get_backend().lower() == "agg"

    def test_importing_the_package_does_not_import_matplotlib(self):
        code = ("import sys, estimator, estimator.plotting, estimator.app.plots, "
                "estimator.model.figures; print('matplotlib' in sys.modules)")
        out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                             check=True)
        assert out.stdout.strip() == "False"


class TestSavePng:
    def _figure(self, figsize=(4, 3)):
        plt = pyplot()
        fig, ax = plt.subplots(figsize=figsize)
        ax.plot(np.arange(10), np.arange(10) ** 2, color="tab:red", lw=3)
        ax.set_title("a parabola")
        return plt, fig

    def test_writes_png_of_expected_size(self, tmp_path):
        plt, fig = self._figure()
        path = save_png(fig, tmp_path / "sub" / "fig.png", dpi=50)
        assert path == tmp_path / "sub" / "fig.png"
        assert path.read_bytes()[:8] == PNG_SIGNATURE
        img = assert_png(path, (4, 3), 50)
        assert colour_pixels(img, "tab:red") > 50  # the curve itself was drawn

    def test_default_dpi(self, tmp_path):
        plt, fig = self._figure((5, 3.5))
        assert_png(save_png(fig, tmp_path / "fig.png"), (5, 3.5), DEFAULT_DPI)

    def test_closes_the_figure(self, tmp_path):
        plt, fig = self._figure()
        save_png(fig, tmp_path / "fig.png")
        assert not plt.fignum_exists(fig.number)

    def test_replaces_an_existing_file(self, tmp_path):
        target = tmp_path / "fig.png"
        target.write_bytes(b"old")
        plt, fig = self._figure()
        save_png(fig, target, dpi=40)
        assert target.read_bytes()[:8] == PNG_SIGNATURE
        assert [p.name for p in tmp_path.iterdir()] == ["fig.png"]  # no temporary left

    def test_failed_write_leaves_no_file_and_closes(self, tmp_path, monkeypatch):
        plt, fig = self._figure()

        def broken(*args, **kwargs):
            raise OSError("disk full")

        monkeypatch.setattr(fig, "savefig", broken)
        with pytest.raises(OSError, match="disk full"):
            save_png(fig, tmp_path / "fig.png")
        assert list(tmp_path.iterdir()) == []
        assert not plt.fignum_exists(fig.number)
