"""Speed of the end-to-end localisation: a 20-minute walk (120,000 IMU samples) and its beacon frames.

``.venv/bin/python benchmarks/bench_localize.py [--ckpt CKPT] [--data-root DIR] [--threads 2]``

Measured (rendering and the walk simulation excluded; both are data generation): PDR without and
with MDR over all samples, VPR of every beacon frame (MSGC-NetVLAD descriptors + exact top-25 search
over the test database), and the fused methods (paper KF top1 / voted / GES and the default filter:
``fusion=default`` as composed from conf/fusion/default.yaml, the two-track EKF bank on both PDR tracks).
The database descriptors are computed once per checkpoint and cached (reported separately). Without
``--ckpt`` an untrained MSGC-NetVLAD of the default architecture is used (same cost); without the
city's database the search runs over random descriptors of the same size.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--ckpt", default=None)
    ap.add_argument("--data-root", default=str(ROOT / "data" / "synthetic" / "demo_seed0"))
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--samples", type=int, default=120_000)
    a = ap.parse_args()
    for key in ("threads", "samples"):
        if getattr(a, key) < 1:
            ap.error(f"--{key} must be >= 1, got {getattr(a, key)}")
    if a.ckpt is not None and not Path(a.ckpt).is_file():
        ap.error(f"--ckpt {a.ckpt}: no such file")
    if a.ckpt is not None and not (Path(a.data_root) / "datasets" / "synthetic_test.mat").is_file():
        ap.error(f"--ckpt needs the city's database: no {Path(a.data_root) / 'datasets' / 'synthetic_test.mat'}")
    torch.set_num_threads(a.threads)

    from src.data.synthetic import SyntheticCity, load_city, read_manifest
    from benchmarks.bench_fusion import default_config
    from src.localization.methods import run_methods
    from src.localization.walk import WalkConfig, render_beacons, simulate_walk

    root = Path(a.data_root)
    city = load_city(root) if read_manifest(root) else SyntheticCity.generate(seed=0, preset="demo")
    t0 = time.perf_counter()
    cfg = WalkConfig(seed=0, length_m=1500.0)
    walk = simulate_walk(city, cfg)
    while walk.recording.n < a.samples:   # lengthen until the walk has the requested samples
        cfg = WalkConfig(seed=0, length_m=cfg.length_m * a.samples / walk.recording.n * 1.01)
        walk = simulate_walk(city, cfg)
    t_sim = time.perf_counter() - t0
    t0 = time.perf_counter()
    images = render_beacons(city, walk.beacons)
    t_render = time.perf_counter() - t0

    from src.localization.observer import Database, ModelVPR
    if (root / "datasets" / "synthetic_test.mat").is_file():
        from src.localization.observer import load_database

        db = load_database(root)
    else:
        db = None
    t0 = time.perf_counter()
    if a.ckpt:
        vpr = ModelVPR(a.ckpt, db, cache_dir=ROOT / ".cache" / "localize_db")
    else:
        vpr = _untrained(db, len(db.paths) if db else 1572)
    t_db = time.perf_counter() - t0
    fusion = default_config()   # fusion=default (conf/fusion/default.yaml); run_methods gives it both PDR tracks

    def run() -> dict:
        t = {}
        s = time.perf_counter()
        cands = vpr(walk.beacons, images)
        t["vpr_s"] = time.perf_counter() - s
        s = time.perf_counter()
        run_methods(walk, cands, {}, fusion)
        t["pdr_and_fusion_s"] = time.perf_counter() - s
        return t

    run()  # warm-up: numba compilation and first-touch allocations
    best = min((run() for _ in range(3)), key=lambda t: sum(t.values()))
    total = sum(best.values())
    dur = walk.recording.duration
    print(f"walk: {walk.distance:.0f} m, {dur / 60:.1f} min, {walk.recording.n} IMU samples, {len(walk.beacons)} "
          f"beacon frames, {len(walk.step_t)} steps; database {len(vpr.db_desc)} images")
    what = "database descriptors (cached per checkpoint)" if a.ckpt else "model set-up (random database descriptors)"
    print(f"not timed: walk simulation {t_sim:.1f} s, rendering {t_render:.1f} s, {what} {t_db:.1f} s")
    print(f"fused: paper KF top1 / voted / GES and fusion=default (filter: {fusion.filter}, conf/fusion/default.yaml)")
    print(f"end to end (best of 3, {a.threads} threads): VPR {best['vpr_s']:.2f} s + PDR x2 and fusion "
          f"{best['pdr_and_fusion_s']:.2f} s = {total:.2f} s  ->  {dur / total:.0f}x real time "
          f"({'OK' if total <= 10.0 else 'SLOWER THAN'} the 10 s target)")


def _untrained(db, n_db: int):
    """An untrained MSGC-NetVLAD observer (same cost as a trained one)."""
    from omegaconf import OmegaConf

    from src.data.images import make_transform
    from src.localization.observer import ModelVPR
    from src.models.place_model import build_place_model

    obs = ModelVPR.__new__(ModelVPR)
    bb = OmegaConf.to_container(OmegaConf.load(ROOT / "conf" / "backbone" / "msgc.yaml"))
    ag = OmegaConf.to_container(OmegaConf.load(ROOT / "conf" / "aggregator" / "netvlad.yaml"))
    torch.manual_seed(0)
    obs.model = build_place_model(bb, ag).eval().to(memory_format=torch.channels_last)
    obs.device = torch.device("cpu")
    obs.transform = make_transform((120, 160))
    obs.batch_size = 64
    obs.k = 25
    obs.name = "untrained msgc"
    d = obs.describe([np.zeros((120, 160, 3), np.uint8)]).shape[1]
    rng = np.random.default_rng(0)
    desc = rng.normal(size=(n_db, d)).astype(np.float32)
    obs.db_desc = desc / np.linalg.norm(desc, axis=1, keepdims=True)
    xy = db.xy if db is not None else rng.uniform(0, 300, (n_db, 2))
    from src.localization.observer import Database

    obs.db = db if db is not None else Database([""] * n_db, xy)
    return obs


if __name__ == "__main__":
    main()
