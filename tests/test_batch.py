"""Batches of recordings (estimator.app.batch and estimator.app.results): issue 15's rules,
the tracking check, the results table and JSON, partial writes.

The recordings are SYNTHETIC taps of the M12x260 model (estimator.sim.taps, fixed seeds).
"""

from __future__ import annotations

import json
import math
import shutil
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pandas as pd
import pytest

from estimator import load_bolt
from estimator.app import batch
from estimator.app.batch import (
    SequenceResult,
    combine_measurements,
    estimate_paths,
    results_json,
    results_table,
    run_sequences,
    track_sequence,
    write_results_csv,
)
from estimator.app.pipeline import EstimateOptions, SignalEstimate
from estimator.app.results import RESULTS_COLUMNS
from estimator.app.sequences import SignalSequence, discover_sequences
from estimator.exceptions import BoltTensionError
from estimator.inference.inversion import ModalMeasurement, grid_posterior
from estimator.sim.bolt_sequences import physical_sequence
from estimator.sim.coverage import synthetic_measurement, tightening_path

ROOT = Path(__file__).resolve().parents[1]
SAMPLES = ROOT / "sample_signals" / "M12x260"
BOLT = "M12x260"
FS_HZ = 25600.0
GRID = EstimateOptions(inversion="grid", use_higher_modes=False)
TRACKED = ["tracked_tension_kN", "tracked_tension_kN_std", "filtered_tension_kN",
           "filtered_tension_kN_std"]
# An inspection round: one tap on each of five unrelated bolts, at their own tensions.
INSPECTION_KN = [12.0, 3.3, 31.0, 6.6, 22.0]
MONOTONE_KN = [3.0, 8.0, 14.0, 21.0, 29.0]
CI_SLACK_KN = 0.05
MAX_FALSE_FLAG_RATE = 0.01  # issue 15: <= 1 % of the steps of a true monotone sequence


def has_nis() -> bool:
    """True once the tracker reports per-step NIS (interface 3)."""
    from estimator.inference.tracking import TrackResult

    return {"nis", "step_status", "nis_threshold"} <= set(TrackResult.__dataclass_fields__)


needs_nis = pytest.mark.skipif(not has_nis(), reason="TrackResult has no nis/step_status yet "
                               "(interface 3)")


def write_taps(folder: Path, tensions_kn, seed: int, prefix="bolt") -> list[Path]:
    """SYNTHETIC 0.5 s taps at the given tensions, one WAV each."""
    from estimator.signal.recording import write_wav
    from estimator.sim.taps import bolt_tap

    bolt = load_bolt(BOLT)
    rng = np.random.default_rng(seed)
    folder.mkdir(parents=True, exist_ok=True)
    out = []
    for i, kn in enumerate(tensions_kn, start=1):
        tap = bolt_tap(bolt, kn * 1e3, rng=rng, fs_hz=FS_HZ, duration_s=0.5, snr_db=45.0)
        out.append(write_wav(folder / f"{prefix}_{i:03d}.wav", tap.samples, FS_HZ,
                             sample_format="int24", comment="SYNTHETIC test tap"))
    return out


@pytest.fixture(scope="module")
def inspection(tmp_path_factory) -> Path:
    folder = tmp_path_factory.mktemp("round") / "inspection"
    write_taps(folder, INSPECTION_KN, seed=15)
    return folder


@pytest.fixture(scope="module")
def tightening(tmp_path_factory) -> Path:
    folder = tmp_path_factory.mktemp("campaign") / "boltA"
    write_taps(folder, MONOTONE_KN, seed=16, prefix="step")
    return folder


