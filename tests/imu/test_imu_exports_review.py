"""IMU recordings as real apps export them (review imu_exports): one line per sensor reading in ms, Sensor
Logger's folder and single CSV (``time,seconds_elapsed,z,y,x``, time in ns), gravity-free ("Linear
Acceleration") data, UTF-16 files, a header-less CSV with gyroscope and magnetometer columns."""
from __future__ import annotations

import gzip
import logging
from pathlib import Path

import numpy as np
import pytest

from src.imu import load_recording, read_csv, read_phyphox
from src.imu.streams import Stream, build_recording, check_units
from src.utils.errors import DataError

from ._fixtures import smooth_signals, write_phyphox

T0NS = 1698765432000000000


# -- 1. one line per sensor reading, integer ms sharing each stamp -------------------------------------------

def _per_reading_ms(path: Path, duration: float = 4.0) -> Path:
    t = np.arange(0.0, duration, 0.02)
    acc, gyr, mag = smooth_signals(t)
    lines = ["timestamp,acc_x,acc_y,acc_z,gyr_x,gyr_y,gyr_z,mag_x,mag_y,mag_z"]
    for k, tk in enumerate(t):
        ms = 1574138790658 + int(round(tk * 1000))
        for j, v in enumerate((acc[k], gyr[k], mag[k])):   # acc, gyr, mag lines at the same ms, as Android loggers
            cells = [""] * 9
            cells[3 * j:3 * j + 3] = [f"{x:.6f}" for x in v]
            lines.append(f"{ms}," + ",".join(cells))
    path.write_text("\n".join(lines) + "\n")
    return path


def test_per_reading_csv_in_ms_gets_the_time_unit_hint_not_a_gap(tmp_path):
    """Before: the median spacing of the rows was 0 (three lines a stamp), the time-unit check passed, the error
    named a 20 s gap and allow_gaps=True loaded a walk 1000 times too slow without a word."""
    p = _per_reading_ms(tmp_path / "walk.csv")
    for kw in ({}, {"allow_gaps": True}):
        with pytest.raises(DataError, match=r"assumed to be time in s; its median spacing of 20 s .*time_unit='ms'"):
            read_csv(p, **kw)
    rec = read_csv(p, time_unit="ms")
    assert rec.gyr is not None and rec.mag is not None and rec.duration == pytest.approx(3.98, abs=0.02)


# -- 2. a Sensor Logger folder is no phyphox export ----------------------------------------------------------

def _sensor_logger_file(path: Path, x: np.ndarray, t: np.ndarray) -> Path:
    rows = [f"{T0NS + int(round(tk * 1e9))},{tk:.6f},{v[2]:.9g},{v[1]:.9g},{v[0]:.9g}" for tk, v in zip(t, x)]
    path.write_text("time,seconds_elapsed,z,y,x\n" + "\n".join(rows) + "\n")
    return path


def test_sensor_logger_folder_is_refused_in_one_line_not_read_as_phyphox(tmp_path):
    """Before: columns 1-3 (seconds_elapsed, z, y) were the axes and the ns time a 'gap'; allow_gaps=True then
    allocated 10 TiB (MemoryError)."""
    d = tmp_path / "sensorlogger"
    d.mkdir()
    t = np.arange(0.0, 3.0, 0.01)
    for name, x in zip(("Accelerometer.csv", "Gyroscope.csv", "Magnetometer.csv"), smooth_signals(t)):
        _sensor_logger_file(d / name, x, t)
    for kw in ({}, {"allow_gaps": True}):
        with pytest.raises(DataError, match=r"Accelerometer\.csv: header 'time,seconds_elapsed,z,y,x' is not a "
                                            r"phyphox export's .*Sensor Logger .*TotalAcceleration\.csv") as ei:
            load_recording(d, **kw)
        assert "\n" not in str(ei.value)


def _phyphox_with_header(d: Path, header: str, order=(1, 2, 3)) -> Path:
    """write_phyphox's folder with the accelerometer's header replaced and its axis columns reordered."""
    acc = d / "Accelerometer.csv"
    lines = acc.read_text(encoding="utf-8").splitlines()
    rows = [l.split(",") for l in lines[1:]]
    acc.write_text(header + "\n" + "\n".join(",".join([r[0]] + [r[j] for j in order]) for r in rows) + "\n",
                   encoding="utf-8")
    return d


