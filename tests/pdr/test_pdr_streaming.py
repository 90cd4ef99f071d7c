"""StreamingPDR reproduces run_pdr's steps exactly (same floats) on the same samples."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from src.imu.recording import Recording
from src.pdr.config import PDRConfig
from src.pdr.online import StreamingPDR
from src.pdr.pipeline import run_pdr
from tests.pdr.synthetic_walk import synthetic_walk


def _batch_table(res):
    return np.column_stack([res.step_t, res.step_idx, res.length, res.heading, res.heading_var,
                            res.xy[1:, 0], res.xy[1:, 1]])


def _stream_table(steps):
    return np.array([[s.t, s.idx, s.length, s.heading, s.heading_var, s.x, s.y] for s in steps]).reshape(-1, 7)


def _feed(sp, rec, sizes):
    out = []
    i = 0
    for n in sizes:
        if i >= rec.n:
            break
        sl = slice(i, i + n)
        out += sp.push(rec.t[sl], rec.acc[sl], None if rec.gyr is None else rec.gyr[sl],
                       None if rec.mag is None else rec.mag[sl])
        i += n
    while i < rec.n:
        out += sp.push(rec.t[i], rec.acc[i], None if rec.gyr is None else rec.gyr[i],
                       None if rec.mag is None else rec.mag[i])
        i += 1
    return out + sp.finish()


@pytest.fixture(scope="module")
def walk():
    return synthetic_walk(duration_s=60.0, psi0=0.3, yaw_rate=0.05, disturbance=(20.0, 35.0, (5.0, 20.0, 8.0)),
                          noise={"acc": 0.3, "gyr": 0.01, "mag": 0.5}, seed=7)


@pytest.mark.parametrize("mode", ["absolute", "initial"])
def test_stream_equals_batch_random_chunks(walk, mode):
    cfg = PDRConfig(heading_mode=mode, declination_deg=3.5)
    res = run_pdr(walk, cfg)
    assert res.n_steps > 60
    rng = np.random.default_rng(0)
    sizes = list(rng.integers(1, 400, size=40))
    sp = StreamingPDR(cfg, walk.fs)
    steps = _feed(sp, walk, sizes)
    assert np.array_equal(_stream_table(steps), _batch_table(res))  # bit-identical
    assert sp.heading_offset == res.heading_offset


def test_stream_single_samples_and_one_chunk(walk):
    cfg = PDRConfig()
    res = run_pdr(walk, cfg)
    one = _feed(StreamingPDR(cfg, walk.fs), walk, [walk.n])
    singles = _feed(StreamingPDR(cfg, walk.fs), walk, [])
    assert np.array_equal(_stream_table(one), _batch_table(res))
    assert np.array_equal(_stream_table(singles), _batch_table(res))


def test_stream_latency_is_fixed(walk):
    cfg = PDRConfig(mdr_ref="given", mdr_m_ref=48.0, mdr_i_ref_deg=65.0)  # no start-up buffering
    sp = StreamingPDR(cfg, walk.fs)
    lat = []
    for k in range(walk.n):
        for s in sp.push(walk.t[k], walk.acc[k], walk.gyr[k], walk.mag[k]):
            lat.append(k - s.idx)
    n = int((15 - 1) // 2 + round(0.35 * walk.fs))
    assert sp.core.latency == n
    assert set(lat) == {n}


def test_stream_gt_segment_offset_and_start(walk):
    rec = Recording(t=walk.t, fs=walk.fs, acc=walk.acc, gyr=walk.gyr, mag=walk.mag,
                    gt_points=np.array([[5.0, 0.0, 0.0], [15.0, 3.0, 9.0], [50.0, 10.0, 30.0]]))
    cfg = PDRConfig(heading_mode="gt_segment")
    res = run_pdr(rec, cfg)
    assert res.start_t == 5.0 and res.step_t[0] >= 5.0
    with pytest.raises(ValueError, match="heading_offset"):
        StreamingPDR(cfg, rec.fs)
    sp = StreamingPDR(cfg, rec.fs, start_t=res.start_t, start_xy=tuple(res.xy[0]), heading_offset=res.heading_offset)
    steps = _feed(sp, rec, [123, 77, 1000, 5])
    assert np.array_equal(_stream_table(steps), _batch_table(res))


def test_stream_without_magnetometer_or_gyroscope(walk):
    g = Recording(t=walk.t, fs=walk.fs, acc=walk.acc, gyr=walk.gyr)
    cfg = PDRConfig(heading_mode="initial", initial_heading=1.0)
    res = run_pdr(g, cfg)
    steps = _feed(StreamingPDR(cfg, g.fs, has_mag=False), g, [333] * 20)
    assert np.array_equal(_stream_table(steps), _batch_table(res))
    a = Recording(t=walk.t, fs=walk.fs, acc=walk.acc)
    res_a = run_pdr(a, cfg)
    steps_a = _feed(StreamingPDR(cfg, a.fs, has_gyr=False, has_mag=False), a, [250] * 30)
    assert np.array_equal(_stream_table(steps_a), _batch_table(res_a))
    # without a gyroscope only the initial heading mode runs, in streaming as in batch
    am = Recording(t=walk.t, fs=walk.fs, acc=walk.acc, mag=walk.mag)
    for mode in ("auto", "absolute"):
        with pytest.raises(Exception, match="heading needs a gyroscope"):
            run_pdr(am, PDRConfig(heading_mode=mode))
        with pytest.raises(ValueError, match="heading needs a gyroscope"):
            StreamingPDR(PDRConfig(heading_mode=mode), am.fs, has_gyr=False, has_mag=True)


def test_stream_learns_the_mdr_ref_t0_fallback_window_as_batch(walk):
    """mdr_ref='static' without a still stretch falls back to the window at mdr_ref_t0. Streaming
    used to start once the static search was over (3 s here) and, t0 not yet seen, took the first
    window instead of batch's (25 s, inside the disturbance: another field, other headings)."""
    cfg = PDRConfig(mdr_mode="band", mdr_ref="static", mdr_static_gyr=1e-9, mdr_ref_search_s=1.0, mdr_ref_t0=25.0)
    res = run_pdr(walk, cfg)
    assert res.mdr_reference.source == "window" and abs(res.mdr_reference.t0 - 25.0) < 0.02
    sp = StreamingPDR(cfg, walk.fs)
    steps = _feed(sp, walk, [50] * 2000)
    assert sp.reference == res.mdr_reference
    assert np.array_equal(_stream_table(steps), _batch_table(res))


