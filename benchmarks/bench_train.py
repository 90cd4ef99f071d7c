"""CPU throughput of a triplet training step per backbone, before/after the speed settings.

    .venv/bin/python benchmarks/bench_train.py                   # all five, 120x160, 4 queries x (1 + 1 + 5)
    .venv/bin/python benchmarks/bench_train.py --models msgc --min-time 2 --output bench_train.json

One training step = forward of ``queries x (2 + negs)`` images, the paper's eq. 7 loss, backward
and an Adam step, on the trainable layers the backbone's config leaves (VGG16: conv5 onwards).
Settings, timed *interleaved* (every round visits every setting and model; best and median
step time over ``--repeats`` rounds, so a disturbed round on a shared machine does not decide):

* ``fp32``      -- NCHW float32 (the default before this benchmark);
* ``cl``        -- channels_last memory format (``task.module.channels_last=true``);
* ``bf16``      -- bf16 autocast (``trainer.precision=bf16-mixed``), only where the CPU has AMX
                   (``amx_bf16`` in /proc/cpuinfo) -- elsewhere bf16 is emulated and slower;
* ``cl+bf16``   -- both.

Also reported: the mining-cache refresh (no-grad inference over the training split) in images/s,
and for bf16 the worst cosine similarity of the descriptors against fp32 (accuracy check).
Prints a markdown table; ``--output`` writes JSON.
"""
from __future__ import annotations

import argparse
import contextlib
import json
import os
import statistics
import time
from pathlib import Path
from typing import Any, Sequence

import torch

ROOT = Path(__file__).resolve().parents[1]
MODELS = ("vgg16", "alexnet", "mobilenetv3", "ghostnet", "msgc")
MIN_SIDE = 32  # the smallest image side every backbone takes (src.utils.validate.check_size's default)


def has_amx() -> bool:
    try:
        return "amx_bf16" in Path("/proc/cpuinfo").read_text()
    except OSError:
        return False


def build(name: str, trainable_all: bool = False) -> torch.nn.Module:
    import sys

    sys.path.insert(0, str(ROOT))
    from omegaconf import OmegaConf

    from src.models.place_model import build_place_model, without_weights

    bcfg = OmegaConf.to_container(OmegaConf.load(ROOT / "conf" / "backbone" / f"{name}.yaml"))
    acfg = OmegaConf.to_container(OmegaConf.load(ROOT / "conf" / "aggregator" / "netvlad.yaml"))
    bcfg = without_weights(bcfg)   # no download; a backbone class without weight options is built as it is
    if trainable_all:  # experiment=paper_synthetic: random init, every layer trained (VGG16 too)
        bcfg["trainable_from"] = None
    return build_place_model(bcfg, acfg)


def _ctx(bf16: bool):
    return torch.autocast("cpu", dtype=torch.bfloat16) if bf16 else contextlib.nullcontext()


def train_step(model, opt, x, n_q: int, per_q: int, bf16: bool) -> float:
    from src.training.losses import triplet_margin_sq

    with _ctx(bf16):
        d = model(x).float()
    d = d.view(n_q, per_q, -1)
    negs = per_q - 2
    loss = triplet_margin_sq(d[:, 0], d[:, 1], d[:, 2:].reshape(-1, d.shape[-1]), [negs] * n_q, margin=0.1)
    opt.zero_grad(set_to_none=True)
    loss.backward()
    opt.step()
    return float(loss.detach())


