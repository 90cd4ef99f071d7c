"""The default filter's metre bound grows with the distance walked since the last fix (``gate_growth``), and
the two-track bank's Markov switching (``imm_switch``) lets the model probabilities follow a change of the
better track. Both passed the other tests unchanged when broken (a plain ``max_gate_m`` bound, a walked
distance never reset, no switching term)."""
from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest
from omegaconf import OmegaConf

from src.fusion.imm import MultiModelFusionFilter
from src.fusion.kalman import FusionConfig, fuse

from ._synth import make_pdr

ROOT = Path(__file__).resolve().parents[2]


def _default_cfg(**over) -> FusionConfig:
    d = OmegaConf.to_container(OmegaConf.load(ROOT / "conf/fusion/default.yaml"), resolve=True)
    d.pop("_target_")
    return dataclasses.replace(FusionConfig(**d), **over)


# ------------------------------------------------------------------------------ gate_growth
L, FIRST = 0.7, 85          # 0.7 m steps; the first (exact) fix after 86 steps = 60.2 m


def _gated_rank(filt: str, off: float, gap: int) -> list[int]:
    """Used ranks of an exact fix at step FIRST (accepted) and a fix ``off`` m beside the truth ``gap`` steps
    later, on an exact straight PDR. The fix std is 10 m, so that the chi-square gate (about 44 m right
    after a fix) is wider than the metre bound under test: the bound alone decides."""
    cfg = _default_cfg(filter=filt, obs_std=10.0)
    assert (cfg.max_gate_m, cfg.gate_growth) == (15.0, 0.05)     # the shipped bound: 15 m + 5 % of the walk
    n = FIRST + gap + 10
    pdr = make_pdr(np.full(n, L), np.zeros(n), math.radians(5.0) ** 2)
    k2 = FIRST + gap
    obs = [(FIRST, pdr.xy[FIRST + 1][None].copy()), (k2, pdr.xy[k2 + 1][None] + [[0.0, off]])]
    return fuse(pdr, obs, cfg, alt=pdr if filt == "imm" else None).used_rank.tolist()


@pytest.mark.parametrize("filt", ["imm", "ekf"])
def test_the_metre_bound_restarts_at_a_fix_and_grows_with_the_distance_walked(filt):
    # one step after an accepted fix the bound is 15 m + 0.05 x 0.7 m: 14 m passes, 17 m does not
    assert _gated_rank(filt, 14.0, 1) == [0, 0]
    assert _gated_rank(filt, 17.0, 1) == [0, -1]          # refused (a walked distance never reset: accepted)
    # 86 steps (60.2 m) after the fix the bound is 15 + 0.05 x 60.2 = 18.0 m: 17 m passes, 18.5 m does not
    assert _gated_rank(filt, 17.0, 86) == [0, 0]          # accepted (a plain 15 m bound: refused)
    assert _gated_rank(filt, 18.5, 86) == [0, -1]


# ------------------------------------------------------------------------------ imm_switch
EVERY, N = 25, 600


def _switching_tracks(seed: int, delta: float = 0.6):
    """The truth and two PDR tracks of the same steps: the first has the true headings for the first half
    of the walk, the second for the second half; otherwise a track's heading is ``delta`` rad off, the sign
    flipping at every beacon interval (a disturbance the filter cannot learn as an offset)."""
    rng = np.random.default_rng(seed)
    head = np.repeat(rng.uniform(-math.pi, math.pi, N // 50 + 1), 50)[:N]
    length = rng.uniform(0.6, 0.8, N)
    truth = make_pdr(length, head, 0.0)
    wobble = delta * np.where((np.arange(N) // EVERY) % 2, 1.0, -1.0)
    first_half = np.arange(N) < N // 2
    a = make_pdr(length, head + np.where(first_half, 0.0, wobble), 0.003)
    b = make_pdr(length, head + np.where(first_half, wobble, 0.0), 0.003)
    return truth, a, b


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_model_probabilities_follow_a_change_of_the_better_track(seed):
    cfg = _default_cfg()
    assert cfg.filter == "imm" and cfg.imm_switch == 0.05
    truth, a, b = _switching_tracks(seed)
    steps = list(range(EVERY - 1, N, EVERY))                    # an exact fix at the end of every interval
    fixes = {i: [truth.xy[i + 1][None].copy()] for i in steps}
    f = MultiModelFusionFilter(cfg, a.xy[0])
    mu = f.run([(a.length, a.heading, a.heading_var), (b.length, b.heading, b.heading_var)], fixes)["mu"][steps]
    half = len(steps) // 2                                      # fixes 0..11 first half, 12..23 second
    assert np.all(mu[2:half, 0] > 0.95)                         # the first track is believed in the first half
    # switching keeps the other track recoverable (its probability stays >= 1e-4; without: ~1e-13), so the
    # probabilities follow the change within two fixes (without switching: ~0 until the last fixes)
    assert mu[:half, 1].min() > 1e-5
    assert mu[half + 1, 1] > 0.5
    assert np.all(mu[half + 2:, 1] > 0.9)
    # and the reported estimate is the second track's from then on (p75 0.15 m; the first track's: 6-7 m)
    res = fuse(a, [(i, c[0]) for i, c in fixes.items()], cfg, alt=b)
    err = np.linalg.norm(res.xy - truth.xy, axis=1)[steps[half + 2] + 2:]
    assert np.percentile(err, 75) < 1.0
