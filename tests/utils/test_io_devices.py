"""An output path that exists and is no regular file -- a device such as /dev/null, a FIFO, a folder -- is
refused with one line naming it (atomic_path's rename would replace the node with a regular file; it once
replaced /dev/null). Only private nodes under tmp_path are used: never a real device path."""
from __future__ import annotations

import os
import stat
from pathlib import Path

import pytest

from src.utils.errors import DataError
from src.utils.io import atomic_path, atomic_write_json, atomic_write_text, special_file_kind
from src.utils.validate import check_writable, check_writable_dir


@pytest.fixture
def fifo(tmp_path: Path) -> Path:
    p = tmp_path / "pipe"
    os.mkfifo(p)
    return p


@pytest.fixture
def null_copy(tmp_path: Path) -> Path:
    """A private character device with /dev/null's numbers (c 1 3), if this user may create one."""
    p = tmp_path / "mynull"
    try:
        os.mknod(p, stat.S_IFCHR | 0o666, os.makedev(1, 3))
    except (PermissionError, OSError) as exc:
        pytest.skip(f"cannot create a device node here ({exc})")
    return p


def _is_fifo(p: Path) -> bool:
    return stat.S_ISFIFO(os.lstat(p).st_mode)


def test_atomic_write_refuses_a_fifo_and_leaves_it(fifo):
    with pytest.raises(DataError, match=r"pipe: not a regular file \(a FIFO\): give a file path") as err:
        atomic_write_text(fifo, "x")
    assert "\n" not in str(err.value)
    assert _is_fifo(fifo)
    assert [p.name for p in fifo.parent.iterdir()] == ["pipe"]  # no temporary left behind


def test_atomic_write_refuses_a_character_device_and_leaves_it(null_copy):
    with pytest.raises(DataError, match=r"mynull: not a regular file \(a character device\)"):
        atomic_write_json(null_copy, {"a": 1})
    assert stat.S_ISCHR(os.lstat(null_copy).st_mode)
    assert [p.name for p in null_copy.parent.iterdir()] == ["mynull"]


def test_a_symlink_to_a_fifo_is_refused_too(fifo, tmp_path):
    link = tmp_path / "out.json"
    link.symlink_to(fifo)
    with pytest.raises(DataError, match=r"not a regular file \(a FIFO\)"):
        atomic_write_text(link, "x")
    assert link.is_symlink() and _is_fifo(fifo)


def test_atomic_path_refuses_a_folder_before_the_writer_runs(tmp_path):
    (tmp_path / "d").mkdir()
    ran = []
    with pytest.raises(DataError, match="is a folder, expected a file path"):
        with atomic_path(tmp_path / "d") as tmp:
            ran.append(tmp)
    assert not ran and (tmp_path / "d").is_dir()


def test_a_node_created_while_writing_is_not_replaced(tmp_path):
    target = tmp_path / "late"
    with pytest.raises(DataError, match=r"not a regular file \(a FIFO\)"):
        with atomic_path(target) as tmp:
            tmp.write_text("x")
            os.mkfifo(target)
    assert _is_fifo(target)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["late"]


def test_regular_files_and_new_paths_are_still_written(tmp_path):
    atomic_write_text(tmp_path / "new" / "a.txt", "one")
    atomic_write_text(tmp_path / "new" / "a.txt", "two")
    assert (tmp_path / "new" / "a.txt").read_text() == "two"
    assert special_file_kind(tmp_path / "new" / "a.txt") is None and special_file_kind(tmp_path / "nope") is None


def test_check_writable_names_the_option_and_the_node(fifo, tmp_path):
    with pytest.raises(DataError, match=r"pipe: output: not a regular file \(a FIFO\): give a file path"):
        check_writable(fifo, "output")
    with pytest.raises(DataError, match="output is a folder, expected a file path"):
        check_writable(tmp_path, "output")
    assert check_writable(tmp_path / "ok.json", "output") == tmp_path / "ok.json"
    with pytest.raises(DataError, match="output is a FIFO, expected a folder"):
        check_writable_dir(fifo, "output")
    (tmp_path / "f.txt").write_text("x")
    with pytest.raises(DataError, match="output is a file, expected a folder"):
        check_writable_dir(tmp_path / "f.txt", "output")


def test_check_writable_refuses_a_character_device(null_copy):
    with pytest.raises(DataError, match=r"out: not a regular file \(a character device\)"):
        check_writable(null_copy, "out")
    assert stat.S_ISCHR(os.lstat(null_copy).st_mode)
