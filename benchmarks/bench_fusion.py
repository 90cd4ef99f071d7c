"""Speed of the fusion core: batch fuse() and the streaming localizer, per step (prints figures).

    .venv/bin/python benchmarks/bench_fusion.py [--steps 5000]
"""
from __future__ import annotations

import argparse
import time
from types import SimpleNamespace

import numpy as np

from src.fusion.kalman import FusionConfig, fuse
from src.fusion.streaming import StreamingLocalizer


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--steps", type=int, default=5000)
    ap.add_argument("--obs-every", type=int, default=10)
    args = ap.parse_args()
    rng = np.random.default_rng(0)
    n = args.steps
    L = rng.uniform(0.5, 0.9, n)
    h = np.cumsum(rng.normal(0, 0.05, n))
    xy = np.vstack([[0, 0], np.cumsum(L[:, None] * np.c_[np.cos(h), np.sin(h)], axis=0)])
    pdr = SimpleNamespace(step_t=0.5 * np.arange(1, n + 1), length=L, heading=h, heading_var=np.full(n, 0.01), xy=xy)
    obs = [(i, xy[i + 1] + rng.normal(0, 3.0, (25, 2))) for i in range(0, n, args.obs_every)]
    for mode in ("none", "ges", "top1", "voted"):
        t0 = time.perf_counter()
        fuse(pdr, obs, FusionConfig(mode=mode))
        dt = time.perf_counter() - t0
        print(f"fuse mode={mode:5s}: {n} steps, {len(obs)} observations: {dt:.3f} s ({1e6 * dt / n:.1f} us/step)")
    loc = StreamingLocalizer(None, FusionConfig(), fs=100.0, start_xy=(0, 0))
    step = SimpleNamespace(t=0.0, length=0.0, heading=0.0, heading_var=0.0)
    t0 = time.perf_counter()
    for i in range(n):
        if i % args.obs_every == 0:
            loc.push_candidates(float(pdr.step_t[i]), obs[i // args.obs_every][1])
        step.t, step.length, step.heading, step.heading_var = pdr.step_t[i], L[i], h[i], 0.01
        loc.push_step(step)
    dt = time.perf_counter() - t0
    print(f"streaming push_step (ges): {1e6 * dt / n:.1f} us/step")


if __name__ == "__main__":
    main()
