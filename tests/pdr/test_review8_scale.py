"""Review 8 (scale): StreamingPDR's kept samples and read_ipin's parsing hold memory in proportion to their
results, and the MDR-reference refusals print epoch-clock times in fixed point (``:g`` printed 1.7e+09)."""
from __future__ import annotations

import gc
import re
import tracemalloc

import numpy as np
import pytest

from src.imu.ipin import read_ipin
from src.imu.recording import Recording
from src.pdr.config import PDRConfig
from src.pdr.online import StreamingPDR
from src.pdr.pipeline import run_pdr
from src.utils.errors import DataError
from tests.imu._fixtures import IPIN_HEADER, write_ipin
from tests.pdr.synthetic_walk import synthetic_walk


@pytest.fixture(scope="module")
def walk():
    return synthetic_walk(duration_s=15.0, yaw_rate=0.05, noise={"acc": 0.05, "gyr": 0.002, "mag": 0.3}, seed=8)


def _held(make):
    """(object, bytes it holds) of ``make()``, by tracemalloc."""
    gc.collect()
    tracemalloc.start()
    try:
        obj = make()
        gc.collect()
        held = tracemalloc.get_traced_memory()[0]
    finally:
        tracemalloc.stop()
    return obj, held


def _kept(sp):
    return {k: np.concatenate([d[k] for d in sp.samples]) for k in sp.samples[0]}


# ---------------------------------------------------------------- StreamingPDR(keep_samples=True)
@pytest.mark.parametrize("mode", ["absolute", "initial"])
def test_one_sample_per_push_keeps_compact_samples_equal_to_one_push(walk, mode):
    """Before: one dict of ten numpy objects per push, ~1.5 KB a sample when pushed one sample at a time
    (StreamingLocalizer.push_imu's way), 25x the 49 B a sample of the outputs."""
    cfg = PDRConfig(heading_mode=mode)
    ref = run_pdr(walk, cfg).mdr_reference
    whole = StreamingPDR(cfg, walk.fs, reference=ref, keep_samples=True)
    steps_whole = whole.push(walk.t, walk.acc, walk.gyr, walk.mag) + whole.finish()

    def one_by_one():
        sp = StreamingPDR(cfg, walk.fs, reference=ref, keep_samples=True)
        steps = []
        for k in range(walk.n):
            steps += sp.push(walk.t[k], walk.acc[k], walk.gyr[k], walk.mag[k])
        return sp, steps + sp.finish()

    (sp, steps), held = _held(one_by_one)
    assert held / walk.n < 200, f"{held / walk.n:.0f} B held per kept sample"
    assert steps == steps_whole
    a, b = _kept(whole), _kept(sp)
    assert a.keys() == b.keys()
    for k in a:
        assert a[k].dtype == b[k].dtype and np.array_equal(a[k], b[k], equal_nan=True), k
    assert b["heading"].shape == (walk.n,) and np.all(np.isfinite(b["heading"]))


def test_no_samples_kept_without_keep_samples(walk):
    sp = StreamingPDR(PDRConfig(), walk.fs)
    sp.push(walk.t[:500], walk.acc[:500], walk.gyr[:500], walk.mag[:500])
    assert sp.samples == []


# ---------------------------------------------------------------- read_ipin
def test_read_ipin_peak_memory_is_a_small_multiple_of_the_lines(tmp_path):
    """Before: every sensor line's fields stayed Python strings until the end of the file (~630 B a line,
    10x the file); now they are parsed into floats as they are read."""
    p = write_ipin(tmp_path / "long.txt", duration=60.0)
    n_lines = sum(1 for line in open(p) if line[:5] in ("ACCE;", "GYRO;", "MAGN;"))
    read_ipin(p)  # warm-up (imports, caches)
    gc.collect()
    tracemalloc.start()
    try:
        rec = read_ipin(p)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert rec.n > 5000
    assert peak / n_lines < 250, f"peak {peak / n_lines:.0f} B a sensor line"


def test_read_ipin_header_line_after_the_data_still_maps_the_fields(tmp_path):
    """The fields are parsed as lines are read, with the header seen so far; a ``%`` line further down
    that redefines a layout (the last definition wins) makes the reader read the file again."""
    swapped = "% Accelerometer data: \t'ACCE;SensorTimestamp(s);AppTimestamp(s);Acc_X(m/s^2);Acc_Y(m/s^2);" \
              "Acc_Z(m/s^2);Accuracy(integer)'\n"
    p = write_ipin(tmp_path / "a.txt")
    body = p.read_text()[len(IPIN_HEADER):]

    def swap(line):  # the ACCE lines written in the swapped layout
        f = line.split(";")
        return ";".join([f[0], f[2], f[1]] + f[3:]) if f[0] == "ACCE" else line

    body = "\n".join(swap(line) for line in body.split("\n"))
    top = tmp_path / "top.txt"
    top.write_text(IPIN_HEADER + swapped + body)
    late = tmp_path / "late.txt"
    late.write_text(IPIN_HEADER + body + swapped)
    ref, got = read_ipin(p), read_ipin(top)
    np.testing.assert_array_equal(got.acc, ref.acc)
    again = read_ipin(late)
    for f in ("t", "acc", "gyr", "mag", "phone_orientation"):
        np.testing.assert_array_equal(getattr(again, f), getattr(got, f))


# ---------------------------------------------------------------- MDR-reference refusals
def _epoch(walk):
    return Recording(t=1.7e9 + walk.t, fs=walk.fs, acc=walk.acc, gyr=walk.gyr, mag=walk.mag, name="epoch")


def test_batch_refusal_prints_an_epoch_span_in_fixed_point(walk):
    """Before: '(1.7e+09 .. 1.7e+09 s)', both ends the same number."""
    ep = _epoch(walk)
    with pytest.raises(DataError) as e:
        run_pdr(ep, PDRConfig(mdr_ref="window", mdr_ref_t0=30.0))
    span = f"({ep.t[0]:.3f} .. {ep.t[-1]:.3f} s)"
    assert "mdr_ref_t0=30.000 s is outside the recording " + span in str(e.value)


def test_stream_refusal_prints_an_epoch_t0_and_span_in_fixed_point(walk):
    """Before: 'pdr.mdr_ref_t0=1.7e+09 s ... (1.7e+09 .. 1.7e+09 s)': the refused t0 looked inside the span."""
    ep = _epoch(walk)
    t0 = 1.7e9 + 700.0
    sp = StreamingPDR(PDRConfig(mdr_ref="window", mdr_ref_t0=t0), ep.fs)
    with pytest.raises(DataError) as e:
        for k in range(0, ep.n, 500):
            sp.push(ep.t[k:k + 500], ep.acc[k:k + 500], ep.gyr[k:k + 500], ep.mag[k:k + 500])
    msg = str(e.value)
    assert f"pdr.mdr_ref_t0={t0:.3f} s is outside the recording's first 600 s " \
           f"({ep.t[0]:.3f} .. {ep.t[0] + 600.0:.3f} s)" in msg
    assert not re.search(r"\de\+\d", msg)
