"""Atomic writes keep modes, follow symlinks, work for long names and catch writers that rename."""
from __future__ import annotations

import os
import stat

import numpy as np
import pytest

from src.utils import io
from src.utils.io import atomic_path, atomic_write_text, atomic_write_with


def _mode(p):
    return stat.S_IMODE(p.stat().st_mode)


@pytest.mark.parametrize("mode", [0o600, 0o755, 0o640])
def test_rewriting_a_file_keeps_its_mode(tmp_path, mode):
    p = tmp_path / "f.json"
    p.write_text("{}")
    os.chmod(p, mode)
    atomic_write_text(p, '{"a": 1}')
    assert _mode(p) == mode and p.read_text() == '{"a": 1}'


def test_a_new_file_gets_the_umask_default(tmp_path):
    old = os.umask(0o027)
    try:
        atomic_write_text(tmp_path / "new.txt", "x")
    finally:
        os.umask(old)
    assert _mode(tmp_path / "new.txt") == 0o640


def test_reading_the_umask_does_not_change_it(monkeypatch):
    if not os.path.exists("/proc/self/status"):
        pytest.skip("no /proc")
    mask = os.umask(0o022)
    os.umask(mask)

    def no_umask(_):
        raise AssertionError("os.umask called (changes the umask for other threads meanwhile)")

    monkeypatch.setattr(io.os, "umask", no_umask)
    assert io._umask() == mask


def test_writing_to_a_symlink_writes_through_to_its_target(tmp_path):
    real = tmp_path / "real.txt"
    real.write_text("old")
    link = tmp_path / "link.txt"
    link.symlink_to(real)
    atomic_write_text(link, "new")
    assert link.is_symlink() and real.read_text() == "new"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["link.txt", "real.txt"]


def test_a_name_near_the_length_limit_works_and_keeps_its_suffix(tmp_path):
    long = tmp_path / ("a" * 245 + ".json")  # 250 bytes: a plain write works
    seen = []
    with atomic_path(long) as tmp:
        seen.append(tmp.name)
        tmp.write_text("x")
    assert long.read_text() == "x" and seen[0].startswith(".tmp-") and seen[0].endswith(".json")
    assert [p.name for p in tmp_path.iterdir()] == [long.name]


def test_a_writer_that_appends_its_own_extension_is_an_error_not_an_empty_file(tmp_path):
    q = tmp_path / "desc"
    with pytest.raises(ValueError, match=r"desc: the writer wrote to .*\.npy"):
        atomic_write_with(q, lambda tmp: np.save(tmp, np.arange(5)))
    assert list(tmp_path.iterdir()) == []  # no empty target, no stray temp file
    q.write_bytes(b"old")
    with pytest.raises(ValueError):
        atomic_write_with(q, lambda tmp: np.save(tmp, np.arange(5)))
    assert q.read_bytes() == b"old" and [p.name for p in tmp_path.iterdir()] == ["desc"]
    atomic_write_with(tmp_path / "d.npy", lambda tmp: np.save(tmp, np.arange(5)))  # with the suffix: fine
    assert np.load(tmp_path / "d.npy").tolist() == [0, 1, 2, 3, 4]
