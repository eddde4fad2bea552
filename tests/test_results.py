"""estimator.app.results: the results CSV table and the ``--json`` objects, on stand-ins.

The stand-ins carry fixed numbers (tensions in N, frequencies in Hz), so every cell of the
table is known; tests/test_batch.py checks the same functions on real estimates.
"""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pandas as pd

from estimator.app.results import (
    RESULTS_COLUMNS,
    model_check_status,
    results_json,
    results_table,
    tracking_of,
    write_results_csv,
)


def estimate(file, step=None, *, ok=True, tracked=None, check="ok"):
    """A stand-in for :class:`estimator.app.pipeline.SignalEstimate` with known numbers."""
    mode = SimpleNamespace(frequency_hz=897.5, frequency_std_hz=1e-4, damping_ratio=1.1e-4,
                           damping_ratio_std=math.nan)
    post = SimpleNamespace(median_N=15_000.0, mean_N=15_200.0, std_N=900.0,
                           ci90_N=(13_500.0, 16_800.0))
    out = SimpleNamespace(file=file, step=step, ok=ok, status="ok" if ok else "error",
                          message="" if ok else f"{file}: no hit found",
                          mode=mode if ok else None, posterior=post if ok else None,
                          tracked=tracked, model_check={"status": check} if ok else None)
    out.to_dict = lambda: {"file": file, "status": out.status, "tension_kN":
                           {"median": 15.0, "std": np.float64(0.9)},
                           "damping_ratio_std": math.nan, "warnings": ["w"]}
    return out


def sequence(name, estimates, *, track=None, steps=()):
    """A stand-in for :class:`estimator.app.batch.SequenceResult`."""
    return SimpleNamespace(sequence=SimpleNamespace(table_name=name), estimates=estimates,
                           track=track, track_steps=list(steps),
                           warnings_for=lambda step: [f"tracking: step {step}"])


class TestResultsTable:
    def test_columns_units_and_empty_cells(self):
        table = results_table([sequence("", [estimate("a.wav"), estimate("b.wav", ok=False)])])
        assert list(table.columns) == RESULTS_COLUMNS
        a, b = table.iloc[0], table.iloc[1]
        assert a["tension_kN_median"] == 15.0 and a["tension_kN_std"] == 0.9  # N -> kN
        assert (a["tension_kN_ci90_low"], a["tension_kN_ci90_high"]) == (13.5, 16.8)
        assert a["frequency_hz"] == 897.5
        assert pd.isna(a["damping_ratio_std"])  # NaN: an empty cell, not "nan"
        assert pd.isna(a["step"]) and a["model_check"] == "ok" and a["tracking"] == ""
        assert b["status"] == "error" and b["message"] == "b.wav: no hit found"
        assert b[["frequency_hz", "tension_kN_median"]].isna().all()
        assert b["model_check"] == ""

    def test_tracked_sequence_rows(self):
        track = SimpleNamespace(step_status=["ok", "inconsistent"], nis=[1.5, math.inf])
        tracked = {"mean": 14.9, "std": 0.2, "filtered_mean": 15.1, "filtered_std": 0.3}
        res = sequence("bolt7", [estimate("s1.wav", 1, tracked=tracked),
                                 estimate("s2.wav", 2, tracked=tracked)],
                       track=track, steps=(1, 2))
        table = results_table([res])
        assert table["step"].dtype == "Int64" and list(table["step"]) == [1, 2]
        assert list(table["tracking"]) == ["ok", "inconsistent"]
        assert list(table["tracked_tension_kN"]) == [14.9, 14.9]
        assert list(table["filtered_tension_kN_std"]) == [0.3, 0.3]
        assert tracking_of(res, res.estimates[1]) == {"status": "inconsistent", "nis": None}

    def test_csv_round_trip(self, tmp_path):
        table = results_table([sequence("", [estimate("a.wav"), estimate("b.wav", ok=False)])])
        path = write_results_csv(table, tmp_path / "out" / "results.csv")
        back = pd.read_csv(path)
        assert list(back.columns) == RESULTS_COLUMNS
        assert back.loc[0, "tension_kN_mean"] == 15.2
        assert back.loc[1, "status"] == "error" and pd.isna(back.loc[1, "tension_kN_mean"])


class TestResultsJson:
    def test_one_file_is_an_object_with_plain_json_types(self):
        out = results_json([sequence("", [estimate("a.wav")])])
        assert isinstance(out, dict) and out["sequence"] is None
        assert out["damping_ratio_std"] is None  # NaN -> null
        assert type(out["tension_kN"]["std"]) is float and "tracking" not in out

    def test_tracked_files_get_tracking_and_its_warnings(self):
        track = SimpleNamespace(step_status=["ok", "ok"], nis=[0.5, 2.0])
        res = sequence("bolt7", [estimate("s1.wav", 1), estimate("s2.wav", 2)], track=track,
                       steps=(1, 2))
        out = results_json([res])
        assert [o["tracking"] for o in out] == [{"status": "ok", "nis": 0.5},
                                              {"status": "ok", "nis": 2.0}]
        assert out[1]["warnings"] == ["w", "tracking: step 2"]
        assert out[0]["sequence"] == "bolt7"


def test_model_check_status():
    assert model_check_status(SimpleNamespace(model_check={"status": "inconsistent"})) == \
        "inconsistent"
    assert model_check_status(SimpleNamespace(model_check=None)) == ""
    assert model_check_status(SimpleNamespace()) == ""
