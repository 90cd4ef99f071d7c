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


def test_recorded_truth_with_a_non_finite_row_names_file_and_line(fake_chain, tmp_path):
    """A NaN in the truth CSV: one line naming the file and the line, before the retrieval (not a table of nan)."""
    truth = tmp_path / "truth_nan.csv"
    truth.write_text("t,east,north\n5,0,0\n\n20,nan,0\n")
    with pytest.raises(DataError, match=r"truth_nan\.csv: line 4: t,east,north = 20,nan,0 is not finite") as ei:
        _run_recorded(tmp_path, truth=str(truth))
    assert "\n" not in str(ei.value)
    truth.write_text("t,east,north\n5,0,0\n6,inf,0\n7,x,0\n")
    with pytest.raises(DataError, match=r"truth_nan\.csv: line 3: .* is not finite"):
        _run_recorded(tmp_path, truth=str(truth))


def test_recorded_start_t_needs_start_xy(fake_chain, tmp_path):
    """start_t without start_xy was silently ignored (the walk started at the first confident fix)."""
    with pytest.raises(DataError, match=r"recorded\.start_t=22\.0 needs recorded\.start_xy"):
        _run_recorded(tmp_path, start_xy=None, start_t=22.0)


@pytest.mark.parametrize("start_xy", [[1.0, 2.0, 3.0], [float("nan"), 0.0], ["east", 0.0], 5.0])
def test_recorded_bad_start_xy_is_rejected_up_front(fake_chain, tmp_path, start_xy, monkeypatch):
    import src.retrieval.folder_search as fs

    def no_retrieval(*a, **k):
        raise AssertionError("the retrieval ran before recorded.start_xy was checked")

    monkeypatch.setattr(fs, "open_database", no_retrieval)
    with pytest.raises(DataError, match=r"recorded\.start_xy=.* is not \[east, north\]") as ei:
        _run_recorded(tmp_path, start_xy=start_xy)
    assert "\n" not in str(ei.value)


def test_recorded_photo_after_the_last_step_is_not_counted_as_fused(fake_chain, tmp_path, monkeypatch):
    import src.localization.recorded as recorded

    monkeypatch.setattr(recorded, "photo_times", lambda names, paths, cfg: np.array([8.0, 14.0, 20.0, 29.8]))
    rep = _run_recorded(tmp_path)
    assert max(rep["trajectories"]["MDR-PDR"]["t"]) < 29.8          # the last photo comes after the last step
    assert rep["num_observations"] == 3 and rep["num_after_last_step"] == 1
    assert rep["table"].splitlines()[-1].endswith("3 of 4 photos fused (1 after the last step, not fused).")
    assert rep["photos_detail"][-1]["after_last_step"] is True
    assert "after_last_step" not in rep["photos_detail"][0]


def test_recorded_bad_fusion_value_is_one_line(tmp_path, monkeypatch):
    """fusion= of the recorded walk goes through cli._build, as in the other modes (was a Hydra traceback)."""
    import src.retrieval.folder_search as fs
    from src.localization.recorded import run

    monkeypatch.setattr(fs, "load_model", lambda ckpt, device: object())
    cfg = compose_cfg("localize", ["recording=r.txt", "photos=p", "database=db", "ckpt_path=x.ckpt",
                                   "fusion.obs_std=-1"], tmp_path)
    with pytest.raises(DataError, match=r"^fusion: FusionConfig\.obs_std must be > 0, got -1$"):
        run(cfg)


def test_photo_times_row_by_file_name_only_when_unique_among_the_photos(tmp_path):
    from src.localization.recorded import RecordedConfig, photo_times

    csv = tmp_path / "times.csv"
    csv.write_text("name,t\nIMG_0001.jpg,5.0\nIMG_0002.jpg,9.0\n")
    cfg = RecordedConfig(photo_times=str(csv))
    names = ["a/IMG_0001.jpg", "a/IMG_0002.jpg"]
    np.testing.assert_allclose(photo_times(names, [str(tmp_path / n) for n in names], cfg), [5.0, 9.0])
    names = ["a/IMG_0001.jpg", "b/IMG_0001.jpg", "a/IMG_0002.jpg"]   # one row, two photos of that name
    with pytest.raises(DataError, match=r"times\.csv: photo 'a/IMG_0001\.jpg' has no row of its own and its file "
                                        r"name 'IMG_0001\.jpg' is not unique \(1 row, 2 photos\)"):
        photo_times(names, [str(tmp_path / n) for n in names], cfg)
    csv.write_text("name,t\na/IMG_0001.jpg,5.0\nb/IMG_0001.jpg,6.0\nIMG_0002.jpg,9.0\n")  # by path: fine
    np.testing.assert_allclose(photo_times(names, [str(tmp_path / n) for n in names], cfg), [5.0, 6.0, 9.0])


