"""Review 8, the config surface: the entry points' true/false options go through ``check_bool`` (``x=no`` is an
error, not a non-empty, i.e. true, string), their numeric options are checked before any work,
``hydra.job.chdir=true`` is refused, ``src.data.synthetic`` writes its default city where ``data=synthetic`` reads
it (also under ``PDR_VPR_ROOT``), and ``src.localize recording=`` refuses a ``ckpt_path`` it would ignore.

Every case runs the entry point in-process (:func:`tests.reliability._cli.run_cli`) and stops before any work."""
from __future__ import annotations

from pathlib import Path

import pytest

from tests.conftest import CONF
from tests.reliability._cli import assert_one_line_error, run_cli


def _err(module: str, args: list[str], tmp_path: Path, capsys, expect: str) -> str:
    run = tmp_path / "run"
    code, err = run_cli(module, [*args, f"hydra.run.dir={run}"], tmp_path, capsys)
    line = assert_one_line_error(code, err, expect)
    assert not run.exists(), "a refused run leaves no run folder"
    return line


# ------------------------------------------------------------------------------------ src.pdr ----

@pytest.mark.parametrize("arg, expect", [
    ("allow_gaps=no", "allow_gaps='no': expected true or false"),
    ("plot=off", "plot='off': expected true or false"),
    ("closed_loop=no", "closed_loop='no': expected true or false"),
    ("fs=abc", "fs='abc': expected a finite number > 0"),
    ("fs=0", "fs=0: expected a finite number > 0"),
    ("max_gap_s=-1", "max_gap_s=-1: expected a finite number > 0"),
    ("max_gap_s=0", "max_gap_s=0: expected a finite number > 0"),
])
def test_pdr_options_are_checked_before_the_recording_loads(tmp_path, capsys, arg, expect):
    _err("src.pdr", [f"recording={tmp_path / 'nowhere.txt'}", arg], tmp_path, capsys, expect)


# --------------------------------------------------------------------------- src.pdr.crossval ----

@pytest.mark.parametrize("arg, expect", [
    ("nested=no", "nested='no': expected true or false"),
    ("limit=abc", "limit='abc': expected an integer >= 0"),
    ("limit=-2", "limit=-2: expected an integer >= 0"),      # it cut the grid's last two candidates
    ("declination=abc", "declination='abc': expected a finite number"),
    ("hde_axis=abc", "hde_axis='abc': expected a finite number"),
])
def test_crossval_options_are_checked_before_the_logs_load(tmp_path, capsys, arg, expect):
    _err("src.pdr.crossval", [f"folder={tmp_path / 'no_logs'}", arg], tmp_path, capsys, expect)


def test_crossval_nested_no_does_not_pass_the_max_worse_rule(tmp_path, capsys):
    _err("src.pdr.crossval", [f"folder={tmp_path / 'no_logs'}", "nested=no", "max_worse=1.0"], tmp_path, capsys,
         "nested='no'")


def test_crossval_hde_axis_null_is_accepted(tmp_path, capsys):
    code, err = run_cli("src.pdr.crossval", [f"folder={tmp_path / 'no_logs'}", "hde_axis=null", "limit=1",
                                             f"hydra.run.dir={tmp_path / 'run'}"], tmp_path, capsys)
    line = assert_one_line_error(code, err, "no_logs")   # past the option checks: the folder is what is wrong
    assert line.endswith("no_logs: not a folder") and "expected" not in line


# ------------------------------------------------------------------------------- src.localize ----

WALK = ["vpr=model"]   # no ckpt_path: without the flag check the walk would stop on "vpr=model needs ckpt_path"


@pytest.mark.parametrize("flag", ["plots", "tensorboard", "compare_white", "oracle"])
@pytest.mark.parametrize("mode", ["walks", "semireal", "measured", "recorded"])
def test_localize_flags_are_checked_in_every_mode(tmp_path, capsys, flag, mode):
    rec = f"recording={tmp_path / 'r.txt'}"
    args = {"walks": WALK, "semireal": [rec], "measured": [rec, "candidates=measured"],
            "recorded": [rec, f"photos={tmp_path / 'p'}", f"database={tmp_path / 'db'}"]}[mode]
    _err("src.localize", [*args, f"{flag}=no"], tmp_path, capsys, f"{flag}='no': expected true or false")


@pytest.mark.parametrize("module", ["src.localize", "src.fusion"])
@pytest.mark.parametrize("key", ["ckpt_path", "measured_retrievals"])
def test_a_recording_with_simulated_candidates_refuses_what_it_would_ignore(tmp_path, capsys, module, key):
    """``recording=LOG ckpt_path=CKPT`` (candidates=simulated, the default) printed the simulator's table and
    never read the checkpoint, not even to see that it exists."""
    line = _err(module, [f"recording={tmp_path / 'r.txt'}", f"{key}=/nonexistent/model.ckpt"], tmp_path, capsys,
                f"{key}=/nonexistent/model.ckpt: not used with recording= and candidates=simulated")
    assert "candidates=measured" in line


