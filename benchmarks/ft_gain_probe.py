"""Issue 14 probe: what triplet fine-tuning changes, query by query, on one split of the synthetic city.

Evaluates a *before* checkpoint (pretraining + k-means NetVLAD, e.g. a fine-tuning run with
``task.module.optimizer.lr=1e-12 trainer.limit_train_batches=1``) and one or more *after* checkpoints
on the same queries and prints, per checkpoint, R@1 overall and per condition, the paired gain over
*before* with a bootstrap 95 % interval over the queries (the noise of a gain measured on one query
set; not the run-to-run noise of training), the discordant pairs (right->wrong, wrong->right), and
how far the wrong rank-1 images lie from the query (near misses vs another part of the district).
With ``--split train`` it measures how much of the change is fitting the training places.

    python benchmarks/ft_gain_probe.py --root data/synthetic/demo_seed0 --split val \
        --before <pretrain-only ckpt> --after <fine-tuned ckpt>
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import torch

from src.data.sources import load_pitts
from src.models.place_model import load_place_model
from src.retrieval.evaluation import evaluate_source

PATTERN = r"_(day|sunset|night)\.[a-z]+$"


def run(ckpt: str, source, image_size) -> dict:
    model = load_place_model(ckpt).eval()
    res = evaluate_source(model, source, image_size=image_size, batch_size=64, progress=False)
    pred, corr = np.asarray(res["predictions"]), np.asarray(res["correct"])
    top1 = pred[:, 0]
    d = np.linalg.norm(np.asarray(source.utm_db)[top1] - np.asarray(source.utm_q), axis=1)
    return {"hit1": corr[:, 0].astype(bool), "d1": d}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--root", required=True, help="generated synthetic city (read only, never regenerated)")
    ap.add_argument("--split", default="val", choices=["train", "val"])
    ap.add_argument("--before", required=True)
    ap.add_argument("--after", nargs="+", required=True)
    ap.add_argument("--image-size", type=int, nargs=2, default=[120, 160])
    ap.add_argument("--boot", type=int, default=10000)
    ap.add_argument("--json", default=None, help="also write the figures here")
    args = ap.parse_args()
    torch.set_num_threads(1)
    root = Path(args.root)
    source = load_pitts(root / "datasets" / f"synthetic_{args.split}.mat", root, condition_pattern=PATTERN)
    conds = np.asarray(source.q_conditions)
    rng = np.random.default_rng(0)
    idx = rng.integers(0, len(conds), (args.boot, len(conds)))
    base = run(args.before, source, args.image_size)
    out = {}
    for name, ck in [("before", args.before)] + [(f"after{i}", c) for i, c in enumerate(args.after)]:
        r = base if name == "before" else run(ck, source, args.image_size)
        h = r["hit1"]
        row = {"ckpt": ck, "R@1": 100 * h.mean(),
               **{c: 100 * h[conds == c].mean() for c in ("day", "sunset", "night")},
               "wrong_rank1_median_m": float(np.median(r["d1"][~h])) if (~h).any() else None,
               "wrong_rank1_within_50m": float(100 * np.mean(r["d1"][~h] <= 50)) if (~h).any() else None}
        if name != "before":
            diff = h.astype(float) - base["hit1"].astype(float)
            boot = 100 * diff[idx].mean(1)
            row.update({"gain": 100 * diff.mean(), "gain_ci95": [float(np.percentile(boot, 2.5)),
                                                                 float(np.percentile(boot, 97.5))],
                        "right_to_wrong": int(((diff < 0)).sum()), "wrong_to_right": int((diff > 0).sum())})
        out[name] = row
        print(name, json.dumps({k: (round(v, 2) if isinstance(v, float) else v) for k, v in row.items()}), flush=True)
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
