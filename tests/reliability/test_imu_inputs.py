"""Bad IMU input through ``python -m src.pdr``: exit code 2 and one line naming the file (or a
recorded warning where the run can go on)."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
FIX = REPO / "tests" / "fixtures" / "imu"


def _pdr(*args, cwd: Path):
    return subprocess.run([sys.executable, "-m", "src.pdr", *args, f"paths.root_dir={cwd}", "plot=false"], cwd=REPO,
                          capture_output=True, text=True, timeout=120)


def _one_error_line(p, *needles):
    assert p.returncode == 2, (p.returncode, p.stdout, p.stderr)
    lines = [l for l in p.stderr.strip().splitlines() if l.strip()]
    assert len(lines) == 1 and lines[0].startswith("error:"), p.stderr
    for n in needles:
        assert n in lines[0], (n, lines[0])
    return lines[0]


def test_truncated_ipin_logfile_is_not_scored(tmp_path):
    txt = (FIX / "ipin_excerpt.txt").read_text()
    cut = tmp_path / "cut_log.txt"
    cut.write_text(txt[:-9])                        # cut mid-line, as an interrupted copy leaves it
    out = tmp_path / "r.json"
    line = _one_error_line(_pdr(f"recording={cut}", f"output={out}", cwd=tmp_path), str(cut), "truncated")
    assert "middle of a line" in line
    assert not out.exists()


def test_one_second_recording_gives_a_recorded_warning(tmp_path):
    out = tmp_path / "short.json"
    p = _pdr(f"recording={FIX / 'ipin_excerpt.txt.xz'}", f"output={out}", cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    warn = [l for l in p.stderr.splitlines() if l.startswith("warning:")]
    assert any("ipin_excerpt.txt.xz" in w and "magnetic reference" in w for w in warn), p.stderr
    rep = json.loads(out.read_text())
    assert any("magnetic reference" in w for w in rep["warnings"])
    assert rep["recording"]["duration_s"] < 1.5


def test_format_csv_on_an_ipin_file(tmp_path):
    f = FIX / "ipin_excerpt.txt"
    _one_error_line(_pdr(f"recording={f}", "format=csv", f"output={tmp_path / 'x.json'}", cwd=tmp_path),
                    str(f), "GetSensorData", "format=ipin")


def test_xio_csv_with_columns_removed(tmp_path):
    rows = [f"{k / 100:.2f},0.1,-0.2,0.1,15.3,0.4,-41.0" for k in range(300)]
    f = tmp_path / "sensor_data.csv"
    f.write_text("Time (s),Gyroscope X (deg/s),Gyroscope Y (deg/s),Gyroscope Z (deg/s),"
                 "Magnetometer X (uT),Magnetometer Y (uT),Magnetometer Z (uT)\n" + "\n".join(rows) + "\n")
    _one_error_line(_pdr(f"recording={f}", f"output={tmp_path / 'x.json'}", cwd=tmp_path),
                    str(f), "missing Accelerometer X (g)")


def test_gt_steps_not_a_number(tmp_path):
    line = _one_error_line(_pdr(f"recording={FIX / 'ipin_excerpt.txt'}", "gt_steps=abc",
                                f"output={tmp_path / 'x.json'}", cwd=tmp_path), "gt_steps", "abc")
    assert "integer" in line


def test_bad_pdr_setting_one_line(tmp_path):
    _one_error_line(_pdr(f"recording={FIX / 'ipin_excerpt.txt'}", "pdr.mdr_mode=kf+band",
                         f"output={tmp_path / 'x.json'}", cwd=tmp_path), "mdr_mode")
