"""Readers on tiny fixture files written in the exact on-disk formats."""
from __future__ import annotations

import numpy as np
import pymap3d
import pytest

from src.imu import detect_format, load_recording, read_csv, read_ipin, read_phyphox
from src.imu.csvfile import CsvLayout, detect_csv_preset
from src.utils.errors import DataError

from ._fixtures import smooth_signals, write_ipin, write_oxford, write_phyphox, write_xio

LAT0, LON0 = 49.461316433032, 11.110964442580


def test_ipin_reader_clock_mapping_and_resampling(tmp_path):
    offset = -65093.5
    posi = [(1.0, LAT0, LON0), (3.0, LAT0 + 1e-4, LON0), (5.0, LAT0 + 1e-4, LON0 + 1e-4)]
    p = write_ipin(tmp_path / "log.txt", duration=6.0, offset=offset, posi=posi)
    rec = read_ipin(p, fs=100.0)
    # sensor clock mapped onto the app clock: the constant is the median app-minus-sensor offset,
    # (sensor = capture time - offset, app = capture time + latency uniform in 0.5..4 ms)
    assert rec.meta["clock_offset_s"] == pytest.approx(offset + 0.00225, abs=0.001)
    # uniform 100 Hz grid on the app clock, within the common interval of the three sensors
    assert np.allclose(np.diff(rec.t), 0.01)
    assert rec.fs == 100.0 and rec.t[0] >= 0.05
    # linear interpolation of 50 Hz ACCE reproduces the smooth signal at the grid times
    # (capture time of a grid time t: sensor time t - clock_offset, plus offset)
    ts = rec.t - rec.meta["clock_offset_s"] + offset
    acc, gyr, mag = smooth_signals(ts)
    assert np.max(np.abs(rec.acc - acc)) < 0.05
    assert np.max(np.abs(rec.gyr - gyr)) < 2e-3
    assert np.max(np.abs(rec.mag - mag)) < 0.02  # MAGN header has the ';;' typo, data lines do not
    # POSI -> local east/north with the first point as origin
    assert rec.origin_wgs84 == pytest.approx((LAT0, LON0))
    g = rec.gt_points
    assert g.shape == (3, 3)
    assert np.allclose(g[:, 0], [1.0, 3.0, 5.0])
    assert np.allclose(g[0, 1:], 0.0)
    e, n, _ = pymap3d.geodetic2enu(LAT0 + 1e-4, LON0 + 1e-4, 0, LAT0, LON0, 0)
    assert np.allclose(g[2, 1:], [e, n], atol=1e-6)
    assert 11.0 < g[1, 2] < 11.2 and abs(g[1, 1]) < 1e-6       # 1e-4 deg of latitude ~ 11.1 m north
    assert rec.gt_distance == pytest.approx(g[1, 2] + e, rel=1e-3)
    assert detect_format(p) == "ipin"


def test_ipin_missing_sensor_and_bad_lines(tmp_path):
    p = write_ipin(tmp_path / "nogyro.txt", rate={"ACCE": 50.0, "MAGN": 50.0})
    with pytest.raises(DataError, match="gyroscope.*missing") as ei:
        read_ipin(p)
    assert str(p) in str(ei.value)
    rec = read_ipin(p, required=("acc", "mag"))
    assert rec.gyr is None and rec.mag is not None

    def drop_fields(kind, rows):
        if kind == "GYRO":
            rows[10] = rows[10][:4] + [float("nan"), 3]
        return rows
    p2 = write_ipin(tmp_path / "nan.txt", mutate=drop_fields)
    rec = read_ipin(p2)  # one NaN gyro sample: interpolated (documented repair)
    assert np.all(np.isfinite(rec.gyr))
    assert any("interpolated" in r for r in rec.meta["repairs"])


def test_ipin_disagreeing_clocks(tmp_path):
    def shift(kind, rows):
        if kind == "MAGN":
            for r in rows:
                r[1] += 0.5
        return rows
    p = write_ipin(tmp_path / "clock.txt", mutate=shift)
    with pytest.raises(DataError, match="clocks"):
        read_ipin(p)


