"""The paper's comparison table from a five-backbone multirun, plus a recall-vs-cost figure.

    .venv/bin/python -m src.train -m experiment=paper_synthetic backbone=vgg16,alexnet,mobilenetv3,ghostnet,msgc
    .venv/bin/python benchmarks/paper_table.py logs/paper_synthetic/multiruns/<timestamp>
    .venv/bin/python benchmarks/paper_table.py <sweep dir> --pitts-root /data/pitts --tokyo-root /data/tokyo247

For every job of the sweep (``combined.json``, or the jobs' ``metrics.json``): the best
checkpoint's test Recall@1/5/10/20/25 on the job's own synthetic city, overall and by condition
(day / sunset / night), the paper's Table 1 figures (thop MACs at 224x224, parameters without the
NetVLAD centroids) and CPU images/s (batch 1, the training image size, 2 threads, best of a few
runs). With ``--pitts-root`` / ``--tokyo-root`` the same checkpoints are also evaluated on the
real Pitts30k-test / Tokyo 24/7 layouts (skipped with a message when the folder is absent).
Writes ``paper_table.md``, ``paper_table.json`` and ``recall_vs_cost.png`` into the sweep dir.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any, Sequence

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

DISPLAY = {"vgg16": "VGG16-NetVLAD", "alexnet": "AlexNet-NetVLAD", "mobilenetv3": "MobileNetV3-NetVLAD",
           "ghostnet": "GhostNet-NetVLAD", "msgc": "MSGC-NetVLAD"}
NS = (1, 5, 10, 20, 25)


def jobs_of(sweep: Path) -> list[dict[str, Any]]:
    comb = sweep / "combined.json"
    rows = json.loads(comb.read_text()) if comb.is_file() else []
    if not rows:
        for m in sorted(sweep.glob("*/metrics.json")):
            r = json.loads(m.read_text())
            r["job"] = m.parent.name
            rows.append(r)
    if not rows:
        from src.utils.errors import DataError

        raise DataError(sweep, "no combined.json and no <job>/metrics.json", "a src.train multirun directory")
    return [r for r in rows if r.get("best_checkpoint")]


def descriptors(model, paths: Sequence[str], size, batch: int = 64) -> np.ndarray:
    from torch.utils.data import DataLoader

    from src.data.images import ImageListDataset, collate_skip_none, make_transform

    ds = ImageListDataset(list(paths), make_transform(size))
    out = []
    with torch.inference_mode():
        for x, _ in DataLoader(ds, batch_size=batch, collate_fn=collate_skip_none):
            out.append(model(x).float())
    return torch.cat(out).numpy()


def evaluate(model, source, size) -> dict[str, Any]:
    from src.retrieval.evaluation import evaluate_descriptors

    d = descriptors(model, source.db_paths + source.q_paths, size)
    n = len(source.db_paths)
    r = evaluate_descriptors(d[n:], d[:n], source, ns=NS)
    return {"recall": r["recall"], "by_condition": r["recall_by_condition"], "num_queries": r["num_queries"]}


def images_per_s(model, size, repeats: int = 20) -> float:
    x = torch.randn(1, 3, *size)
    with torch.inference_mode():
        for _ in range(3):
            model(x)
        best = float("inf")
        for _ in range(repeats):
            t0 = time.perf_counter()
            model(x)
            best = min(best, time.perf_counter() - t0)
    return 1.0 / best


def synthetic_test_source(job_cfg) -> Any:
    from hydra.utils import instantiate

    return instantiate(job_cfg.data.splits.test)


def real_eval(ckpt: str, key: str, root: str | None, out: Path) -> dict[str, Any] | None:
    """``python -m src.evaluate`` (the real protocol: Tokyo NMS, query resizing) on a real layout."""
    import subprocess

    if not root:
        return None
    mat = {"pitts30k": "pitts30k_test.mat", "tokyo247": "tokyo247.mat"}[key]
    if not Path(root, "datasets", mat).is_file():
        print(f"[skip] {key}: {Path(root, 'datasets', mat)} not found")
        return None
    cmd = [sys.executable, "-m", "src.evaluate", f"ckpt_path={ckpt}", f"data={key}", f"data.root={root}",
           f"output={out}", "image_size=[480,640]"] + (["query_resize=640"] if key == "tokyo247" else [])
    subprocess.run(cmd, check=True, cwd=ROOT)
    r = json.loads(out.read_text())
    return {"recall": r["recall"], "by_condition": r.get("recall_by_condition"), "num_queries": r.get("num_queries")}


def build_table(sweep: Path, pitts_root: str | None = None, tokyo_root: str | None = None,
                speed: bool = True) -> list[dict[str, Any]]:
    from omegaconf import OmegaConf

    from src.models.complexity import model_complexity
    from src.models.place_model import load_place_model

    torch.set_num_threads(2)
    rows = []
    for job in jobs_of(sweep):
        out_dir = Path(job["output_dir"])
        cfg = OmegaConf.load(out_dir / ".hydra" / "config.yaml")
        OmegaConf.update(cfg, "paths.output_dir", str(out_dir), force_add=True)
        size = tuple(int(v) for v in cfg.task.image_size)
        model = load_place_model(job["best_checkpoint"])
        name = str(job.get("backbone", cfg.backbone.name))
        row: dict[str, Any] = {"job": job["job"], "backbone": name, "image_size": list(size),
                               "global_step": job.get("global_step"), "timings_s": job.get("timings_s"),
                               "pretrain_timings_s": (job.get("pretrain") or {}).get("timings_s")}
        row["synthetic_test"] = evaluate(model, synthetic_test_source(cfg), size)
        for key, root in (("pitts30k", pitts_root), ("tokyo247", tokyo_root)):
            res = real_eval(job["best_checkpoint"], key, root, sweep / f"{job['job']}_{key}.json")
            if res is not None:
                row[key] = res
        cx = model_complexity(load_place_model(job["best_checkpoint"]), name)
        row["macs_224_M"], row["params_M"] = cx["macs_224"], cx["params_paper"]
        if speed:
            row["images_per_s"] = images_per_s(model, size)
        rows.append(row)
        print(f"{name}: test R@1 {row['synthetic_test']['recall']['R@1']:.1f}", flush=True)
    return rows


def markdown(rows: list[dict[str, Any]], split: str = "synthetic_test") -> str:
    conds = ("day", "sunset", "night")
    head = ("| Model | " + " | ".join(f"R@{n}" for n in NS) + " | " + " | ".join(f"{c} R@1/5" for c in conds)
            + " | Params (M) | MACs 224 (M) | img/s |")
    lines = [head, "|---|" + "---:|" * (len(NS) + len(conds) + 3)]
    for r in sorted(rows, key=lambda r: -r[split]["recall"]["R@1"]):
        rec, bc = r[split]["recall"], r[split].get("by_condition") or {}
        cells = [f"{rec[f'R@{n}']:.1f}" for n in NS]
        cells += [f"{bc[c]['R@1']:.1f}/{bc[c]['R@5']:.1f}" if c in bc else "-" for c in conds]
        ips = f"{r['images_per_s']:.0f}" if "images_per_s" in r else "-"
        cells += [f"{r['params_M']:.2f}", f"{r['macs_224_M']:.0f}", ips]
        lines.append(f"| {DISPLAY.get(r['backbone'], r['backbone'])} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def figure(rows: list[dict[str, Any]], path: Path, split: str = "synthetic_test") -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5.5, 4))
    for r in rows:
        x, y = r["macs_224_M"], r[split]["recall"]["R@1"]
        ax.scatter([x], [y], s=40 + 40 * r["params_M"])
        ax.annotate(DISPLAY.get(r["backbone"], r["backbone"]).replace("-NetVLAD", ""), (x, y),
                    textcoords="offset points", xytext=(5, 4), fontsize=8)
    ax.set_xscale("log")
    ax.set_xlabel("MACs at 224x224 (M, log scale); marker size ~ parameters")
    ax.set_ylabel(f"R@1 (%), {split.replace('_', ' ')}")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    tmp = path.with_name(path.stem + ".tmp.png")
    fig.savefig(tmp, dpi=120)
    plt.close(fig)
    tmp.replace(path)


def main(argv: Sequence[str] | None = None) -> list[dict[str, Any]]:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("sweep", type=Path)
    ap.add_argument("--pitts-root", default=None)
    ap.add_argument("--tokyo-root", default=None)
    ap.add_argument("--no-speed", action="store_true")
    args = ap.parse_args(argv)
    from src.utils.io import atomic_write_json, atomic_write_text

    rows = build_table(args.sweep, args.pitts_root, args.tokyo_root, speed=not args.no_speed)
    md = markdown(rows)
    for key in ("pitts30k", "tokyo247"):
        if rows and key in rows[0]:
            md += f"\n\n{key}:\n" + markdown(rows, key)
    atomic_write_json(args.sweep / "paper_table.json", rows)
    atomic_write_text(args.sweep / "paper_table.md", md + "\n")
    figure(rows, args.sweep / "recall_vs_cost.png")
    print(md)
    print(f"wrote {args.sweep / 'paper_table.md'}, paper_table.json, recall_vs_cost.png")
    return rows


if __name__ == "__main__":
    main()