class TestIssue15Rules:
    def test_inspection_folder_gives_no_tracked_values(self, inspection):
        results = estimate_paths([inspection], BOLT, options=GRID)
        table = results_table(results)
        assert list(table.columns) == RESULTS_COLUMNS
        assert (table["status"] != "error").all(), table["message"].tolist()
        assert table["sequence"].eq("").all() and table["step"].isna().all()
        assert table[TRACKED].isna().all().all() and table["tracking"].eq("").all()
        # Per-file tensions stay right: the 90 % intervals hold the truth.
        lo, hi = table["tension_kN_ci90_low"], table["tension_kN_ci90_high"]
        truth = np.array(INSPECTION_KN)
        assert np.all((lo - CI_SLACK_KN <= truth) & (truth <= hi + CI_SLACK_KN))
        assert all(r.track is None for r in results)

    def test_inspection_folder_in_csv_has_empty_cells(self, inspection, tmp_path):
        out = write_results_csv(results_table(estimate_paths([inspection], BOLT,
                                                             options=GRID)),
                                tmp_path / "r.csv")
        lines = out.read_text().splitlines()
        row = dict(zip(lines[0].split(","), lines[1].split(","), strict=True))
        assert row["sequence"] == "" and row["step"] == "" and row["tracked_tension_kN"] == ""

    def test_declared_sequence_gives_tracked_values(self, tightening, tmp_path):
        folder = tmp_path / "boltA"
        shutil.copytree(tightening, folder)
        names = sorted(p.name for p in folder.glob("*.wav"))
        (folder / "manifest.csv").write_text(
            "file,step\n" + "".join(f"{n},{i}\n" for i, n in enumerate(names, start=1)))
        results = estimate_paths([folder], BOLT, options=GRID)
        table = results_table(results)
        assert table["sequence"].eq("boltA").all()
        assert table["step"].tolist() == [1, 2, 3, 4, 5]
        assert table[TRACKED].notna().all().all()
        err = np.abs(table["tracked_tension_kN"] - MONOTONE_KN)
        assert np.all(err < 3 * table["tracked_tension_kN_std"] + 0.1)

    def test_sequences_flag_declares_the_folder(self, tightening):
        plain = results_table(estimate_paths([tightening], BOLT, options=GRID))
        declared = results_table(estimate_paths([tightening], BOLT, options=GRID,
                                                sequence=True))
        assert plain["tracked_tension_kN"].isna().all()
        assert declared["tracked_tension_kN"].notna().all()
        # The per-file numbers do not depend on the rule.
        pd.testing.assert_series_equal(plain["tension_kN_median"],
                                       declared["tension_kN_median"])

    def test_files_named_together_are_one_sequence(self, tightening):
        files = sorted(tightening.glob("*.wav"))
        results = estimate_paths(files[:3], BOLT, options=GRID)
        assert len(results) == 1 and results[0].track is not None
        table = results_table(results)
        assert table["sequence"].eq("files").all() and table["step"].tolist() == [1, 2, 3]


TAP_F_STD_HZ = 0.05  # identification std of a tap's frequency, Hz
TAP_ZETA_REL_STD = 0.05  # and of its damping ratio, relative


def fake_estimates(bolt, tensions_N, rng, name="s", one_bolt=False, others=()):
    """SYNTHETIC per-step estimates (measurement + grid posterior), no signal: taps of one
    bolt (``one_bolt``: a bolt of the type's physical population, its own E, rho, l, d,
    boundary and damping coefficients, solved with the beam model; the steps in ``others``,
    1-based, are taps of other bolts) or of unrelated bolts (an offset each)."""
    out = []
    if one_bolt:
        seq = physical_sequence(bolt, np.asarray(tensions_N, dtype=float), rng,
                                frequency_std_hz=TAP_F_STD_HZ,
                                damping_rel_std=TAP_ZETA_REL_STD)
    for k, n in enumerate(tensions_N, start=1):
        if one_bolt and k not in others:
            (m,) = seq[k - 1]
        else:
            m = synthetic_measurement(bolt, float(n), rng)
        mode = SimpleNamespace(frequency_hz=m.frequency_hz,
                               frequency_std_hz=m.frequency_std_hz,
                               damping_ratio=m.damping_ratio,
                               damping_ratio_std=m.damping_ratio_std, snr_db=40.0,
                               method="synthetic", n_hits=1, doublet=None)
        out.append(SignalEstimate(file=f"{name}_{k:02d}.wav", bolt=bolt.name, mode=mode,
                                  posterior=grid_posterior(bolt, m), measurements=(m,),
                                  step=k))
    return out


def tracked(bolt, tensions_N, rng, one_bolt=False, others=()) -> SequenceResult:
    ests = fake_estimates(bolt, tensions_N, rng, one_bolt=one_bolt, others=others)
    seq = SignalSequence("mc", [Path(e.file) for e in ests], [e.step for e in ests])
    res = SequenceResult(seq, ests)
    track_sequence(res, bolt)
    return res


