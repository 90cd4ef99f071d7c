"""Bad input to ``python -m src.localize`` gets one clear line; a walk's row depends only on its own seed;
a reused output folder never mixes old and new results."""
from __future__ import annotations

import json
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from src.utils.errors import DataError
from tests.conftest import compose_cfg

WALK = ["walk=short", "walk.length_m=120"]


def _walk_cfg(tmp_path, tiny_city, extra):
    return compose_cfg("localize", WALK + [f"data.root={tiny_city}"] + extra, tmp_path)


# ------------------------------------------------------------------------------ simulated walks
def test_walk_row_depends_only_on_its_own_seed(tmp_path, tiny_city):
    """Walk seed 1 as the second walk of ``walk.seed=0 walks=2`` == run alone as ``walk.seed=1 walks=1``."""
    from src.localization.cli import run_walks

    base = ["vpr=simulated", "plots=false", "tensorboard=false"]
    two = run_walks(_walk_cfg(tmp_path / "a", tiny_city, base + ["walk.seed=0", "walks=2"]))
    one = run_walks(_walk_cfg(tmp_path / "b", tiny_city, base + ["walk.seed=1", "walks=1"]))
    assert two["seeds"] == [0, 1] and one["seeds"] == [1]
    a, b = two["per_seed"][1], one["per_seed"][0]
    assert a["seed"] == b["seed"] == 1
    assert a["methods"] == b["methods"] and a["recall"] == b["recall"] and a["ges"] == b["ges"]


def test_observer_for_seed_keeps_the_first_walk():
    from src.localization.ablation import observer_for_seed
    from src.localization.observer import OracleVPR

    obs = OracleVPR(seed=0)
    assert observer_for_seed(obs, 0).seed == 0 and observer_for_seed(obs, 3).seed == 3 and obs.seed == 0
    model_like = object()
    assert observer_for_seed(model_like, 5) is model_like   # no seed (the model): as is


def test_mistyped_method_base_is_rejected(tmp_path, tiny_city):
    from src.fusion.kalman import FusionConfig
    from src.localization.cli import run_walks
    from src.localization.methods import method_config
    from src.localization.recorded import _method_config

    for fn in (method_config, _method_config):
        with pytest.raises(DataError, match="base must be 'paper' or 'fusion', got 'fusoin'"):
            fn(FusionConfig(), {"base": "fusoin"})
    with pytest.raises(DataError, match="not a FusionConfig setting"):
        method_config(FusionConfig(), {"base": "paper", "mdoe": "ges"}, "x")
    assert method_config(FusionConfig(filter="kf"), {"base": "fusion"}) is None
    with pytest.raises(DataError, match=r"methods\.bad: base must be"):
        run_walks(_walk_cfg(tmp_path, tiny_city, ["vpr=oracle", "walks=1", "+methods.bad={base: fusoin}"]))


@pytest.mark.parametrize("over, match", [
    ("pdr.declination_deg=3.5", r"pdr\.declination_deg=3\.5: the simulated walk's phone defines it as -8\.6"),
    ("pdr.forward_axis=[0,1,1]", r"pdr\.forward_axis"),
    ("pdr.heading_mode=initial", r"pdr\.heading_mode='initial'.*'absolute'"),
    ("pdr.heading_mode=bogus", r"pdr\.heading_mode='bogus'"),
    ("pdr.forward_axis=[0,0]", r"pdr\.forward_axis"),
])
def test_pdr_settings_the_walk_defines_are_not_overwritten(tmp_path, tiny_city, over, match):
    from src.localization.cli import run_walks

    with pytest.raises(DataError, match=match) as ei:
        run_walks(_walk_cfg(tmp_path, tiny_city, ["vpr=oracle", "walks=1", over]))
    assert "\n" not in str(ei.value)


def test_pdr_settings_equal_to_the_walks_are_accepted():
    from src.localization.methods import walk_pdr_settings
    from src.localization.walk import WalkConfig, walk_pdr_overrides

    need = walk_pdr_overrides(WalkConfig())
    d = walk_pdr_settings({"declination_deg": -8.6, "forward_axis": [0, 0, -1], "heading_mode": "absolute",
                           "weinberg_k": 0.5}, need)
    assert d["declination_deg"] == -8.6 and d["weinberg_k"] == 0.5
    d = walk_pdr_settings({"declination_deg": 0.0, "forward_axis": [0.0, 1.0, 0.0], "heading_mode": "auto"}, need)
    assert d == need   # PDRConfig's defaults (what conf/pdr composes when not set): the walk's values


def test_walk_region_and_condition_errors_name_the_key(tmp_path, tiny_city):
    from src.localization.cli import run_walks

    with pytest.raises(DataError, match=r"walk\.region='tst' is not a district.*valid: .*test") as ei:
        run_walks(_walk_cfg(tmp_path, tiny_city, ["vpr=oracle", "walks=1", "walk.region=tst"]))
    assert "\n" not in str(ei.value)
    with pytest.raises(DataError, match=r"^walk: .*condition must be day\|sunset\|night\|mixed, got 'dusk'") as ei:
        run_walks(_walk_cfg(tmp_path, tiny_city, ["vpr=oracle", "walks=1", "walk.condition=dusk"]))
    assert "\n" not in str(ei.value)


