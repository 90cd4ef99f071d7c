"""Paths that cannot be looked up, and what ``output=`` means in ``src.pdr``'s single-file mode.

* A path part over 255 bytes (ENAMETOOLONG) or a symlink loop (ELOOP), as an input or an output, is one line
  ``error: <path>: [<key>: ]cannot use this path (<strerror>)`` and exit 2 (before: an OSError traceback, rc 1,
  in every entry point: the stat helpers caught only FileNotFoundError / NotADirectoryError).
* ``src.pdr recording=<file> output=newdir/`` writes ``newdir/pdr.json`` (before: a JSON *file* named
  ``newdir``), and ``output='~/x.json'`` writes ``$HOME/x.json`` (before: ``./~/x.json``), as folder mode does.
"""
from __future__ import annotations

import errno
import os
from pathlib import Path

import pytest

from src.utils.errors import DataError
from src.utils.io import OutputWriteError, atomic_write_text, output_set, special_file_kind
from src.utils.validate import check_writable, check_writable_dir, checkpoint_info

REPO = Path(__file__).resolve().parents[2]
TOO_LONG = "(File name too long)"
LOOP = "(Too many levels of symbolic links)"


@pytest.fixture
def long_name(tmp_path) -> Path:
    return tmp_path / ("y" * 260)


@pytest.fixture
def loop(tmp_path) -> Path:
    p = tmp_path / "loop.json"
    p.symlink_to("loop.json")
    return p


# ------------------------------------------------------------------------------ (A) the stat helpers ----

def test_stat_helpers_name_the_path_and_the_reason(long_name, loop, tmp_path):
    from src.utils.io import UnusablePathError, is_folder, stat_path

    for p, why in ((long_name, TOO_LONG), (long_name / "x.json", TOO_LONG), (loop, LOOP)):
        for call in (lambda: special_file_kind(p), lambda: stat_path(p), lambda: is_folder(p, "recording")):
            with pytest.raises(UnusablePathError) as e:
                call()
            assert str(e.value).startswith(f"{p}: ") and str(e.value).endswith(f"cannot use this path {why}")
            assert "\n" not in str(e.value) and e.value.errno in (errno.ENAMETOOLONG, errno.ELOOP)
    with pytest.raises(DataError, match=r"recording: cannot use this path \(File name too long\)$"):
        is_folder(long_name, "recording")
    assert stat_path(tmp_path / "missing") is None and stat_path(tmp_path / "missing" / "x") is None
    assert is_folder(tmp_path) and not is_folder(tmp_path / "missing")


def test_output_checks_refuse_them_in_one_line(long_name, loop):
    for p, why in ((long_name.with_suffix(".json"), TOO_LONG), (long_name / "a.json", TOO_LONG), (loop, LOOP)):
        with pytest.raises(DataError) as e:
            check_writable(p, "output")
        assert str(e.value) == f"{p}: output: cannot use this path {why}"
    for p, why in ((long_name, TOO_LONG), (long_name / "sub", TOO_LONG), (loop, LOOP)):
        with pytest.raises(DataError) as e:
            check_writable_dir(p, "output")
        assert str(e.value) == f"{p}: output: cannot use this path {why}"


def test_a_checkpoint_path_that_cannot_be_looked_up_is_one_line(long_name, loop):
    for p, why in ((long_name.with_suffix(".ckpt"), TOO_LONG), (loop, LOOP)):
        with pytest.raises(DataError) as e:
            checkpoint_info(p)
        assert str(e.value) == f"{p}: ckpt_path: cannot use this path {why}"


def test_the_writers_report_them_as_a_failed_write(long_name, loop, tmp_path):
    for p, why in ((long_name, TOO_LONG), (loop, LOOP)):
        with pytest.raises(OutputWriteError) as e:
            atomic_write_text(p, "x")
        assert str(e.value) == f"{p}: cannot write {why}" and isinstance(e.value, OSError)
    with pytest.raises(OutputWriteError, match=r"cannot write \(File name too long\)$"), output_set() as stage:
        stage(long_name)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["loop.json"]  # nothing written, no temporary


