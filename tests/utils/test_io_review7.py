"""Review 7: a failed output write is a one-line DataError naming the file (atomic_path), and a run's outputs
are replaced as one set (output_set): a failure or interrupt part-way keeps the previous set."""
from __future__ import annotations

import contextlib
import errno
import fnmatch
import os
import pickle
import resource
import stat
import subprocess
import sys
from pathlib import Path

import pytest

from src.utils.errors import DataError
from src.utils.io import (OutputWriteError, atomic_path, atomic_write_json, atomic_write_text, output_set,
                          temp_glob)

REPO = Path(__file__).resolve().parents[2]


@contextlib.contextmanager
def file_size_limit(nbytes: int):
    """``ulimit -f`` for this process (Python ignores SIGXFSZ: a write past it fails with EFBIG)."""
    soft, hard = resource.getrlimit(resource.RLIMIT_FSIZE)
    resource.setrlimit(resource.RLIMIT_FSIZE, (nbytes, hard))
    try:
        yield
    finally:
        resource.setrlimit(resource.RLIMIT_FSIZE, (soft, hard))


def _names(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir())


# --- bug 1: atomic_path -----------------------------------------------------------------------------

def test_a_write_past_the_file_size_limit_is_one_line_naming_the_file(tmp_path):
    out = tmp_path / "report.json"
    out.write_text("old")
    with file_size_limit(1000), pytest.raises(DataError) as e:
        atomic_write_text(out, "x" * 5000)
    assert str(e.value) == f"{out}: cannot write (File too large)"
    assert isinstance(e.value, OSError) and e.value.errno == errno.EFBIG  # callers catching OSError still do
    assert out.read_text() == "old" and _names(tmp_path) == ["report.json"]  # the temporary removed