@pytest.mark.parametrize("times, match", [([10.0, 1000.0], "1000 s lies outside the walk"),
                                          ([-5.0], "-5 s lies outside the walk"),
                                          (["ten"], "'ten' is not a time"),
                                          ([float("nan")], "nan is not a time")])
def test_listed_beacon_times_outside_the_walk(tiny_city, times, match):
    from src.data.synthetic import load_city
    from src.localization.walk import WalkConfig, simulate_walk

    city = load_city(tiny_city)
    cfg = WalkConfig(seed=0, length_m=60, park=False, lakeside=False, beacons={"mode": "list", "times": times})
    with pytest.raises(DataError, match=r"walk\.beacons\.times: " + match):
        simulate_walk(city, cfg)
    ok = simulate_walk(city, WalkConfig(seed=0, length_m=60, park=False, lakeside=False,
                                        beacons={"mode": "list", "times": [0, 10.0]}))
    assert [round(b.t, 2) for b in ok.beacons] == [0.0, 10.0]


def test_reused_walk_output_folder_drops_old_figures_and_events(tmp_path, tiny_city):
    from src.localization.cli import run_walks

    out = tmp_path / "out"
    run_walks(_walk_cfg(tmp_path, tiny_city, ["vpr=oracle", "walks=1", f"output={out}"]))
    assert (out / "trajectories.png").is_file() and list((out / "tensorboard").glob("events.out.tfevents.*"))
    mine = out / "notes.txt"
    mine.write_text("the user's own file")
    run_walks(_walk_cfg(tmp_path, tiny_city, ["vpr=oracle", "walks=1", f"output={out}", "plots=false",
                                              "tensorboard=false"]))
    assert not (out / "trajectories.png").exists() and not (out / "error_cdf.png").exists()
    assert not (out / "tensorboard").exists()
    assert (out / "localize.json").is_file() and mine.read_text() == "the user's own file"
    assert "trajectory_png" not in json.loads((out / "localize.json").read_text())["files"]


# ------------------------------------------------------------------------------ recorded walk
def _recording(duration: float = 30.0, fs: float = 50.0):
    from src.imu.recording import Recording

    t = np.arange(0, duration, 1 / fs)
    n = len(t)
    acc = np.c_[np.zeros(n), np.zeros(n), 9.81 + 2.0 * np.sin(2 * np.pi * 1.8 * t) * (t > 3)]
    return Recording(t=t, fs=fs, acc=acc, gyr=np.zeros((n, 3)), mag=np.tile([0.0, 20.0, -40.0], (n, 1)),
                     name="steps in place")


@pytest.fixture
def fake_chain(monkeypatch, tmp_path):
    """The recorded-walk chain with its file readers and retrieval replaced (PDR and fusion are real):
    a 30 s recording, 4 photos at 8/14/20/26 s, a database of 10 places."""
    import src.data.folders as folders
    import src.imu.loader as loader
    import src.localization.recorded as recorded
    import src.retrieval.folder_search as fs

    rec = _recording()
    db_xy = np.c_[np.arange(10.0) * 3.0, np.zeros(10)]
    db = SimpleNamespace(root=tmp_path / "db", xy=db_xy, names=[f"d{i}.jpg" for i in range(10)],
                         has_position=np.ones(10, bool), summary=lambda what: f"{what}: 10 images",
                         __len__=None)
    photos = SimpleNamespace(root=tmp_path / "photos", names=[f"p{i}.jpg" for i in range(4)],
                             paths=[str(tmp_path / f"p{i}.jpg") for i in range(4)])

    class _Folder(SimpleNamespace):
        def __len__(self):
            return len(self.names)

    db, photos = _Folder(**{k: v for k, v in vars(db).items() if k != "__len__"}), _Folder(**vars(photos))
    monkeypatch.setattr(loader, "load_recording", lambda path, format="auto": rec)
    monkeypatch.setattr(folders, "load_folder", lambda path, *a, what="", **k: db if what == "database" else photos)
    monkeypatch.setattr(folders, "to_local", lambda *a, **k: None)
    monkeypatch.setattr(recorded, "photo_times", lambda names, paths, cfg: np.array([8.0, 14.0, 20.0, 26.0]))
    monkeypatch.setattr(fs, "open_database", lambda *a, **k: SimpleNamespace(info={}, kind="exact"))
    monkeypatch.setattr(fs, "extract", lambda model, paths, *a, **k: (np.zeros((len(paths), 4), np.float32),
                                                                      np.ones(len(paths), bool)))
    monkeypatch.setattr(fs, "search_topk", lambda dbi, q, ok, k, dev=None: (
        np.tile(np.arange(k, dtype=np.int64), (len(ok), 1)), np.zeros((len(ok), k), np.float32)))
    return rec


