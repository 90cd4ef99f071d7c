"""A real walk with photos, end to end, on a constructed example where only the photos are not real.

* IMU: the phyphox closed-loop hallway walk in ``../shared/data/imu/aymdi-loop`` (real; skipped
  when absent), 169 steps in four legs.
* Route: a loop of the same shape placed on the streets of a small synthetic city (one block whose
  street ring measures 32.0 x 26.1 m, 116.3 m round -- the walk is 116 m), walked counter-clockwise
  like the walk, each leg in the time the walker took for it (leg boundaries from the walk's own
  turns). The grid's orientation relative to magnetic north is the mean difference between the
  route's and the walk's leg directions (given to PDR as ``pdr.declination_deg``).
* Photos: renders of the city along the route every 4 s, looking along the street, with EXIF
  ``DateTimeOriginal`` on the walk's clock (``recorded.recording_start``).
* Database: the city's database images (the route's district and two others, 997 images) as a
  plain folder with a ``name,east,north`` CSV.

The fused track (the default ``fusion=`` filter) must be closer to the route than MDR-PDR alone
(75th percentile of the errors at every step).
The descriptor model is the untrained small MSGC-NetVLAD of :mod:`tests._own_data` (k-means
NetVLAD init on the database), so only a minority of the photos' top-1 are right: the paper's
position-only KF + GES is reported in the table but not asserted; without a gate (``top1``,
``voted``) the wrong fixes drag the track tens of metres away.
"""
from __future__ import annotations

import datetime as dt
import json
import re
import shlex
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from omegaconf import open_dict
from PIL import ExifTags, Image

from tests._own_data import write_tiny_checkpoint
from tests.conftest import REPO, SHARED, compose_cfg

WALK = SHARED / "data" / "imu" / "aymdi-loop"
CITY = dict(road_width=6.0, sidewalk_width=2.0, block_min=13.0, block_max=25.0, train_cols=1, val_cols=1,
            test_cols=1, grid_rows=1, query_lateral_max=4.0, db_spacing=4.0, query_offset_min=0.5,
            query_offset_max=5.0, queries_train=4, queries_val=2, queries_test=2, places_train_per_class=1,
            places_val_per_class=1)
CITY_SEED = 14
DB_SPLITS = ("train", "val", "test")   # the database: every district's images, not only the route's
SIZE = (48, 64)
LOOK_DEG = 0.0          # photo direction relative to the walking direction (+ = left)
START = dt.datetime(2024, 5, 1, 10, 0, 0, tzinfo=dt.timezone.utc)


def _legs(heading: np.ndarray) -> list[int]:
    """First step of each straight leg: where the (median-filtered) heading leaves the leg's by > 50 deg."""
    from scipy.ndimage import median_filter

    u = median_filter(np.unwrap(heading), 9, mode="nearest")
    legs = [0]
    for i in range(len(u)):
        if abs(u[i] - np.median(u[legs[-1]:legs[-1] + 5])) > np.radians(50):
            legs.append(i)
    return legs


def _circmean(a: np.ndarray) -> float:
    return float(np.arctan2(np.sin(a).mean(), np.cos(a).mean()))


@pytest.fixture(scope="module")
def example(tmp_path_factory):
    if not WALK.is_dir():
        pytest.skip(f"{WALK} not available")
    return construct_example(tmp_path_factory.mktemp("recorded"))