def run(names: Sequence[str], size: tuple[int, int], queries: int, negs: int, repeats: int, min_time: float,
        settings: Sequence[str], trainable_all: bool = False) -> list[dict[str, Any]]:
    torch.manual_seed(0)
    per_q = 2 + negs
    n_img = queries * per_q
    x = torch.randn(n_img, 3, *size)
    x_eval = torch.randn(32, 3, *size)
    models = {}
    for n in names:
        m = build(n, trainable_all).train()
        for b in m.modules():  # bn_mode=recalibrate: BatchNorm on running statistics during the steps
            if isinstance(b, torch.nn.modules.batchnorm._BatchNorm):
                b.eval()
        models[n] = m
    opts = {n: torch.optim.Adam([p for p in m.parameters() if p.requires_grad], lr=1e-6) for n, m in models.items()}
    times: dict[tuple[str, str], list[float]] = {(n, s): [] for n in names for s in settings}
    ref_desc = {}
    for n, m in models.items():  # warm-up + fp32 reference descriptors (eval mode)
        m.eval()
        with torch.no_grad():
            ref_desc[n] = m(x_eval).float()
        m.train()
        for b in m.modules():
            if isinstance(b, torch.nn.modules.batchnorm._BatchNorm):
                b.eval()
        for s in settings:
            xx = x.contiguous(memory_format=torch.channels_last) if "cl" in s else x
            m.to(memory_format=torch.channels_last if "cl" in s else torch.contiguous_format)
            train_step(m, opts[n], xx, queries, per_q, "bf16" in s)
    for _ in range(repeats):
        for s in settings:
            for n, m in models.items():
                cl = "cl" in s
                m.to(memory_format=torch.channels_last if cl else torch.contiguous_format)
                xx = x.contiguous(memory_format=torch.channels_last) if cl else x
                t_end = time.perf_counter() + min_time
                while True:
                    t0 = time.perf_counter()
                    train_step(m, opts[n], xx, queries, per_q, "bf16" in s)
                    times[(n, s)].append(time.perf_counter() - t0)
                    if time.perf_counter() > t_end:
                        break
    out = []
    for n, m in models.items():
        m.eval()
        row: dict[str, Any] = {"model": n, "images_per_step": n_img}
        for s in settings:
            t = times[(n, s)]
            best, med = min(t), statistics.median(t)
            row[s] = {"step_s_best": best, "step_s_median": med, "triplets_per_s": queries / best,
                      "images_per_s": n_img / best}
        for s in settings:
            cl, bf = "cl" in s, "bf16" in s
            m.to(memory_format=torch.channels_last if cl else torch.contiguous_format)
            xe = x_eval.contiguous(memory_format=torch.channels_last) if cl else x_eval
            with torch.no_grad(), _ctx(bf):
                t0 = time.perf_counter()
                d = m(xe).float()
                dt = time.perf_counter() - t0
            # weights moved since the reference: compare against fp32 of the current weights instead
            with torch.no_grad():
                d32 = m(x_eval).float()
            row[s]["refresh_images_per_s"] = len(x_eval) / dt
            row[s]["min_cosine_vs_fp32"] = float(torch.nn.functional.cosine_similarity(d, d32).min())
        out.append(row)
    return out


def markdown(rows: list[dict[str, Any]], settings: Sequence[str]) -> str:
    head = "| model | " + " | ".join(f"{s} triplets/s (img/s)" for s in settings) + " | refresh img/s " + \
        " / ".join(settings) + " | min cos bf16 |"
    lines = [head, "|---|" + "---:|" * (len(settings) + 2)]
    for r in rows:
        cells = [f"{r[s]['triplets_per_s']:.2f} ({r[s]['images_per_s']:.1f})" for s in settings]
        ref = " / ".join(f"{r[s]['refresh_images_per_s']:.0f}" for s in settings)
        cos = min((r[s]["min_cosine_vs_fp32"] for s in settings if "bf16" in s), default=float("nan"))
        lines.append(f"| {r['model']} | " + " | ".join(cells) + f" | {ref} | {cos:.5f} |")
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> list[dict[str, Any]]:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--models", nargs="+", default=list(MODELS), choices=MODELS)
    ap.add_argument("--size", nargs=2, type=int, default=[120, 160], metavar=("H", "W"))
    ap.add_argument("--queries", type=int, default=4)
    ap.add_argument("--negs", type=int, default=5)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--min-time", type=float, default=3.0)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--trainable-all", action="store_true",
                    help="train every layer (experiment=paper_synthetic) instead of the backbone config's trainable_from")
    ap.add_argument("--output", default=None)
    args = ap.parse_args(argv)
    for key in ("queries", "negs", "repeats", "threads"):
        if getattr(args, key) < 1:
            ap.error(f"--{key} must be >= 1, got {getattr(args, key)}")
    if min(args.size) < MIN_SIDE:  # the backbones downsample by 16-32 (AlexNet fails below 31)
        ap.error(f"--size must be H W with both sides at least {MIN_SIDE} pixels, got {args.size[0]} {args.size[1]}")
    torch.set_num_threads(args.threads)
    amx = has_amx()
    settings = ["fp32", "cl"] + (["bf16", "cl+bf16"] if amx else [])
    load0 = os.getloadavg()[0]
    rows = run(args.models, tuple(args.size), args.queries, args.negs, args.repeats, args.min_time, settings,
               trainable_all=args.trainable_all)
    print(f"training step: {args.queries} queries x (1 + 1 + {args.negs}) images at {args.size[0]}x{args.size[1]}, "
          f"{args.threads} threads, {'all layers' if args.trainable_all else 'trainable_from of the configs'} trained, "
          f"AMX bf16: {amx}, load average {load0:.1f} -> {os.getloadavg()[0]:.1f}")
    print(markdown(rows, settings))
    if args.output:
        from src.utils.io import atomic_write_json

        atomic_write_json(Path(args.output), {"settings": settings, "amx_bf16": amx, "size": args.size,
                                              "queries": args.queries, "negs": args.negs, "rows": rows})
    return rows


if __name__ == "__main__":
    main()