def test_phyphox_axes_are_read_by_their_header_names(tmp_path):
    ref = read_phyphox(write_phyphox(tmp_path / "ref"))
    d = _phyphox_with_header(write_phyphox(tmp_path / "zyx"), '"Time (s)","Z (m/s^2)","Y (m/s^2)","X (m/s^2)"', (3, 2, 1))
    assert np.array_equal(read_phyphox(d).acc, ref.acc)
    d = _phyphox_with_header(write_phyphox(tmp_path / "long"), '"Time (s)","Acceleration x (m/s^2)","Acceleration y '
                             '(m/s^2)","Acceleration z (m/s^2)"')
    assert np.array_equal(read_phyphox(d).acc, ref.acc)
    d = _phyphox_with_header(write_phyphox(tmp_path / "noaxes"), '"Time (s)","A (m/s^2)","B (m/s^2)","C (m/s^2)"')
    with pytest.raises(DataError, match=r"is not a phyphox export's .*0 x columns, 0 y columns, 0 z columns"):
        read_phyphox(d)


def test_build_recording_refuses_an_absurd_grid_in_one_line(tmp_path):
    """ns time stamps read as s, gaps interpolated across: one line, not a TiB allocation."""
    t = T0NS + np.arange(100) * 1e7          # 100 Hz in ns, read as s: 1e7 "s" apart
    acc, _, _ = smooth_signals(np.arange(100) * 0.01)
    with pytest.raises(DataError, match=r"f\.csv: the recording would span .* days\), .* samples at 100 Hz .*are the "
                                        r"time stamps in seconds\?"):
        build_recording({"acc": Stream(t, acc, "f.csv")}, source="f.csv", allow_gaps=True)
    with pytest.raises(DataError, match=r"median spacing of 1\.0+\d*e\+07 s is over max_gap_s=0\.5 s too: no sensor rate; "
                                        r"are the time stamps in seconds\?$"):
        build_recording({"acc": Stream(t, acc, "f.csv")}, source="f.csv")


# -- 3. Sensor Logger's single CSV: bare x, y, z ----------------------------------------------------------------

def test_sensor_logger_csv_reads_x_y_z_by_name(tmp_path):
    """Before: acc = (seconds_elapsed, z, y), with no warning."""
    t = np.arange(0.0, 5.0, 0.01)
    acc, _, _ = smooth_signals(t)
    p = _sensor_logger_file(tmp_path / "TotalAcceleration.csv", acc, t)
    with pytest.raises(DataError, match=r"time_unit='ns'"):
        read_csv(p)
    rec = read_csv(p, time_unit="ns")
    assert np.allclose(rec.acc[0], acc[0], atol=1e-6)
    assert np.max(np.abs(rec.acc - smooth_signals(rec.t - rec.t[0])[0])) < 1e-3
    gyro = _sensor_logger_file(tmp_path / "Gyroscope.csv", acc, t)   # bare x, y, z of another sensor's file
    with pytest.raises(DataError, match=r"Gyroscope\.csv: header names bare axis columns .* not an accelerometer"):
        read_csv(gyro, time_unit="ns")


def test_header_naming_a_time_where_the_default_reads_an_axis_is_refused(tmp_path):
    p = tmp_path / "walk.csv"
    t = np.arange(0.0, 3.0, 0.01)
    acc, _, _ = smooth_signals(t)
    p.write_text("stamp,seconds_elapsed,a,b,c\n" + "\n".join(f"{tk},{tk},{v[0]},{v[1]},{v[2]}" for tk, v in zip(t, acc)) + "\n")
    with pytest.raises(DataError, match=r"column 1 is 'seconds_elapsed', not an axis"):
        read_csv(p)
    rec = read_csv(p, {"t": 0, "acc": [2, 3, 4]})
    assert np.allclose(rec.acc[0], acc[0])


# -- 4. gravity-free data -------------------------------------------------------------------------------------

def _linear(n: int = 3000) -> np.ndarray:
    t = np.arange(n) / 100.0
    return np.column_stack([1.2 * np.sin(2 * np.pi * 1.8 * t), 0.8 * np.cos(2 * np.pi * 0.9 * t),
                            1.5 * np.sin(2 * np.pi * 1.8 * t + 1.0)])


def test_gravity_free_data_are_said_to_be_linear_acceleration_not_g():
    """Before: 'data look like g ... pass acc_unit='g''; that option then passed linear acceleration x9.81."""
    lin = _linear()
    with pytest.raises(DataError, match=r"gravity seems removed \(linear acceleration") as ei:
        check_units(lin, "acc", "f.csv", declared="m/s^2")
    assert "acc_unit" not in str(ei.value) and "look like g" not in str(ei.value)
    with pytest.raises(DataError, match=r"\(converted from g\) .*gravity seems removed"):
        check_units(lin * 9.80665, "acc", "f.csv", declared="g")
    acc, _, _ = smooth_signals(np.arange(3000) / 100.0)
    assert check_units(acc, "acc") is None
    with pytest.raises(DataError, match=r"look like g, not m/s\^2, though the unit 'm/s\^2' was declared.*acc_unit='g'"):
        check_units(acc / 9.80665, "acc", "f.csv", declared="m/s^2")   # g data under an m/s^2 header: still g


