"""Which recordings form a tightening sequence (estimator.app.sequences, issue 15)."""

from __future__ import annotations

from pathlib import Path

import pytest

from estimator.app.sequences import SignalSequence, discover_sequences, natural_key
from estimator.exceptions import BoltTensionError


def touch(folder: Path, *names: str) -> list[Path]:
    folder.mkdir(parents=True, exist_ok=True)
    out = []
    for name in names:
        (folder / name).write_bytes(b"")
        out.append(folder / name)
    return out


def names(seq: SignalSequence) -> list[str]:
    return [p.name for p in seq.files]


class TestNaturalKey:
    def test_numbers_sort_as_numbers(self):
        assert sorted(["s10", "s2", "S1"], key=natural_key) == ["S1", "s2", "s10"]


class TestFolderRules:
    def test_inspection_folder_is_independent(self, tmp_path):
        touch(tmp_path / "round", "bolt_010.wav", "bolt_002.wav", "bolt_001.wav")
        (seq,) = discover_sequences([tmp_path / "round"])
        assert not seq.tracked and seq.table_name == ""
        assert names(seq) == ["bolt_001.wav", "bolt_002.wav", "bolt_010.wav"]
        assert seq.steps == [None, None, None]

    def test_sequences_flag_declares_the_folder(self, tmp_path):
        touch(tmp_path / "boltA", "step_10.wav", "step_2.wav")
        (seq,) = discover_sequences([tmp_path / "boltA"], sequences=True)
        assert seq.tracked and seq.table_name == "boltA"
        assert names(seq) == ["step_2.wav", "step_10.wav"] and seq.steps == [1, 2]

    def test_manifest_step_column_declares_a_sequence(self, tmp_path):
        folder = tmp_path / "A"
        touch(folder, "a.wav", "b.wav", "c.wav", "d.wav")
        (folder / "manifest.csv").write_text("# comment\nfile,step\nc.wav,1\na.wav,3\n"
                                             "b.wav,2\nd.wav,2\n")
        (seq,) = discover_sequences([folder])
        assert seq.tracked
        # By step, then manifest order for repeated taps of one step.
        assert names(seq) == ["c.wav", "b.wav", "d.wav", "a.wav"]
        assert seq.steps == [1, 2, 2, 3]

    def test_manifest_without_step_is_independent(self, tmp_path):
        folder = tmp_path / "A"
        touch(folder, "a.wav", "b.wav", "extra.wav")
        (folder / "manifest.csv").write_text("file,tension_kN\nb.wav,3\na.wav,5\n"
                                             "gone.wav,1\n")
        (seq,) = discover_sequences([folder])
        assert not seq.tracked
        assert names(seq) == ["b.wav", "a.wav", "extra.wav"]
        assert [p.name for p in seq.missing] == ["gone.wav"]

    def test_bolt_column_gives_one_track_per_bolt(self, tmp_path):
        folder = tmp_path / "line"
        touch(folder, "x1.wav", "x2.wav", "y1.wav", "y2.wav", "y3.wav")
        (folder / "manifest.csv").write_text(
            "file,bolt,step\ny2.wav,Y,2\nx2.wav,X,2\nx1.wav,X,1\ny1.wav,Y,1\ny3.wav,Y,3\n")
        seqs = discover_sequences([folder])
        assert [s.name for s in seqs] == ["line/Y", "line/X"]
        assert all(s.tracked for s in seqs)
        assert names(seqs[0]) == ["y1.wav", "y2.wav", "y3.wav"]
        assert names(seqs[1]) == ["x1.wav", "x2.wav"] and seqs[1].steps == [1, 2]

    def test_sequence_column_with_sequences_flag_and_unlisted_file(self, tmp_path):
        folder = tmp_path / "line"
        touch(folder, "x1.wav", "y1.wav", "stray.wav")
        (folder / "manifest.csv").write_text("file,sequence\nx1.wav,X\ny1.wav,Y\n")
        assert not discover_sequences([folder])[0].tracked  # no step column: independent
        seqs = discover_sequences([folder], sequences=True)
        assert [(s.name, s.tracked) for s in seqs] == [("line/X", True), ("line/Y", True),
                                                      ("line", False)]
        assert names(seqs[2]) == ["stray.wav"]

    def test_nested_folders_each_follow_their_rules(self, tmp_path):
        touch(tmp_path / "c" / "boltA", "s1.wav", "s2.wav")
        (tmp_path / "c" / "boltA" / "manifest.csv").write_text("file,step\ns1.wav,1\n"
                                                               "s2.wav,2\n")
        touch(tmp_path / "c" / "inspection", "b1.wav", "b2.wav")
        seqs = discover_sequences([tmp_path / "c"])
        assert [(s.name, s.tracked, s.folder) for s in seqs] == [
            ("boltA", True, "boltA"), ("inspection", False, "inspection")]

    def test_sequences_false_turns_everything_independent(self, tmp_path):
        folder = tmp_path / "A"
        touch(folder, "a.wav", "b.wav")
        (folder / "manifest.csv").write_text("file,step\na.wav,1\nb.wav,2\n")
        (seq,) = discover_sequences([folder], sequences=False)
        assert not seq.tracked


class TestNamedFiles:
    def test_several_files_are_one_sequence_in_the_order_given(self, tmp_path):
        files = touch(tmp_path, "z.wav", "a.wav", "m.wav")
        (seq,) = discover_sequences(files)
        assert seq.tracked and seq.name == "files"
        assert names(seq) == ["z.wav", "a.wav", "m.wav"] and seq.steps == [1, 2, 3]

    def test_one_file_is_independent(self, tmp_path):
        (seq,) = discover_sequences(touch(tmp_path, "tap.wav"))
        assert not seq.tracked and seq.name == "tap" and seq.steps == [None]

    def test_sequence_false_for_named_files(self, tmp_path):
        (seq,) = discover_sequences(touch(tmp_path, "a.wav", "b.wav"), sequences=False)
        assert not seq.tracked

    def test_named_files_come_first(self, tmp_path):
        touch(tmp_path / "dir", "x.wav")
        (f,) = touch(tmp_path, "one.wav")
        seqs = discover_sequences([tmp_path / "dir", f])
        assert [s.name for s in seqs] == ["one", "dir"]


class TestErrors:
    def test_missing_path(self, tmp_path):
        with pytest.raises(BoltTensionError, match="nope.wav: no such file"):
            discover_sequences([tmp_path / "nope.wav"])

    def test_folder_without_recordings(self, tmp_path):
        touch(tmp_path, "notes.txt.bak")
        with pytest.raises(BoltTensionError, match="no recordings found"):
            discover_sequences([tmp_path])

    @pytest.mark.parametrize("text, match", [
        ("name,step\na.wav,1\n", "no 'file' column"),
        ("file,step\na.wav,first\n", r"row 2, column 'step': not a number"),
        ("file,bolt,step\na.wav,,1\n", r"row 2, column 'bolt': empty"),
    ])
    def test_bad_manifest_names_the_row_and_column(self, tmp_path, text, match):
        touch(tmp_path, "a.wav")
        (tmp_path / "manifest.csv").write_text(text)
        with pytest.raises(BoltTensionError, match=match):
            discover_sequences([tmp_path])
