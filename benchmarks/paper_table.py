"""The paper's comparison table from a five-backbone multirun, plus a recall-vs-cost figure.

    .venv/bin/python -m src.train -m experiment=paper_synthetic backbone=msgc,alexnet,mobilenetv3,ghostnet,vgg16
    .venv/bin/python benchmarks/paper_table.py logs/paper_synthetic/multiruns/<timestamp>
    .venv/bin/python benchmarks/paper_table.py <sweep dir> --pitts-root /data/pitts --tokyo-root /data/tokyo247

For every job of the sweep (``combined.json``, or the jobs' ``metrics.json``, so a sweep stopped
before its last job still gives the rows it finished): the best checkpoint's test Recall@1/5/10/20/25
on the job's own synthetic city, overall and by condition (day / sunset / night) -- the job's own
test figures (``metrics.json``), or the checkpoint evaluated again with ``--reevaluate`` --, the
paper's Table 1 figures (thop MACs at 224x224, parameters without the NetVLAD centroids), CPU
images/s (batch 1, the training image size, ``--threads`` threads, best of a few runs), the budget
each job had (pretraining epochs and scene val top-1, fine-tuning steps and image size, the first
and last logged training loss, wall time) and the paper's place beside ours. The header names the
date, the machine (CPU model name) and the thread count. With ``--pitts-root`` / ``--tokyo-root``
the same checkpoints are also evaluated on the real Pitts30k-test / Tokyo 24/7 layouts (skipped with
a message when the folder is absent). Writes ``paper_table.md``, ``paper_table.json`` and
``recall_vs_cost.png`` into the sweep dir (``--figure`` copies the figure elsewhere too).
"""
from __future__ import annotations

import argparse
import json
import os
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
CONDS = ("day", "sunset", "night")
# The paper's ranking (Tables 2-3, as issue 14 states it; the paper's recall figures are not in this
# repository, so none is quoted): MSGC-NetVLAD close to VGG16-NetVLAD, ahead of the other three
# (their order among themselves is not stated).
PAPER_PLACE = {"vgg16": "1", "msgc": "2 (close to VGG16)", "mobilenetv3": "3-5", "ghostnet": "3-5",
               "alexnet": "3-5"}
PAPER_RANKING = ("paper (Tables 2-3, Pitts30k and Tokyo 24/7): MSGC-NetVLAD close to VGG16-NetVLAD's recall "
                 "and ahead of MobileNetV3-, GhostNet- and AlexNet-NetVLAD (their order not stated here)")


def cpu_model() -> str:
    """The CPU's model name (what ``lscpu`` prints as ``Model name``)."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.lower().startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    import platform

    return platform.processor() or platform.machine()


def job_test_figures(metrics: dict[str, Any]) -> dict[str, Any] | None:
    """The job's own test figures (``test/R@N``, ``test/<condition>/R@N``) in :func:`evaluate`'s shape."""
    if not all(f"test/R@{n}" in metrics for n in NS):
        return None
    rec = {f"R@{n}": float(metrics[f"test/R@{n}"]) for n in NS}
    bc = {c: {f"R@{n}": float(metrics[f"test/{c}/R@{n}"]) for n in NS if f"test/{c}/R@{n}" in metrics}
          for c in CONDS}
    return {"recall": rec, "by_condition": {c: v for c, v in bc.items() if v} or None, "source": "metrics.json"}


def loss_curve(out_dir: Path, tag: str = "train/loss_epoch") -> list[float]:
    """The job's logged training loss per epoch (TensorBoard events of the fine-tuning run)."""
    try:
        from tensorboard.backend.event_processing.event_accumulator import EventAccumulator
    except ImportError:
        return []
    vals: list[tuple[int, float]] = []
    for ev in sorted((out_dir / "tensorboard").rglob("events.out.tfevents.*")):
        acc = EventAccumulator(str(ev), size_guidance={"scalars": 0})
        acc.Reload()
        if tag in acc.Tags().get("scalars", []):
            vals += [(e.step, float(e.value)) for e in acc.Scalars(tag)]
    return [v for _, v in sorted(vals)]


