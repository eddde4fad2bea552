"""Tests of calibration.data: training CSVs (modes 1-3, gaps, bolts) and recordings folders."""

from __future__ import annotations

import numpy as np
import pytest
from calibration_cases import bare_config

from calibration.data import TrainingData, load_training_data, read_training_csv
from calibration.fit import CalibrationProblem, calibrate, free_parameters
from estimator.exceptions import CalibrationError
from estimator.model.bolt import BoltModel
from estimator.model.config import load_config


@pytest.fixture(scope="module")
def base_config():
    return bare_config()


def _write(tmp_path, text, name="train.csv"):
    path = tmp_path / name
    path.write_text(text)
    return path


GOOD = ("# comment line\ntension_kN,frequency_hz,damping_ratio,test\n"
        "1.0,800,2e-3,1\n5.0,860,3e-4,1\n20,910,1.2e-4,2\n")


class TestReadTrainingCsv:
    def test_basic(self, tmp_path):
        data = read_training_csv(_write(tmp_path, GOOD))
        assert data.n_points == 3
        assert np.allclose(data.tension_N, [1e3, 5e3, 20e3])
        assert data.tests == ["1", "2"]
        assert len(data.sha256) == 64
        assert list(data.to_pandas().columns)[:3] == ["tension_kN", "frequency_hz",
                                                      "damping_ratio"]

    def test_shipped_sets(self):
        for name in ("M12x260", "M12x140"):
            cfg = load_config(name)
            data = read_training_csv(cfg.resolve(f"training/{name}.csv"))
            assert data.n_points == 80 and len(data.tests) >= 5  # 5 bolts x 16 levels
            assert data.modes_present(3, 2) == [1, 2, 3]
            assert np.all(np.isfinite(data.frequencies_hz))
            assert data.tension_N.min() <= 0.6e3 and data.tension_N.max() >= 39e3
            assert "SYNTHETIC" in cfg.resolve(f"training/{name}.csv").read_text()[:80]

    def test_higher_modes_with_gaps(self, tmp_path):
        text = ("tension_kN,frequency_hz,damping_ratio,frequency_2_hz,frequency_3_hz,"
                "damping_ratio_2,test\n"
                "1.0,800,2e-3,1700,,3e-3,A\n5.0,860,3e-4,,3100,,A\n20,910,1.2e-4,2300,4500,"
                "1e-4,B\n")
        data = read_training_csv(_write(tmp_path, text))
        f = data.frequencies_hz
        assert f.shape == (3, 3)
        np.testing.assert_array_equal(f[:, 1], [1700, np.nan, 2300])
        np.testing.assert_array_equal(f[:, 2], [np.nan, 3100, 4500])
        np.testing.assert_array_equal(data.damping(2), [3e-3, np.nan, 1e-4])
        assert np.all(np.isnan(data.damping(3)))  # column absent
        assert data.tests == ["A", "B"]
        assert data.modes_present(1, 1) == [1, 2, 3]
        assert data.modes_present(3, 1) == [1]  # 2 rows of each higher mode only
        assert data.modes_present(2, 2) == [1, 2, 3]
        table = data.to_pandas()
        assert list(table.columns)[:5] == ["tension_kN", "frequency_hz", "damping_ratio",
                                           "frequency_2_hz", "damping_ratio_2"]

    def test_bad_higher_mode_cell_names_row_and_column(self, tmp_path):
        text = ("tension_kN,frequency_hz,damping_ratio,frequency_2_hz\n"
                "1.0,800,2e-3,1700\n5.0,860,3e-4,-5\n")
        with pytest.raises(CalibrationError, match=r"train\.csv: row 3: column "
                                                   "'frequency_2_hz'.*must be > 0"):
            read_training_csv(_write(tmp_path, text))
        text = text.replace("-5", "x")
        with pytest.raises(CalibrationError, match=r"row 3: column 'frequency_2_hz': 'x'"):
            read_training_csv(_write(tmp_path, text))

    def test_from_arrays_2d(self):
        f = np.array([[800.0, 1700.0, np.nan], [860.0, np.nan, 3100.0]])
        data = TrainingData.from_arrays([1e3, 5e3], f, [2e-3, 3e-4], test=["1", "2"])
        np.testing.assert_array_equal(data.frequency_2_hz, [1700.0, np.nan])
        np.testing.assert_array_equal(data.frequency_3_hz, [np.nan, 3100.0])
        assert data.where() == "<training data>" and data.row(1) == 2

    def test_missing_column(self, tmp_path):
        path = _write(tmp_path, "tension_kN,frequency_hz\n1,800\n")
        with pytest.raises(CalibrationError, match=r"train\.csv: row 1: missing column "
                                                   "'damping_ratio'"):
            read_training_csv(path)

    def test_non_numeric(self, tmp_path):
        path = _write(tmp_path, GOOD.replace("860", "abc"))
        with pytest.raises(CalibrationError, match=r"train\.csv: row 4: column 'frequency_hz'"
                                                   ": 'abc' is not a number"):
            read_training_csv(path)

    def test_negative_tension(self, tmp_path):
        path = _write(tmp_path, GOOD.replace("20,910", "-20,910"))
        with pytest.raises(CalibrationError, match=r"row 5: column 'tension_kN'.*negative"):
            read_training_csv(path)

    def test_nonpositive_damping(self, tmp_path):
        path = _write(tmp_path, GOOD.replace("3e-4", "0"))
        with pytest.raises(CalibrationError, match=r"row 4: column 'damping_ratio'"):
            read_training_csv(path)

    def test_same_tension(self, tmp_path):
        path = _write(tmp_path, "tension_kN,frequency_hz,damping_ratio\n5,800,1e-3\n"
                                "5,801,1e-3\n")
        with pytest.raises(CalibrationError, match=r"train\.csv: column 'tension_kN': every "
                                                   "tension is the same"):
            read_training_csv(path)

    def test_too_few_points(self, tmp_path, base_config):
        data = read_training_csv(_write(tmp_path, GOOD))
        with pytest.raises(CalibrationError, match=r"train\.csv: 3 data rows but 7 free"):
            calibrate(base_config, data)

    def test_zero_tension_in_fit(self, tmp_path, base_config):
        text = GOOD + "0,700,3e-3,2\n" + "".join(f"{t},900,1e-4,2\n" for t in range(21, 27))
        data = read_training_csv(_write(tmp_path, text))
        with pytest.raises(CalibrationError, match=r"row 6: column 'tension_kN': tension 0"):
            CalibrationProblem(base_config, data, free_parameters(base_config))

    def test_missing_file(self, tmp_path):
        with pytest.raises(CalibrationError, match="not found"):
            load_training_data(tmp_path / "nope.csv")

    def test_folder_without_manifest(self, tmp_path, base_config):
        with pytest.raises(CalibrationError, match="manifest.csv"):
            load_training_data(tmp_path, BoltModel(base_config))


