"""``estimate-tension`` end to end, called through ``main(argv)``."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import yaml

from estimator.cli import estimate_tension
from estimator.model.config import load_config

ROOT = Path(__file__).resolve().parents[1]
SAMPLES = ROOT / "sample_signals" / "M12x260"
TRUTH = pd.read_csv(SAMPLES / "manifest.csv", comment="#").set_index("file")
CI_SLACK_KN = 0.05  # rounding slack when comparing a 90 % interval with the truth


def run(main, argv, capsys):
    code = main(argv)
    out, err = capsys.readouterr()
    return code, out, err


def truth_kn(name):
    return float(TRUTH.loc[name, "tension_kN"])


class TestEstimateTensionOneFile:
    def test_summary_contains_the_truth(self, capsys):
        code, out, err = run(estimate_tension.main, [str(SAMPLES / "step_05.wav"), "--bolt",
                                                     "M12x260", "--inversion", "grid"], capsys)
        assert code == 0, err
        assert "tension" in out and "90 % interval" in out and "frequency" in out
        line = next(ln for ln in out.splitlines() if ln.strip().startswith("tension"))
        median = float(line.split()[1])
        assert median == pytest.approx(truth_kn("step_05.wav"), abs=0.5)

    def test_gated_higher_modes_are_said(self, capsys):
        # The shipped M12x140 validates its higher modes from 6.88 kN (calibrate-bolt
        # --cross-validate); its first sample step (about 1 kN, SYNTHETIC) uses mode 1 alone.
        short = ROOT / "sample_signals" / "M12x140"
        code, out, err = run(estimate_tension.main, [str(short / "step_01.wav"), "--bolt",
                                                     "M12x140", "--inversion", "grid"], capsys)
        assert code == 0, err
        assert "modes used: 1 (the calibration's cross-validation did not validate" in out
        code, out, err = run(estimate_tension.main, [str(short / "step_01.wav"), "--bolt",
                                                     "M12x140", "--inversion", "grid",
                                                     "--json"], capsys)
        assert "modes_not_validated" in json.loads(out)["posterior"]["flags"]

    @pytest.mark.parametrize("name", ["step_06.csv", "step_06.uff", "step_06_hammer.wav"])
    def test_json_for_every_format(self, capsys, name):
        argv = [str(SAMPLES / name), "--bolt", "M12x260", "--inversion", "grid", "--json"]
        if name.endswith("hammer.wav"):
            argv += ["--channel", "0", "--force-channel", "1"]
        code, out, err = run(estimate_tension.main, argv, capsys)
        assert code == 0, err
        data = json.loads(out)
        for key in ("file", "bolt", "frequency_hz", "frequency_std_hz", "damping_ratio",
                    "damping_ratio_std", "tension_kN", "warnings"):
            assert key in data
        lo, hi = data["tension_kN"]["ci90"]
        assert lo - CI_SLACK_KN <= truth_kn(name) <= hi + CI_SLACK_KN
        assert data["frequency_hz"] == pytest.approx(TRUTH.loc[name, "frequency_hz"],
                                                     rel=2e-4)

    def test_emcee_default(self, capsys):
        code, out, err = run(estimate_tension.main, [str(SAMPLES / "step_08.wav"), "--bolt",
                                                     "M12x260", "--json"], capsys)
        assert code == 0, err
        data = json.loads(out)
        assert data["posterior"]["method"] == "emcee"
        lo, hi = data["tension_kN"]["ci90"]
        assert lo - CI_SLACK_KN <= truth_kn("step_08.wav") <= hi + CI_SLACK_KN


class TestEstimateTensionSequences:
    def test_files_in_order_are_tracked(self, capsys):
        files = [str(SAMPLES / f"step_0{i}.wav") for i in (4, 5, 6, 7)]
        code, out, err = run(estimate_tension.main, files + ["--bolt", "M12x260", "--json",
                                                             "--inversion", "grid"], capsys)
        assert code == 0, err
        data = json.loads(out)
        assert [d["step"] for d in data] == [1, 2, 3, 4]
        for d in data:
            tracked = d["tracked_tension_kN"]
            truth = truth_kn(Path(d["file"]).name)
            assert abs(tracked["mean"] - truth) < 3 * tracked["std"] + 0.1

    def test_folder_batch_with_a_bad_file(self, tmp_path, capsys):
        folder = tmp_path / "campaign" / "boltA"
        folder.mkdir(parents=True)
        for name in ("step_02.wav", "step_04.wav", "step_07.wav"):
            shutil.copy(SAMPLES / name, folder / name)
        (folder / "step_05.wav").write_bytes(b"RIFF\x00\x00not a wav")
        out_csv = tmp_path / "results.csv"
        code, out, err = run(estimate_tension.main, [str(tmp_path / "campaign"), "--bolt",
                                                     "M12x260", "--inversion", "grid",
                                                     "--out", str(out_csv), "--quiet"], capsys)
        assert code == 0
        table = pd.read_csv(out_csv)
        for col in ("file", "step", "frequency_hz", "damping_ratio", "tension_kN_median",
                    "tension_kN_ci90_low", "tension_kN_ci90_high", "tracked_tension_kN",
                    "tracked_tension_kN_std", "status", "message"):
            assert col in table.columns
        # Natural order of names; the corrupt file reported and the run goes on.
        assert [Path(f).name for f in table["file"]] == ["step_02.wav", "step_04.wav",
                                                          "step_05.wav", "step_07.wav"]
        bad = table[table["status"] == "error"]
        assert len(bad) == 1 and "step_05.wav" in bad["message"].iloc[0]
        good = table[table["status"] != "error"]
        truth = np.array([truth_kn(Path(f).name) for f in good["file"]])
        assert np.all(good["tension_kN_ci90_low"] - CI_SLACK_KN <= truth)
        assert np.all(truth <= good["tension_kN_ci90_high"] + CI_SLACK_KN)
        # A folder without a manifest step column is not a sequence (issue 15).
        assert good["tracked_tension_kN"].isna().all() and table["sequence"].isna().all()
        assert "step_05.wav" in err and "Traceback" not in err

    def test_jobs_give_identical_results(self, tmp_path, capsys):
        folder = tmp_path / "seq"
        folder.mkdir()
        for name in ("step_01.wav", "step_03.wav", "step_09.wav"):
            shutil.copy(SAMPLES / name, folder / name)
        tables = []
        for jobs in ("1", "2"):
            out_csv = tmp_path / f"r{jobs}.csv"
            code, _, err = run(estimate_tension.main, [str(folder), "--bolt", "M12x260",
                                                       "--jobs", jobs, "--out", str(out_csv),
                                                       "--inversion", "emcee", "--quiet"],
                               capsys)
            assert code == 0, err
            tables.append(out_csv.read_text())
        assert tables[0] == tables[1]

    def test_plots(self, tmp_path, capsys):
        files = [str(SAMPLES / f"step_0{i}.wav") for i in (2, 3)]
        code, out, err = run(estimate_tension.main, files + ["--bolt", "M12x260", "--inversion",
                                                             "grid", "--plot",
                                                             str(tmp_path / "p")], capsys)
        assert code == 0, err
        names = sorted(p.name for p in (tmp_path / "p").iterdir())
        assert any(n.startswith("track_") for n in names)
        assert sum(n.startswith("spectrum_") for n in names) == 2


class TestEstimateTensionErrors:
    def test_unknown_bolt(self, capsys):
        code, out, err = run(estimate_tension.main, [str(SAMPLES / "step_05.wav"), "--bolt",
                                                     "M99"], capsys)
        assert code == 1 and "unknown bolt 'M99'" in err and "Traceback" not in err

    def test_invalid_config_names_the_field(self, tmp_path, capsys):
        data = load_config("M12x260").to_dict()
        data["boundary"]["c2"] = -1.0
        cfg = tmp_path / "bad.yaml"
        cfg.write_text(yaml.safe_dump(data))
        code, out, err = run(estimate_tension.main, [str(SAMPLES / "step_05.wav"), "--config",
                                                     str(cfg)], capsys)
        assert code == 1 and "boundary.c2" in err and str(cfg) in err
        assert len(err.strip().splitlines()) == 1

    def test_empty_folder(self, tmp_path, capsys):
        code, out, err = run(estimate_tension.main, [str(tmp_path), "--bolt", "M12x260"],
                             capsys)
        assert code == 1 and "no recordings found" in err

    def test_no_mode_in_the_band(self, tmp_path, capsys):
        from estimator.signal.recording import write_wav
        from estimator.sim.taps import tap_response

        tap = tap_response([150.0], [2e-3], [1.0], fs_hz=48000, duration_s=1.0,
                           rng=np.random.default_rng(3))
        path = write_wav(tmp_path / "foreign.wav", tap.samples, 48000)
        code, out, err = run(estimate_tension.main, [str(path), "--bolt", "M12x260"], capsys)
        assert code == 1
        assert "foreign.wav" in err and "band" in err

    def test_all_inputs_failed_exits_1_one_failed_exits_0(self, tmp_path, capsys):
        bad = tmp_path / "bad.wav"
        bad.write_bytes(b"")
        code, _, err = run(estimate_tension.main, [str(bad), "--bolt", "M12x260"], capsys)
        assert code == 1 and "bad.wav" in err
        code, _, _ = run(estimate_tension.main, [str(bad), str(SAMPLES / "step_03.wav"),
                                                 "--bolt", "M12x260", "--inversion", "grid"],
                         capsys)
        assert code == 0

    def test_usage_errors_exit_2(self, capsys):
        assert run(estimate_tension.main, [str(SAMPLES / "step_05.wav")], capsys)[0] == 2
        assert run(estimate_tension.main, [str(SAMPLES / "step_05.wav"), "--bolt", "M12x260",
                                           "--jobs", "0"], capsys)[0] == 2

    def test_never_overwrites_an_input(self, tmp_path, capsys):
        target = tmp_path / "step_03.wav"
        shutil.copy(SAMPLES / "step_03.wav", target)
        before = target.read_bytes()
        code, _, err = run(estimate_tension.main, [str(target), "--bolt", "M12x260", "--out",
                                                   str(target)], capsys)
        assert code == 1 and "refusing to overwrite" in err
        assert target.read_bytes() == before

    def test_debug_shows_the_traceback(self, tmp_path):
        with pytest.raises(Exception, match="M99"):
            estimate_tension.main([str(SAMPLES / "step_05.wav"), "--bolt", "M99", "--debug"])


class TestIssue15Cli:
    def test_help_documents_both_rules(self):
        text = " ".join(estimate_tension.build_parser().format_help().split())
        assert "several files named on the command line are one sequence" in text
        assert "only when its manifest.csv has a 'step' column, or --sequences" in text
        assert "--scheduler" in text and "shared mount" in text

    def test_inconsistent_model_check_is_printed(self):
        import io
        from types import SimpleNamespace

        out = io.StringIO()
        e = SimpleNamespace(model_check={"status": "inconsistent",
                                         "message": "frequency_2 does not fit"})
        estimate_tension._model_check_line(e, out)
        assert out.getvalue() == "  model check: frequency_2 does not fit\n"
        out = io.StringIO()
        estimate_tension._model_check_line(SimpleNamespace(model_check={"status": "ok"}), out)
        assert out.getvalue() == ""


class TestLossyDampingOption:
    """``--lossy-damping`` reaches the pipeline options; without it lossy damping stays out."""

    def test_default_leaves_lossy_damping_out(self):
        from estimator.cli.estimate_tension import _options, build_parser

        args = build_parser().parse_args(["tap.ogg", "--bolt", "M12x260"])
        assert _options(args, folders=[]).lossy_damping is False

    def test_flag_asks_for_it(self):
        from estimator.cli.estimate_tension import _options, build_parser

        args = build_parser().parse_args(["tap.ogg", "--bolt", "M12x260", "--lossy-damping"])
        opts = _options(args, folders=[])
        assert opts.lossy_damping is True and opts.use_damping is True
