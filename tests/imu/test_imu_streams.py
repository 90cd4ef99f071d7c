"""Bad input: every case gets a clear DataError naming the file, or a documented repair."""
from __future__ import annotations

import numpy as np
import pytest

from src.imu.recording import Recording
from src.imu.streams import Stream, build_recording, clean_stream
from src.utils.errors import DataError

FILE = "/data/rec/acc.csv"


def _streams(n=500, fs=100.0, acc_scale=1.0, gyr_scale=1.0, mag_scale=1.0):
    t = np.arange(n) / fs
    acc = np.column_stack([0.1 * np.sin(t), 0.2 * np.cos(t), 9.81 + np.sin(7 * t)]) * acc_scale
    gyr = np.column_stack([0.1 * np.sin(t), 0.1 * np.cos(t), 0.2 + 0 * t]) * gyr_scale
    mag = np.column_stack([20 + 0 * t, 1 + 0 * t, -40 + 0 * t]) * mag_scale
    return t, {"acc": Stream(t, acc, FILE), "gyr": Stream(t, gyr, FILE), "mag": Stream(t, mag, FILE)}


def test_good_streams_resample_exactly_on_same_grid():
    t, s = _streams()
    rec = build_recording(s, fs=100.0, source=FILE)
    assert isinstance(rec, Recording) and rec.n == 500
    assert np.allclose(rec.acc, s["acc"].x) and np.allclose(rec.t, t)


def test_missing_required_sensor():
    _, s = _streams()
    s["mag"] = None
    with pytest.raises(DataError, match="magnetometer data are missing") as ei:
        build_recording(s, required=("acc", "gyr", "mag"), source=FILE)
    assert FILE in str(ei.value)
    assert build_recording(s, required=("acc", "gyr")).mag is None


def test_non_monotonic_timestamps():
    t, s = _streams()
    t2 = t.copy()
    t2[100], t2[101] = t[101], t[100]
    with pytest.raises(DataError, match="not monotonic") as ei:
        clean_stream(Stream(t2, s["acc"].x, FILE), "acc")
    assert FILE in str(ei.value)


def test_exact_duplicates_dropped_conflicting_duplicates_rejected():
    t, s = _streams()
    x = s["acc"].x
    td = np.insert(t, 50, t[50])
    xd = np.insert(x, 50, x[50], axis=0)
    notes: list[str] = []
    c = clean_stream(Stream(td, xd, FILE), "acc", notes=notes)
    assert c.t.shape[0] == t.shape[0] and np.array_equal(c.t, t)
    assert any("duplicate" in n for n in notes)
    xc = xd.copy()
    xc[51] += 1.0
    with pytest.raises(DataError, match="duplicated time stamp"):
        clean_stream(Stream(td, xc, FILE), "acc")


def test_interleaved_csv_lines_sharing_a_time_stamp_are_no_conflict(tmp_path):
    """One line per sensor reading, the same time stamp, the other sensors' cells empty: each
    stream sees its value and an all-missing row at that time (before: "different values")."""
    from src.imu.csvfile import read_csv

    t, s = _streams(n=300)
    acc, gyr = s["acc"].x, s["gyr"].x
    p = tmp_path / "interleaved.csv"
    rows = ["t,ax,ay,az,gx,gy,gz"]
    for k in range(t.shape[0]):
        a = ",".join(f"{v:.6f}" for v in acc[k])
        g = ",".join(f"{v:.6f}" for v in gyr[k])
        rows += [f"{t[k]:.3f},{a},,,", f"{t[k]:.3f},,,,{g}"] if k % 2 else [f"{t[k]:.3f},,,,{g}", f"{t[k]:.3f},{a},,,"]
    p.write_text("\n".join(rows) + "\n")
    rec = read_csv(p, t=0, acc=(1, 2, 3), gyr=(4, 5, 6))
    assert rec.n == 300 and np.allclose(rec.acc, acc, atol=1e-6) and np.allclose(rec.gyr, gyr, atol=1e-6)
    assert any("empty rows sharing a time stamp" in n for n in rec.meta["repairs"])
    # a partly missing row is still a conflicting duplicate
    td = np.insert(t, 50, t[50])
    xd = np.insert(acc, 50, [np.nan, np.nan, 1.0], axis=0)
    with pytest.raises(DataError, match="duplicated time stamp"):
        clean_stream(Stream(td, xd, FILE), "acc")