def construct_example(tmp: Path, size=SIZE, city_over=None, look_deg: float = LOOK_DEG) -> dict:
    """Build the constructed example under ``tmp`` (city, photos, database folder, truth, checkpoint)."""
    from src.data.sources import load_pitts
    from src.data.synthetic import Pose, UTM_OFFSET, load_city, prepare
    from src.imu.loader import load_recording
    from src.pdr import PDRConfig, run_pdr

    over = {**CITY, "image_width": size[1], "image_height": size[0], **dict(city_over or {})}
    root = prepare(tmp / "city", preset="tiny", seed=CITY_SEED, overrides=over, progress=False)
    city = load_city(root)
    reg = city.regions["test"]
    (x0, x1), (y0, y1) = reg.x_range, reg.y_range
    # the walk: four legs, counter-clockwise (left turns), first leg along a long side
    rec = load_recording(WALK)
    pdr = run_pdr(rec, PDRConfig())
    legs = _legs(pdr.heading)
    assert len(legs) == 4, legs
    corners = np.array([[x1, y1], [x0, y1], [x0, y0], [x1, y0], [x1, y1]])   # NE -> NW -> SW -> SE -> NE
    d = np.diff(corners, axis=0)
    leg_dir = np.arctan2(d[:, 1], d[:, 0])
    bounds = legs + [pdr.n_steps]
    walk_dir = np.array([_circmean(pdr.heading[a:b]) for a, b in zip(bounds, bounds[1:])])
    rotation = _circmean(leg_dir - walk_dir)              # grid orientation w.r.t. magnetic east
    # truth after every step: along each leg at constant speed; the start corner before the first step
    step_xy = np.empty((pdr.n_steps, 2))
    for k, (a, b) in enumerate(zip(bounds, bounds[1:])):
        frac = (np.arange(a, b) - a + 1) / (b - a)
        step_xy[a:b] = corners[k] + frac[:, None] * d[k]
    truth = np.vstack([[rec.t[0], *corners[0]], np.column_stack([pdr.step_t, step_xy])])
    step_dir = np.repeat(leg_dir, np.diff(bounds))
    # photos every 4 s along the route, looking along the street, EXIF time on the walk's clock
    photos = tmp / "photos"
    photos.mkdir()
    times = np.arange(3.0, pdr.step_t[-1], 4.0)
    for j, t in enumerate(times):
        x = np.interp(t, truth[:, 0], truth[:, 1])
        y = np.interp(t, truth[:, 0], truth[:, 2])
        yaw = float(step_dir[min(np.searchsorted(pdr.step_t, t), len(step_dir) - 1)]) + np.radians(look_deg)
        img = city.render(Pose(float(x), float(y), yaw), "day", size[1], size[0], seed=j)
        exif = Image.Exif()
        sub = exif.get_ifd(ExifTags.IFD.Exif)
        when = START + dt.timedelta(seconds=float(t))
        sub[36867] = when.strftime("%Y:%m:%d %H:%M:%S")
        sub[37521] = f"{when.microsecond // 10000:02d}"
        Image.fromarray(img).save(photos / f"IMG_{j:04d}.jpg", quality=92, exif=exif)
    # the city's database images (all three districts, the route's and two others) as a plain
    # folder with a positions CSV (local metres)
    db = tmp / "database"
    db.mkdir()
    lines = ["name,east,north"]
    db_paths = []
    for split in DB_SPLITS:
        src = load_pitts(root / "datasets" / f"synthetic_{split}.mat", root)
        for p, (e, n) in zip(src.db_paths, src.utm_db - np.asarray(UTM_OFFSET)):
            rel = f"{split}_{Path(p).name}"
            shutil.copy2(p, db / rel)
            db_paths.append(str(db / rel))
            lines.append(f"{rel},{float(e)!r},{float(n)!r}")
    (db / "positions.csv").write_text("\n".join(lines) + "\n")
    truth_csv = tmp / "truth.csv"
    truth_csv.write_text("t,east,north\n" + "\n".join(f"{float(t)!r},{float(e)!r},{float(n)!r}" for t, e, n in truth) + "\n")
    ckpt = write_tiny_checkpoint(tmp / "model.ckpt", db_paths[::3], size)
    return {"tmp": tmp, "photos": photos, "db": db, "ckpt": ckpt, "truth": truth, "truth_csv": truth_csv,
            "rotation_deg": float(np.degrees(rotation)), "start": corners[0], "perimeter": float(np.abs(d).sum())}


def _cfg(ex, out: Path, extra=()):
    over = [f"recording={WALK}", f"photos={ex['photos']}", f"database={ex['db']}", f"ckpt_path={ex['ckpt']}",
            f"++pdr.declination_deg={-ex['rotation_deg']}", f"++recorded.recording_start={START.isoformat()}",
            f"++recorded.image_size=[{SIZE[0]},{SIZE[1]}]", f"++recorded.truth={ex['truth_csv']}", *extra]
    cfg = compose_cfg("localize", over, out)
    with open_dict(cfg):
        cfg.output = str(out / "out")
    return cfg


