"""``bolt-model``: the forward model's command line, called through ``main(argv)``."""

from __future__ import annotations

import json

import pytest

import estimator
from estimator.cli import bolt_model


def run(main, argv, capsys):
    code = main(argv)
    out, err = capsys.readouterr()
    return code, out, err


class TestBoltModelCli:
    def test_predict_json_matches_the_model(self, capsys):
        import estimator

        code, out, err = run(bolt_model.main, ["predict", "--bolt", "M12x140", "--tension-kN",
                                               "5", "20", "--modes", "2", "--json"], capsys)
        assert code == 0, err
        rows = json.loads(out)["predictions"]
        bolt = estimator.load_bolt("M12x140")
        assert len(rows) == 4
        assert rows[2]["frequency_hz"] == pytest.approx(bolt.frequency_hz(20e3), rel=1e-12)
        assert rows[3]["damping_ratio"] == pytest.approx(bolt.damping_ratio(20e3, 2),
                                                         rel=1e-12)

    def test_predict_table(self, capsys):
        code, out, _ = run(bolt_model.main, ["predict", "--tension-kN", "10"], capsys)
        f1 = estimator.load_bolt("M12x260").frequency_hz(10e3)  # the default bolt
        assert code == 0 and "f1_hz" in out and f"{f1:.2f}" in out

    def test_figures(self, tmp_path, capsys):
        code, out, _ = run(bolt_model.main, ["figures", "--out", str(tmp_path)], capsys)
        assert code == 0
        names = {p.name for p in tmp_path.glob("*.png")}
        assert {"fig2_eq16_vs_eq18.png", "fig4a_mode_shapes.png",
                "fig4b_mode_shapes_zoom.png"} <= names
        assert len(names) == 7

    @pytest.mark.parametrize("argv, code, text", [
        (["predict", "--tension-kN", "-5"], 1, "--tension-kN"),
        (["predict", "--modes", "0"], 1, "--modes"),
        (["predict", "--bolt", "M1"], 1, "unknown bolt"),
        (["predict", "--bolt", "M12x260", "--config", "x.yaml"], 2, "not both"),
        (["nonsense"], 2, "usage"),
    ])
    def test_errors(self, capsys, argv, code, text):
        got, out, err = run(bolt_model.main, argv, capsys)
        assert got == code and text in err and "Traceback" not in err
