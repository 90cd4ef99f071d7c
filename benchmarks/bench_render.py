"""Render speed of the synthetic city (prints ms/image; not a test).

Target: one 224x168 image in <= 20 ms on one core. The machine may be shared, so each figure
is the minimum over ``--repeats`` passes (half as many, at least 1, at 640x480; the count is
printed) of the mean over ``--poses`` random street poses (the median pass is printed too). Also
times city generation and a grown city (more district columns) to show that the cost per image
does not depend on the city size.

    .venv/bin/python benchmarks/bench_render.py [--repeats 5] [--poses 40] [--preset small]
"""
from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from src.data.synthetic import Effects, Pose, SyntheticCity  # noqa: E402
from src.data.synthetic.config import preset_names  # noqa: E402


def _poses(city: SyntheticCity, n: int, seed: int = 0) -> list[Pose]:
    xy, _ = city.street_points(10.0, "train")
    rng = np.random.default_rng(seed)
    idx = rng.choice(len(xy), n)
    return [Pose(float(xy[i, 0] + rng.uniform(-4, 4) * (i % 2)), float(xy[i, 1] + rng.uniform(-4, 4) * (1 - i % 2)),
                 float(rng.uniform(0, 2 * np.pi)), float(rng.normal(0, 0.03))) for i in idx]


def _time(city: SyntheticCity, poses: list[Pose], cond: str, w: int, h: int, repeats: int,
          effects: Effects | None = None) -> tuple[float, float]:
    city.render(poses[0], cond, width=w, height=h)  # warm-up (geometry cache)
    runs = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for k, p in enumerate(poses):
            city.render(p, cond, width=w, height=h, effects=effects, seed=k)
        runs.append((time.perf_counter() - t0) / len(poses) * 1e3)
    return min(runs), float(np.median(runs))


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--poses", type=int, default=40)
    ap.add_argument("--preset", default="small", choices=preset_names())
    args = ap.parse_args()
    for key in ("repeats", "poses"):
        if getattr(args, key) < 1:
            ap.error(f"--{key} must be >= 1, got {getattr(args, key)}")

    t0 = time.perf_counter()
    city = SyntheticCity.generate(seed=0, preset=args.preset)
    print(f"city generation ({args.preset}): {time.perf_counter() - t0:.2f} s, {len(city.seg_a)} walls, "
          f"{len(city.spr_xy)} sprites")
    poses = _poses(city, args.poses)
    for w, h in ((224, 168), (160, 120), (640, 480)):
        for cond in ("day", "night"):
            passes = args.repeats if w < 640 else max(1, args.repeats // 2)  # half the passes at 640x480
            best, med = _time(city, poses, cond, w, h, passes)
            print(f"render {w}x{h} {cond:6s}: {best:6.2f} ms/image (min of {passes} passes; median {med:.2f})")
    eff = Effects(exposure=1.2, blur_sigma=1.0)
    best, med = _time(city, poses, "sunset", 224, 168, args.repeats, eff)
    print(f"render 224x168 sunset+blur: {best:6.2f} ms/image (median {med:.2f})")

    big = SyntheticCity.generate(seed=0, preset=args.preset, train_cols=16, grid_rows=10)
    best_b, _ = _time(big, _poses(big, args.poses), "day", 224, 168, args.repeats)
    print(f"render 224x168 day in a {len(big.seg_a)}-wall city (vs {len(city.seg_a)}): {best_b:6.2f} ms/image")


if __name__ == "__main__":
    main()
