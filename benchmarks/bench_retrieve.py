"""Build once, query many: ``src.retrieve``'s database index, first call vs later calls (not a test).

A folder of ``--images`` city renders (224x168 by default, positions in a CSV) and ``--queries``
query renders; the default MSGC-NetVLAD (seeded random weights: descriptor speed does not depend on
training) at ``--size``. Prints the time of the index stage for: the first call (hash + extract +
save), a second call (load), a call after one image changed (hash it, extract it alone), and the
search of the queries.

    .venv/bin/python benchmarks/bench_retrieve.py [--images 600] [--queries 20] [--size 120x160]
"""
from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np
import torch


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--images", type=int, default=600)
    ap.add_argument("--queries", type=int, default=20)
    ap.add_argument("--size", default="120x160", help="HxW the images are resized to")
    ap.add_argument("--threads", type=int, default=2)
    a = ap.parse_args()
    if a.images < 4:  # the "one image changed" row rewrites 00003.jpg
        ap.error(f"--images must be >= 4, got {a.images}")
    for key in ("queries", "threads"):
        if getattr(a, key) < 1:
            ap.error(f"--{key} must be >= 1, got {getattr(a, key)}")
    try:
        size = tuple(int(v) for v in a.size.lower().split("x"))
    except ValueError:
        size = ()
    if len(size) != 2 or min(size) < 32:
        ap.error(f"--size must be HxW with both sides at least 32 pixels (e.g. 120x160), got {a.size!r}")
    torch.set_num_threads(a.threads)
    import cv2
    from omegaconf import OmegaConf

    from src.data.folders import load_folder, to_local
    from src.data.synthetic import Pose, SyntheticCity
    from src.models.place_model import build_place_model
    from src.retrieval.folder_search import open_database, retrieve_folders

    city = SyntheticCity.generate(seed=0, preset="tiny")
    xy, head = city.street_points(3.0)
    rng = np.random.default_rng(0)
    with tempfile.TemporaryDirectory() as tmp:
        db, q = Path(tmp) / "db", Path(tmp) / "q"
        db.mkdir(), q.mkdir()
        rows = ["name,east,north"]
        for i in range(a.images + a.queries):
            j = i % len(xy)
            img = city.render(Pose(float(xy[j, 0]), float(xy[j, 1]), float(rng.uniform(0, 2 * np.pi))), "day", 224, 168)
            name = f"{i:05d}.jpg"
            cv2.imwrite(str((db if i < a.images else q) / name), cv2.cvtColor(img, cv2.COLOR_RGB2BGR))
            if i < a.images:
                rows.append(f"{name},{xy[j, 0]:.2f},{xy[j, 1]:.2f}")
        (db / "positions.csv").write_text("\n".join(rows) + "\n")
        root = Path(__file__).resolve().parents[1] / "conf"
        torch.manual_seed(0)
        model = build_place_model(OmegaConf.load(root / "backbone" / "msgc.yaml"),
                                  OmegaConf.load(root / "aggregator" / "netvlad.yaml")).eval()
        folder = load_folder(db)
        to_local(folder)

        from src.retrieval.folder_search import extract

        extract(model, folder.paths[:2], size, progress=False)      # warm-up: imports, thread pools

        def timed(label: str) -> None:
            t0 = time.perf_counter()
            dbi = open_database(model, load_folder(db), image_size=size, progress=False, log=lambda s: None)
            dt = time.perf_counter() - t0
            print(f"{label:<34} {dt:8.2f} s   extracted {dbi.info['extracted']:4d}, hashed {dbi.info['hashed']:4d}")

        print(f"{a.images} database images ({size[0]}x{size[1]}), MSGC-NetVLAD, {a.threads} threads")
        timed("first call (build + save)")
        timed("second call (load)")
        p = db / "00003.jpg"
        cv2.imwrite(str(p), 255 - cv2.imread(str(p)))
        timed("one image changed (update)")
        t0 = time.perf_counter()
        rep = retrieve_folders(model, db, q, k=25, output_dir=Path(tmp) / "out", image_size=size, grids=False,
                               progress=False, log=lambda s: None)
        print(f"{'full call, ' + str(a.queries) + ' queries (index reused)':<34} {time.perf_counter() - t0:8.2f} s"
              f"   (queries {rep['timings_s']['queries_s']:.2f} s, search {rep['timings_s']['search_s']:.3f} s)")


if __name__ == "__main__":
    main()
