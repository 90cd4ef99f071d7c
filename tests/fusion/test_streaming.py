"""StreamingLocalizer reproduces the batch fuse() exactly."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from src.fusion.kalman import FusionConfig, fuse, paper_config
from src.fusion.streaming import StreamingLocalizer

from ._synth import noisy_walk_with_lists
from src.pdr.online import Step


def _case(seed=0, n=80):
    return noisy_walk_with_lists(seed, n)


@pytest.mark.parametrize("mode", ["ges", "top1", "voted", "none"])
def test_streaming_over_precomputed_steps_equals_batch(mode):
    pdr, obs = _case()
    cfg = FusionConfig(filter="kf", mode=mode, gamma=1.5, smoothing=0.8)
    batch = fuse(pdr, obs, cfg, start_t=10.0)
    loc = StreamingLocalizer(None, cfg, fs=100.0, start_xy=pdr.xy[0], start_t=10.0)
    steps = [Step(float(pdr.step_t[i]), i, float(pdr.length[i]), float(pdr.heading[i]),
                  float(pdr.heading_var[i]), *pdr.xy[i + 1]) for i in range(len(pdr.length))]
    # interleave in time order: candidates observed at t are pushed before any step at/after t
    k = 0
    for s in steps:
        while k < len(obs) and obs[k][0] <= s.t:
            loc.push_candidates(*obs[k])
            k += 1
        out = loc.push_step(s)
        assert out.idx == s.idx
        np.testing.assert_array_equal(loc.position(), out.xy)
    for o in obs[k:]:
        loc.push_candidates(*o)
    stream = loc.result()
    for f in ("xy", "cov", "t", "accepted", "thresholds", "used_rank", "obs_step"):
        np.testing.assert_array_equal(getattr(stream, f), getattr(batch, f), err_msg=f)
    np.testing.assert_array_equal(loc.covariance(), batch.cov[-1])
    if mode == "ges":
        assert 0 < batch.accepted.sum() < len(obs)


def test_streaming_without_pdr_cfg_rejects_imu():
    loc = StreamingLocalizer(None, FusionConfig(), fs=50.0, start_xy=(0, 0))
    with pytest.raises(RuntimeError, match="push_step"):
        loc.push_imu(0.0, np.zeros(3))
    with pytest.raises(ValueError, match=r"\(K, 2\)"):
        loc.push_candidates(0.0, np.zeros(3))


REPO = Path(__file__).resolve().parents[2]
IPIN = REPO / "../shared/data/imu/ipin2023/IPIN2023_T3_TrainingTrial01_repetition01.txt"


def _streaming_pdr_available() -> bool:
    try:
        import src.imu.loader  # noqa: F401
        import src.pdr.online  # noqa: F401
        import src.pdr.pipeline  # noqa: F401
    except ImportError:
        return False
    return IPIN.exists()


@pytest.mark.skipif(not _streaming_pdr_available(), reason="IPIN recording (../shared) or src.pdr.online absent")
@pytest.mark.parametrize("filt", ["kf", "ekf", "imm"])
def test_streaming_imu_sample_by_sample_equals_batch_on_ipin(filt):
    from src.localization.semireal import SimConfig, simulate_observations
    from src.imu.loader import load_recording
    from src.pdr.config import PDRConfig
    from src.pdr.pipeline import run_pdr

    rec = load_recording(IPIN)
    pcfg = PDRConfig()
    pdr = run_pdr(rec, pcfg)
    obs = (simulate_observations(rec.gt_points, SimConfig(p=0.6, obs_offset=0), seed=3)[0]
           + simulate_observations(rec.gt_points, SimConfig(p=0.6, obs_offset=1), seed=4)[0])
    obs.sort(key=lambda o: o.t)
    # the paper's KF / the one-track EKF / the default two-track bank (two StreamingPDRs in lockstep)
    fcfg = paper_config() if filt == "kf" else FusionConfig(filter=filt)
    alt = None
    if filt == "imm":
        from dataclasses import replace

        alt = run_pdr(rec, replace(pcfg, use_mdr=not pcfg.use_mdr))
    batch = fuse(pdr, obs, fcfg, start_t=pdr.start_t, alt=alt)
    assert 0 < batch.accepted.sum()

    loc = StreamingLocalizer(pcfg, fcfg, rec.fs, start_xy=pdr.xy[0], start_t=pdr.start_t)
    k, n_steps = 0, 0
    for i in range(len(rec.t)):
        while k < len(obs) and obs[k].t <= rec.t[i]:
            loc.push_candidates(obs[k].t, obs[k].candidates)
            k += 1
        n_steps += len(loc.push_imu(rec.t[i], rec.acc[i], rec.gyr[i], rec.mag[i]))
    for o in obs[k:]:
        loc.push_candidates(o.t, o.candidates)
    n_steps += len(loc.finish())
    stream = loc.result()
    assert n_steps == len(pdr.length)
    fields = ("xy", "cov", "t", "accepted", "thresholds", "used_rank", "obs_step") + (() if filt == "kf" else ("state",))
    for f in fields:
        if filt == "kf" or f in ("t", "accepted", "used_rank", "obs_step"):
            np.testing.assert_array_equal(getattr(stream, f), getattr(batch, f), err_msg=f)
        else:  # the EKF's batch run predicts whole segments in closed form
            np.testing.assert_allclose(getattr(stream, f), getattr(batch, f), rtol=1e-9, atol=1e-9, err_msg=f)


def _step(t, length=0.7, i=0):
    return Step(t=t, idx=i, length=length, heading=0.0, heading_var=0.01, x=0.0, y=0.0)


@pytest.mark.parametrize("filt", ["kf", "ekf"])
def test_refused_step_keeps_the_queued_candidate_lists(filt):
    """A refused step consumes nothing: the list queued before it is applied at the next good step
    (before: it was dequeued before the filter refused the step, and lost)."""
    loc = StreamingLocalizer(None, FusionConfig(filter=filt), fs=100.0, start_xy=(0, 0), start_t=0.0)
    loc.push_candidates(0.5, np.array([[0.7, 0.0], [5.0, 5.0]]))
    with pytest.raises(ValueError, match="bad step"):
        loc.push_step(_step(1.0, length=float("nan")))
    assert loc.num_steps == 0 and loc.result().t.tolist() == [0.0]
    out = loc.push_step(_step(1.0))
    assert out.idx == 0 and out.ranks == [0]
    r = loc.result()
    assert r.used_rank.tolist() == [0] and r.obs_step.tolist() == [0]


def test_push_step_refuses_nan_and_backwards_times():
    """As batch fuse (finite, sorted step times); the refused step leaves everything as it was (before:
    both were accepted, and a list queued before a NaN-time step waited forever)."""
    loc = StreamingLocalizer(None, paper_config(), fs=100.0, start_xy=(0, 0), start_t=0.0)
    loc.push_step(_step(2.0))
    loc.push_candidates(2.5, np.array([[1.4, 0.0]]))
    before = loc.result()
    for t, match in ((float("nan"), "step 1 time is nan"), (1.0, "before the previous step"),
                     (float("inf"), "must be finite"), (None, "must be a number")):
        with pytest.raises(ValueError, match=match):
            loc.push_step(_step(t))
    after = loc.result()
    for f in ("xy", "cov", "t", "used_rank", "obs_step"):
        np.testing.assert_array_equal(getattr(after, f), getattr(before, f), err_msg=f)
    out = loc.push_step(_step(2.0))           # equal times are fine (batch: sorted, not strictly)
    out = loc.push_step(_step(3.0))
    assert out.ranks == [0] and loc.result().obs_step.tolist() == [2]


@pytest.mark.parametrize("kw, match", [
    ({"fs": 0.0}, "fs must be a positive"), ({"fs": float("nan")}, "fs must be a finite"),
    ({"start_t": float("nan")}, "start_t must be a finite"),
])
def test_constructor_refuses_bad_arguments(kw, match):
    kw = {"fs": 100.0, **kw}
    with pytest.raises(ValueError, match=match):
        StreamingLocalizer(None, paper_config(), kw.pop("fs"), start_xy=(0, 0), **kw)


@pytest.mark.parametrize("t", ["abc", None, float("inf")])
def test_push_candidates_refuses_a_bad_time(t):
    loc = StreamingLocalizer(None, paper_config(), 100.0, start_xy=(0, 0))
    with pytest.raises(ValueError, match="push_candidates time t must be a finite number"):
        loc.push_candidates(t, np.zeros((3, 2)))
    assert loc.result().used_rank.size == 0


def test_push_step_names_a_missing_field():
    loc = StreamingLocalizer(None, paper_config(), 100.0, start_xy=(0, 0))
    with pytest.raises(ValueError, match="lacks a field"):
        loc.push_step(type("S", (), {"t": 1.0, "length": 0.7, "heading": 0.0})())


def test_internal_pdr_empty_imu_chunk_does_nothing():
    """Before: finish() after an empty IMU chunk raised IndexError."""
    from src.pdr.config import PDRConfig

    e0, e3 = np.zeros(0), np.zeros((0, 3))
    loc = StreamingLocalizer(PDRConfig(), paper_config(), 100.0, start_xy=(0, 0))
    assert loc.push_imu(e0, e3, e3, e3) == []
    assert loc.finish() == [] and loc.result().t.tolist() == [0.0]


def test_internal_pdr_without_start_t_starts_at_the_first_sample():
    """Without start_t, result().t[0] is the internal PDR's start (the first sample, as batch fuse takes
    pdr.start_t), not the first step's time."""
    from src.pdr.config import PDRConfig
    from tests.pdr.synthetic_walk import synthetic_walk

    walk = synthetic_walk(duration_s=10.0, seed=1)
    t = walk.t + 0.25
    loc = StreamingLocalizer(PDRConfig(), paper_config(), walk.fs, start_xy=(0, 0))
    steps = loc.push_imu(t, walk.acc, walk.gyr, walk.mag) + loc.finish()
    r = loc.result()
    assert len(steps) > 5 and r.t[1] > t[0]
    assert r.t[0] == t[0] == loc._pdr.start_t
