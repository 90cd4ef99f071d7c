"""CSV reader checks: x-io header units/order, non-numeric cells, Oxford detection by time-stamp spacing."""
from __future__ import annotations

import numpy as np
import pytest

from src.imu import load_recording, read_csv
from src.imu.csvfile import CsvLayout, detect_csv_preset
from src.utils.errors import DataError

from ._fixtures import smooth_signals, write_oxford, write_xio

_HDR = {"t": "Time ({u})", "gyr": "Gyroscope {a} ({u})", "acc": "Accelerometer {a} ({u})",
        "mag": "Magnetometer {a} ({u})"}


def _xio(path, order=("t", "gyr", "acc", "mag"), units=None, t_scale=1.0, duration=3.0):
    """An x-io style CSV with the given column order and header units (values written in those units)."""
    units = {"t": "s", "gyr": "deg/s", "acc": "g", "mag": "uT", **(units or {})}
    t = np.arange(0, duration, 0.01)
    acc, gyr, mag = smooth_signals(t)
    vals = {"t": t[:, None] * t_scale,
            "gyr": np.degrees(gyr) if units["gyr"] == "deg/s" else gyr,
            "acc": acc / 9.80665 if units["acc"] == "g" else acc,
            "mag": mag * 1000 if units["mag"] == "nT" else mag}
    names, cols = [], []
    for s in order:
        if s == "t":
            names.append(_HDR["t"].format(u=units["t"]))
        else:
            names += [_HDR[s].format(a=a, u=units[s]) for a in "XYZ"]
        cols.append(vals[s])
    data = np.hstack(cols)
    path.write_text(",".join(names) + "\n" + "\n".join(",".join(f"{v:.9g}" for v in r) for r in data) + "\n",
                    encoding="utf-8")
    return path


# ------------------------------------------------------------------ 1. x-io: units and order from the header
def test_xio_header_units_are_used(tmp_path):
    p = _xio(tmp_path / "rad.csv", units={"gyr": "rad/s", "acc": "m/s^2", "mag": "nT"})
    assert detect_csv_preset(p) == "xio"
    rec = read_csv(p)
    acc, gyr, mag = smooth_signals(rec.t)
    assert np.max(np.abs(rec.gyr - gyr)) < 1e-6           # rad/s kept, not divided by 57.3
    assert np.max(np.abs(rec.acc - acc)) < 1e-5           # m/s^2 kept, not multiplied by g
    assert np.max(np.abs(rec.mag - mag)) < 1e-5           # nT -> uT


def test_xio_header_column_order_is_used(tmp_path):
    ref = read_csv(write_xio(tmp_path / "sensor_data.csv", duration=3.0))
    p = _xio(tmp_path / "swapped.csv", order=("acc", "mag", "t", "gyr"), units={"mag": "µT"})
    rec = read_csv(p, "xio")
    np.testing.assert_allclose(rec.t, ref.t)
    for s in ("acc", "gyr", "mag"):
        np.testing.assert_allclose(getattr(rec, s), getattr(ref, s), atol=1e-5)


def test_xio_time_unit_from_header(tmp_path):
    rec = read_csv(_xio(tmp_path / "ms.csv", units={"t": "ms"}, t_scale=1000.0))
    assert rec.t[-1] == pytest.approx(2.99, abs=0.011) and np.allclose(np.diff(rec.t), 0.01)


@pytest.mark.parametrize("change, match", [
    (("Gyroscope X (deg/s)", "Gyroscope X (rpm)"), r"'Gyroscope X \(rpm\)': unknown unit 'rpm'"),
    (("Gyroscope Y (deg/s)", "Gyroscope Y (rad/s)"), r"gyr axes have different units"),
    (("Accelerometer Z (g)", "Accelerometer Z"), r"'Accelerometer Z' gives no unit"),
])
def test_xio_header_unit_problems_are_errors(tmp_path, change, match):
    p = write_xio(tmp_path / "sensor_data.csv", duration=1.0)
    lines = p.read_text().splitlines(keepends=True)
    assert change[0] in lines[0]
    lines[0] = lines[0].replace(change[0], change[1])
    p.write_text("".join(lines))
    with pytest.raises(DataError, match=match) as ei:
        read_csv(p)
    assert str(p) in str(ei.value)


def test_xio_repeated_column_is_an_error(tmp_path):
    p = write_xio(tmp_path / "sensor_data.csv", duration=1.0)
    lines = p.read_text().splitlines()
    lines = [lines[0] + ",Gyroscope X (rad/s)"] + [ln + "," + ln.split(",")[1] for ln in lines[1:]]
    p.write_text("\n".join(lines) + "\n")
    with pytest.raises(DataError, match=r"two gyroscope X columns"):
        read_csv(p)


