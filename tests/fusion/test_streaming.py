"""StreamingLocalizer reproduces the batch fuse() exactly."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest

from src.fusion.kalman import FusionConfig, fuse
from src.fusion.streaming import StreamingLocalizer

from ._synth import make_pdr


@dataclass
class Step:
    t: float
    idx: int
    length: float
    heading: float
    heading_var: float
    x: float
    y: float


def _case(seed=0, n=80):
    rng = np.random.default_rng(seed)
    pdr = make_pdr(rng.uniform(0.5, 0.9, n), np.cumsum(rng.normal(0, 0.1, n)), rng.uniform(0, 0.02, n),
                   start=(2.0, -3.0), dt=0.55, t0=10.0)
    obs = []
    for t in np.sort(rng.uniform(10.0, 10.0 + 0.55 * n + 2.0, 15)):
        i = min(int(np.searchsorted(pdr.step_t, t)), n)
        c = pdr.xy[i] + rng.normal(0, 1.0, (25, 2))
        c[: rng.integers(0, 3)] += rng.uniform(-40, 40, 2)  # some gross outliers at the top ranks
        obs.append((float(t), c))
    return pdr, obs


@pytest.mark.parametrize("mode", ["ges", "top1", "voted", "none"])
def test_streaming_over_precomputed_steps_equals_batch(mode):
    pdr, obs = _case()
    cfg = FusionConfig(mode=mode, gamma=1.5, smoothing=0.8)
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
