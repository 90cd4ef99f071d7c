"""Speed of the fusion core: batch fuse() per filter and the streaming localizer (prints figures).

    .venv/bin/python benchmarks/bench_fusion.py                 # 30-minute walk, 100 fixes of 25 candidates
    .venv/bin/python benchmarks/bench_fusion.py --minutes 5 --fixes 20 --repeat 1
    .venv/bin/python benchmarks/bench_fusion.py --steps 200             # a smoke run

Targets (issue 11): the extended Kalman filter (fusion=default: the two-track bank of two EKFs, filter=imm;
and the one-track EKF) fuses a 30-minute walk with 100 fixes in < 50 ms,
the particle filter (1,000 particles) in < 1 s. The walk: one step every 0.55 s (about 3,270
steps), lengths 0.5-0.9 m, a slowly wandering heading; the fixes: 25 candidates each, rank 1
near the truth, the rest scattered.
"""
from __future__ import annotations

import argparse
import time
from types import SimpleNamespace

import numpy as np

from src.fusion.kalman import FusionConfig, fuse, paper_config, pf_config
from src.fusion.streaming import StreamingLocalizer

TARGET_S = {"ekf": 0.050, "pf": 1.0}


def make_walk(minutes: float, fixes: int, seed: int = 0, steps: int | None = None):
    """A walk of ``steps`` steps (default: ``minutes`` at one step every 0.55 s) and its fixes."""
    rng = np.random.default_rng(seed)
    n = int(minutes * 60 / 0.55) if steps is None else int(steps)
    L = rng.uniform(0.5, 0.9, n)
    h = np.cumsum(rng.normal(0, 0.05, n))
    xy = np.vstack([[0, 0], np.cumsum(L[:, None] * np.c_[np.cos(h), np.sin(h)], axis=0)])
    pdr = SimpleNamespace(step_t=0.55 * np.arange(1, n + 1), length=L, heading=h, heading_var=np.full(n, 0.01),
                          xy=xy, start_t=0.0)
    h2 = h + np.cumsum(rng.normal(0, 0.01, n))   # the other PDR track (fusion=default's two-track bank): same steps
    alt = SimpleNamespace(step_t=pdr.step_t, length=L, heading=h2, heading_var=np.full(n, 0.01),
                          xy=np.vstack([[0, 0], np.cumsum(L[:, None] * np.c_[np.cos(h2), np.sin(h2)], axis=0)]))
    make_walk.alt = alt
    at = np.linspace(0, n - 1, fixes).astype(int)
    obs = []
    for i in at:
        c = xy[i + 1] + rng.normal(0, 15.0, (25, 2))
        c[0] = xy[i + 1] + rng.normal(0, 1.0, 2)
        obs.append((int(i), c))
    return pdr, obs


def best_of(fn, repeat: int) -> tuple[float, float]:
    """Best wall-clock and best CPU (process) time over ``repeat`` runs, seconds."""
    best, best_cpu = float("inf"), float("inf")
    for _ in range(repeat):
        t0, c0 = time.perf_counter(), time.process_time()
        fn()
        best, best_cpu = min(best, time.perf_counter() - t0), min(best_cpu, time.process_time() - c0)
    return best, best_cpu


def default_config() -> FusionConfig:
    """``fusion=default`` as composed from conf/fusion/default.yaml (the two-track EKF bank)."""
    from pathlib import Path

    from hydra.utils import instantiate
    from omegaconf import OmegaConf

    return instantiate(OmegaConf.load(Path(__file__).resolve().parents[1] / "conf" / "fusion" / "default.yaml"),
                       _convert_="all")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--minutes", type=float, default=30.0)
    ap.add_argument("--fixes", type=int, default=100)
    ap.add_argument("--particles", type=int, default=1000)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--steps", type=int, default=None, help="walk length in steps instead of --minutes")
    args = ap.parse_args()
    for key in ("particles", "repeat", "steps"):
        if getattr(args, key) is not None and getattr(args, key) < 1:
            ap.error(f"--{key} must be >= 1, got {getattr(args, key)}")
    if args.fixes < 0:
        ap.error(f"--fixes must be >= 0, got {args.fixes}")
    if args.steps is None and not args.minutes * 60 / 0.55 >= 1:  # one step every 0.55 s
        ap.error(f"--minutes must give at least one step (>= {0.55 / 60:.4f}), got {args.minutes:g}")
    if args.steps is not None:
        args.minutes = args.steps * 0.55 / 60.0
        args.fixes = min(args.fixes, max(1, args.steps // 10))
    pdr, obs = make_walk(args.minutes, args.fixes, steps=args.steps)
    alt = make_walk.alt
    n = len(pdr.length)
    warm, warm_obs = make_walk(0.5, 3, seed=1)   # imports and caches (scipy's chi-square quantile) outside the timing
    default = default_config()
    for cfg in (FusionConfig(), pf_config(particles=10), paper_config(), default):
        fuse(warm, warm_obs, cfg, alt=make_walk.alt)
    print(f"walk: {args.minutes:g} min, {n} steps, {len(obs)} fixes of 25 candidates (best of {args.repeat})")
    cases = [(f"{default.filter} (fusion=default)", default, "ekf"),
             ("ekf (one track)", FusionConfig(), "ekf"),
             ("ekf + rts (offline)", FusionConfig(smoother="rts"), None),
             (f"pf ({args.particles} particles)", pf_config(particles=args.particles), "pf"),
             ("kf + GES (fusion=paper)", paper_config(), None),
             ("kf top1", paper_config(mode="top1"), None),
             ("kf voted", paper_config(mode="voted"), None)]
    import os

    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(f"load average {load:.1f} on {os.cpu_count()} CPUs (wall time grows with the load, CPU time much less)")
    for name, cfg, target in cases:
        dt, cpu = best_of(lambda: fuse(pdr, obs, cfg, alt=alt), args.repeat)
        verdict = ""
        if target is not None and args.minutes == 30.0 and args.fixes == 100:
            verdict = (f"  target < {TARGET_S[target] * 1e3:.0f} ms: wall {'OK' if dt < TARGET_S[target] else 'MISSED'}, "
                       f"cpu {'OK' if cpu < TARGET_S[target] else 'MISSED'}")
        print(f"fuse {name:26s}: {dt * 1e3:8.1f} ms wall, {cpu * 1e3:8.1f} ms cpu ({1e6 * dt / n:5.1f} us/step){verdict}")
    for name, cfg in (("ekf", FusionConfig()), ("kf + GES", paper_config())):
        loc = StreamingLocalizer(None, cfg, fs=100.0, start_xy=(0, 0))
        step = SimpleNamespace(t=0.0, length=0.0, heading=0.0, heading_var=0.0)
        by_step = dict(obs)
        t0 = time.perf_counter()
        for i in range(n):
            if i in by_step:
                loc.push_candidates(float(pdr.step_t[i]), by_step[i])
            step.t, step.length, step.heading, step.heading_var = pdr.step_t[i], pdr.length[i], pdr.heading[i], 0.01
            loc.push_step(step)
        dt = time.perf_counter() - t0
        print(f"streaming push_step ({name}): {1e6 * dt / n:.1f} us/step")


if __name__ == "__main__":
    main()
