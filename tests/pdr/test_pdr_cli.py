"""``python -m src.pdr recording=... output=...``: outputs, summary, and the error path."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np

from tests.imu._fixtures import write_phyphox

REPO = Path(__file__).resolve().parents[2]


def _phyphox_walk(folder: Path) -> Path:
    from tests.pdr.synthetic_walk import synthetic_walk

    rec = synthetic_walk(duration_s=12.0, psi0=1.0, fs=100.0)
    folder.mkdir(parents=True)
    t = rec.t + 0.003
    for fname, x, unit in (("Accelerometer.csv", rec.acc, "m/s^2"), ("Gyroscope.csv", rec.gyr, "rad/s"),
                           ("Magnetometer.csv", rec.mag, "µT")):
        hdr = '"Time (s)","X ({u})","Y ({u})","Z ({u})"'.format(u=unit)
        (folder / fname).write_text(hdr + "\n" + "\n".join(f"{a:.9E},{b:.9E},{c:.9E},{d:.9E}" for a, (b, c, d) in zip(t, x)) + "\n",
                                    encoding="utf-8")
    return folder


def _run(*args, cwd=REPO):
    return subprocess.run([sys.executable, "-m", "src.pdr", *args, f"paths.root_dir={cwd}"], cwd=REPO,
                          capture_output=True, text=True, timeout=120)


def test_cli_writes_json_and_plot(tmp_path):
    d = _phyphox_walk(tmp_path / "walk")
    out = tmp_path / "res" / "walk.json"
    p = _run(f"recording={d}", f"output={out}", "gt_steps=15", "gt_distance=8.5", "closed_loop=true",
             "pdr.declination_deg=2.0", cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    assert "15 steps" in p.stdout and "step count error +0" in p.stdout
    rep = json.loads(out.read_text())
    assert rep["steps"] == len(rep["per_step"]["t"]) == 15
    assert set(rep["per_step"]) >= {"t", "x", "y", "heading_rad", "length_m"}
    assert rep["ground_truth"]["step_count_error"] == 0
    assert "loop_closure_m" in rep["ground_truth"] and "distance_error_pct" in rep["ground_truth"]
    assert rep["config"]["declination_deg"] == 2.0
    assert np.isclose(rep["distance_m"], sum(rep["per_step"]["length_m"]))
    png = out.with_name("walk_trajectory.png")
    assert png.is_file() and png.read_bytes()[:4] == b"\x89PNG"
    assert not list(out.parent.glob(".*"))  # no temp files left behind


def test_cli_bad_input_one_line_exit_2(tmp_path):
    d = write_phyphox(tmp_path / "broken", sensors=("acc", "mag"))
    p = _run(f"recording={d}", f"output={tmp_path / 'x.json'}", cwd=tmp_path)
    assert p.returncode == 2
    lines = [l for l in p.stderr.strip().splitlines() if l.strip()]
    assert len(lines) == 1 and lines[0].startswith("error:") and "Gyroscope.csv" in lines[0]
    assert not (tmp_path / "x.json").exists()
    p = _run(cwd=tmp_path)
    assert p.returncode == 2 and "recording" in p.stderr


def test_cli_runs_a_phone_export_without_magnetometer(tmp_path):
    """The readers require a magnetometer by default; the CLI requires acc + gyr only (before:
    "missing Magnetometer.csv"). heading_mode=auto then runs 'initial'."""
    d = _phyphox_walk(tmp_path / "walks" / "nomag")
    (d / "Magnetometer.csv").unlink()
    p = _run(f"recording={d}", f"output={tmp_path / 'one.json'}", "plot=false", cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    rep = json.loads((tmp_path / "one.json").read_text())
    assert rep["steps"] == 15 and rep["heading_mode"] == "initial"
    p = _run(f"recording={d.parent}", f"output={tmp_path / 'f' / 'x.json'}", "plot=false", cwd=tmp_path)  # folder mode
    assert p.returncode == 0, p.stderr
    assert "| nomag | MDR-PDR | initial | 15 |" in p.stdout


def test_cli_time_unit_option_and_units_keys(tmp_path):
    """The hint for a CSV in ms names an option the CLI has (before: time_unit was no key of
    conf/pdr.yaml); units={...} overrides (before: refused by hydra, units: {} being a struct); a
    units key that is no sensor is an error (before: silently ignored with +units=)."""
    from tests.pdr.synthetic_walk import synthetic_walk

    rec = synthetic_walk(duration_s=12.0, fs=100.0)
    csv = tmp_path / "walk_ms.csv"
    csv.write_text("t_ms,ax,ay,az\n" + "\n".join(f"{t * 1000:.3f},{a:.6f},{b:.6f},{c:.6f}"
                                                  for t, (a, b, c) in zip(rec.t, rec.acc)) + "\n")
    p = _run(f"recording={csv}", f"output={tmp_path / 'x.json'}", "plot=false", cwd=tmp_path)
    assert p.returncode == 2 and "time_unit='ms'" in p.stderr
    p = _run(f"recording={csv}", f"output={tmp_path / 'x.json'}", "plot=false", "time_unit=ms",
             "units={gyr: rad/s}", cwd=tmp_path)  # units= as conf/pdr.yaml shows it (before: "not in struct")
    assert p.returncode == 0, p.stderr
    assert json.loads((tmp_path / "x.json").read_text())["steps"] == 15
    p = _run(f"recording={csv}", f"output={tmp_path / 'y.json'}", "plot=false", "time_unit=ms",
             "units={gyro: deg/s}", cwd=tmp_path)
    lines = [l for l in p.stderr.strip().splitlines() if l.strip()]
    assert p.returncode == 2 and len(lines) == 1, p.stderr
    assert "unknown sensor key 'gyro'" in lines[0] and "acc, gyr, mag" in lines[0]


def test_cli_csv_layout_column_map(tmp_path):
    """csv_layout={t: 0, acc: [2, 3, 4]} on the command line reaches the reader as a column map (before: it
    was turned into the string "{'t': 0, ...}" and refused as an unknown preset)."""
    from tests.pdr.synthetic_walk import synthetic_walk

    rec = synthetic_walk(duration_s=12.0, fs=100.0)
    csv = tmp_path / "walk.csv"
    csv.write_text("c0,c1,c2,c3,c4\n" + "\n".join(f"{t:.4f},7.0,{a:.6f},{b:.6f},{c:.6f}"
                                                 for t, (a, b, c) in zip(rec.t, rec.acc)) + "\n")
    p = _run(f"recording={csv}", f"output={tmp_path / 'x.json'}", "plot=false", "csv_layout={t: 0, acc: [2, 3, 4]}",
             cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    assert json.loads((tmp_path / "x.json").read_text())["steps"] == 15