def test_an_unwritable_folder_is_one_line_naming_the_file(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("")
    with pytest.raises(DataError, match=r"/file/sub/x\.txt: cannot write \(") as e:
        atomic_write_text(blocker / "sub" / "x.txt", "x")  # the parent cannot be created under a file
    assert "\n" not in str(e.value)


def test_an_oserror_about_another_file_inside_the_writer_passes_unchanged(tmp_path):
    with pytest.raises(FileNotFoundError), atomic_path(tmp_path / "out.txt"):
        open(tmp_path / "missing-input.txt")  # reading an input failed: not this output's write
    assert _names(tmp_path) == []


def test_output_write_error_pickles_with_its_message(tmp_path):
    e = OutputWriteError.of(tmp_path / "a.json", OSError(errno.ENOSPC, "No space left on device"))
    assert str(e) == f"{tmp_path / 'a.json'}: cannot write (No space left on device)"
    back = pickle.loads(pickle.dumps(e))
    assert str(back) == str(e) and back.path == str(tmp_path / "a.json")


def test_the_cli_prints_one_line_and_exits_2_under_ulimit_f(tmp_path):
    """``python -m src.pdr`` under ``ulimit -f``: rc 2, ``error: <file>: cannot write (File too large)``, no
    traceback, no run folder -- whether or not the numba cache is filled (with an empty one, a fresh clone, each
    compiled kernel's cache save fails under the limit too; before review 10 that was numba's ``OSError: [Errno
    27] File too large`` traceback, rc 1; tests/utils/test_numba_cache_save.py shows the save is not fatal)."""
    folder = tmp_path / "walks"
    folder.mkdir()
    for i in range(8):  # a JSON of ~14 KB, past the 8 KB limit; Hydra's own files (~4 KB) within it
        (folder / f"IPIN2023_T3_TrainingTrial01_repetition0{i}.txt").write_bytes(
            (REPO / "tests" / "fixtures" / "imu" / "ipin_excerpt.txt").read_bytes())
    run_dir = tmp_path / "hydra"

    def limit():
        resource.setrlimit(resource.RLIMIT_FSIZE, (8192, resource.getrlimit(resource.RLIMIT_FSIZE)[1]))

    p = subprocess.run([sys.executable, "-m", "src.pdr", f"recording={folder}", f"output={tmp_path / 'res'}/",
                        f"hydra.run.dir={run_dir}", "plot=false"], cwd=REPO, capture_output=True, text=True,
                       timeout=300, preexec_fn=limit)
    assert p.returncode == 2, p.stderr
    lines = [ln for ln in p.stderr.splitlines() if ln.strip()]
    assert lines == [f"error: {tmp_path / 'res' / 'pdr_folder.json'}: cannot write (File too large)"], p.stderr
    assert not run_dir.exists()
    assert not any(fnmatch.fnmatch(n, temp_glob()) for n in os.listdir(tmp_path / "res"))


# --- bug 2: output_set ------------------------------------------------------------------------------

def test_output_set_replaces_the_files_and_removes_the_stale(tmp_path):
    (tmp_path / "a.json").write_text("old a")
    (tmp_path / "b.md").write_text("old b")
    (tmp_path / "old.png").write_text("old figure")
    (tmp_path / "olddir").mkdir()
    (tmp_path / "olddir" / "x").write_text("")
    with output_set(stale=[tmp_path / "old.png", tmp_path / "olddir", tmp_path / "a.json",
                           tmp_path / "never-there"]) as stage:
        ta = stage(tmp_path / "a.json")
        assert ta.parent == tmp_path and fnmatch.fnmatch(ta.name, temp_glob(".json"))
        atomic_write_json(ta, {"a": 1})
        stage(tmp_path / "b.md").write_text("new b")
        assert (tmp_path / "a.json").read_text() == "old a"  # nothing in place changes before the end
    assert (tmp_path / "a.json").read_text().strip() == '{\n  "a": 1\n}'
    assert (tmp_path / "b.md").read_text() == "new b"
    # the stale file removed, a final kept; a folder among the stale names is the user's and stays
    assert _names(tmp_path) == ["a.json", "b.md", "olddir"] and (tmp_path / "olddir" / "x").is_file()


@pytest.mark.parametrize("exc", [KeyboardInterrupt, RuntimeError])
def test_output_set_failure_part_way_keeps_the_previous_set(tmp_path, exc):
    (tmp_path / "a.json").write_text("old a")
    (tmp_path / "b.md").write_text("old b")
    (tmp_path / "old.png").write_text("old figure")
    with pytest.raises(exc), output_set(stale=[tmp_path / "old.png"]) as stage:
        atomic_write_text(stage(tmp_path / "a.json"), "new a")
        d = stage(tmp_path / "grids")
        d.mkdir()
        (d / "g.png").write_text("")
        raise exc()
    assert _names(tmp_path) == ["a.json", "b.md", "old.png"]  # temporaries (file and folder) removed
    assert (tmp_path / "a.json").read_text() == "old a" and (tmp_path / "old.png").exists()


def test_output_set_write_failure_names_the_final_and_keeps_the_set(tmp_path):
    (tmp_path / "a.json").write_text("old a")
    (tmp_path / "b.json").write_text("old b")
    with pytest.raises(DataError) as e, file_size_limit(1000), output_set() as stage:
        atomic_write_text(stage(tmp_path / "a.json"), "small")
        atomic_write_text(stage(tmp_path / "b.json"), "x" * 5000)
    assert str(e.value) == f"{tmp_path / 'b.json'}: cannot write (File too large)"  # not the temporary's name
    assert (tmp_path / "a.json").read_text() == "old a" and _names(tmp_path) == ["a.json", "b.json"]


def test_output_set_folder_output_replaces_the_old_folder(tmp_path):
    g = tmp_path / "grids"
    g.mkdir()
    (g / "old.png").write_text("")
    with output_set() as stage:
        t = stage(g)
        t.mkdir()
        (t / "new.png").write_text("")
        assert (g / "old.png").exists()
    assert _names(g) == ["new.png"] and _names(tmp_path) == ["grids"]


def test_output_set_a_file_onto_a_folder_replaces_nothing(tmp_path):
    (tmp_path / "a.json").write_text("old a")
    (tmp_path / "b.png").mkdir()
    with pytest.raises(DataError, match=r"b\.png: is a folder"), output_set() as stage:
        stage(tmp_path / "a.json").write_text("new a")
        stage(tmp_path / "b.png").write_text("png")
    assert (tmp_path / "a.json").read_text() == "old a" and _names(tmp_path) == ["a.json", "b.png"]


def test_output_set_an_unwritten_stage_replaces_nothing(tmp_path):
    (tmp_path / "a.json").write_text("old a")
    with pytest.raises(RuntimeError, match=r"b\.md: staged output was not written"), output_set() as stage:
        stage(tmp_path / "a.json").write_text("new a")
        stage(tmp_path / "b.md")
    assert (tmp_path / "a.json").read_text() == "old a" and _names(tmp_path) == ["a.json"]


def test_output_set_keeps_modes_and_writes_through_links(tmp_path):
    real = tmp_path / "real.json"
    real.write_text("old")
    os.chmod(real, 0o600)
    (tmp_path / "link.json").symlink_to(real)
    with output_set(stale=[tmp_path / "link.json"]) as stage:
        atomic_write_text(stage(tmp_path / "link.json"), "new")
        atomic_write_text(stage(tmp_path / "sub" / "fresh.txt"), "x")  # the folder is created
    assert (tmp_path / "link.json").is_symlink() and real.read_text() == "new"
    assert stat.S_IMODE(real.stat().st_mode) == 0o600
    mask = os.umask(0)
    os.umask(mask)
    assert stat.S_IMODE((tmp_path / "sub" / "fresh.txt").stat().st_mode) == 0o666 & ~mask