def _is_sweep(d: Path) -> bool:
    return (d / "combined.json").is_file() or any(d.glob("*/metrics.json"))


def resolve_sweep(path: Path) -> Path:
    """``path`` itself when it is a multirun directory, else its latest multirun (``.../multiruns``)."""
    from src.utils.errors import DataError

    if path.is_dir() and _is_sweep(path):
        return path
    subs = sorted(d for d in path.iterdir() if d.is_dir() and _is_sweep(d)) if path.is_dir() else []
    if not subs:
        raise DataError(path, "no combined.json and no <job>/metrics.json here or in a sub-folder",
                        "a src.train multirun directory (or the multiruns/ folder above it)")
    print(f"[paper_table] latest sweep under {path}: {subs[-1].name}")
    return subs[-1]


def jobs_of(sweep: Path) -> list[dict[str, Any]]:
    comb = sweep / "combined.json"
    rows = json.loads(comb.read_text()) if comb.is_file() else []
    if not rows:
        for m in sorted(sweep.glob("*/metrics.json")):
            r = json.loads(m.read_text())
            r["job"] = m.parent.name
            rows.append(r)
    rows = [r for r in rows if r.get("best_checkpoint")]
    if not rows:
        from src.utils.errors import DataError

        raise DataError(sweep, "no job with a best checkpoint", "a src.train multirun directory of fine-tuning jobs")
    return rows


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


def chance_recall(source, ns: Sequence[int] = NS) -> dict[str, float]:
    """Expected Recall@N of a random ranking: ``1 - C(N - p, n) / C(N, n)`` per query with ``p`` of the
    ``N`` database images within the positives radius, averaged over the queries that have one."""
    from src.data.ground_truth import positives_within

    pos = positives_within(source.utm_db, source.utm_q, float(source.pos_dist_thr), sort=False)
    p = np.array([len(x) for x in pos], dtype=np.float64)
    p = p[p > 0]
    n_db = len(source.utm_db)
    out = {}
    for n in ns:
        miss = np.ones_like(p)
        for i in range(n):
            miss *= np.clip((n_db - p - i) / (n_db - i), 0.0, 1.0)
        out[f"R@{n}"] = float(100.0 * (1.0 - miss).mean()) if len(p) else 0.0
    return out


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
                speed: bool = True, threads: int = 1, reevaluate: bool = False) -> list[dict[str, Any]]:
    from omegaconf import OmegaConf

    from src.models.complexity import model_complexity
    from src.models.place_model import load_place_model

    torch.set_num_threads(threads)
    rows = []
    for job in jobs_of(sweep):
        out_dir = Path(job["output_dir"])
        if not out_dir.is_dir():  # the sweep folder was moved: its jobs are beside this table
            out_dir = sweep / str(job["job"])
        cfg = OmegaConf.load(out_dir / ".hydra" / "config.yaml")
        OmegaConf.update(cfg, "paths.output_dir", str(out_dir), force_add=True)
        size = tuple(int(v) for v in cfg.task.image_size)
        model = load_place_model(job["best_checkpoint"])
        name = str(job.get("backbone", cfg.backbone.name))
        pre = job.get("pretrain") or {}
        ps = cfg.get("pretrain_stage") or {}
        row: dict[str, Any] = {"job": job["job"], "backbone": name, "image_size": list(size),
                               "global_step": job.get("global_step"), "epochs": int(cfg.trainer.max_epochs),
                               "batch_queries": int(cfg.task.datamodule.batch_size),
                               "num_negs": int(cfg.task.datamodule.mining.num_negs),
                               "timings_s": job.get("timings_s"), "pretrain_timings_s": pre.get("timings_s"),
                               "pretrain_epochs": (ps.get("trainer") or {}).get("max_epochs") if pre else None,
                               "pretrain_image_size": list((ps.get("task") or {}).get("image_size") or []) or None,
                               "pretrain_val_top1": (pre.get("metrics") or {}).get("val/top1"),
                               "train_loss_per_epoch": loss_curve(out_dir)}
        own = None if reevaluate else job_test_figures(job.get("metrics") or {})
        test_src = synthetic_test_source(cfg)
        row["synthetic_test"] = own or evaluate(model, test_src, size)
        row["synthetic_test_chance"] = chance_recall(test_src)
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