def test_fused_track_closer_to_the_route_than_mdr_pdr(example, tmp_path):
    from src.localization.recorded import run

    ex = example
    assert 110.0 < ex["perimeter"] < 122.0               # same size as the 116-m walk
    s = ex["start"]
    rep = run(_cfg(ex, tmp_path, [f"++recorded.start_xy=[{s[0]},{s[1]}]"]))
    m = rep["methods"]
    print(f"\ngrid rotation {ex['rotation_deg']:.1f} deg; {rep['num_observations']} photos fused\n{rep['table']}")
    assert rep["num_observations"] >= 20
    # the fused track of the default filter (fusion= default; the paper's KF if that is the default)
    fused = m.get("PDR-VPR (EKF)") or m["PDR-VPR (GES)"]
    assert fused["p75_m"] < m["MDR-PDR"]["p75_m"]
    assert fused["updates"] > 0
    assert m["PDR-VPR (GES)"]["updates"] < rep["num_observations"]      # the gate rejects some photos
    out = tmp_path / "out"
    saved = json.loads((out / "recorded.json").read_text())
    assert saved["methods"]["MDR-PDR"]["p75_m"] == pytest.approx(m["MDR-PDR"]["p75_m"])
    assert (out / "trajectory.png").stat().st_size > 0 and "| PDR-VPR (GES) |" in (out / "recorded.md").read_text()
    # the README quotes this run's p75 figures; they went stale once (review 9): keep them in step. The IMU-only
    # rows are float64 and exact to the printed digit; the fused ones follow an untrained network's ranks, which
    # another CPU may order differently for near ties, so they get a tolerance
    text = (REPO / "README.md").read_text(encoding="utf-8")
    claim = re.search(r"Measured on that constructed example.*?PDR ([\d.]+) m,\s+MDR-PDR ([\d.]+) m, PDR-VPR without "
                      r"GES \(top1\) ([\d.]+) m, voted ([\d.]+) m, with GES ([\d.]+) m, default filter \(EKF\) ([\d.]+) m",
                      text, flags=re.S)
    assert claim, "README: the constructed example's figures are not where this test reads them"
    quoted = [float(v) for v in claim.groups()]
    rows = ["PDR", "MDR-PDR", "PDR-VPR (top1)", "PDR-VPR (voted)", "PDR-VPR (GES)", "PDR-VPR (EKF)"]
    got = [m[r]["p75_m"] for r in rows]
    assert got[:2] == pytest.approx(quoted[:2], abs=0.006)
    assert got[2:] == pytest.approx(quoted[2:], rel=0.15)


def test_confident_fix_rule():
    from src.localization.recorded import confident_fix

    agree = np.array([[0.0, 0.0], [50.0, 0.0], [3.0, 1.0], [2.0, -2.0], [90.0, 9.0], [1.0, 1.0], [1.0, 2.0]])
    np.testing.assert_allclose(confident_fix(agree), [0.0, 0.0])          # 3 of the top 5 within 10 m
    scattered = np.array([[0.0, 0.0], [50.0, 0.0], [3.0, 1.0], [90.0, 9.0], [-40.0, 0.0], [1.0, 1.0], [2.0, 2.0]])
    assert confident_fix(scattered) is None                             # agreement below rank 5 does not count
    assert confident_fix(scattered, min_support=2) is not None


def _readme_commands() -> list[str]:
    text = (REPO / "README.md").read_text(encoding="utf-8")
    section = text.split("## Your own data", 1)[1].split("\n## ", 1)[0]
    block = re.search(r"```bash\n(.*?)```", section, flags=re.S).group(1)
    return [ln.strip() for ln in block.splitlines() if ln.strip() and not ln.strip().startswith("#")]


