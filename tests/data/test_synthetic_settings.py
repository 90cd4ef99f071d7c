"""The synthetic city's settings: types and ranges checked up front (one error naming the setting), the
CLI's runner options and default root, and prepare()'s checks of its output folder."""
from __future__ import annotations

import math
from pathlib import Path

import pytest

from src.data.synthetic import make_config, prepare, preset_config, read_manifest
from src.data.synthetic.config import preset_names
from src.data.synthetic.naming import city_dir
from src.utils.errors import DataError

# a smaller tiny (about 1 s a generation)
SMALLER = {"db_yaws": 3, "image_width": 48, "image_height": 36, "places_train_per_class": 1,
           "places_val_per_class": 1, "queries_train": 8, "queries_val": 6, "queries_test": 6}
NAN, INF = float("nan"), float("inf")


def test_every_preset_validates():
    for name in preset_names():
        assert make_config(name, 0)["preset"] == name


@pytest.mark.parametrize("knob, value", [
    ("eye_height", NAN), ("eye_height", -3.0), ("eye_height", 0.0), ("view_distance", -5.0),
    ("n_landmarks", -1), ("places_train_per_class", -2), ("places_val_per_class", -1),
    ("jpeg_quality", 500), ("jpeg_quality", 0), ("block_max", INF), ("query_offset_max", INF),
    ("tree_spacing", 0.0), ("lamp_spacing", -1.0), ("db_yaw_jitter_deg", -1.0),
    ("query_pitch_jitter_deg", -1.0), ("query_height_jitter", -1.0), ("query_fov_jitter_deg", -0.5),
    ("exposure_jitter", -0.1), ("white_balance_jitter", NAN), ("blur_sigma_max", -1.0), ("occluder_max", -1),
    ("noise", {"day": NAN, "sunset": 3.0, "night": 7.0}), ("noise", {"day": -1.0, "sunset": 3.0, "night": 7.0}),
    ("condition_mix", {"day": INF}),
])
def test_out_of_range_settings_are_refused_naming_the_setting(knob, value):
    with pytest.raises(ValueError, match=f"synthetic-city .*{knob}"):
        make_config("tiny", 0, {knob: value})


def test_a_query_fov_must_stay_in_range():
    """A query's fov is fov_deg + U(-1, 1) * query_fov_jitter_deg: both ends are checked, not fov_deg alone."""
    with pytest.raises(ValueError, match="query_fov_jitter_deg"):
        make_config("tiny", 0, {"fov_deg": 10.0, "query_fov_jitter_deg": 15.0})
    with pytest.raises(ValueError, match="query_fov_jitter_deg"):
        make_config("tiny", 0, {"fov_deg": 160.0, "query_fov_jitter_deg": 10.0})
    make_config("tiny", 0, {"fov_deg": 11.0, "query_fov_jitter_deg": 10.0})   # 1 .. 21 degrees: fine


@pytest.mark.parametrize("value", [20.7, True, "abc", INF, NAN, "2.5", [3]])
def test_integer_settings_take_whole_numbers_only(value):
    with pytest.raises(ValueError, match=r"synthetic-city option 'queries_train'=.*: expected a whole number"):
        make_config("tiny", 0, {"queries_train": value})


def test_whole_numbers_are_taken_as_integers():
    assert make_config("tiny", 0, {"queries_train": 20.0, "db_yaws": "3"})["queries_train"] == 20
    assert make_config("tiny", 0, {"db_yaws": "3"})["db_yaws"] == 3
    with pytest.raises(ValueError, match="'db_yaws'=2.9: expected a whole number"):
        make_config("tiny", 0, {"db_yaws": 2.9})
    with pytest.raises(ValueError, match="'block_max'='wide': expected a finite number"):
        make_config("tiny", 0, {"block_max": "wide"})
    with pytest.raises(ValueError, match="'noise.day'='x': expected a finite number"):
        make_config("tiny", 0, {"noise": {"day": "x", "sunset": 3.0, "night": 7.0}})
    with pytest.raises(ValueError, match="seed"):
        make_config("tiny", -1)
    with pytest.raises(ValueError, match="'seed'=0.5"):
        make_config("tiny", 0.5)


