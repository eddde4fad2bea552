"""estimator.atomic: outputs appear whole or not at all, with normal permissions, and never
over an input."""

from __future__ import annotations

import os
import stat
import threading

import pytest

from estimator.atomic import atomic_path, guard_not_input, write_bytes_atomic, write_text_atomic
from estimator.exceptions import ArgumentError, BoltTensionError, CalibrationError


def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def _mode(path) -> int:
    return stat.S_IMODE(os.stat(path).st_mode)


class TestAtomicPath:
    def test_renames_onto_target(self, tmp_path):
        target = tmp_path / "out.txt"
        with atomic_path(target) as tmp:
            assert tmp.parent == tmp_path and tmp != target
            assert tmp.name.startswith(".out.txt.") and tmp.suffix == ".tmp"
            tmp.write_text("complete")
            assert not target.exists()  # nothing visible before the block ends
        assert target.read_text() == "complete"
        assert [p.name for p in tmp_path.iterdir()] == ["out.txt"]

    def test_replaces_existing_file_whole(self, tmp_path):
        target = tmp_path / "out.txt"
        target.write_text("old result")
        with atomic_path(target) as tmp:
            tmp.write_text("new")
            assert target.read_text() == "old result"  # readers see the old one meanwhile
        assert target.read_text() == "new"

    def test_exception_leaves_no_partial_file(self, tmp_path):
        target = tmp_path / "out.txt"
        with pytest.raises(RuntimeError, match="crash"):
            with atomic_path(target) as tmp:
                tmp.write_text("half of it")
                raise RuntimeError("crash mid-write")
        assert list(tmp_path.iterdir()) == []

    def test_exception_keeps_the_old_file(self, tmp_path):
        target = tmp_path / "out.txt"
        target.write_text("old result")
        with pytest.raises(RuntimeError):
            with atomic_path(target) as tmp:
                tmp.write_text("half")
                raise RuntimeError("crash")
        assert target.read_text() == "old result"
        assert [p.name for p in tmp_path.iterdir()] == ["out.txt"]

    def test_creates_parent_folders(self, tmp_path):
        target = tmp_path / "a" / "b" / "out.txt"
        write_text_atomic(target, "x")
        assert target.read_text() == "x"

    def test_new_file_gets_umask_permissions(self, tmp_path):
        # mkstemp makes 0600; the result must be what open(target, "w") would give.
        target = write_text_atomic(tmp_path / "out.txt", "x")
        assert _mode(target) == 0o666 & ~_umask()
        plain = tmp_path / "plain.txt"
        plain.write_text("x")
        assert _mode(target) == _mode(plain)

    def test_existing_file_keeps_its_permissions(self, tmp_path):
        target = tmp_path / "out.txt"
        target.write_text("old")
        os.chmod(target, 0o640)
        write_text_atomic(target, "new")
        assert _mode(target) == 0o640

    def test_target_is_a_folder(self, tmp_path):
        (tmp_path / "out").mkdir()
        with pytest.raises(OSError):
            write_text_atomic(tmp_path / "out", "x")
        assert [p.name for p in tmp_path.iterdir()] == ["out"]  # temporary removed

    def test_concurrent_writers_never_mix(self, tmp_path):
        # Each writer's content arrives whole; the last rename wins.
        target = tmp_path / "out.txt"
        texts = [str(i) * 10_000 for i in range(8)]
        threads = [threading.Thread(target=write_text_atomic, args=(target, t))
                   for t in texts]
        for th in threads:
            th.start()
        for th in threads:
            th.join()
        assert target.read_text() in texts
        assert [p.name for p in tmp_path.iterdir()] == ["out.txt"]


class TestWriteHelpers:
    def test_text_is_utf8(self, tmp_path):
        path = write_text_atomic(tmp_path / "t.txt", "tension 12.5 kN ± 0.3, ζ")
        assert path == tmp_path / "t.txt"
        assert path.read_bytes() == "tension 12.5 kN ± 0.3, ζ".encode()

    def test_bytes(self, tmp_path):
        data = bytes(range(256))
        path = write_bytes_atomic(tmp_path / "b.bin", data)
        assert path.read_bytes() == data

    def test_accepts_str_paths(self, tmp_path):
        path = write_text_atomic(str(tmp_path / "s.txt"), "x")
        assert path.read_text() == "x"


class TestGuardNotInput:
    def test_output_distinct_from_inputs(self, tmp_path):
        (tmp_path / "in.wav").write_bytes(b"")
        guard_not_input(tmp_path / "out.csv", [tmp_path / "in.wav"])  # no error

    def test_refuses_an_input(self, tmp_path):
        src = tmp_path / "in.csv"
        src.write_text("data")
        with pytest.raises(ArgumentError, match="in.csv: refusing to overwrite an input"):
            guard_not_input(src, [tmp_path / "other.wav", src])
        assert src.read_text() == "data"

    def test_error_is_a_value_error_and_a_project_error(self, tmp_path):
        src = tmp_path / "in.csv"
        with pytest.raises(ValueError):
            guard_not_input(src, [src])
        with pytest.raises(BoltTensionError):
            guard_not_input(src, [src])

    def test_same_file_by_another_spelling(self, tmp_path):
        src = tmp_path / "in.csv"
        src.write_text("data")
        (tmp_path / "sub").mkdir()
        with pytest.raises(ArgumentError, match="refusing"):
            guard_not_input(tmp_path / "sub" / ".." / "in.csv", [src])

    def test_symlink_to_an_input(self, tmp_path):
        src = tmp_path / "in.csv"
        src.write_text("data")
        link = tmp_path / "link.csv"
        link.symlink_to(src)
        with pytest.raises(ArgumentError, match="refusing"):
            guard_not_input(link, [src])

    def test_hard_link_to_an_input(self, tmp_path):
        src = tmp_path / "in.csv"
        src.write_text("data")
        link = tmp_path / "hard.csv"
        os.link(src, link)
        with pytest.raises(ArgumentError, match="refusing"):
            guard_not_input(link, [src])

    def test_custom_error_class(self, tmp_path):
        src = tmp_path / "in.csv"
        with pytest.raises(CalibrationError, match="refusing"):
            guard_not_input(src, [src], error=CalibrationError)

    def test_no_inputs(self, tmp_path):
        guard_not_input(tmp_path / "out.csv", [])
