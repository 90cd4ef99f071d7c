"""Review 7 of the stream checks: a sensor that starts late or stops early is refused (it silently cut the
recording to the common span), the CSV time-unit hint covers spacings of 0.5..1 s, a declared gyroscope or
magnetometer unit is trusted (a warning), the deg/s hint is not offered where deg/s is absurd, and a
magnetometer in mG is refused."""
from __future__ import annotations

import numpy as np
import pytest

from src.imu.loader import load_recording
from src.imu.streams import Stream, build_recording, check_units
from src.utils.errors import DataError
from tests.imu._fixtures import write_ipin, write_phyphox

FILE = "/data/rec/imu.csv"


def _streams(n=1000, fs=100.0):
    t = np.arange(n) / fs
    acc = np.column_stack([0.1 * np.sin(t), 0.2 * np.cos(t), 9.81 + np.sin(7 * t)])
    gyr = np.column_stack([0.3 * np.sin(t), 0.3 * np.cos(t), 0.2 + 0 * t])
    mag = np.column_stack([20 + np.sin(t), 1 + 0 * t, -40 + 0 * t])
    return t, {"acc": Stream(t, acc, FILE), "gyr": Stream(t, gyr, FILE), "mag": Stream(t, mag, FILE)}


# ------------------------------------------------------------------ sensors covering different spans
def test_sensor_that_ends_early_is_refused_or_cut_with_a_note(tmp_path):
    """Before: a magnetometer stopping at 2 s of a 5 s walk cut the recording to 2 s, repairs [] and no warning."""
    root = write_phyphox(tmp_path / "walk", duration=5.0)
    mag = root / "Magnetometer.csv"
    lines = mag.read_text(encoding="utf-8").splitlines()
    mag.write_text("\n".join([lines[0]] + [l for l in lines[1:] if float(l.split(",")[0]) < 2.0]) + "\n",
                   encoding="utf-8")
    with pytest.raises(DataError) as e:
        load_recording(root)
    msg = str(e.value)
    assert "\n" not in msg and msg.startswith(str(mag))
    assert "magnetometer ends" in msg and "lose its last 3.0" in msg and "allow_gaps=True" in msg
    rec = load_recording(root, allow_gaps=True)
    assert rec.t[-1] == pytest.approx(2.0, abs=0.02)
    assert any("magnetometer ends" in r and "last 3.0" in r for r in rec.meta["repairs"])
    assert len(rec.meta["warnings"]) == 1 and "magnetometer ends" in rec.meta["warnings"][0]


def test_sensor_that_starts_late_is_refused_or_cut_with_a_note():
    t, s = _streams()
    late = t >= 4.0
    s["gyr"] = Stream(t[late], s["gyr"].x[late], "/data/rec/gyro.csv")
    with pytest.raises(DataError, match=r"^/data/rec/gyro.csv: gyroscope starts at t=4.000 s, 4.00 s after the "
                                        r"other sensors: the recording would lose its first 4.00 s") as e:
        build_recording(s, source=FILE)
    assert "allow_gaps=True" in str(e.value)
    rec = build_recording(s, source=FILE, allow_gaps=True)
    assert rec.t[0] == pytest.approx(4.0) and rec.n == 600
    assert "gyroscope starts" in rec.meta["repairs"][0] and "gyroscope starts" in rec.meta["warnings"][0]


def test_small_start_and_end_offsets_load_without_a_note():
    """Real logs start and end their sensors a few ms apart (IPIN: up to 0.016 s): no error, no note."""
    t, s = _streams()
    keep = (t > 0.3) & (t < 9.6)
    s["mag"] = Stream(t[keep], s["mag"].x[keep], FILE)
    rec = build_recording(s, source=FILE)
    assert rec.meta["repairs"] == [] and "warnings" not in rec.meta
    assert rec.t[0] == pytest.approx(0.31) and rec.t[-1] == pytest.approx(9.59)


# ------------------------------------------------------------------ gyroscope units
def _fast_rad_s(kind, rows):
    """A phone spun past 1000 deg/s for 1 % of a walk, in rad/s (p99.5 25 rad/s, median 0.3)."""
    if kind == "GYRO":
        for k in range(0, len(rows), 100):
            rows[k][4] = 25.0
    return rows


def test_declared_gyroscope_unit_is_trusted(tmp_path):
    """Before: gyr_unit='rad/s' was still refused as 'looks like deg/s', and following that hint turned the
    gyroscope 57 times too slow."""
    p = write_ipin(tmp_path / "fast.txt", duration=20.0, mutate=_fast_rad_s)
    with pytest.raises(DataError) as e:
        load_recording(p)
    msg = str(e.value)
    assert "\n" not in msg and "no unit fits" in msg and "a phone at rest" in msg
    assert "deg/s' to convert" not in msg and "gyr_unit='rad/s'" in msg
    for kw in ({"gyr_unit": "rad/s"}, {"units": {"gyr": "rad/s"}}):
        rec = load_recording(p, **kw)
        assert np.percentile(np.linalg.norm(rec.gyr, axis=1), 99.5) > 17.5
        assert len(rec.meta["warnings"]) == 1 and "declared" in rec.meta["warnings"][0]