def test_city_dir_names_a_folder_for_any_override():
    """The ${city_dir:...} resolver hashes a value the city rejects as given (the city's generation then
    names it), whatever the error: `+data.overrides.queries_train=inf` is no traceback while composing."""
    for bad in ({"queries_train": INF}, {"tree_spacing": 0.0}, {"queries_train": "abc"}):
        name = Path(city_dir("d", "tiny", 0, bad)).name
        assert name.startswith("tiny_seed0_") and len(name) == len("tiny_seed0_") + 8


def test_stale_temp_folders_of_another_root_are_kept(tmp_path):
    """The clean-up of a killed run's temp folders globs the root's name literally: `city[1]` is not `city1`."""
    other = tmp_path / ".city1.tmp-123-abcdef12"
    other.mkdir()
    (other / "keep").write_text("x")
    mine = tmp_path / ".city[1].tmp-123-abcdef12"
    mine.mkdir()
    prepare(tmp_path / "city[1]", preset="tiny", seed=0, overrides=SMALLER, progress=False)
    assert (other / "keep").is_file()
    assert not mine.exists()


def test_a_root_that_cannot_be_created_is_a_data_error(tmp_path):
    (tmp_path / "file").write_text("x")
    with pytest.raises(DataError, match="root: cannot create it"):
        prepare(tmp_path / "file" / "city", preset="tiny", seed=0, overrides=SMALLER, progress=False)


# ------------------------------------------------------------------------------------------ CLI ----

def _cli(args, cwd, capsys):
    from tests.reliability._cli import run_cli

    return run_cli("src.data.synthetic", [*args, "progress=false"], cwd, capsys)


def test_cli_default_root_is_named_after_the_settings(tmp_path, capsys):
    """Without root=, the CLI writes the folder data=synthetic uses for the same settings, so a city with
    other knobs gets its own <preset>_seed<seed>_<hash> folder instead of the shipped preset's."""
    knobs = [f"{k}={v}" for k, v in SMALLER.items()]
    code, err = _cli(["preset=tiny", *knobs], tmp_path, capsys)
    assert code == 0, err
    want = tmp_path / city_dir("data/synthetic", "tiny", 0, SMALLER)
    assert want.name != "tiny_seed0" and read_manifest(want)["config"]["db_yaws"] == SMALLER["db_yaws"]
    assert not (tmp_path / "data" / "synthetic" / "tiny_seed0").exists()


def test_cli_bad_runner_options_and_settings_are_one_line_errors(tmp_path, capsys):
    from tests.reliability._cli import assert_one_line_error, run_cli

    root = tmp_path / "c"
    (tmp_path / "file").write_text("x")
    for args, expect in ((["force=no"], "force='no': expected true or false"),
                         (["progress=1"], "progress=1: expected true or false"),
                         (["seed=-1"], "seed=-1"),
                         (["queries_train=inf"], "'queries_train'=inf: expected a whole number"),
                         (["queries_train=20.7"], "'queries_train'=20.7: expected a whole number"),
                         (["tree_spacing=0"], "tree_spacing must be > 0"),
                         ([f"root={tmp_path / 'file' / 'city'}"], "root: cannot create it")):
        code, err = run_cli("src.data.synthetic", [f"root={root}", "preset=tiny", *args], tmp_path, capsys)
        assert_one_line_error(code, err, expect)
    assert not root.exists()


def test_cli_error_for_a_city_with_other_settings_gives_the_cli_options(tmp_path, capsys):
    root = tmp_path / "c"
    prepare(root, preset="tiny", seed=0, overrides=SMALLER, progress=False)
    code, err = _cli([f"root={root}", "preset=tiny", *(f"{k}={v}" for k, v in SMALLER.items()), "db_spacing=30"],
                     tmp_path, capsys)
    assert code == 2 and "generated with other settings (differing: db_spacing)" in err, err
    assert "root=" in err and "force=true" in err
    assert "data.root" not in err and "+data.prepare" not in err
    assert math.isclose(read_manifest(root)["config"]["db_spacing"], preset_config("tiny")["db_spacing"])