def _run_recorded(tmp_path, out=None, plots=False, **over):
    from src.fusion.kalman import FusionConfig
    from src.localization.recorded import RecordedConfig, localize_recorded

    cfg = RecordedConfig(**{"start_xy": [0.0, 0.0], **over})
    return localize_recorded("rec.txt", "photos", "db", None, cfg, FusionConfig(), {}, None, out, plots=plots,
                             progress=False)


def test_recorded_chain_runs_with_fakes(fake_chain, tmp_path):
    truth = tmp_path / "truth.csv"
    truth.write_text("t,east,north\n5,0,0\n20,1,0\n")
    rep = _run_recorded(tmp_path, truth=str(truth))
    assert rep["methods"]["MDR-PDR"]["steps"] > 0 and "p75_m" in rep["methods"]["MDR-PDR"]


def test_recorded_truth_without_points_after_the_start(fake_chain, tmp_path):
    truth = tmp_path / "truth_early.csv"
    truth.write_text("t,east,north\n1,0,0\n2,1,0\n")
    with pytest.raises(DataError, match=r"truth_early\.csv: no truth point at or after the start t=5\.0 s"):
        _run_recorded(tmp_path, truth=str(truth), start_t=5.0)
    empty = tmp_path / "truth_empty.csv"
    empty.write_text("t,east,north\n")
    with pytest.raises(DataError, match=r"truth_empty\.csv: no truth point at or after the start t=0\.0 s"):
        _run_recorded(tmp_path, truth=str(empty))


@pytest.mark.parametrize("start_t", [-1.0, 30.0, 500.0, "soon"])
def test_recorded_start_t_outside_the_recording(fake_chain, tmp_path, start_t):
    with pytest.raises(DataError, match=r"recorded\.start_t=.* lies outside the recording \(0\.0\.\.30\.0 s\)"):
        _run_recorded(tmp_path, start_t=start_t)


def test_recorded_reused_output_folder_drops_the_old_figure(fake_chain, tmp_path):
    out = tmp_path / "out"
    rep = _run_recorded(tmp_path, out=out, plots=True)
    assert Path(rep["trajectory_png"]).is_file()
    (out / "mine.png").write_bytes(b"user file")
    rep = _run_recorded(tmp_path, out=out, plots=False)
    assert not (out / "trajectory.png").exists() and (out / "recorded.json").is_file()
    assert (out / "mine.png").read_bytes() == b"user file"


def test_recorded_mistyped_base_rejected_before_the_retrieval(fake_chain, tmp_path):
    from src.fusion.kalman import FusionConfig
    from src.localization.recorded import RecordedConfig, localize_recorded

    with pytest.raises(DataError, match=r"methods\.m: base must be"):
        localize_recorded("rec.txt", "photos", "db", None, RecordedConfig(start_xy=[0, 0]), FusionConfig(), {},
                          {"m": {"base": "papr"}}, None, plots=False, progress=False)


# ------------------------------------------------------------------------------ measured candidates
def test_measured_options_are_checked(tmp_path):
    from src.localize import localize

    rec = tmp_path / "rec.txt"
    rec.write_text("x")
    for seeds, match in (("0", "seeds must be a whole number >= 1, got 0"),
                         ("1.5", "seeds must be a whole number >= 1, got 1.5")):
        with pytest.raises(DataError, match=match):
            localize(compose_cfg("localize", [f"recording={rec}", "candidates=measured", f"seeds={seeds}"],
                                 tmp_path))


def test_measured_retrievals_file_is_validated(tmp_path):
    from src.localization.measured import MeasuredRetrievals

    good = tmp_path / "good.npz"
    MeasuredRetrievals(np.zeros((3, 5, 2)), model="m").save(good)
    back = MeasuredRetrievals.load(good)
    assert back.offsets.shape == (3, 5, 2) and back.model == "m"
    cases = {"no_offsets.npz": lambda p: np.savez(p, model="m"),
             "shape.npz": lambda p: np.savez(p, offsets=np.zeros((3, 5))),
             "nan.npz": lambda p: np.savez(p, offsets=np.full((2, 3, 2), np.nan)),
             "text.npz": lambda p: Path(p).write_text("not an archive"),
             "strings.npz": lambda p: np.savez(p, offsets=np.array([["a", "b"]])),
             "single.npy": lambda p: np.save(p, np.zeros((3, 5, 2)))}
    expect = {"no_offsets.npz": "no 'offsets' array", "shape.npz": r"offsets have shape \(3, 5\)",
              "nan.npz": "offsets hold 12 non-finite", "text.npz": "not a readable .npz",
              "strings.npz": "offsets are not numbers", "single.npy": "not an .npz"}
    for name, write in cases.items():
        p = tmp_path / name
        write(p)
        with pytest.raises(DataError, match=name.replace(".", r"\.") + ": " + expect[name]) as ei:
            MeasuredRetrievals.load(p)
        assert "\n" not in str(ei.value)