def test_readme_commands_run_as_written(example, tmp_path):
    """The two commands of the README's "Your own data" section, on this example (``my_walk`` ->
    the example folder, ``path/to/aymdi-loop`` -> the shared walk), with small overrides appended."""
    cmds = _readme_commands()
    assert [c.split()[2] for c in cmds] == ["src.retrieve", "src.localize"]
    decl = float(re.search(r"pdr\.declination_deg=(\S+)", cmds[1]).group(1))
    assert decl == pytest.approx(-example["rotation_deg"], abs=0.5)    # the README's value is this example's
    (tmp_path / "my_walk").symlink_to(example["tmp"])
    extra = {"src.retrieve": [f"image_size=[{SIZE[0]},{SIZE[1]}]", "max_grids=3"],
             "src.localize": [f"recorded.image_size=[{SIZE[0]},{SIZE[1]}]", f"recorded.truth={example['truth_csv']}"]}
    outs = []
    for cmd in cmds:
        words = shlex.split(cmd.replace("path/to/aymdi-loop", str(WALK)))
        words = [sys.executable] + words[1:] + extra[words[2]]
        r = subprocess.run(words, cwd=tmp_path, capture_output=True, text=True, timeout=600,
                           env={**__import__("os").environ, "PYTHONPATH": str(REPO)})
        assert r.returncode == 0, f"{cmd}\n{r.stdout[-2000:]}\n{r.stderr[-3000:]}"
        outs.append(r.stdout)
    assert "csv:" in outs[0] and "| PDR-VPR (GES) |" in outs[1] and "| MDR-PDR |" in outs[1]
    assert "index: reused" in outs[1]                   # the localize run reuses the index src.retrieve built
    # no recorded.start_xy in the README command: the walk starts at the first confident fix
    rep = json.loads(Path(re.search(r"json: (\S+)", outs[1]).group(1)).read_text())
    _check_first_confident_fix(rep)


def _check_first_confident_fix(rep: dict) -> None:
    from src.localization.recorded import confident_fix

    start = rep["start"]
    assert start["how"].startswith("first confident fix")
    photos = sorted(rep["photos_detail"], key=lambda p: p["t"])
    first = next(p for p in photos if p["t"] == start["t"])

    def fix(p):
        return confident_fix(np.array([c["position"] for c in p["top5"]]).reshape(-1, 2))

    assert all(fix(p) is None for p in photos[:photos.index(first)])      # earlier photos: no confident fix
    np.testing.assert_allclose(fix(first), start["xy"])
    for name, tr in rep["trajectories"].items():         # every method starts at the fix, at its time
        assert tr["t"][0] == start["t"] and tr["xy"][0] == pytest.approx(start["xy"]), name
        assert tr["t"][1] > start["t"]
    # photos after the start are fused, but for any after the last step (counted apart)
    assert rep["num_observations"] + rep["num_after_last_step"] == sum(p["t"] > start["t"] for p in photos)


def test_photo_times_from_csv_or_exif(tmp_path):
    from src.data.folders import load_folder
    from src.localization.recorded import RecordedConfig, photo_times
    from src.utils.errors import DataError

    d = tmp_path / "photos"
    d.mkdir()
    for i, when in enumerate(["2024:05:01 10:00:05", "2024:05:01 10:01:00"]):
        exif = Image.Exif()
        exif.get_ifd(ExifTags.IFD.Exif)[36867] = when
        Image.fromarray(np.zeros((8, 8, 3), np.uint8)).save(d / f"{i}.jpg", exif=exif)
    ph = load_folder(d, use_exif=False)
    cfg = RecordedConfig(recording_start="2024-05-01T10:00:00", clock_offset_s=-0.5)
    np.testing.assert_allclose(photo_times(ph.names, ph.paths, cfg), [4.5, 59.5])
    with pytest.raises(DataError, match="recording_start"):
        photo_times(ph.names, ph.paths, RecordedConfig())
    (d / "t.csv").write_text("name,t\n0.jpg,12.25\n1.jpg,13\n")         # beside the photos: not positions
    ph = load_folder(d, what="photos", positions=False)
    np.testing.assert_allclose(photo_times(ph.names, ph.paths, RecordedConfig(photo_times=str(d / "t.csv"),
                                                                               clock_offset_s=1.0)), [13.25, 14.0])
    (d / "t.csv").write_text("name,t\n0.jpg,12.25\n")
    with pytest.raises(DataError, match=r"t\.csv: photo '1\.jpg' has no row"):
        photo_times(ph.names, ph.paths, RecordedConfig(photo_times=str(d / "t.csv")))
    with pytest.raises(DataError, match="recorded.bogus is not a setting"):
        RecordedConfig.from_cfg({"bogus": 1})


def test_particle_filter_row_is_named_pf(example, tmp_path):
    """fusion=pf: the {base: fusion} row ran the particle filter under the name "PDR-VPR (EKF)"."""
    from src.localization.recorded import run

    s = example["start"]
    rep = run(_cfg(example, tmp_path, [f"++recorded.start_xy=[{s[0]},{s[1]}]", "fusion=pf"]))
    assert "PDR-VPR (PF)" in rep["methods"] and "PDR-VPR (EKF)" not in rep["methods"]