# ------------------------------------------------------------------ 2. non-numeric cells
def _acc_csv(path, n=300, edit=None):
    t = np.arange(n) * 0.01
    acc, _, _ = smooth_signals(t)
    rows = ["t,ax,ay,az"] + [f"{ti:.2f},{a[0]:.5f},{a[1]:.5f},{a[2]:.5f}" for ti, a in zip(t, acc)]
    for i, row in (edit or {}).items():
        rows[i] = row
    path.write_text("\n".join(rows) + "\n")
    return path


def test_non_numeric_cell_is_an_error_naming_the_line(tmp_path):
    p = _acc_csv(tmp_path / "garbage.csv", edit={150: "1.49,0.1,abc,9.8"})   # rows[150] is line 151
    with pytest.raises(DataError, match=r"line 151: value 'abc' is not a number") as ei:
        read_csv(p)
    assert str(p) in str(ei.value)
    q = _acc_csv(tmp_path / "quoted.csv", edit={10: '0.09,0.1,"x1",9.8'})
    with pytest.raises(DataError, match=r"line 11: value '\"x1\"' is not a number"):
        read_csv(q)
    r = _acc_csv(tmp_path / "under.csv", edit={20: "0.19,0.1,1_0,9.8"})       # float() would say 10
    with pytest.raises(DataError, match=r"line 21: value '1_0' is not a number"):
        read_csv(r)


def test_empty_and_nan_cells_are_still_repaired_and_reported(tmp_path):
    ok = read_csv(_acc_csv(tmp_path / "ok.csv"))
    p = _acc_csv(tmp_path / "gaps.csv", edit={100: "0.99,,0.5,9.8", 200: "1.99,0.1,nan,NaN"})
    rec = read_csv(p)
    assert any("interpolated" in r for r in rec.meta["repairs"])
    np.testing.assert_allclose(rec.acc, ok.acc, atol=0.05)
    assert np.isfinite(rec.acc).all()
    q = _acc_csv(tmp_path / "quoted_ok.csv", edit={50: '0.49,"0.1","0.2","9.8"'})   # quoted numbers are numbers
    assert read_csv(q).acc.shape == ok.acc.shape


def test_row_with_a_wrong_field_count_names_the_line(tmp_path):
    p = _acc_csv(tmp_path / "short.csv", edit={40: "0.39,0.1,9.8"})
    with pytest.raises(DataError, match=r"line 41 has 3 fields, expected 4"):
        read_csv(p)


# ------------------------------------------------------------------ 3. Oxford detection by time-stamp spacing
def _ms7(path, n=300):
    t = np.arange(n) * 0.01
    acc, gyr, _ = smooth_signals(t)
    ms = 1_700_000_000_000 + np.arange(n) * 10                             # integer unix ms, > 1e9
    path.write_text("\n".join(f"{m},{a[0]:.5f},{a[1]:.5f},{a[2]:.5f},{g[0]:.5f},{g[1]:.5f},{g[2]:.5f}"
                              for m, a, g in zip(ms, acc, gyr)) + "\n")
    return path


def test_integer_ms_seven_columns_is_not_oxford(tmp_path):
    p = _ms7(tmp_path / "ms7.csv")
    assert detect_csv_preset(p) is None
    with pytest.raises(DataError, match=r"assumed to be time in s.*median spacing of 10 s.*time_unit='ms'") as ei:
        load_recording(p)
    assert "overlap" not in str(ei.value) and str(p) in str(ei.value)
    rec = read_csv(p, time_unit="ms", gyr=(4, 5, 6))
    assert np.allclose(np.diff(rec.t), 0.01, atol=1e-6) and rec.gyr is not None  # epoch s: float64 grain


def test_oxford_still_detected_by_spacing(tmp_path):
    p = write_oxford(tmp_path / "user1_hand_1.csv", gt_steps=9)
    assert detect_csv_preset(p) == "oxford"
    assert load_recording(p).gt_steps == 9


def test_standard_xio_header_gives_the_preset_unchanged(tmp_path):
    """The header-derived map of a standard x-io file is the preset itself (same reading as before)."""
    from pathlib import Path

    from src.imu.csvfile import PRESETS

    assert read_csv(write_xio(tmp_path / "sensor_data.csv", duration=1.0)).meta["layout"] == repr(PRESETS["xio"])
    real = Path(__file__).resolve().parents[2] / ".." / "shared" / "data" / "imu" / "xio-fusion" / "sensor_data.csv"
    if real.is_file():
        assert read_csv(real).meta["layout"] == repr(PRESETS["xio"])


# ------------------------------------------------------------------ 4. truncated last line; lines before the header
def test_csv_cut_mid_number_in_its_last_line_is_rejected(tmp_path):
    """Before: an x-io file that lost its last 8 bytes (``-40.62421`` -> ``-4``) loaded silently."""
    full = write_xio(tmp_path / "sensor_data.csv", duration=2.0)
    data = full.read_bytes()
    assert data.endswith(b"\n")
    whole = read_csv(full)
    for n in (2, 5, 8):
        cut = tmp_path / f"cut{n}.csv"
        cut.write_bytes(data[:-n])
        with pytest.raises(DataError, match=r"cut%d\.csv: the file ends in the middle of a line: truncated last line"
                                             % n):
            load_recording(cut)
    # a cut exactly at a line end loses whole rows only: read as before
    at_eol = tmp_path / "at_eol.csv"
    at_eol.write_bytes(data[: data.rstrip(b"\n").rfind(b"\n") + 1])
    assert load_recording(at_eol).n < whole.n