@pytest.mark.parametrize("over", [["photos=/nowhere/photos", "database=/nowhere/db"], ["photos=/nowhere/photos"],
                                  ["database=/nowhere/db"]])
def test_photos_or_database_without_recording_is_an_error(tmp_path, over):
    """photos= / database= without recording= ran the simulated city walk, ignoring them."""
    from src.localize import localize

    with pytest.raises(DataError, match=r"^a real walk needs recording=, photos= and database= together$"):
        localize(compose_cfg("localize", WALK + over, tmp_path))   # (the walk would stop at: no ckpt_path)


# ------------------------------------------------------------------------------ measured candidates (2)
def test_measured_bad_sim_or_fusion_value_is_one_line(tmp_path):
    from src.localization.measured import MeasuredRetrievals, run_measured

    rec = tmp_path / "rec.txt"
    rec.write_text("not read: the options are checked first\n")
    npz = tmp_path / "m.npz"
    MeasuredRetrievals(np.zeros((4, 25, 2)), model="m").save(npz)
    base = [f"recording={rec}", "candidates=measured", f"measured_retrievals={npz}", "seeds=1"]
    for over, match in (("sim.k=0", r"^sim: SimConfig: k >= 1"),
                        ("fusion.obs_std=-1", r"^fusion: FusionConfig\.obs_std must be > 0, got -1$")):
        with pytest.raises(DataError, match=match):
            run_measured(compose_cfg("localize", base + [over, f"output={tmp_path / 'out'}"], tmp_path))


IPIN_T01 = Path(__file__).resolve().parents[2] / "../shared/data/imu/ipin2023" / \
    "IPIN2023_T3_TrainingTrial01_repetition01.txt"


@pytest.mark.skipif(not IPIN_T01.exists(), reason="IPIN recording (../shared) absent")
def test_measured_passes_ext_base_and_compare_white_and_keeps_same_named_logs(tmp_path):
    """candidates=measured: ext_base and compare_white reach the ablation (ext_base was checked but dropped,
    compare_white hard-coded off); two logs of one name in two subfolders are two rows (one was dropped)."""
    from src.localization.measured import MeasuredRetrievals, run_measured

    npz = tmp_path / "m.npz"
    MeasuredRetrievals(np.random.default_rng(0).normal(0.0, 3.0, (20, 25, 2)), model="m").save(npz)
    base = ["candidates=measured", f"measured_retrievals={npz}", "seeds=1"]
    one = run_measured(compose_cfg("localize", base + [f"recording={IPIN_T01}", "ext_base=PDR",
                                                       f"output={tmp_path / 'one'}"], tmp_path))
    logs = tmp_path / "logs"
    for sub in ("phoneA", "phoneB"):
        (logs / sub).mkdir(parents=True)
        (logs / sub / "walk.txt").symlink_to(IPIN_T01.resolve())
    two = run_measured(compose_cfg("localize", base + [f"recording={logs}", "compare_white=false",
                                                       f"output={tmp_path / 'two'}"], tmp_path))
    row = one["logs"][IPIN_T01.stem]
    assert "PDR-VPR (GES, white model)" in row                       # compare_white (default true) honoured
    assert list(two["logs"]) == ["phoneA/walk.txt", "phoneB/walk.txt"]
    other = two["logs"]["phoneA/walk.txt"]
    assert "PDR-VPR (GES, white model)" not in other                 # compare_white=false honoured
    assert other == two["logs"]["phoneB/walk.txt"]
    # the paper's rows fuse the MDR-PDR either way; the one-track EKF fuses ext_base (PDR vs the default MDR-PDR)
    assert row["PDR-VPR (GES)"] == pytest.approx(other["PDR-VPR (GES)"])
    assert row["PDR-VPR (EKF, one track)"] != pytest.approx(other["PDR-VPR (EKF, one track)"])


@pytest.mark.parametrize("extra, key", [(["walks=1.5"], "walks"), (["walks=abc"], "walks"), (["walks=0"], "walks"),
                                        (["walk.seed=abc"], "walk.seed")])
def test_walks_and_walk_seed_are_checked_before_the_city_loads(tmp_path, extra, key):
    """walks=1.5 was cut to one walk, walks=abc / walk.seed=abc a traceback after the city and database
    had loaded: now one line naming the key, before any work (the city folder here does not exist)."""
    from src.localization.cli import run_walks

    missing = tmp_path / "no_city_here"
    with pytest.raises(DataError, match=rf"^{key}="):
        run_walks(compose_cfg("localize", WALK + [f"data.root={missing}", "vpr=oracle"] + extra, tmp_path))
    assert not missing.exists()
