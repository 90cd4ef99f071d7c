"""StreamingPDR review 6: an unreachable mdr_ref_t0 is refused (not buffered forever), a refused stream stays
refused, and emitted steps are not kept by the stream."""
from __future__ import annotations

import gc

import numpy as np
import pytest

from src.pdr.config import PDRConfig
from src.pdr.online import Step, StreamingPDR
from src.pdr.pipeline import run_pdr
from src.utils.errors import DataError
from tests.pdr.synthetic_walk import synthetic_walk


def _push(sp, rec, a, b):
    return sp.push(rec.t[a:b], rec.acc[a:b], rec.gyr[a:b], rec.mag[a:b])


def _table(steps):
    return np.array([[s.t, s.idx, s.length, s.heading, s.heading_var, s.x, s.y] for s in steps]).reshape(-1, 7)


def _batch_table(res):
    return np.column_stack([res.step_t, res.step_idx, res.length, res.heading, res.heading_var,
                            res.xy[1:, 0], res.xy[1:, 1]])


@pytest.fixture(scope="module")
def walk():
    return synthetic_walk(duration_s=40.0, yaw_rate=0.05, noise={"acc": 0.05, "gyr": 0.002, "mag": 0.3}, seed=3)


@pytest.mark.parametrize("ref", ["window", "static"])
def test_mdr_ref_t0_far_past_the_first_sample_is_refused_at_once_and_for_good(walk, ref):
    """Before: mdr_ref_t0=1e6 on a stream starting at 0 buffered every sample forever, without a word."""
    cfg = PDRConfig(mdr_ref=ref, mdr_ref_t0=1.0e6, mdr_static_gyr=1e-9, mdr_ref_search_s=1.0)  # static: none there
    sp = StreamingPDR(cfg, walk.fs)
    with pytest.raises(DataError) as e:
        for k in range(0, walk.n, 50):
            _push(sp, walk, k, k + 50)
    msg = str(e.value)
    assert "\n" not in msg and "pdr.mdr_ref_t0=1000000.000 s is outside the recording" in msg
    assert walk.t[k] <= 3.0 + 0.5  # at the first check after the static search (1 s + 2 s window), not later
    assert sp._buf == []          # the buffered samples are let go
    with pytest.raises(DataError) as again:
        _push(sp, walk, k + 50, k + 100)
    assert str(again.value) == msg
    with pytest.raises(DataError) as fin:
        sp.finish()
    assert str(fin.value) == msg


def test_far_mdr_ref_t0_with_a_still_stretch_is_not_needed_and_not_refused():
    """mdr_ref='static' that finds a still stretch never looks at mdr_ref_t0 (batch neither)."""
    rec = synthetic_walk(duration_s=30.0)  # no rotation, no noise: still gyroscope from the start
    cfg = PDRConfig(mdr_ref="static", mdr_ref_t0=1.0e6)
    res = run_pdr(rec, cfg)
    assert res.mdr_reference.source == "static"
    sp = StreamingPDR(cfg, rec.fs)
    steps = []
    for k in range(0, rec.n, 100):
        steps += _push(sp, rec, k, k + 100)
    steps += sp.finish()
    assert res.n_steps > 20 and np.array_equal(_table(steps), _batch_table(res))


@pytest.mark.parametrize("t0", [0.5, 12.0, 30.0])
def test_stream_equals_batch_for_a_reachable_window_t0(walk, t0):
    cfg = PDRConfig(mdr_mode="band", mdr_ref="window", mdr_ref_t0=t0)
    res = run_pdr(walk, cfg)
    assert abs(res.mdr_reference.t0 - t0) < 0.02
    sp = StreamingPDR(cfg, walk.fs)
    steps = []
    for k in range(0, walk.n, 37):
        steps += _push(sp, walk, k, k + 37)
    steps += sp.finish()
    assert sp.reference == res.mdr_reference
    assert np.array_equal(_table(steps), _batch_table(res))


def test_mdr_ref_t0_before_the_stream_stays_refused(walk):
    """Before: each later push started afresh on the new samples, dropping them, and raised (or not) with
    another 'recording' range every time."""
    t = walk.t + 1000.0
    sp = StreamingPDR(PDRConfig(mdr_ref="window", mdr_ref_t0=5.0), walk.fs)
    msgs = []
    for k in range(0, 800, 100):
        try:
            sp.push(t[k:k + 100], walk.acc[k:k + 100], walk.gyr[k:k + 100], walk.mag[k:k + 100])
        except DataError as e:
            msgs.append(str(e))
    assert len(msgs) == 7 and len(set(msgs)) == 1  # refused at the 2nd chunk (2 s window), then every time
    assert msgs[0].startswith("StreamingPDR: pdr.mdr_ref_t0=5.000 s is outside the recording (1000.000 .. ")
    with pytest.raises(DataError, match=r"mdr_ref_t0=5\.000 s is outside"):
        sp.finish()


def test_emitted_steps_are_not_kept_by_the_stream(walk):
    """Before: every step stayed in StreamingPDR.steps (read by nothing), ~350 B a step without end."""
    def live_steps():
        gc.collect()
        return sum(type(o) is Step for o in gc.get_objects())

    before = live_steps()
    sp = StreamingPDR(PDRConfig(), walk.fs)
    n = 0
    for k in range(0, walk.n, 100):
        n += len(_push(sp, walk, k, k + 100))
    n += len(sp.finish())
    assert n > 40
    assert live_steps() == before