def test_gyroscope_unit_in_a_phyphox_header_is_trusted(tmp_path):
    root = write_phyphox(tmp_path / "walk", duration=10.0)
    gyr = root / "Gyroscope.csv"
    lines = gyr.read_text(encoding="utf-8").splitlines()
    for k in range(1, len(lines), 50):  # 2 % of the samples at 30 rad/s about z
        c = lines[k].split(",")
        lines[k] = ",".join(c[:3] + ["3.0E1"])
    gyr.write_text("\n".join(lines) + "\n", encoding="utf-8")
    rec = load_recording(root)  # the header says rad/s
    assert rec.meta["warnings"] and "gyroscope unit 'rad/s' was declared" in rec.meta["warnings"][0]


def test_deg_per_s_still_hinted_when_the_data_read_as_deg_per_s_are_a_walk():
    t, s = _streams()
    s["gyr"] = Stream(t, np.degrees(s["gyr"].x) * 5, FILE)   # 5x the synthetic turn rate, in deg/s
    with pytest.raises(DataError, match=r"look like deg/s.*pass gyr_unit='deg/s' to convert"):
        build_recording(s, source=FILE)


# ------------------------------------------------------------------ magnetometer units
def test_magnetometer_in_milligauss_is_refused(tmp_path):
    """Before: a field in mG (x10) passed as uT, with a 466 uT reference field."""
    p = write_ipin(tmp_path / "mg.txt", mutate=lambda k, r: [[a, b, 10 * x, 10 * y, 10 * z, c] for a, b, x, y, z, c in r]
                   if k == "MAGN" else r)
    with pytest.raises(DataError) as e:
        load_recording(p)
    msg = str(e.value)
    assert "\n" not in msg and "look like mG" in msg and "mag_unit='mG'" in msg
    rec = load_recording(p, mag_unit="mG")
    assert 30 < np.median(np.linalg.norm(rec.mag, axis=1)) < 60 and "warnings" not in rec.meta
    rec = load_recording(p, mag_unit="uT")  # declared: kept, with a warning
    assert "implausible" in rec.meta["warnings"][0]


def test_magnetometer_bounds():
    x = np.tile([[60.0, 0.0, 80.0]], (100, 1))        # 100 uT: a strong but possible field
    assert check_units(x, "mag") is None
    with pytest.raises(DataError, match="look like mG"):
        check_units(x * 2, "mag")                      # 200 uT
    assert check_units(x * 2, "mag", mag_max_ut=500.0) is None   # the looser bound for a stream's first second
    with pytest.raises(DataError, match=r"implausible.*\(expected: uT \(if they are uT, pass mag_unit='uT'"):
        check_units(x * 30, "mag")                     # 3000 uT: as mG 300 uT, as nT 3 uT: no unit fits


def test_check_units_hint_is_the_callers():
    x = np.tile([[0.0, 0.0, 1.0]], (100, 1))
    with pytest.raises(DataError, match=r"look like g.*\(expected: m/s\^2 \(convert acc from g\)\)"):
        check_units(x, "acc", hint=lambda sensor, unit: f"convert {sensor} from {unit}")


# ------------------------------------------------------------------ CSV time unit
@pytest.mark.parametrize("step", [1.0, 0.7])
def test_csv_time_unit_hint_for_spacings_between_max_gap_and_one_second(tmp_path, step):
    """Before: a 1 kHz (or 1.4 kHz) log in ms, read as s, spaced 1 (0.7) "s": no hint, only a gap error."""
    t = 1000.0 + step * np.arange(3000)
    p = tmp_path / "ms.csv"
    p.write_text("t,ax,ay,az\n" + "\n".join(f"{v:g},0.1,0.2,9.8" for v in t) + "\n")
    with pytest.raises(DataError, match=rf"median spacing of {step:g} s is no sensor rate \(pass time_unit='ms'"):
        load_recording(p)
    rec = load_recording(p, time_unit="ms")
    assert rec.duration == pytest.approx(2999 * step / 1000, abs=0.011)


def test_declared_unit_still_refused_beyond_any_phone_sensor():
    """A declared unit is trusted only within what a phone can read: a gyroscope far beyond its range
    (deg/s data declared rad/s) and a field median of tens of thousands of uT (nT data declared uT) stay
    errors, naming the declared unit; inside those limits the declared unit gives a warning only."""
    rng = np.random.default_rng(0)
    w_deg = rng.normal(0.0, 60.0, (2000, 3))           # a walk's rates in deg/s: |w| up to ~200
    with pytest.raises(DataError, match="beyond any phone gyroscope's range.*'rad/s' was declared"):
        check_units(w_deg, "gyr", "f.csv", declared="rad/s")
    m_nt = np.tile([20000.0, 0.0, -40000.0], (100, 1))  # ~45 000 "uT": nT data
    with pytest.raises(DataError, match="outside 1..1000 uT, though the unit 'uT' was declared"):
        check_units(m_nt, "mag", "f.csv", declared="uT")
    fast = rng.normal(0.0, 8.0, (2000, 3))             # rad/s, fast but possible: kept with a warning
    assert "was declared" in check_units(fast, "gyr", "f.csv", declared="rad/s")