def test_mdr_ref_t0_outside_the_recording_is_an_error(walk):
    """Before: silently replaced by the first window."""
    from src.utils.errors import DataError

    for t0 in (1e6, -100.0):
        for ref in ("window", "static"):
            cfg = PDRConfig(mdr_mode="band", mdr_ref=ref, mdr_static_gyr=1e-9, mdr_ref_t0=t0)
            with pytest.raises(DataError, match=r"^synthetic: mdr_ref_t0=.* is outside the recording"):
                run_pdr(walk, cfg)
            with pytest.raises(DataError, match="is outside the recording"):
                _feed(StreamingPDR(cfg, walk.fs), walk, [500] * 20)
    # t0 just before the first sample (window still overlaps): the first window, as before
    assert run_pdr(walk, PDRConfig(mdr_mode="band", mdr_ref="window", mdr_ref_t0=-1.0)).mdr_reference.t0 == walk.t[0]



_IPIN = Path(__file__).resolve().parents[2] / "../shared/data/imu/ipin2023/IPIN2023_T3_TrainingTrial01_repetition01.txt"


@pytest.mark.skipif(not _IPIN.is_file(), reason="../shared IPIN recording absent")
def test_stream_equals_batch_on_a_real_ipin_log_sample_by_sample():
    # real phone data, one sample per push (every sample a chunk's first) and in random chunks: the
    # kernel's FMA contraction is decided per code site, so the attitude update has ONE site
    from src.imu import load_recording

    rec = load_recording(_IPIN).slice_time(0.0, 150.0)
    for cfg in (PDRConfig(), PDRConfig(mdr_mode="band", use_mdr=False)):
        res = run_pdr(rec, cfg)
        assert res.n_steps > 50
        for sizes in ([], list(np.random.default_rng(1).integers(1, 300, size=100))):
            steps = _feed(StreamingPDR(cfg, rec.fs, start_t=res.start_t, start_xy=tuple(res.xy[0])), rec, sizes)
            assert np.array_equal(_stream_table(steps), _batch_table(res))


def test_push_refuses_non_finite_samples_and_off_grid_time_stamps(walk):
    """Batch validates its Recording; streaming checks every pushed chunk the same way. A refused
    chunk consumes nothing, so the stream then goes on exactly as batch (before: one NaN gyro sample
    froze every later heading, and a 1 s gap was integrated as one sample interval)."""
    cfg = PDRConfig()
    res = run_pdr(walk, cfg)
    sp = StreamingPDR(cfg, walk.fs, start_t=res.start_t, start_xy=tuple(res.xy[0]))
    out = sp.push(walk.t[:3000], walk.acc[:3000], walk.gyr[:3000], walk.mag[:3000])
    sl = slice(3000, 3050)
    for name in ("acc", "gyr", "mag"):
        bad = {k: getattr(walk, k)[sl].copy() for k in ("acc", "gyr", "mag")}
        bad[name][7, 1] = np.nan
        with pytest.raises(ValueError, match=f"{name} sample 3007 is NaN"):
            sp.push(walk.t[sl], bad["acc"], bad["gyr"], bad["mag"])
    with pytest.raises(ValueError, match="not on the uniform"):                     # a 1 s gap
        sp.push(walk.t[sl] + 1.0, walk.acc[sl], walk.gyr[sl], walk.mag[sl])
    with pytest.raises(ValueError, match="not on the uniform"):                     # time runs back
        sp.push(walk.t[sl][::-1], walk.acc[sl], walk.gyr[sl], walk.mag[sl])
    t_bad = walk.t[sl].copy()
    t_bad[20:] += 0.5 / walk.fs                                                      # a jump inside the chunk
    with pytest.raises(ValueError, match="sample 3020"):
        sp.push(t_bad, walk.acc[sl], walk.gyr[sl], walk.mag[sl])
    out += sp.push(walk.t[3000:], walk.acc[3000:], walk.gyr[3000:], walk.mag[3000:])
    assert np.array_equal(_stream_table(out + sp.finish()), _batch_table(res))