def test_phyphox_reader(tmp_path):
    d = write_phyphox(tmp_path / "walk")
    rec = load_recording(d, gt_steps=12, gt_distance=8.0, gt_closed_loop=True)
    assert detect_format(d) == "phyphox"
    assert rec.meta["reader"] == "phyphox"
    assert rec.gt_steps == 12 and rec.gt_distance == 8.0 and rec.gt_closed_loop
    acc, gyr, mag = smooth_signals(rec.t)
    assert np.max(np.abs(rec.acc - acc)) < 0.01   # 100.7 Hz -> 100 Hz linear interpolation
    assert np.max(np.abs(rec.mag - mag)) < 1e-3
    # a missing file is named in the error
    (d / "Gyroscope.csv").unlink()
    with pytest.raises(DataError, match="Gyroscope.csv"):
        read_phyphox(d)
    rec = read_phyphox(d, required=("acc",))
    assert rec.gyr is None


def test_phyphox_units_from_header(tmp_path):
    d = write_phyphox(tmp_path / "g", acc_unit="g")
    rec = read_phyphox(d)   # header says (g): converted
    assert np.median(np.linalg.norm(rec.acc, axis=1)) == pytest.approx(9.83, abs=0.2)


def test_oxford_csv_preset(tmp_path):
    p = write_oxford(tmp_path / "user1_hand_1.csv", gt_steps=9)
    assert detect_csv_preset(p) == "oxford"
    rec = load_recording(p)
    assert rec.gyr is None and rec.mag is None
    assert rec.gt_steps == 9                               # last row of the ground-truth column
    assert any("all-zero" in r for r in rec.meta["repairs"])  # the leading zero row is dropped
    assert rec.t[0] == pytest.approx(1012.47154, abs=1e-4)  # ns -> s
    assert np.allclose(np.diff(rec.t), 0.01)


def test_xio_csv_units(tmp_path):
    p = write_xio(tmp_path / "sensor_data.csv")
    assert detect_csv_preset(p) == "xio"
    rec = load_recording(p)
    acc, gyr, mag = smooth_signals(rec.t)
    assert np.max(np.abs(rec.acc - acc)) < 1e-4          # g -> m/s^2
    assert np.max(np.abs(rec.gyr - gyr)) < 1e-6          # deg/s -> rad/s
    # declaring the wrong units is caught by the unit checks
    with pytest.raises(DataError, match="look like g"):
        read_csv(p, "xio", units={"acc": "m/s^2"})


def test_generic_csv_column_map(tmp_path):
    t = np.arange(0, 4, 0.005)
    acc, gyr, _ = smooth_signals(t)
    p = tmp_path / "custom.csv"
    rows = ["ms;gx;gy;gz;ax;ay;az"] + [";".join(f"{v:.6f}" for v in (ti * 1000, *g, *a)) for ti, g, a in zip(t, gyr, acc)]
    p.write_text("\n".join(rows) + "\n")
    layout = CsvLayout(t="ms", acc=("ax", "ay", "az"), gyr=("gx", "gy", "gz"), time_unit="ms")
    rec = read_csv(p, layout, fs=50.0)
    assert rec.fs == 50.0 and np.allclose(np.diff(rec.t), 0.02)
    acc2, gyr2, _ = smooth_signals(rec.t)
    assert np.max(np.abs(rec.acc - acc2)) < 1e-3
    assert np.max(np.abs(rec.gyr - gyr2)) < 1e-4
    with pytest.raises(DataError, match="no column named"):
        read_csv(p, CsvLayout(t="time", acc=("ax", "ay", "az")))


def test_detect_format_errors(tmp_path):
    with pytest.raises(DataError, match="not found"):
        detect_format(tmp_path / "nope.txt")
    (tmp_path / "empty_dir").mkdir()
    with pytest.raises(DataError, match="not a phyphox"):
        detect_format(tmp_path / "empty_dir")
    with pytest.raises(DataError, match="unknown format"):
        load_recording(tmp_path, format="matlab")