def test_csv_without_a_final_line_end_loads_when_its_last_row_is_complete(tmp_path):
    """A writer that omits the final line end (phyphox does) with fixed decimals: its last row is read;
    the same file cut in its last number, or with varying decimals (no way to tell), is one clear error."""
    t = np.arange(300) / 100.0
    rows = [f"{a:.3f},{0.1 * np.sin(a):.5f},0.20000,{9.8 + 0.1 * np.sin(3 * a):.5f}" for a in t]
    ref = tmp_path / "ref.csv"
    ref.write_text("t,ax,ay,az\n" + "\n".join(rows) + "\n")
    nonl = tmp_path / "nonl.csv"
    nonl.write_text("t,ax,ay,az\n" + "\n".join(rows))
    a, b = read_csv(ref), read_csv(nonl)
    np.testing.assert_array_equal(a.acc, b.acc)
    cut = tmp_path / "cut.csv"
    cut.write_text("t,ax,ay,az\n" + "\n".join(rows)[:-3])
    with pytest.raises(DataError, match=r"truncated last line 301 \(column 4: '9\.\d\d' lacks the number format"):
        read_csv(cut)
    short = tmp_path / "short.csv"
    short.write_text("t,ax,ay,az\n" + "\n".join(rows)[:-8])
    with pytest.raises(DataError, match=r"truncated last line 301 \(3 of the 4 fields"):
        read_csv(short)
    var = tmp_path / "var.csv"
    var.write_text("t,ax,ay,az\n" + "\n".join(f"{a:g},0.1,0.2,{9.8 + np.sin(a):g}" for a in t))
    with pytest.raises(DataError, match=r"var\.csv: .*truncated last line 301 .*has no line end"):
        read_csv(var)
    one = tmp_path / "one.csv"                     # the only data row without a line end: too few rows, as before
    one.write_text("t,ax,ay,az\n0.0,0.1,0.2,9.8")
    with pytest.raises(DataError, match="only 1 data rows"):
        read_csv(one)


def test_blank_and_comment_lines_before_the_header_are_skipped(tmp_path):
    """Before: '# exported by ...' above the header gave "line 2: value 'time' is not a number", a blank
    first line "empty CSV file"."""
    t = np.arange(500) / 100.0
    body = "".join(f"{a:.3f},{0.1 * np.sin(a):.5f},0.20000,{9.8 + 0.1 * np.sin(3 * a):.5f}\n" for a in t)
    plain = tmp_path / "plain.csv"
    plain.write_text("time,ax,ay,az\n" + body)
    ref = read_csv(plain)
    for name, pre in (("comment.csv", "# exported by MyLogger v2\n"), ("blank.csv", "\n"),
                      ("both.csv", "\n# exported\n  \n")):
        p = tmp_path / name
        p.write_text(pre + "time,ax,ay,az\n" + body)
        rec = read_csv(p)
        np.testing.assert_array_equal(rec.acc, ref.acc)
        by_name = read_csv(p, CsvLayout(t="time", acc=("ax", "ay", "az")))   # the header's names are found
        np.testing.assert_array_equal(by_name.acc, ref.acc)
    nohdr = tmp_path / "nohdr.csv"
    nohdr.write_text("# no header\n\n" + body)
    np.testing.assert_array_equal(read_csv(nohdr).acc, ref.acc)
    xio = write_xio(tmp_path / "x.csv", duration=2.0)
    xc = tmp_path / "xc.csv"
    xc.write_text("# x-io Fusion export\n" + xio.read_text())
    assert detect_csv_preset(xc) == "xio"
    np.testing.assert_array_equal(read_csv(xc).gyr, read_csv(xio).gyr)


def test_a_commented_header_is_not_replaced_by_the_first_data_row(tmp_path):
    """np.savetxt(header=...) writes the header as '# t,ax,ay,az': with an explicit header=True layout the
    comment is the header; skipping it and taking the first data row for the header lost a sample silently."""
    t = np.arange(300) / 100.0
    data = np.c_[t, 0.1 * np.sin(t), np.full_like(t, 0.2), 9.8 + 0.1 * np.cos(t)]
    p = tmp_path / "savetxt.csv"
    np.savetxt(p, data, delimiter=",", header="t,ax,ay,az", fmt="%.6f")
    rec = read_csv(p, CsvLayout(t=0, acc=(1, 2, 3), header=True))
    assert len(rec.t) == len(t)
    np.testing.assert_allclose(rec.acc[0], data[0, 1:4])
