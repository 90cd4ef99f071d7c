"""Review 7: NaN ground-truth points, uncalibrated lines without a bias, streams_used of absent sensors."""
from __future__ import annotations

from pathlib import Path

import pytest

from src.imu import read_ipin
from src.imu.ilc import read_ilc
from src.utils.errors import DataError

from ._fixtures import write_ipin

FIX = Path(__file__).resolve().parents[1] / "fixtures" / "imu"
LAT0, LON0 = 49.461316433032, 11.110964442580
POSI = [(1.0, LAT0, LON0), (3.0, LAT0 + 2e-5, LON0), (5.0, LAT0 + 2e-5, LON0 + 3e-5)]


def _replace_line(src: Path, dst: Path, match, nth: int, edit) -> int:
    """Write ``src`` to ``dst`` with the ``nth`` line where ``match(line)`` edited; its line number."""
    lines = src.read_text().splitlines(keepends=True)
    idx = [k for k, ln in enumerate(lines) if match(ln)][nth]
    lines[idx] = edit(lines[idx].rstrip("\n")) + "\n"
    dst.write_text("".join(lines))
    return idx + 1


@pytest.mark.parametrize("field,col", [("Timestamp", 1), ("Latitude", 3), ("Longitude", 4)])
def test_ipin_nan_posi_is_a_one_line_error(tmp_path, field, col):
    """Before: NaN passed the monotonic check (NaN < x is False) and the GT errors became NaN."""
    ok = write_ipin(tmp_path / "ok.txt", posi=POSI)
    read_ipin(ok)

    def nan(line: str) -> str:
        f = line.split(";")
        f[col] = "nan"
        return ";".join(f)

    bad = tmp_path / "nan.txt"
    lineno = _replace_line(ok, bad, lambda ln: ln.startswith("POSI;"), 1, nan)
    with pytest.raises(DataError) as ei:
        read_ipin(bad)
    msg = str(ei.value)
    assert "\n" not in msg and str(bad) in msg
    assert f"line {lineno}:" in msg and f"POSI line: {field} is 'nan'" in msg


@pytest.mark.parametrize("field,col", [("time", 0), ("x", 2), ("y", 3)])
def test_ilc_nan_waypoint_is_a_one_line_error(tmp_path, field, col):
    src = FIX / "ilc_excerpt.txt"

    def nan(line: str) -> str:
        f = line.split("\t")
        f[col] = "nan"
        return "\t".join(f)

    bad = tmp_path / "way_nan.txt"
    lineno = _replace_line(src, bad, lambda ln: "\tTYPE_WAYPOINT\t" in ln, 1, nan)
    with pytest.raises(DataError) as ei:
        read_ilc(bad)
    msg = str(ei.value)
    assert "\n" not in msg and str(bad) in msg
    assert f"line {lineno}:" in msg and f"TYPE_WAYPOINT line: {field} is 'nan'" in msg


def test_ilc_uncalibrated_line_without_bias_is_an_error(tmp_path):
    """Before: a 4-value _UNCALIBRATED line (x, y, z, accuracy) was read with bias 0."""
    src = FIX / "ilc_excerpt.txt"
    lines = src.read_text().splitlines(keepends=True)
    only_unc = [ln for ln in lines if "\tTYPE_MAGNETIC_FIELD\t" not in ln]   # mag from _UNCALIBRATED only
    idx = next(k for k, ln in enumerate(only_unc) if "\tTYPE_MAGNETIC_FIELD_UNCALIBRATED\t" in ln)
    f = only_unc[idx].rstrip("\n").split("\t")
    only_unc[idx] = "\t".join(f[:5] + f[-1:]) + "\n"                       # x, y, z, accuracy
    bad = tmp_path / "nobias.txt"
    bad.write_text("".join(only_unc))
    with pytest.raises(DataError) as ei:
        read_ilc(bad)
    msg = str(ei.value)
    assert "\n" not in msg and str(bad) in msg and f"line {idx + 1}:" in msg
    assert "uncalibrated line has 4 of the 6 values x, y, z, bias x, y, z" in msg


def test_ilc_streams_used_has_no_entry_for_an_absent_sensor(tmp_path):
    """Before: streams_used said 'calibrated' for a sensor the file does not have."""
    lines = (FIX / "ilc_excerpt.txt").read_text().splitlines(keepends=True)
    nogyr = tmp_path / "nogyr.txt"
    nogyr.write_text("".join(ln for ln in lines if "\tTYPE_GYROSCOPE" not in ln and "\tTYPE_WAYPOINT\t" not in ln))
    rec = read_ilc(nogyr, required=("acc", "mag"))
    assert rec.gyr is None
    assert rec.meta["streams_used"] == {"acc": "calibrated", "mag": "calibrated"}