def header(rows: list[dict[str, Any]], sweep: Path, threads: int) -> str:
    """Date, machine, budget and the paper's ranking: what the table was measured on."""
    import datetime

    r0 = rows[0] if rows else {}
    size = "x".join(str(v) for v in r0.get("image_size", []))
    psize = "x".join(str(v) for v in (r0.get("pretrain_image_size") or []))
    steps = sorted({r.get("global_step") for r in rows})
    budget = (f"fine-tuning {'/'.join(str(s) for s in steps)} steps of {r0.get('batch_queries')} queries x "
              f"(1 + 1 + {r0.get('num_negs')}) at {size} over {r0.get('epochs')} epoch(s)")
    if r0.get("pretrain_epochs"):
        budget = f"scene pretraining {r0['pretrain_epochs']} epochs at {psize}, then " + budget
    return "\n".join([
        f"Sweep `{sweep.name}`; table written {datetime.date.today().isoformat()} on {cpu_model()} "
        f"({os.cpu_count()} logical CPUs); img/s: batch 1 at {size}, {threads} thread(s).",
        f"Budget, the same for every job: {budget}.",
        f"Ranking here (test R@1; '=' the same R@1, then by R@5): {ranking(rows)}; "
        f"{PAPER_RANKING}.", ""])


def _ranked(rows: list[dict[str, Any]], split: str = "synthetic_test") -> list[dict[str, Any]]:
    """By R@1, ties broken by R@5."""
    return sorted(rows, key=lambda r: (-r[split]["recall"]["R@1"], -r[split]["recall"]["R@5"]))


def ranking(rows: list[dict[str, Any]], split: str = "synthetic_test") -> str:
    """``A > B = C`` by R@1 (``=``: the same R@1, the order then by R@5)."""
    out = ""
    prev = None
    for r in _ranked(rows, split):
        r1 = r[split]["recall"]["R@1"]
        if prev is not None:
            out += " = " if abs(r1 - prev) < 1e-9 else " > "
        out += DISPLAY.get(r["backbone"], r["backbone"])
        prev = r1
    return out


def markdown(rows: list[dict[str, Any]], split: str = "synthetic_test") -> str:
    head = ("| Model | " + " | ".join(f"R@{n}" for n in NS) + " | " + " | ".join(f"{c} R@1/5" for c in CONDS)
            + " | Params (M) | MACs 224 (M) | img/s | place | paper's place | scene top-1 (%) | FT steps "
              "| loss first -> last epoch | wall (min) |")
    lines = [head, "|---|" + "---:|" * (len(NS) + len(CONDS) + 9)]
    for i, r in enumerate(_ranked(rows, split), 1):
        rec, bc = r[split]["recall"], r[split].get("by_condition") or {}
        cells = [f"{rec[f'R@{n}']:.1f}" for n in NS]
        cells += [f"{bc[c]['R@1']:.1f}/{bc[c]['R@5']:.1f}" if c in bc else "-" for c in CONDS]
        ips = f"{r['images_per_s']:.0f}" if "images_per_s" in r else "-"
        cells += [f"{r['params_M']:.2f}", f"{r['macs_224_M']:.0f}", ips]
        cells += [str(i), PAPER_PLACE.get(r["backbone"], "-")]
        top1 = r.get("pretrain_val_top1")
        cells.append(f"{100 * top1:.1f}" if isinstance(top1, (int, float)) else "-")
        cells.append(str(r.get("global_step", "-")))
        loss = r.get("train_loss_per_epoch") or []
        cells.append(f"{loss[0]:.3f} -> {loss[-1]:.3f}" if loss else "-")
        wall = ((r.get("timings_s") or {}).get("total"))
        cells.append(f"{wall / 60:.1f}" if isinstance(wall, (int, float)) else "-")
        lines.append(f"| {DISPLAY.get(r['backbone'], r['backbone'])} | " + " | ".join(cells) + " |")
    chance = rows[0].get(f"{split}_chance") if rows else None
    if chance:
        lines.append("| chance (random ranking) | " + " | ".join(f"{chance[f'R@{n}']:.1f}" for n in NS)
                     + " |" + " |" * (len(CONDS) + 9))
    return "\n".join(lines)


