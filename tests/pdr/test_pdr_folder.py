"""Folder mode of ``python -m src.pdr`` and the phone-orientation anchor."""
from __future__ import annotations

import json
import shutil
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from src.pdr.config import PDRConfig
from src.pdr.phone import phone_heading_samples, run_phone_pdr
from src.pdr.pipeline import run_pdr
from tests.pdr.synthetic_walk import synthetic_walk
from src.utils.errors import DataError

REPO = Path(__file__).resolve().parents[2]
FIX = REPO / "tests" / "fixtures" / "imu"


def _quat_yaw(theta):
    """Device -> ENU quaternion of a phone lying flat, turned by theta CCW about up."""
    return np.column_stack([np.cos(theta / 2), 0 * theta, 0 * theta, np.sin(theta / 2)])


def test_phone_heading_of_the_forward_axis():
    rec = synthetic_walk(duration_s=20.0, psi0=0.3)
    th = np.linspace(0.0, 1.0, 50)
    t = np.linspace(rec.t[0], rec.t[-1], 50)
    rec.phone_orientation = np.column_stack([t, _quat_yaw(th)])
    psi = phone_heading_samples(rec)
    # flat phone, y (top edge) = north when theta = 0: heading pi/2 + theta (CCW from east)
    np.testing.assert_allclose(psi, np.pi / 2 + np.interp(rec.t, t, th), atol=1e-9)


def test_phone_pdr_keeps_steps_and_takes_the_phone_heading():
    rec = synthetic_walk(duration_s=20.0, psi0=0.3, yaw_rate=0.0)
    t = rec.t[::5]
    rec.phone_orientation = np.column_stack([t, _quat_yaw(np.full(t.shape, 0.3 - np.pi / 2))])
    cfg = PDRConfig(heading_mode="absolute")
    ph, own = run_phone_pdr(rec, cfg), run_pdr(rec, replace(cfg, use_mdr=False))
    assert np.array_equal(ph.step_idx, own.step_idx) and np.array_equal(ph.length, own.length)
    np.testing.assert_allclose(ph.heading, 0.3, atol=1e-9)
    with pytest.raises(DataError, match="phone orientation"):
        run_phone_pdr(synthetic_walk(duration_s=5.0), cfg)


def test_folder_mode_one_table_and_one_cdf(tmp_path):
    folder = tmp_path / "walks"
    folder.mkdir()
    shutil.copy(FIX / "ipin_excerpt.txt", folder / "IPIN2023_T3_TrainingTrial01_repetition01.txt")
    shutil.copy(FIX / "ipin_excerpt.txt.xz", folder / "IPIN2023_T3_TrainingTrial01_repetition02.txt.xz")
    shutil.copy(FIX / "ilc_excerpt.txt.bz2", folder / "site2_F1_5dd35c6944333f00067aa0bc.txt.bz2")
    (folder / "notes.md").write_text("not a recording\n")
    out = tmp_path / "res" / "x.json"
    p = subprocess.run([sys.executable, "-m", "src.pdr", f"recording={folder}", f"output={out}",
                        f"paths.root_dir={tmp_path}", "pdr.declination_deg=3.5"], cwd=REPO,
                       capture_output=True, text=True, timeout=180)
    assert p.returncode == 0, p.stderr
    md = (out.parent / "pdr_folder.md").read_text()
    assert md in p.stdout
    rep = json.loads((out.parent / "pdr_folder.json").read_text())
    rows = rep["rows"]
    names = {r["file"] for r in rows}
    assert names == {"IPIN2023_T3_TrainingTrial01_repetition01", "IPIN2023_T3_TrainingTrial01_repetition02",
                     "site2_F1_5dd35c6944333f00067aa0bc"}
    # every file gets PDR, MDR-PDR and the phone's own orientation; ILC (floor-plan frame) twice
    for n in names:
        mine = [(r["method"], r["heading_mode"]) for r in rows if r["file"] == n]
        modes = ["absolute", "gt_segment"] if n.startswith("site") else ["absolute"]
        assert mine == [(m, h) for h in modes for m in ("PDR", "MDR-PDR", "phone")]
    for r in rows:
        assert set(r) >= {"steps", "gt_steps", "step_error_pct", "distance_m", "p50_m", "p75_m", "max_m"}
    # the plain and the .xz copy of the same excerpt give the same figures
    a = [r for r in rows if r["file"].endswith("repetition01")]
    b = [r for r in rows if r["file"].endswith("repetition02")]
    assert [r["p75_m"] for r in a] == [r["p75_m"] for r in b]
    assert "PDR [absolute]" in rep["mean"] and "phone [absolute]" in rep["mean"]
    assert "**mean over" in md
    png = out.parent / "pdr_folder_cdf.png"
    assert png.read_bytes()[:4] == b"\x89PNG"


