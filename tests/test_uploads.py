"""estimator.service.uploads: names, content-addressed saving and checked zip extraction.

Each hostile archive is built in the test (zipfile), so what it holds is known exactly.
"""

from __future__ import annotations

import hashlib
import io
import stat
import zipfile

import pytest

from estimator.exceptions import BoltTensionError
from estimator.service.uploads import (
    TooLargeError,
    UploadError,
    display_name,
    extract_zip,
    is_zip,
    recording_ext,
    remove_tree,
    save_stream,
)

LIMITS = {"max_members": 10, "max_total_bytes": 10_000}


def make_zip(path, members):
    """Write ``members`` ({name: bytes}) to a zip at ``path``."""
    with zipfile.ZipFile(path, "w") as zf:
        for name, data in members.items():
            zf.writestr(name, data)
    return path


@pytest.mark.parametrize(("raw", "expected"), [
    ("a.wav", "a.wav"), ("C:\\x\\y.wav", "y.wav"), ("../../y.wav", "y.wav"),
    ("", "upload"), (None, "upload"), ("..", "upload"), ("a\x00b\x1f.wav", "ab.wav"),
    ("x" * 300 + ".wav", ("x" * 300 + ".wav")[-200:]),
])
def test_display_name(raw, expected):
    assert display_name(raw) == expected


def test_recording_ext():
    assert recording_ext("A.WAV") == ".wav" and recording_ext("b.uff") == ".uff"
    assert recording_ext("evil.exe") == ".bin" and recording_ext("noext") == ".bin"


class TestSaveStream:
    def test_content_addressed(self, tmp_path):
        data = b"RIFF" + bytes(range(256)) * 10
        up = save_stream(io.BytesIO(data), tmp_path, tmp_path, name="tap.wav",
                         max_bytes=10_000)
        sha = hashlib.sha256(data).hexdigest()
        assert (up.sha256, up.size_bytes, up.ext, up.name) == (sha, len(data), ".wav", "tap.wav")
        assert up.path == str(tmp_path / f"{sha}.wav")
        assert (tmp_path / f"{sha}.wav").read_bytes() == data
        assert not list(tmp_path.glob("*.part"))

    def test_over_the_limit_leaves_nothing(self, tmp_path):
        with pytest.raises(TooLargeError, match="big.wav: file is over the size limit"):
            save_stream(io.BytesIO(b"x" * 2001), tmp_path, tmp_path, name="big.wav",
                        max_bytes=2000)
        assert list(tmp_path.iterdir()) == []


class TestZip:
    def test_extracts_a_campaign_folder(self, tmp_path):
        path = make_zip(tmp_path / "c.zip", {"run/a.wav": b"aa", "run/sub/b.csv": b"bbb",
                                              "run/empty/": b""})
        assert is_zip(path) and not is_zip(__file__)
        n = extract_zip(path, tmp_path / "out", archive="c.zip", **LIMITS)
        assert n == 2
        assert (tmp_path / "out" / "run" / "a.wav").read_bytes() == b"aa"
        assert (tmp_path / "out" / "run" / "sub" / "b.csv").read_bytes() == b"bbb"
        remove_tree(tmp_path / "out")
        assert not (tmp_path / "out").exists()
        remove_tree(tmp_path / "out")  # a missing folder is not an error

    @pytest.mark.parametrize(("members", "message"), [
        ({"../evil.wav": b"x"}, "escapes the archive folder"),
        ({"/abs.wav": b"x"}, "escapes the archive folder"),
        ({"C:/win.wav": b"x"}, "escapes the archive folder"),
        ({"dir/": b""}, "holds no files"),
    ])
    def test_refused_archives(self, tmp_path, members, message):
        path = make_zip(tmp_path / "bad.zip", members)
        with pytest.raises(UploadError, match=message):
            extract_zip(path, tmp_path / "out", archive="bad.zip", **LIMITS)
        assert not list(tmp_path.glob("out/**/*.wav"))  # checked before anything is written

    def test_link_member_is_refused(self, tmp_path):
        info = zipfile.ZipInfo("link.wav")
        info.external_attr = (stat.S_IFLNK | 0o777) << 16
        path = tmp_path / "l.zip"
        with zipfile.ZipFile(path, "w") as zf:
            zf.writestr(info, "/etc/passwd")
        with pytest.raises(UploadError, match="is a link"):
            extract_zip(path, tmp_path / "out", archive="l.zip", **LIMITS)

    def test_limits(self, tmp_path):
        many = make_zip(tmp_path / "m.zip", {f"{i}.wav": b"x" for i in range(11)})
        with pytest.raises(TooLargeError, match="11 entries, more than the limit of 10"):
            extract_zip(many, tmp_path / "o1", archive="m.zip", **LIMITS)
        big = make_zip(tmp_path / "b.zip", {"a.wav": b"0" * 10_001})
        with pytest.raises(TooLargeError, match="uncompressed, more than the limit"):
            extract_zip(big, tmp_path / "o2", archive="b.zip", **LIMITS)

    def test_not_a_zip(self, tmp_path):
        path = tmp_path / "x.zip"
        path.write_bytes(b"PK\x03\x04 but not really")
        with pytest.raises(UploadError, match="not a readable zip archive") as info:
            extract_zip(path, tmp_path / "out", archive="x.zip", **LIMITS)
        assert isinstance(info.value, BoltTensionError) and isinstance(info.value, ValueError)