def test_cli_errors_turns_an_unchecked_lookup_into_one_line_and_exit_2(long_name, capsys):
    """The net for code that looks a path up without a check first (an input folder's listing)."""
    from src.utils.runtime import cli_errors

    @cli_errors
    def app():
        os.listdir(long_name)

    with pytest.raises(SystemExit) as e:
        app()
    assert e.value.code == 2
    assert capsys.readouterr().err.splitlines() == [f"error: {long_name}: cannot use this path {TOO_LONG}"]

    @cli_errors
    def other():
        raise PermissionError(errno.EACCES, "Permission denied", str(long_name))

    with pytest.raises(PermissionError):  # only the two "this name cannot be used" errors are caught
        other()


# --------------------------------------------------------------------------------- src.pdr, in-process ----

def _pdr_cfg(monkeypatch, tmp_path: Path, *overrides: str):
    """``src.pdr``'s config as the CLI composes it (HydraConfig restored after the test)."""
    from hydra.core.hydra_config import HydraConfig

    from tests.conftest import compose_cfg

    monkeypatch.setattr(HydraConfig.instance(), "cfg", HydraConfig.instance().cfg)  # undone at teardown
    return compose_cfg("pdr", [*overrides, "hydra.mode=RUN"], tmp_path)


def _walk(tmp_path: Path) -> Path:
    from tests.pdr.test_pdr_cli import _phyphox_walk

    return _phyphox_walk(tmp_path / "walks" / "w")


def test_pdr_refuses_long_and_looping_paths_before_the_run(monkeypatch, tmp_path, long_name, loop, capsys):
    from src.pdr.job import run

    walk = _walk(tmp_path)
    for overrides, msg in (([f"recording={long_name}.csv"],
                            f"{long_name}.csv: recording: cannot use this path {TOO_LONG}"),
                           ([f"recording={walk}", f"output={loop}"], f"{loop}: output: cannot use this path {LOOP}"),
                           ([f"recording={walk}", f"output={long_name}.json"],
                            f"{long_name}.json: output: cannot use this path {TOO_LONG}"),
                           ([f"recording={walk.parent}", f"output={long_name}"],
                            f"{long_name}: output: cannot use this path {TOO_LONG}")):
        with pytest.raises(DataError) as e:
            run(_pdr_cfg(monkeypatch, tmp_path, *overrides, "plot=false"))
        assert str(e.value) == msg
    assert "steps" not in capsys.readouterr().out  # refused before any PDR ran


def test_pdr_single_file_output_ending_in_a_slash_is_a_folder(monkeypatch, tmp_path):
    from src.pdr.job import run

    walk = _walk(tmp_path)
    for out in (tmp_path / "newdir", tmp_path / "deep" / "er"):
        rep = run(_pdr_cfg(monkeypatch, tmp_path, f"recording={walk}", f"output={out}/", "plot=false"))
        assert rep["json"] == str(out / "pdr.json")
        assert out.is_dir() and (out / "pdr.json").is_file(), list(tmp_path.iterdir())
    rep = run(_pdr_cfg(monkeypatch, tmp_path, f"recording={walk}", f"output={tmp_path / 'newdir'}/"))  # a plot too
    assert rep["plot"] == str(tmp_path / "newdir" / "pdr_trajectory.png")
    (tmp_path / "afile").write_text("x")
    with pytest.raises(DataError, match=r"afile is a file, not a folder"):   # "afile/": a folder, not that file
        run(_pdr_cfg(monkeypatch, tmp_path, f"recording={walk}", f"output={tmp_path / 'afile'}/", "plot=false"))
    assert (tmp_path / "afile").read_text() == "x"


def test_pdr_expands_the_tilde_in_both_modes(monkeypatch, tmp_path):
    from src.pdr.job import run

    walk = _walk(tmp_path)
    home = tmp_path / "home"
    home.mkdir()
    monkeypatch.setenv("HOME", str(home))
    monkeypatch.chdir(tmp_path)
    rep = run(_pdr_cfg(monkeypatch, tmp_path, f"recording={walk}", "output='~/x.json'", "plot=false"))
    assert rep["json"] == str(home / "x.json") and (home / "x.json").is_file()
    rep = run(_pdr_cfg(monkeypatch, tmp_path, f"recording={walk}", "output='~/d/'", "plot=false"))
    assert rep["json"] == str(home / "d" / "pdr.json")
    rep = run(_pdr_cfg(monkeypatch, tmp_path, f"recording={walk.parent}", "output='~/pf/'", "plot=false"))
    assert rep["json"] == str(home / "pf" / "pdr_folder.json")
    assert not (tmp_path / "~").exists()  # never a folder literally named ~
