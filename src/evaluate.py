"""Evaluation entry point: ``python -m src.evaluate ckpt_path=... data=pitts30k|tokyo247|synthetic``.

Batched no-grad extraction, exact top-25 search, Recall@1/5/10/20/25 (per condition where the
dataset has conditions, e.g. Tokyo 24/7 day/sunset/night), optional PCA-whitening fitted on the
training database. Writes ``results.json`` (or ``output=PATH``) and a markdown table in the layout
of the paper's Tables 2/3 next to it; a multirun over checkpoints also writes a combined table in
the sweep directory (see :mod:`src.utils.hydra_callbacks`).
"""
from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import hydra
import torch
from hydra.utils import instantiate
from omegaconf import DictConfig

from src.utils.errors import DataError
from src.utils.io import atomic_write_text
from src.utils.runtime import cli_errors, require_values, stage


def _device(name: str) -> torch.device:
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    return torch.device(name)


def evaluate(cfg: DictConfig) -> dict[str, Any]:
    from src.models.place_model import load_place_model
    from src.retrieval.evaluation import evaluate_source, recall_table_markdown, save_results_json

    require_values(cfg)
    timings: dict[str, float] = {}
    ckpt = Path(str(cfg.ckpt_path))
    if not ckpt.is_file():
        raise DataError(ckpt, "checkpoint not found")
    with stage("load model", timings):
        model = load_place_model(ckpt).to(_device(cfg.device)).eval()
    if cfg.data.get("prepare") is not None:
        with stage("prepare dataset", timings):
            instantiate(cfg.data.prepare)
    splits = cfg.data.get("splits") or {}
    if cfg.split not in splits:
        raise DataError(None, f"data={cfg.data.name} has no split '{cfg.split}' (available: {sorted(splits)})")
    source = instantiate(splits[cfg.split])
    pca_source = None
    if cfg.get("pca_dim"):
        if "train" not in splits:
            raise DataError(None, f"pca_dim needs a training database; data={cfg.data.name} has no train split")
        pca_source = instantiate(splits["train"])
    image_size = tuple(cfg.image_size) if cfg.get("image_size") else None
    with stage(f"evaluate {cfg.data.name}/{cfg.split}", timings):
        result = evaluate_source(model, source, image_size=image_size, batch_size=int(cfg.batch_size),
                                 ns=tuple(cfg.recall_ns), pca_fit_source=pca_source,
                                 pca_dim=cfg.get("pca_dim"), query_resize=cfg.get("query_resize"),
                                 on_error=str(cfg.on_error), device=_device(cfg.device),
                                 num_workers=int(cfg.num_workers), backend=str(cfg.search))
    hp = torch.load(ckpt, map_location="cpu", weights_only=False).get("hyper_parameters", {})
    backbone = (hp.get("model_cfg") or {}).get("backbone", {}).get("name", "model")
    name = f"{backbone}"
    predictions = result.pop("predictions", None)
    result.pop("correct", None)
    out = {"model": name, "checkpoint": str(ckpt), "data": str(cfg.data.name), "split": str(cfg.split),
           **result, "timings_s": {**timings, **result.get("timing", {})}}
    out_path = Path(cfg.output) if cfg.get("output") else Path(cfg.paths.output_dir) / "results.json"
    save_results_json(out_path, out)
    table = recall_table_markdown({name: out})
    atomic_write_text(out_path.with_suffix(".md"), table + "\n")
    if cfg.get("log_tensorboard"):
        _log_tensorboard(Path(cfg.paths.output_dir) / "tensorboard", source, out, predictions)
    print(table)
    print(f"results: {out_path}")
    return out


def _log_tensorboard(logdir: Path, source, out: dict, predictions) -> None:
    try:
        import numpy as np
        from torch.utils.tensorboard import SummaryWriter

        from src.retrieval.ground_truth import positives_within
        from src.retrieval.visualize import recall_curve_figure, topk_grid

        writer = SummaryWriter(str(logdir))
        for k, v in out["recall"].items():
            writer.add_scalar(f"eval/{k}", v, 0)
        writer.add_figure("eval/recall_curve", recall_curve_figure(out["recall"]), 0)
        if predictions is not None:
            pred = np.asarray(predictions)[:8, :5]
            pos = positives_within(source.utm_db, source.utm_q[: len(pred)], source.pos_dist_thr)
            correct = np.stack([np.isin(pred[i], pos[i]) for i in range(len(pred))])
            grid = np.asarray(topk_grid(source.q_paths[: len(pred)], source.db_paths, pred, correct, k=5))
            writer.add_image("eval/top5", grid, 0, dataformats="HWC" if grid.shape[-1] == 3 else "CHW")
        writer.close()
    except Exception as exc:  # a convenience; never fail an evaluation for it
        print(f"[warn] TensorBoard logging skipped: {exc}")


@hydra.main(version_base="1.3", config_path="../conf", config_name="eval")
@cli_errors
def main(cfg: DictConfig) -> float:
    out = evaluate(cfg)
    return float(out["recall"].get("R@1", 0.0))


if __name__ == "__main__":
    main()
