"""`python -m src.localize` end to end on the tiny city (seconds), streaming = batch with images."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from tests.conftest import REPO, compose_cfg

BASE = ["walk=short", "walk.length_m=120", "walks=2"]


def _cfg(tmp_path, tiny_city, extra):
    return compose_cfg("localize", BASE + [f"data.root={tiny_city}"] + extra, tmp_path)


@pytest.fixture(scope="module")
def tiny_ckpt(tiny_city, tmp_path_factory):
    from src.localization.observer import load_database
    from tests._own_data import write_tiny_checkpoint

    db = load_database(tiny_city)
    return write_tiny_checkpoint(tmp_path_factory.mktemp("ckpt") / "tiny.ckpt", db.paths[::3])


def test_tiny_city_simulated_vpr_end_to_end(tmp_path, tiny_city):
    from src.localize import localize

    rep = localize(_cfg(tmp_path, tiny_city, ["vpr=simulated", "vpr.sim.p=0.8"]))
    out = tmp_path / "out"
    saved = json.loads((out / "localize.json").read_text())
    names = set(saved["methods"])
    assert {"PDR", "MDR-PDR", "PDR-VPR (top1)", "PDR-VPR (voted)", "PDR-VPR (GES)"} <= names
    assert saved["seeds"] == [0, 1] and len(saved["per_seed"]) == 2
    for r in saved["per_seed"]:
        assert r["methods"]["MDR-PDR"]["steps_detected"] == r["steps"]
        g = r["ges"]
        assert g["accepted"] + g["rejected"] == r["recall"]["beacons"] > 0
    assert "| PDR-VPR (GES) |" in (out / "localize.md").read_text()
    for png in ("trajectories.png", "error_cdf.png"):
        assert (out / png).stat().st_size > 5000
    assert any((out / "tensorboard").iterdir())
    imp = rep["p75_improvement_ges_over_mdr_pct"]
    assert np.isfinite(imp["mean"]) and len(imp["per_seed"]) == 2


def test_tiny_city_model_in_the_loop(tmp_path, tiny_city, tiny_ckpt):
    from src.localize import localize

    cfg = _cfg(tmp_path, tiny_city, ["walks=1", f"ckpt_path={tiny_ckpt}", "vpr.image_size=[48,64]"])
    rep = localize(cfg)
    r = rep["per_seed"][0]
    assert r["recall"]["beacons"] >= 3 and 0.0 <= rep["beacon_recall_all"] <= 1.0
    assert rep["timings_s"]["render_s"] > 0 and rep["vpr"] == "model"
    assert list((tmp_path / "cache" / "localize_db").glob("*.npy"))   # database descriptors cached
    # same inputs, cached database: identical report
    rep2 = localize(cfg)
    assert rep2["per_seed"][0]["methods"] == r["methods"]


def test_model_needs_a_checkpoint(tmp_path, tiny_city):
    from src.localize import localize
    from src.utils.errors import DataError

    with pytest.raises(DataError, match="ckpt_path"):
        localize(_cfg(tmp_path, tiny_city, []))
    with pytest.raises(DataError, match="photos"):
        localize(_cfg(tmp_path, tiny_city, ["recording=x.txt", "photos=p"]))


def test_streaming_push_image_equals_batch(tiny_city, tiny_ckpt):
    from src.data.synthetic import load_city
    from src.fusion.kalman import Observation, fuse, paper_config
    from src.fusion.streaming import StreamingLocalizer
    from src.localization.methods import _pdr_config
    from src.localization.observer import ModelVPR, load_database
    from src.localization.walk import WalkConfig, render_beacons, simulate_walk
    from src.pdr.pipeline import run_pdr

    city, db = load_city(tiny_city), load_database(tiny_city)
    walk = simulate_walk(city, WalkConfig(seed=2, length_m=100.0, park=False, lakeside=False), db_xy=db.xy)
    images = render_beacons(city, walk.beacons)
    vpr = ModelVPR(tiny_ckpt, db, image_size=(48, 64))
    pcfg = _pdr_config({}, walk, True)
    fcfg = paper_config()
    pdr = run_pdr(walk.recording, pcfg)
    batch = fuse(pdr, [Observation(c, t=b.t) for b, c in zip(walk.beacons, vpr(walk.beacons, images))], fcfg,
                 start_t=pdr.start_t)
    rec = walk.recording
    loc = StreamingLocalizer(pcfg, fcfg, rec.fs, start_xy=pdr.xy[0], start_t=pdr.start_t, observer=vpr,
                             reference=pdr.mdr_reference)
    k = 0
    for i in range(rec.n):
        while k < len(walk.beacons) and walk.beacons[k].t <= rec.t[i]:
            loc.push_image(walk.beacons[k].t, images[k])
            k += 1
        loc.push_imu(rec.t[i], rec.acc[i], rec.gyr[i], rec.mag[i])
    loc.finish()
    stream = loc.result()
    assert len(walk.beacons) >= 2 and (batch.obs_step >= 0).sum() >= 2
    for f in ("xy", "cov", "t", "accepted", "used_rank", "obs_step"):
        np.testing.assert_array_equal(getattr(stream, f), getattr(batch, f), err_msg=f)


@pytest.mark.slow   # a fresh interpreter (~10 s of imports); the README test runs the multirun command too
def test_cli_multirun_combined_table(tmp_path, tiny_city):
    cmd = [sys.executable, "-m", "src.localize", "-m", "walk.condition=day,night", "vpr=oracle", *BASE, "walks=1",
           f"data.root={tiny_city}", f"paths.root_dir={tmp_path}", "tensorboard=false", "plots=false"]
    p = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr[-2000:]
    combined = list((tmp_path / "logs" / "localize" / "multiruns").glob("*/combined.md"))
    assert len(combined) == 1
    text = combined[0].read_text()
    assert text.count("| oracle | day |") == 1 and text.count("| oracle | night |") == 1


def test_demo_ends_with_the_localize_stage(tmp_path, tiny_city, tiny_ckpt, capsys):
    from hydra import initialize_config_dir

    from src.localization.cli import demo_stage as localize_stage

    cfg = compose_cfg("demo", [f"data.root={tiny_city}", "+localize_walks=2"], tmp_path)
    with initialize_config_dir(config_dir=str(REPO / "conf"), version_base="1.3"):
        rep = localize_stage(cfg, str(tiny_ckpt), ("walk=short", "walk.length_m=120", "vpr.image_size=[48,64]"))
    printed = capsys.readouterr().out
    assert "| PDR-VPR (GES) |" in printed and "[stage] localize (end to end, 2 walk(s)" in printed
    assert len(rep["per_seed"]) == 2
    assert (tmp_path / "out" / "localize" / "localize.json").is_file()
    assert rep["ckpt_path"] == str(tiny_ckpt)


def test_measured_retrievals_drive_the_semireal_ablation(tmp_path, tiny_city, tiny_ckpt):
    from src.localization.semireal import SimConfig, run_semireal
    from src.fusion.kalman import FusionConfig
    from src.localization.measured import MeasuredCandidates, MeasuredRetrievals, measure_retrievals
    from tests.fusion._synth import make_pdr

    import inspect

    if "candidates" not in inspect.signature(run_semireal).parameters:
        pytest.skip("src.localization.semireal.run_semireal has no candidates= hook in this version")
    m = measure_retrievals(tiny_ckpt, tiny_city, image_size=(48, 64))
    assert m.offsets.shape[1:] == (25, 2) and m.offsets.shape[0] == 12   # the tiny city's 12 test queries
    m.save(tmp_path / "m.npz")
    m2 = MeasuredRetrievals.load(tmp_path / "m.npz")
    np.testing.assert_array_equal(m.offsets, m2.offsets)
    rng = np.random.default_rng(0)
    n = 60
    pdr = make_pdr(np.full(n, 0.7), np.cumsum(rng.normal(0, 0.05, n)), np.full(n, 1e-3), start=(0.0, 0.0),
                   dt=0.5, t0=0.0)
    gt = np.c_[np.r_[0.0, pdr.step_t[9::10]], pdr.xy[np.r_[0, np.arange(10, n + 1, 10)]]]
    src = MeasuredCandidates(m)
    obs, ranks = src(gt, SimConfig(), 0)
    for o, (j, r) in zip(obs, zip(range(0, len(gt), 2), ranks)):
        d = np.linalg.norm(o.candidates - gt[j, 1:3], axis=1)
        assert r == (int(np.flatnonzero(d <= 25.0)[0]) if (d <= 25.0).any() else -1)
    rep = run_semireal({"PDR": pdr, "MDR-PDR": pdr}, gt, SimConfig(), FusionConfig(), [0, 1], candidates=src)
    assert "PDR-VPR (GES)" in rep["methods"]


IPIN = REPO / "../shared/data/imu/ipin2023/IPIN2023_T3_TrainingTrial01_repetition01.txt"


@pytest.mark.skipif(not IPIN.exists(), reason="IPIN recording (../shared) absent")
def test_recording_alone_dispatches_to_the_semireal_ablation(tmp_path):
    from src.localize import localize

    cfg = compose_cfg("localize", [f"recording={IPIN}", "seeds=2", "ps=[0.7]", "plots=false"], tmp_path)
    rep = localize(cfg)
    assert rep["main"]["seeds"] == [0, 1] and "PDR-VPR (GES)" in rep["main"]["methods"]
    assert (tmp_path / "out" / "ablation.json").is_file()


@pytest.mark.skipif(not IPIN.exists(), reason="IPIN recording (../shared) absent")
def test_measured_candidates_from_the_command_line(tmp_path, tiny_city, tiny_ckpt):
    import json

    from src.localize import localize
    from src.utils.errors import DataError

    base = [f"recording={IPIN}", f"data.root={tiny_city}", "seeds=2", "vpr.image_size=[48,64]"]
    with pytest.raises(DataError, match="ckpt_path"):
        localize(compose_cfg("localize", [*base, "candidates=measured"], tmp_path))
    with pytest.raises(DataError, match="candidates must be"):
        localize(compose_cfg("localize", [*base, "candidates=oracle"], tmp_path))
    rep = localize(compose_cfg("localize", [*base, "candidates=measured", f"ckpt_path={tiny_ckpt}"], tmp_path))
    saved = json.loads((tmp_path / "out" / "measured.json").read_text())
    assert set(saved["logs"]) == {IPIN.stem} and saved["seeds"] == [0, 1]
    m = saved["logs"][IPIN.stem]
    assert {"PDR", "MDR-PDR", "PDR-VPR (GES)"} <= set(m) and all(np.isfinite(v) and v > 0 for v in m.values())
    # a saved list is reused without the checkpoint and gives the same numbers
    again = localize(compose_cfg("localize", [*base, "candidates=measured",
                                              f"measured_retrievals={tmp_path / 'out' / 'measured.npz'}"], tmp_path))
    assert again["logs"] == rep["logs"]