def test_empty_chunks_do_nothing(walk):
    """An empty chunk (a sensor callback with no new samples) returns [] and changes nothing; finish()
    with no samples returns [] (before: IndexError in finish(), and on the first push without start-up
    buffering)."""
    e0, e3 = np.zeros(0), np.zeros((0, 3))
    sp = StreamingPDR(PDRConfig(), walk.fs)
    assert sp.push(e0, e3, e3, e3) == []
    assert sp.finish() == []
    cfg_g = PDRConfig(heading_mode="initial")
    g = Recording(t=walk.t, fs=walk.fs, acc=walk.acc, gyr=walk.gyr)
    sp = StreamingPDR(cfg_g, walk.fs, has_mag=False)                 # starts on the first sample
    assert sp.push(e0, e3, e3) == []
    assert sp.finish() == []
    # empty chunks interleaved in a stream: still bit-identical with batch
    for cfg, rec, kw in ((PDRConfig(), walk, {}), (cfg_g, g, {"has_mag": False})):
        res = run_pdr(rec, cfg)
        sp = StreamingPDR(cfg, rec.fs, **kw)
        out = []
        for a in range(0, rec.n, 500):
            for sl in (slice(a, a), slice(a, a + 500), slice(a + 500, a + 500)):
                out += sp.push(rec.t[sl], rec.acc[sl], rec.gyr[sl], None if rec.mag is None else rec.mag[sl])
        assert np.array_equal(_stream_table(out + sp.finish()), _batch_table(res))


@pytest.mark.parametrize("kw, match", [
    ({"fs": 0.0}, "fs must be a positive"), ({"fs": -100.0}, "fs must be a positive"),
    ({"fs": float("nan")}, "fs must be a finite"), ({"fs": float("inf")}, "fs must be a finite"),
    ({"start_t": float("nan")}, "start_t must be a finite"), ({"start_xy": (np.nan, 0.0)}, "start_xy must be two"),
    ({"start_xy": (1.0,)}, "start_xy must be two"), ({"heading_offset": float("nan")}, "heading_offset must be a finite"),
])
def test_constructor_refuses_bad_arguments(kw, match):
    """Before: fs=0 ZeroDivisionError, fs=nan a raw conversion error, and a NaN start_t / start_xy /
    heading_offset silently dropped every step or gave a NaN track."""
    kw = {"fs": 100.0, **kw}
    with pytest.raises(ValueError, match=match):
        StreamingPDR(PDRConfig(), kw.pop("fs"), **kw)


def test_push_refuses_a_non_1d_time_array(walk):
    sp = StreamingPDR(PDRConfig(), walk.fs)
    with pytest.raises(ValueError, match="1-D"):
        sp.push(walk.t[:10, None], walk.acc[:10], walk.gyr[:10], walk.mag[:10])


@pytest.mark.parametrize("chunk", [1, 37, 10_000])
def test_stream_refuses_acceleration_in_g(walk, chunk):
    """Acceleration in g pushed as m/s^2 gave 0 steps without a word; the batch readers refuse it. The
    first second of samples is checked (processing does not wait), and the stream then stays refused."""
    sp = StreamingPDR(PDRConfig(), walk.fs)
    g = walk.acc / 9.80665
    with pytest.raises(ValueError, match=r"look like g, not m/s\^2.*start a new StreamingPDR"):
        for a in range(0, walk.n, chunk):
            sl = slice(a, a + chunk)
            sp.push(walk.t[sl], g[sl], walk.gyr[sl], walk.mag[sl])
    with pytest.raises(ValueError, match="look like g"):
        sp.push(walk.t[-1] + 1 / walk.fs, g[0], walk.gyr[0], walk.mag[0])


def test_stream_units_checked_at_finish_of_a_short_stream(walk):
    sp = StreamingPDR(PDRConfig(), walk.fs)
    n = int(walk.fs // 2)   # half a second: below the check window, checked when the stream ends
    sp.push(walk.t[:n], walk.acc[:n], walk.gyr[:n], walk.mag[:n] * 1000.0)   # nT pushed as uT
    with pytest.raises(ValueError, match="look like nT"):
        sp.finish()


def test_stream_units_check_keeps_results(walk):
    """The check is only a check: the right units give the batch table bit for bit (as above)."""
    cfg = PDRConfig()
    sp = StreamingPDR(cfg, walk.fs)
    assert np.array_equal(_stream_table(_feed(sp, walk, [7] * (walk.n // 7 + 1))), _batch_table(run_pdr(walk, cfg)))