def test_phyphox_linear_acceleration_header_is_refused(tmp_path):
    d = _phyphox_with_header(write_phyphox(tmp_path / "lin"), '"Time (s)","Linear Acceleration x (m/s^2)","Linear '
                             'Acceleration y (m/s^2)","Linear Acceleration z (m/s^2)"')
    for kw in ({}, {"acc_unit": "g"}):
        with pytest.raises(DataError, match=r"linear acceleration, gravity removed") as ei:
            load_recording(d, **kw)
        assert "acc_unit" not in str(ei.value)


# -- 5. UTF-16 files -------------------------------------------------------------------------------------------

@pytest.mark.parametrize("encoding", ["utf-16", "utf-16-be", "utf-16-le", "utf-32"])
def test_utf16_csv_is_decoded(tmp_path, encoding):
    """Before: 'line 2: value '\\x003\\x00.\\x004...' is not a number' (phyphox: 'truncated last line')."""
    t = np.arange(0.0, 3.0, 0.01)
    acc, _, _ = smooth_signals(t)
    text = "t,acc_x,acc_y,acc_z\n" + "\n".join(f"{tk:.3f},{v[0]:.6f},{v[1]:.6f},{v[2]:.6f}" for tk, v in zip(t, acc)) + "\n"
    (tmp_path / "utf8.csv").write_text(text, encoding="utf-8")
    ref = read_csv(tmp_path / "utf8.csv")
    bom = {"utf-16-be": b"\xfe\xff", "utf-16-le": b""}.get(encoding, b"")   # utf-16-le: no BOM at all
    (tmp_path / "u.csv").write_bytes(bom + text.encode(encoding))
    assert np.array_equal(read_csv(tmp_path / "u.csv").acc, ref.acc)
    (tmp_path / "u.csv.gz").write_bytes(gzip.compress(bom + text.encode(encoding)))
    assert np.array_equal(load_recording(tmp_path / "u.csv.gz").acc, ref.acc)


def test_utf16_phyphox_folder_and_folder_mode(tmp_path, capsys):
    from src.pdr.folder import recording_paths

    ref = read_phyphox(write_phyphox(tmp_path / "ref"))
    d = write_phyphox(tmp_path / "walks" / "u16")
    for f in d.iterdir():   # phyphox writes no final line end
        f.write_bytes(f.read_text(encoding="utf-8").rstrip("\n").encode("utf-16"))
    rec = read_phyphox(d)
    assert np.array_equal(rec.acc, ref.acc) and np.array_equal(rec.mag, ref.mag)
    text = (d / "Accelerometer.csv").read_bytes().decode("utf-16").replace('"Time (s)","X (m/s^2)","Y (m/s^2)",'
                                                                          '"Z (m/s^2)"', "t,acc_x,acc_y,acc_z")
    (tmp_path / "walks" / "acc16.csv").write_bytes((text + "\n").encode("utf-16"))
    assert [p.name for p in recording_paths(tmp_path / "walks")] == ["acc16.csv", "u16"]
    assert "skipped" not in capsys.readouterr().err


# -- 6. header-less CSV with more than t + acc -----------------------------------------------------------------

def test_headerless_csv_with_unread_columns_warns_once(tmp_path, caplog):
    """Before: gyroscope and magnetometer columns silently dropped (src.pdr walked a straight line)."""
    t = np.arange(0.0, 3.0, 0.01)
    acc, gyr, mag = smooth_signals(t)
    p = tmp_path / "noheader10.csv"
    np.savetxt(p, np.column_stack([t, acc, gyr, mag]), delimiter=",", fmt="%.9g")
    with caplog.at_level(logging.WARNING):
        rec = read_csv(p)
    w = rec.meta["warnings"]
    assert len(w) == 1 and w[0].startswith(f"{p}: 10 columns and no header") and "columns 4-9 are not" in w[0]
    assert "csv_layout={t: 0, acc: [1, 2, 3], gyr: [4, 5, 6], mag: [7, 8, 9]}" in w[0]
    assert [r.getMessage() for r in caplog.records].count(w[0]) == 1
    rec = read_csv(p, {"t": 0, "acc": [1, 2, 3], "gyr": [4, 5, 6], "mag": [7, 8, 9]})   # the way the warning names
    assert rec.mag is not None and "warnings" not in rec.meta
    np.savetxt(p, np.column_stack([t, acc]), delimiter=",", fmt="%.9g")    # t + acc only: nothing unread
    assert "warnings" not in read_csv(p).meta