class TestTrackingCheck:
    def test_no_nis_yet_leaves_the_column_empty(self, monkeypatch):
        """Until the tracker reports NIS, nothing is made up."""
        bolt = load_bolt(BOLT)
        res = tracked(bolt, np.array(MONOTONE_KN) * 1e3, np.random.default_rng(1))
        table = results_table([res])
        if not has_nis():
            assert table["tracking"].eq("").all()
        else:
            assert set(table["tracking"]) <= {"ok", "inconsistent"}

    @needs_nis
    def test_unrelated_bolts_declared_as_one_sequence_are_flagged_on_the_right_steps(self):
        bolt = load_bolt(BOLT)
        # One bolt tightened 6 -> 36 kN, with taps of two other, slack bolts (1.5 kN) at
        # steps 4 and 7.
        kn = np.array([6.0, 10.0, 14.0, 1.5, 22.0, 26.0, 1.5, 34.0, 36.0])
        res = tracked(bolt, kn * 1e3, np.random.default_rng(2), one_bolt=True, others=(4, 7))
        status = dict(zip(res.track_steps, res.track.step_status, strict=True))
        assert status[4] == "inconsistent" and status[7] == "inconsistent"
        assert [status[s] for s in (1, 2, 3)] == ["ok"] * 3
        for step in (4, 7):
            (w,) = res.step_warnings[step]
            assert w.startswith(f"step {step} (s_{step:02d}.wav)") and "NIS" in w
        table = results_table([res])
        assert table.loc[table["step"] == 4, "tracking"].item() == "inconsistent"
        data = results_json([res])
        assert data[3]["tracking"]["status"] == "inconsistent"
        assert data[3]["tracking"]["nis"] > 0
        assert any("step 4" in w for w in data[3]["warnings"])

    @needs_nis
    def test_most_steps_inconsistent_says_not_one_bolt(self):
        bolt = load_bolt(BOLT)
        kn = np.array([30.0, 2.0, 35.0, 1.0, 38.0, 1.5, 40.0, 1.0])
        res = tracked(bolt, kn * 1e3, np.random.default_rng(3))
        # Every drop (steps 2, 4, 6, 8) disagrees with a monotone track by design; the
        # gate keeps a drop out of the track, so whether a rise is flagged too is chance.
        status = np.array(res.track.step_status)
        assert np.all(status[1::2] == "inconsistent"), status
        assert np.sum(status == "inconsistent") >= len(kn) / 2
        assert any("do not look like one bolt" in w for w in res.warnings)

    @needs_nis
    @pytest.mark.slow
    def test_monotone_sequences_give_no_false_flags(self):
        """Seeded Monte Carlo: 10 true tightening sequences of one bolt each (a bolt of the
        type's physical population the calibration never saw), 10 steps each: at most 1 of
        100 steps flagged. (Before the tracker's state came from the population's factor
        form: 5 of 400 steps, 1.25 %, on one-bolt sequences.)"""
        bolt = load_bolt(BOLT)
        rng = np.random.default_rng(20261216)
        flags = steps = 0
        for _ in range(10):
            res = tracked(bolt, tightening_path(rng, 10), rng, one_bolt=True)
            flags += sum(s == "inconsistent" for s in res.track.step_status)
            steps += len(res.track.step_status)
        assert flags / steps <= MAX_FALSE_FLAG_RATE


class TestCombineMeasurements:
    def test_inverse_variance_mean(self):
        a = ModalMeasurement(mode=1, frequency_hz=900.0, frequency_std_hz=0.1,
                             damping_ratio=1e-4, damping_ratio_std=1e-5)
        b = ModalMeasurement(mode=1, frequency_hz=901.0, frequency_std_hz=0.2,
                             damping_ratio=2e-4, damping_ratio_std=2e-5)
        (c,) = combine_measurements([a, b])
        assert c.frequency_hz == pytest.approx((900 / 0.01 + 901 / 0.04) / (1 / 0.01 + 1 / 0.04))
        assert c.frequency_std_hz == pytest.approx(1 / math.sqrt(1 / 0.01 + 1 / 0.04))
        # ln zeta weighted by (zeta/std)^2 = 100 each: the geometric mean.
        assert c.damping_ratio == pytest.approx(math.sqrt(2) * 1e-4)

    def test_modes_kept_apart(self):
        ms = [ModalMeasurement(mode=k, frequency_hz=100.0 * k, frequency_std_hz=1.0)
              for k in (2, 1)]
        assert [m.mode for m in combine_measurements(ms)] == [1, 2]