def test_short_nan_run_interpolated_long_run_rejected():
    t, s = _streams()
    x = s["gyr"].x.copy()
    x[:, 2] = 0.2 + 0.5 * t        # a ramp: a held or nearest sample is not the interpolated value
    truth = x.copy()
    x[100:105] = np.nan            # 5 samples: 0.06 s between the surrounding valid samples
    notes: list[str] = []
    rec = build_recording({"acc": s["acc"], "gyr": Stream(t, x, FILE)}, source=FILE)
    assert np.all(np.isfinite(rec.gyr))
    np.testing.assert_allclose(rec.gyr[100:105, 2], 0.2 + 0.5 * t[100:105], rtol=0, atol=1e-9)  # linear across the run
    np.testing.assert_allclose(rec.gyr[95:110, :2], truth[95:110, :2], rtol=0, atol=2e-4)      # sin / cos: chord error only
    # off the source grid too (50 Hz output between the 100 Hz samples): the ramp, not the previous sample
    rec50 = build_recording({"acc": s["acc"], "gyr": Stream(t - 0.005, truth, FILE)}, fs=50.0, source=FILE)
    assert rec50.t[0] == 0.0 and rec50.n > 200        # the grid lies half-way between the gyro samples
    np.testing.assert_allclose(rec50.gyr[:, 2], 0.2 + 0.5 * (rec50.t + 0.005), rtol=0, atol=1e-9)
    x[200:230] = np.nan            # 0.31 s > 0.1 s
    with pytest.raises(DataError, match="NaN") as ei:
        clean_stream(Stream(t, x, FILE), "gyr", notes=notes)
    assert FILE in str(ei.value)


def test_leading_nan_trimmed():
    t, s = _streams()
    x = s["acc"].x.copy()
    x[:3] = np.nan
    c = clean_stream(Stream(t, x, FILE), "acc")
    assert c.t[0] == t[3]


def test_gap_over_half_second():
    t, s = _streams()
    keep = (t < 2.0) | (t > 2.7)
    with pytest.raises(DataError, match="gap of 0.7") as ei:
        build_recording({"acc": Stream(t[keep], s["acc"].x[keep], FILE)}, source=FILE)
    assert FILE in str(ei.value)
    rec = build_recording({"acc": Stream(t[keep], s["acc"].x[keep], FILE)}, allow_gaps=True)
    assert rec.meta["gaps"] and rec.meta["gaps"][0][1] - rec.meta["gaps"][0][0] == pytest.approx(0.71, abs=0.011)
    assert np.all(np.isfinite(rec.acc))


def test_acceleration_in_g_rejected_or_converted():
    _, s = _streams(acc_scale=1 / 9.80665)
    with pytest.raises(DataError, match="look like g") as ei:
        build_recording(s, source=FILE)
    assert FILE in str(ei.value)
    rec = build_recording(s, units={"acc": "g"})
    assert np.allclose(rec.acc, _streams()[1]["acc"].x)


def test_gyro_in_deg_per_s_rejected_or_converted():
    t = np.arange(2000) / 100.0
    _, s = _streams(n=2000)
    gyr_deg = np.column_stack([200 * np.sin(3 * t), 100 * np.cos(2 * t), 150 * np.sin(t)])  # turning: deg/s
    s["gyr"] = Stream(t, gyr_deg, FILE)
    with pytest.raises(DataError, match="deg/s"):
        build_recording(s)
    rec = build_recording(s, units={"gyr": "deg/s"})
    assert np.allclose(rec.gyr, np.radians(gyr_deg))


def test_magnetometer_units():
    _, s = _streams(mag_scale=1000.0)   # nT
    with pytest.raises(DataError, match="nT"):
        build_recording(s)
    assert build_recording(s, units={"mag": "nT"}).mag[0, 0] == pytest.approx(20.0)
    _, s = _streams(mag_scale=0.01)     # gauss
    with pytest.raises(DataError, match="gauss"):
        build_recording(s)


def test_unknown_unit_and_zero_vectors():
    t, s = _streams()
    with pytest.raises(DataError, match="unknown accelerometer unit"):
        build_recording(s, units={"acc": "ft/s^2"})
    x = s["acc"].x.copy()
    x[0] = 0.0
    notes: list[str] = []
    c = clean_stream(Stream(t, x, FILE), "acc", notes=notes)
    assert c.t[0] == t[1] and any("all-zero" in n for n in notes)


def test_recording_validation():
    t = np.arange(10) / 100.0
    acc = np.tile([0, 0, 9.81], (10, 1))
    with pytest.raises(DataError, match="not uniform"):
        Recording(t=np.r_[t[:5], t[5:] + 0.003], fs=100.0, acc=acc)
    bad = acc.astype(float).copy()
    bad[3, 0] = np.nan
    with pytest.raises(DataError, match="NaN"):
        Recording(t=t, fs=100.0, acc=bad)
    with pytest.raises(DataError, match="shape"):
        Recording(t=t, fs=100.0, acc=acc[:, :2])