def test_unit_shorthands(tmp_path):
    d = write_phyphox(tmp_path / "w", acc_unit="m/s^2")
    rec_ok = load_recording(d)
    # a phyphox folder whose header claims m/s^2 but holds g: rejected, then converted on request
    for f in ("Accelerometer.csv",):
        lines = (d / f).read_text(encoding="utf-8").splitlines()
        vals = np.array([[float(v) for v in l.split(",")] for l in lines[1:]])
        vals[:, 1:] /= 9.80665
        (d / f).write_text(lines[0] + "\n" + "\n".join(",".join(f"{v:.9E}" for v in r) for r in vals) + "\n",
                           encoding="utf-8")
    with pytest.raises(DataError, match="acc_unit='g'"):
        load_recording(d)
    rec = load_recording(d, acc_unit="g")
    assert np.allclose(rec.acc, rec_ok.acc, atol=1e-6)


def test_ipin_empty_value_is_an_error_not_a_shift(tmp_path):
    """An empty field in a data line must not move the values after it one column left."""
    p = write_ipin(tmp_path / "ok.txt")
    lines = p.read_text().splitlines(keepends=True)
    i = next(k for k, ln in enumerate(lines) if ln.startswith("ACCE;"))
    f = lines[i].rstrip("\n").split(";")
    f[3] = ""                                            # Acc_X emptied, the field kept
    lines[i] = ";".join(f) + "\n"
    bad = tmp_path / "empty.txt"
    bad.write_text("".join(lines))
    with pytest.raises(DataError, match="malformed ACCE line") as ei:
        read_ipin(bad)
    assert str(bad) in str(ei.value)
    lines[i] = ";".join(p.read_text().splitlines()[i].split(";")) + ";\n"   # a trailing ';' is harmless
    (tmp_path / "trail.txt").write_text("".join(lines))
    np.testing.assert_array_equal(read_ipin(tmp_path / "trail.txt").acc, read_ipin(p).acc)


def test_closed_loop_flag_reaches_ipin_and_ilc_recordings(tmp_path):
    from pathlib import Path

    p = write_ipin(tmp_path / "loop.txt")
    assert not load_recording(p).gt_closed_loop
    assert load_recording(p, gt_closed_loop=True).gt_closed_loop
    ilc = Path(__file__).resolve().parents[1] / "fixtures" / "imu" / "ilc_excerpt.txt"
    assert load_recording(ilc, gt_closed_loop=True).gt_closed_loop


def test_ilc_phone_orientation_is_in_time_order(tmp_path):
    from pathlib import Path

    src = Path(__file__).resolve().parents[1] / "fixtures" / "imu" / "ilc_excerpt.txt"
    lines = src.read_text(encoding="utf-8").splitlines(keepends=True)
    rot = [k for k, ln in enumerate(lines) if "\tTYPE_ROTATION_VECTOR\t" in ln]
    a, b = rot[2], rot[5]
    lines[a], lines[b] = lines[b], lines[a]               # two rotation-vector lines out of order
    swapped = tmp_path / "swapped.txt"
    swapped.write_text("".join(lines), encoding="utf-8")
    po, ref = load_recording(swapped).phone_orientation, load_recording(src).phone_orientation
    assert np.all(np.diff(po[:, 0]) >= 0)
    np.testing.assert_array_equal(po, ref)


def test_recording_grid_check_holds_for_epoch_time_stamps():
    from src.imu.recording import Recording

    t = 1.7e9 + np.arange(2000) / 100.0
    Recording(t=t, fs=100.0, acc=np.zeros((2000, 3)))   # uniform: accepted
    t2 = t.copy()
    t2[1000:] += 10.0                                     # a 10 s hole
    with pytest.raises(DataError, match="not uniform"):
        Recording(t=t2, fs=100.0, acc=np.zeros((2000, 3)))


def test_csv_with_a_header_only_says_so(tmp_path):
    p = tmp_path / "hdr.csv"
    p.write_text("t,ax,ay,az\n")
    with pytest.raises(DataError, match="no data rows"):
        read_csv(p)


def test_a_units_key_that_is_no_sensor_is_an_error(tmp_path):
    """Before: ``units={"gyro": "deg/s"}`` was dropped and the data read unconverted."""
    from pathlib import Path

    ilc = Path(__file__).resolve().parents[1] / "fixtures" / "imu" / "ilc_excerpt.txt"
    files = [write_phyphox(tmp_path / "w"), write_ipin(tmp_path / "i.txt"), write_oxford(tmp_path / "user1_hand_1.csv"),
             write_xio(tmp_path / "sensor_data.csv"), ilc]
    for p in files:
        with pytest.raises(DataError, match=r"units: unknown sensor key 'gyro' \(expected: keys acc, gyr, mag\)") as ei:
            load_recording(p, units={"gyro": "deg/s"})
        assert str(ei.value).startswith(str(p))
    with pytest.raises(DataError, match="'accel', 'gyro'"):
        read_csv(files[2], units={"gyro": "deg/s", "accel": "g", "acc": "m/s^2"})
    assert load_recording(files[0], units={"gyr": "rad/s"}).meta["units_in"]["gyr"] == "rad/s"