class TestResults:
    def test_broken_and_missing_files_are_error_rows(self, tmp_path):
        folder = tmp_path / "A"
        folder.mkdir()
        shutil.copy(SAMPLES / "step_03.wav", folder / "a.wav")
        (folder / "b.wav").write_bytes(b"RIFF\x00\x00not a wav")
        (folder / "manifest.csv").write_text("file,step\na.wav,1\nb.wav,2\ngone.wav,3\n")
        table = results_table(estimate_paths([folder], BOLT, options=GRID))
        assert table["status"].tolist()[1:] == ["error", "error"]
        assert "b.wav" in table["message"][1] and "missing" in table["message"][2]
        assert table["tension_kN_median"][1:].isna().all()

    def test_json_one_file_is_an_object_several_a_list(self):
        one = results_json(estimate_paths([SAMPLES / "step_05.wav"], BOLT, options=GRID))
        assert isinstance(one, dict) and one["sequence"] is None and "tracking" not in one
        several = results_json(estimate_paths([SAMPLES / "step_04.wav",
                                               SAMPLES / "step_05.wav"], BOLT, options=GRID))
        assert [d["step"] for d in several] == [1, 2]
        assert all(d["sequence"] == "files" and "tracking" in d for d in several)
        json.dumps(several, allow_nan=False)  # plain JSON: no NaN, no numpy types

    def test_model_check_column(self):
        est = SignalEstimate(file="x.wav", bolt=BOLT, status="error", message="x")
        est.model_check = {"status": "inconsistent", "message": "m"}
        res = SequenceResult(SignalSequence("x", [Path("x.wav")], [None], tracked=False),
                             [est])
        assert results_table([res])["model_check"].tolist() == ["inconsistent"]

    def test_plot_names_come_from_the_recording(self, tmp_path):
        folder = tmp_path / "c" / "boltA"
        folder.mkdir(parents=True)
        for name in ("step_06.wav", "step_06.csv"):
            shutil.copy(SAMPLES / name, folder / name)
        seqs = discover_sequences([tmp_path / "c", SAMPLES / "step_06.wav"])
        paths = batch._plot_paths(seqs, tmp_path / "p")
        got = sorted(str(Path(p).relative_to(tmp_path / "p")) for p in paths.values())
        assert got == ["boltA/spectrum_step_06.csv.png", "boltA/spectrum_step_06.wav.png",
                       "spectrum_step_06.wav.png"]


class TestPartialResults:
    def test_partial_rows_written_as_they_arrive(self, inspection):
        seen = []
        seqs = discover_sequences([inspection])
        run_sequences(seqs, BOLT, options=GRID, on_partial=seen.append,
                      partial_interval_s=0.0)
        assert [len(results_table(r)) for r in seen] == [1, 2, 3, 4]

    def test_an_interrupted_batch_leaves_a_whole_csv(self, inspection, tmp_path,
                                                     monkeypatch):
        monkeypatch.setattr(batch, "PARTIAL_WRITE_INTERVAL_S", 0.0)
        out = tmp_path / "r.csv"

        def stop_after_three(it, total):
            for i, item in enumerate(it):
                if i == 3:
                    raise KeyboardInterrupt
                yield item

        with pytest.raises(KeyboardInterrupt):
            estimate_paths([inspection], BOLT, options=GRID, progress=stop_after_three,
                           partial_csv=out)
        table = pd.read_csv(out)
        assert list(table.columns) == RESULTS_COLUMNS and len(table) == 3
        assert table["status"].isin(["ok", "warning"]).all()

    def test_partial_csv_never_an_input(self, inspection):
        with pytest.raises(BoltTensionError, match="refusing to overwrite"):
            estimate_paths([inspection], BOLT, options=GRID,
                           partial_csv=sorted(inspection.glob("*.wav"))[0])


class TestSeeds:
    def test_file_rng_depends_on_seed_and_name_only(self):
        a = batch.file_rng(3, "x/step_01.wav").standard_normal(3)
        assert np.array_equal(a, batch.file_rng(3, "x/step_01.wav").standard_normal(3))
        assert not np.array_equal(a, batch.file_rng(4, "x/step_01.wav").standard_normal(3))
        assert not np.array_equal(a, batch.file_rng(3, "x/step_02.wav").standard_normal(3))