class TestReadTrainingFolder:
    @pytest.mark.slow
    def test_folder_of_recordings_through_the_signal_pipeline(self, tmp_path):
        # SYNTHETIC taps of a known bolt at known tensions, written as WAV files with a
        # manifest, are read back through identification to the training data.
        from calibration.data import read_training_folder
        from estimator.signal.recording import write_wav
        from estimator.sim.taps import bolt_tap

        model = BoltModel(load_config("M12x260"))
        rng = np.random.default_rng(8)
        tensions_kn = [1.0, 4.0, 9.0, 16.0, 25.0, 36.0]
        lines = ["file,tension_kN"]
        for i, t in enumerate(tensions_kn):
            tap = bolt_tap(model, t * 1e3, rng=rng)
            write_wav(tmp_path / f"t{i}.wav", tap.samples, tap.fs_hz, sample_format="int24")
            lines.append(f"t{i}.wav,{t}")
        (tmp_path / "manifest.csv").write_text("\n".join(lines) + "\n")
        data = read_training_folder(tmp_path, model)
        np.testing.assert_allclose(data.tension_N, np.array(tensions_kn) * 1e3)
        truth = model.modes(data.tension_N, 1)
        np.testing.assert_allclose(data.frequency_hz, truth.frequency_hz[0], rtol=1e-5)
        np.testing.assert_allclose(data.damping_ratio, truth.damping_ratio[0], rtol=0.02)
        # modes 2 and 3 identified where they ring below 0.45 fs, mapped by frequency ratio
        truth3 = model.modes(data.tension_N, 3)
        ok = np.isfinite(data.frequency_2_hz)
        assert ok.sum() >= 4
        np.testing.assert_allclose(data.frequency_2_hz[ok], truth3.frequency_hz[1][ok],
                                   rtol=5e-4)
