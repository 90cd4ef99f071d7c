"""Val Recall@1 of a fine-tuned checkpoint with and without per-image colour normalisation at inference.

    .venv/bin/python benchmarks/colour_norm_probe.py --ckpt logs/demo/runs/<run>/checkpoints/<best>.ckpt
    .venv/bin/python benchmarks/colour_norm_probe.py --ckpt CKPT --root data/synthetic/demo_seed0 --split val

Database and queries of the split go through :func:`src.data.images.make_transform` at 120x160
(the demo's fine-tuning size), then optionally :class:`src.data.augment.InstanceColourNorm`
(what the model's ``input_norm`` does; the removed ``task.datamodule.colour_norm`` did it in the data module)
or a log tone curve before it; no weights change. Prints
overall and per-condition Recall@1/5 per variant (the diagnosis behind ``colour_norm``).
"""
from __future__ import annotations

import argparse

import numpy as np
import torch
from PIL import Image

from src.data.augment import InstanceColourNorm
from src.data.images import make_transform
from src.data.sources import load_pitts
from src.models.place_model import load_place_model
from src.retrieval.evaluation import evaluate_descriptors, extract_descriptors


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ckpt", required=True, help="fine-tuning checkpoint (Lightning)")
    ap.add_argument("--root", default="data/synthetic/demo_seed0", help="synthetic city folder")
    ap.add_argument("--split", default="val", choices=("val", "test"))
    ap.add_argument("--variants", nargs="+", default=["plain", "colour_norm", "log+colour_norm"])
    args = ap.parse_args(argv)
    src = load_pitts(f"{args.root}/datasets/synthetic_{args.split}.mat", args.root,
                     condition_pattern=r"_(day|sunset|night)\.[a-z]+$")
    model = load_place_model(args.ckpt).eval()
    base, norm = make_transform((120, 160)), InstanceColourNorm()

    def log_tone(img: Image.Image) -> torch.Tensor:
        a = np.log(np.asarray(img.convert("RGB"), np.float32) / 255 + 0.03)
        a = (a - a.min()) / (a.max() - a.min() + 1e-6)
        return norm(base(Image.fromarray((a * 255).astype(np.uint8))))

    variants = {"plain": base, "colour_norm": lambda im: norm(base(im)), "log+colour_norm": log_tone}
    for name in args.variants:
        tf = variants[name]
        d_db = extract_descriptors(model, src.db_paths, transform=tf, batch_size=64, progress=False)
        d_q = extract_descriptors(model, src.q_paths, transform=tf, batch_size=64, progress=False)
        r = evaluate_descriptors(d_q, d_db, src, ns=[1, 5])
        by = {c: round(v["R@1"], 1) for c, v in (r["recall_by_condition"] or {}).items()}
        print(f"{name:16s} R@1 {r['recall']['R@1']:.1f}  R@5 {r['recall']['R@5']:.1f}  R@1 by condition {by}",
              flush=True)


if __name__ == "__main__":
    main()
