"""estimator.model.figures: the model curves of the paper's Figs. 2-5 as PNGs."""

from __future__ import annotations

import pytest
from pngcheck import assert_png, colour_pixels

from estimator.exceptions import ArgumentError
from estimator.model.figures import write_model_figures
from estimator.plotting import DEFAULT_DPI

FIGSIZE_IN = (6, 4)
EXPECTED = ["fig2_eq16_vs_eq18.png",
            "fig3a_frequency_M12x260.png", "fig5a_damping_M12x260.png",
            "fig3b_frequency_M12x140.png", "fig5b_damping_M12x140.png",
            "fig4a_mode_shapes.png", "fig4b_mode_shapes_zoom.png"]
MIN_CURVE_PIXELS = 100  # a 1.5 px line across a 6 in axis is ~1000 px


@pytest.fixture(scope="module")
def figures(tmp_path_factory):
    out = tmp_path_factory.mktemp("model-figures") / "new"  # the folder is created
    return out, write_model_figures(out, n_points=8)


class TestWriteModelFigures:
    def test_writes_every_figure_in_order(self, figures):
        out, paths = figures
        assert [p.name for p in paths] == EXPECTED
        assert sorted(p.name for p in out.iterdir()) == sorted(EXPECTED)  # no temporaries

    @pytest.mark.parametrize("name", EXPECTED)
    def test_png_size_and_content(self, figures, name):
        out, _ = figures
        img = assert_png(out / name, FIGSIZE_IN, DEFAULT_DPI)
        assert colour_pixels(img, "C0") > MIN_CURVE_PIXELS  # the first model curve

    def test_fig2_draws_both_equations(self, figures):
        img = assert_png(figures[0] / "fig2_eq16_vs_eq18.png", FIGSIZE_IN, DEFAULT_DPI)
        assert colour_pixels(img, "C1") > MIN_CURVE_PIXELS // 4  # Eq. (18) markers

    def test_fig4_draws_three_tensions(self, figures):
        img = assert_png(figures[0] / "fig4a_mode_shapes.png", FIGSIZE_IN, DEFAULT_DPI)
        for colour in ("C0", "C1", "C2"):
            assert colour_pixels(img, colour) > MIN_CURVE_PIXELS // 4, colour


class TestWriteModelFiguresErrors:
    @pytest.mark.parametrize("bolts, match", [
        ((), "one or two bolts"),
        (("M12x260", "M12x140", "M12x260"), "one or two bolts"),
    ])
    def test_bolt_count(self, tmp_path, bolts, match):
        with pytest.raises(ArgumentError, match=match):
            write_model_figures(tmp_path, bolts=bolts)

    @pytest.mark.parametrize("n_points", [0, 2.5, "many"])
    def test_n_points(self, tmp_path, n_points):
        with pytest.raises(ValueError, match="n_points"):
            write_model_figures(tmp_path, n_points=n_points)

    def test_unknown_bolt_is_a_config_error(self, tmp_path):
        from estimator.exceptions import ConfigError

        with pytest.raises(ConfigError, match="M99x1"):
            write_model_figures(tmp_path, bolts=("M99x1",))
        assert list(tmp_path.iterdir()) == []