def test_candidates_measured_still_reads_ckpt_path(tmp_path, capsys):
    code, err = run_cli("src.localize", [f"recording={tmp_path / 'r.txt'}", "candidates=measured",
                                         "ckpt_path=/nonexistent/model.ckpt", f"hydra.run.dir={tmp_path / 'run'}"],
                        tmp_path, capsys)
    line = assert_one_line_error(code, err, "recording not found")   # the measured mode's own first check
    assert "not used" not in line


# ------------------------------------------------------------------- src.export, src.evaluate, src.demo ----

@pytest.mark.parametrize("arg, expect", [("check=no", "check='no': expected true or false"),
                                         ("fuse_dilations=no", "fuse_dilations='no': expected true or false")])
def test_export_flags(tmp_path, capsys, arg, expect):
    code, err = run_cli("src.export", ["ckpt_path=/nonexistent/model.ckpt", arg], tmp_path, capsys)
    assert_one_line_error(code, err, expect)


def test_evaluate_log_tensorboard_no(tmp_path, capsys):
    _err("src.evaluate", ["ckpt_path=/nonexistent/model.ckpt", "log_tensorboard=no"], tmp_path, capsys,
         "log_tensorboard='no': expected true or false")


@pytest.mark.parametrize("arg, expect", [("+localize_stage=no", "localize_stage='no': expected true or false"),
                                         ("+localize_walks=abc", "localize_walks='abc': expected an integer >= 1")])
def test_demo_options_are_checked_before_the_training(tmp_path, capsys, arg, expect):
    # trainer.max_epochs=abc: without these checks the training's own validation stops it (nothing renders)
    _err("src.demo", [arg, "trainer.max_epochs=abc", f"paths.root_dir={tmp_path}"], tmp_path, capsys, expect)


# --------------------------------------------------------------------------- hydra.job.chdir ----

def test_chdir_true_is_refused_and_leaves_no_run_folder(tmp_path, capsys):
    """With chdir, ``${cwd:}`` (paths.root_dir) resolved to the run folder: the city re-rendered there, relative
    inputs "not found". Refused in cli_errors, the one place every entry point passes through."""
    line = _err("src.pdr", ["recording=rel/walk.txt", "hydra.job.chdir=true"], tmp_path, capsys,
                "hydra.job.chdir=true is not supported")
    assert "recording" not in line.split("supported")[0]


def test_chdir_true_with_run_dir_dot_keeps_the_working_folder(tmp_path, capsys):
    """src.data.synthetic / src.export run in ``.`` (hydra.run.dir: .): the refusal removes nothing there."""
    (tmp_path / "keep.txt").write_text("x")
    code, err = run_cli("src.data.synthetic", ["preset=tiny", "hydra.job.chdir=true"], tmp_path, capsys)
    assert_one_line_error(code, err, "hydra.job.chdir=true is not supported")
    assert (tmp_path / "keep.txt").read_text() == "x" and not (tmp_path / "data").exists()


# ------------------------------------------------------------------- PDR_VPR_ROOT, src.data.synthetic ----

def test_synthetic_cli_writes_the_city_under_pdr_vpr_root_where_data_synthetic_reads_it(tmp_path, capsys,
                                                                                         monkeypatch):
    from hydra import compose, initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra

    from src.data.synthetic import read_manifest
    from tests.data.test_synthetic_settings import SMALLER

    cwd, root = tmp_path / "cwd", tmp_path / "root"
    cwd.mkdir()
    monkeypatch.setenv("PDR_VPR_ROOT", str(root))
    knobs = [f"{k}={v}" for k, v in SMALLER.items()]
    code, err = run_cli("src.data.synthetic", ["preset=tiny", "workers=1", "progress=false", *knobs], cwd, capsys)
    assert code == 0, err
    assert not (cwd / "data").exists()
    GlobalHydra.instance().clear()
    overrides = "{" + ",".join(f"{k}:{v}" for k, v in SMALLER.items()) + "}"
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        cfg = compose(config_name="train", overrides=["data.preset=tiny", f"++data.overrides={overrides}"])
    GlobalHydra.instance().clear()
    reads = Path(str(cfg.data.root))
    assert reads.parent == root / "data" / "synthetic"
    assert read_manifest(reads)["config"]["db_yaws"] == SMALLER["db_yaws"]   # the city the CLI wrote


def test_synthetic_cli_paths_data_dir_moves_the_default_city(tmp_path, capsys):
    from src.data.synthetic import read_manifest
    from src.data.synthetic.naming import city_dir
    from tests.data.test_synthetic_settings import SMALLER

    knobs = [f"{k}={v}" for k, v in SMALLER.items()]
    code, err = run_cli("src.data.synthetic", ["preset=tiny", "workers=1", "progress=false",
                                               f"paths.data_dir={tmp_path / 'elsewhere'}", *knobs], tmp_path, capsys)
    assert code == 0, err
    city = Path(city_dir(str(tmp_path / "elsewhere" / "synthetic"), "tiny", 0, SMALLER))
    assert read_manifest(city)["config"]["db_yaws"] == SMALLER["db_yaws"]
    assert not (tmp_path / "data").exists()