def test_folder_of_step_counting_traces_reports_the_count_error(tmp_path):
    """Oxford step-counter traces (no positions, a ground-truth count): per-file true steps and error, and the mean."""
    from src.pdr.folder import run_folder

    walk = synthetic_walk(duration_s=40.0, step_freq=1.8, amp=2.5, seed=5)
    folder = tmp_path / "traces"
    folder.mkdir()
    ns = (584_391_996_435_789 + walk.t * 1e9).astype(np.int64)   # ns since boot, as the traces store them
    for name, gt in (("user9_hand_1.csv", 70), ("user9_bag_2.csv", 75)):
        # timestamp_ns, ax, ay, az, algorithm count, ground-truth count (cumulative), hardware count
        rows = [f"{t},{a[0]:.6f},{a[1]:.6f},{a[2]:.6f},0,{round(gt * i / (len(ns) - 1))},0"
                for i, (t, a) in enumerate(zip(ns, walk.acc))]
        (folder / name).write_text("\n".join(rows) + "\n")
    rep = run_folder(folder, PDRConfig(), tmp_path / "out", plot=False)
    n = run_pdr(walk.slice_time(0, walk.t[-1]), PDRConfig(heading_mode="initial")).n_steps
    rows = [r for r in rep["rows"] if r["method"] == "PDR"]
    assert {r["file"]: r["gt_steps"] for r in rows} == {"user9_hand_1": 70, "user9_bag_2": 75}
    for r in rows:
        assert abs(r["steps"] - n) <= 1 and r["step_error_pct"] == pytest.approx(100.0 * (r["steps"] - r["gt_steps"]) / r["gt_steps"])
    c = rep["step_count"]["PDR [initial]"]
    assert c["files"] == 2 and c["abs_error_pct"] == pytest.approx(np.mean([abs(r["step_error_pct"]) for r in rows]))
    assert "**step count over 2 files** | PDR [initial]" in rep["table"] and rep["mean"] == {}


def test_folder_without_recordings(tmp_path):
    (tmp_path / "empty").mkdir()
    p = subprocess.run([sys.executable, "-m", "src.pdr", f"recording={tmp_path / 'empty'}",
                        f"paths.root_dir={tmp_path}"], cwd=REPO, capture_output=True, text=True, timeout=120)
    assert p.returncode == 2 and "no recordings in the folder" in p.stderr


def test_no_steps_warning():
    rec = synthetic_walk(duration_s=6.0)
    res = run_pdr(rec, PDRConfig(peak_threshold=30.0))
    assert res.n_steps == 0 and any("no steps detected" in w for w in res.meta["warnings"])
    assert run_pdr(rec, PDRConfig()).meta["warnings"] == []


def test_folder_mode_writes_no_cdf_without_ground_truth_points_and_removes_an_old_one(tmp_path):
    """No file with ground-truth points: no (empty) CDF figure, said in the report; plot=false or nothing to
    plot removes a previous run's pdr_folder_cdf.png (before: it stayed beside the new tables)."""
    from src.pdr.folder import run_folder

    walk = synthetic_walk(duration_s=12.0, step_freq=1.8, amp=2.5, seed=5)
    folder = tmp_path / "traces"
    folder.mkdir()
    rows = [f"{int(1e12 + t * 1e9)},{a[0]:.6f},{a[1]:.6f},{a[2]:.6f},0,0,0" for t, a in zip(walk.t, walk.acc)]
    (folder / "user9_hand_1.csv").write_text("\n".join(rows) + "\n")
    out = tmp_path / "out"
    out.mkdir()
    cdf = out / "pdr_folder_cdf.png"
    for plot in (True, False):
        cdf.write_bytes(b"\x89PNG old run")
        rep = run_folder(folder, PDRConfig(), out, plot=plot)
        assert not cdf.exists() and "plot" not in rep and (out / "pdr_folder.json").is_file()
        assert ("no_plot" in rep) == plot and "no error CDF" in rep.get("no_plot", "no error CDF")
