"""Readers on small real excerpts (tests/fixtures/imu): plain and compressed give the same recording."""
from __future__ import annotations

import lzma
import shutil
from pathlib import Path

import numpy as np
import pytest

from src.imu import detect_format, load_recording, read_ilc, read_ipin
from src.imu.compressed import compression_of, open_text, strip_compression_suffix
from src.utils.errors import DataError

FIX = Path(__file__).resolve().parents[1] / "fixtures" / "imu"


def _same(a, b):
    assert a.name == b.name
    np.testing.assert_array_equal(a.t, b.t)
    for s in ("acc", "gyr", "mag", "gt_points", "phone_orientation"):
        np.testing.assert_array_equal(getattr(a, s), getattr(b, s))


def test_compression_detected_by_magic_bytes(tmp_path):
    assert compression_of(FIX / "ipin_excerpt.txt") is None
    assert compression_of(FIX / "ipin_excerpt.txt.xz") == "xz"
    assert compression_of(FIX / "ilc_excerpt.txt.gz") == "gz"
    assert compression_of(FIX / "ilc_excerpt.txt.bz2") == "bz2"
    renamed = tmp_path / "no_suffix.txt"           # an .xz file without its suffix still opens
    shutil.copy(FIX / "ipin_excerpt.txt.xz", renamed)
    with open_text(renamed) as f:
        assert f.readline().startswith("%")
    assert strip_compression_suffix("a/b.txt.xz") == Path("a/b.txt")


@pytest.mark.parametrize("name", ["ipin_excerpt.txt", "ipin_excerpt.txt.xz"])
def test_ipin_excerpt(name):
    assert detect_format(FIX / name) == "ipin"
    rec = load_recording(FIX / name)
    assert rec.name == "ipin_excerpt" and rec.meta["reader"] == "ipin"
    assert 1.0 < rec.duration < 1.3 and rec.fs == 100.0
    assert rec.gt_points.shape == (1, 3) and rec.gt_points[0, 1:].tolist() == [0.0, 0.0]
    # AHRS lines: unit quaternions on the IMU clock, spanning the recording
    po = rec.phone_orientation
    assert po.shape[1] == 5 and len(po) > 50
    np.testing.assert_allclose(np.linalg.norm(po[:, 1:], axis=1), 1.0, atol=1e-9)
    assert po[0, 0] < rec.t[0] + 0.1 and po[-1, 0] > rec.t[-1] - 0.1
    assert 8.0 < np.median(np.linalg.norm(rec.acc, axis=1)) < 11.5


def test_ipin_plain_equals_xz():
    _same(read_ipin(FIX / "ipin_excerpt.txt"), read_ipin(FIX / "ipin_excerpt.txt.xz"))


@pytest.mark.parametrize("name", ["ilc_excerpt.txt", "ilc_excerpt.txt.gz", "ilc_excerpt.txt.bz2"])
def test_ilc_excerpt(name):
    assert detect_format(FIX / name) == "ilc"
    rec = load_recording(FIX / name)
    assert rec.name == "ilc_excerpt" and rec.meta["reader"] == "ilc" and rec.meta["gt_frame"] == "floor_plan"
    assert rec.meta["unix_t0_ms"] == 1574129692070.0        # startTime header
    # waypoints in the floor plan's frame (metres), times relative to startTime
    np.testing.assert_allclose(rec.gt_points[:, 1:], [[188.932, 110.21481], [191.56146, 108.105385]])
    np.testing.assert_allclose(rec.gt_points[:, 0], [0.008, 3.163])
    assert rec.meta["streams_used"] == {"acc": "calibrated", "gyr": "calibrated", "mag": "calibrated"}
    np.testing.assert_allclose(np.linalg.norm(rec.phone_orientation[:, 1:], axis=1), 1.0, atol=1e-9)
    assert 20.0 < np.median(np.linalg.norm(rec.mag, axis=1)) < 80.0      # uT


def test_ilc_compressed_equal_plain():
    a = read_ilc(FIX / "ilc_excerpt.txt")
    _same(a, read_ilc(FIX / "ilc_excerpt.txt.gz"))
    _same(a, read_ilc(FIX / "ilc_excerpt.txt.bz2"))


def test_ilc_uncalibrated_is_value_minus_bias(tmp_path):
    lines = (FIX / "ilc_excerpt.txt").read_text().splitlines(keepends=True)
    # drop the calibrated magnetometer: the reader falls back to MAGNETIC_FIELD_UNCALIBRATED - bias
    only_unc = tmp_path / "unc.txt"
    only_unc.write_text("".join(l for l in lines if "\tTYPE_MAGNETIC_FIELD\t" not in l))
    rec = read_ilc(only_unc)
    assert rec.meta["streams_used"]["mag"] == "uncalibrated"
    rows = np.array([[float(x) for x in l.split("\t")[0:1] + l.split("\t")[2:8]]
                     for l in lines if "\tTYPE_MAGNETIC_FIELD_UNCALIBRATED\t" in l])
    t_raw = (rows[:, 0] - rec.meta["unix_t0_ms"]) / 1000.0
    expect = np.column_stack([np.interp(rec.t, t_raw, rows[:, 1 + i] - rows[:, 4 + i]) for i in range(3)])
    np.testing.assert_allclose(rec.mag, expect, atol=1e-9)
    forced = read_ilc(FIX / "ilc_excerpt.txt", uncalibrated=True)
    assert forced.meta["streams_used"]["gyr"] == "uncalibrated"


def test_truncated_files_rejected(tmp_path):
    txt = (FIX / "ipin_excerpt.txt").read_text()
    cut = tmp_path / "cut.txt"
    cut.write_text(txt[: len(txt) - 7])              # cut in the middle of the last line
    with pytest.raises(DataError, match="cut.txt.*truncated"):
        load_recording(cut)
    cut_xz = tmp_path / "cut.txt.xz"
    cut_xz.write_bytes(lzma.compress(txt[: len(txt) - 7].encode()))
    with pytest.raises(DataError, match="truncated"):
        load_recording(cut_xz)
    broken = tmp_path / "broken.txt.xz"               # the compressed stream itself cut short
    data = (FIX / "ipin_excerpt.txt.xz").read_bytes()
    broken.write_bytes(data[: len(data) // 2])
    with pytest.raises(DataError, match="broken.txt.xz"):
        load_recording(broken, format="ipin")
    ilc = (FIX / "ilc_excerpt.txt").read_text()
    (tmp_path / "cut_ilc.txt").write_text(ilc[:-5])
    with pytest.raises(DataError, match="truncated"):
        load_recording(tmp_path / "cut_ilc.txt")


def test_csv_reader_reads_compressed(tmp_path):
    import gzip

    t = np.arange(300) / 100.0
    rows = "\n".join(f"{a:.3f},{0.1:.3f},{0.2:.3f},{9.8:.3f}" for a in t) + "\n"
    (tmp_path / "acc.csv.gz").write_bytes(gzip.compress(rows.encode()))
    (tmp_path / "acc.csv").write_text(rows)
    a, b = load_recording(tmp_path / "acc.csv"), load_recording(tmp_path / "acc.csv.gz")
    np.testing.assert_array_equal(a.acc, b.acc)
    assert b.name == "acc"
