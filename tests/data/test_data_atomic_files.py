"""posehmm._files: atomic writes used by the data writers and the animation writer."""

import os

import pytest

from posehmm._files import atomic_path, atomic_write, atomic_write_text, default_file_mode
from posehmm.data import read_asf, write_asf
from posehmm.data.synthetic import cmu_like_skeleton


def test_atomic_write_text_newline_mode_and_parents(tmp_path):
    p = atomic_write_text(tmp_path / "a" / "b" / "x.txt", "one\ntwo\n")
    assert p == tmp_path / "a" / "b" / "x.txt"
    assert p.read_bytes() == b"one\ntwo\n"
    assert (p.stat().st_mode & 0o777) == default_file_mode()
    atomic_write_text(p, "caf\u00e9\n", newline="\r\n")
    assert p.read_bytes() == "caf\u00e9\r\n".encode()
    assert os.listdir(p.parent) == ["x.txt"]


def test_atomic_write_error_keeps_the_old_file(tmp_path):
    p = atomic_write(tmp_path / "x.bin", lambda f: f.write(b"old"))

    def fail(f):
        f.write(b"half")
        raise RuntimeError("boom")

    with pytest.raises(RuntimeError, match="boom"):
        atomic_write(p, fail)
    assert p.read_bytes() == b"old" and os.listdir(tmp_path) == ["x.bin"]


def test_atomic_path_renames_on_success_and_removes_on_error(tmp_path):
    out = tmp_path / "sub" / "fig.png"
    with atomic_path(out) as tmp:
        assert tmp.parent == out.parent and tmp.suffix == ".png" and tmp != out
        assert (tmp.stat().st_mode & 0o777) == default_file_mode()
        tmp.write_bytes(b"new")
    assert out.read_bytes() == b"new"
    with pytest.raises(RuntimeError):
        with atomic_path(out) as tmp:
            tmp.write_bytes(b"half")
            raise RuntimeError
    assert out.read_bytes() == b"new" and os.listdir(out.parent) == ["fig.png"]


def test_data_writers_write_atomically(tmp_path):
    sk = cmu_like_skeleton()
    p = write_asf(tmp_path / "new" / "s.asf", sk)
    assert read_asf(p) == sk and b"\r\n" not in p.read_bytes()
    assert os.listdir(p.parent) == ["s.asf"]