def figure(rows: list[dict[str, Any]], path: Path, split: str = "synthetic_test") -> None:
    """R@1 and R@5 against MACs (log scale), marker size ~ parameters, the chance level dashed."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(9, 3.8))
    chance = rows[0].get(f"{split}_chance") if rows else None
    for ax, n in zip(axes, (1, 5)):
        top = 0.0
        for i, r in enumerate(sorted(rows, key=lambda r: r["macs_224_M"])):
            x, y = r["macs_224_M"], r[split]["recall"][f"R@{n}"]
            top = max(top, y)
            ax.scatter([x], [y], s=40 + 40 * r["params_M"], alpha=0.8)
            ax.annotate(DISPLAY.get(r["backbone"], r["backbone"]).replace("-NetVLAD", ""), (x, y),
                        textcoords="offset points", xytext=(6, 8 if i % 2 == 0 else -12), fontsize=8)
        if chance:
            ax.axhline(chance[f"R@{n}"], ls="--", color="grey", lw=1, label="chance (random ranking)")
            ax.legend(fontsize=7, loc="lower right")
        ax.set_ylim(0, max(top * 1.25, 1.0))
        ax.set_xscale("log")
        ax.set_xlabel("MACs at 224x224 (M, log); marker size ~ params")
        ax.set_ylabel(f"R@{n} (%), {split.replace('_', ' ')}")
        ax.grid(alpha=0.3)
    fig.tight_layout()
    tmp = path.with_name(path.stem + ".tmp.png")
    fig.savefig(tmp, dpi=100)
    plt.close(fig)
    tmp.replace(path)


def main(argv: Sequence[str] | None = None) -> list[dict[str, Any]]:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("sweep", type=Path)
    ap.add_argument("--pitts-root", default=None)
    ap.add_argument("--tokyo-root", default=None)
    ap.add_argument("--no-speed", action="store_true")
    ap.add_argument("--threads", type=int, default=1, help="torch threads for img/s (default 1)")
    ap.add_argument("--reevaluate", action="store_true",
                    help="evaluate the best checkpoints on the test split again instead of reading metrics.json")
    ap.add_argument("--figure", type=Path, default=None, help="also write the figure to this path")
    args = ap.parse_args(argv)
    from src.utils.io import atomic_write_json, atomic_write_text

    args.sweep = resolve_sweep(args.sweep)

    rows = build_table(args.sweep, args.pitts_root, args.tokyo_root, speed=not args.no_speed,
                       threads=args.threads, reevaluate=args.reevaluate)
    md = header(rows, args.sweep, args.threads) + markdown(rows)
    for key in ("pitts30k", "tokyo247"):
        if rows and key in rows[0]:
            md += f"\n\n{key}:\n" + markdown(rows, key)
    atomic_write_json(args.sweep / "paper_table.json", rows)
    atomic_write_text(args.sweep / "paper_table.md", md + "\n")
    figure(rows, args.sweep / "recall_vs_cost.png")
    if args.figure is not None:
        args.figure.parent.mkdir(parents=True, exist_ok=True)
        figure(rows, args.figure)
    print(md)
    print(f"wrote {args.sweep / 'paper_table.md'}, paper_table.json, recall_vs_cost.png")
    return rows


if __name__ == "__main__":
    from src.utils.runtime import cli_errors

    cli_errors(main)()