def _strip_final_newline(folder):
    """phyphox writes no line end after the last row."""
    for f in ("Accelerometer.csv", "Gyroscope.csv", "Magnetometer.csv"):
        (folder / f).write_bytes((folder / f).read_bytes().rstrip(b"\n"))


def test_phyphox_file_cut_in_its_last_line_is_rejected(tmp_path):
    """Before: Gyroscope.csv that lost 3 bytes (``-5.550370365E-2`` -> ``-5.550370365``) loaded with a
    last value 100x too large."""
    d = write_phyphox(tmp_path / "w")
    ref = read_phyphox(d)
    _strip_final_newline(d)
    rec = read_phyphox(d)                           # as phyphox writes it: read exactly as before
    for s in ("acc", "gyr", "mag"):
        np.testing.assert_array_equal(getattr(rec, s), getattr(ref, s))
    g = (d / "Gyroscope.csv").read_bytes()
    e = g.rfind(b"E")                               # the last number's exponent
    for end, match in ((e, r"column 4: '-?\d\.\d{9}' lacks the number format of the other rows, e\.g\. '"),
                       (e + 1, r"column 4: '-?\d\.\d{9}E' lacks"), (e - 3, r"column 4: '-?\d\.\d{6}' lacks"),
                       (g.rfind(b",") - 2, r"3 of the 4 fields")):
        (d / "Gyroscope.csv").write_bytes(g[:end])
        with pytest.raises(DataError, match=r"Gyroscope\.csv: the file ends in the middle of a line: "
                                            r"truncated last line \d+ \(" + match):
            read_phyphox(d)


def test_phyphox_header_only_and_truncated_compressed_are_one_line(tmp_path):
    """Before: a header-only export printed a numpy UserWarning before the error; a cut .csv.gz said
    '...csv.gz: malformed numeric data: ...csv.gz: corrupt or truncated compressed file'."""
    import gzip
    import warnings

    d = write_phyphox(tmp_path / "hdr")
    for f in ("Accelerometer.csv", "Gyroscope.csv", "Magnetometer.csv"):
        (d / f).write_text((d / f).read_text(encoding="utf-8").splitlines()[0] + "\n", encoding="utf-8")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with pytest.raises(DataError, match=r"Accelerometer\.csv: no data rows \(the file has a header only\)"):
            read_phyphox(d)
    z = write_phyphox(tmp_path / "gz")
    acc = z / "Accelerometer.csv"
    blob = gzip.compress(acc.read_bytes())
    acc.unlink()
    (z / "Accelerometer.csv.gz").write_bytes(blob[: len(blob) // 2])
    with pytest.raises(DataError) as ei:
        read_phyphox(z)
    msg = str(ei.value)
    assert msg.startswith(f"{z / 'Accelerometer.csv.gz'}: corrupt or truncated compressed file")
    assert msg.count("Accelerometer.csv.gz") == 1 and "malformed" not in msg


def test_folder_or_file_given_with_the_wrong_format_says_so(tmp_path):
    """Before: a folder with format=csv / ipin / ilc was reported as 'file not found'."""
    d = write_phyphox(tmp_path / "walk")
    for fmt, what in (("csv", "a CSV file"), ("ipin", "an IPIN GetSensorData logfile"),
                      ("ilc", "an ILC 2.0 path file")):
        with pytest.raises(DataError, match=f"walk: is a folder, not {what}$"):
            load_recording(d, format=fmt)
    f = write_ipin(tmp_path / "i.txt")
    with pytest.raises(DataError, match=r"i\.txt: is a file, not a phyphox export folder$"):
        load_recording(f, format="phyphox")
    with pytest.raises(DataError, match="not found"):
        load_recording(tmp_path / "nope.csv", format="csv")
