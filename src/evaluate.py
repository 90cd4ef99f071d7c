"""Evaluation entry point: ``python -m src.evaluate ckpt_path=... data=pitts30k|tokyo247|synthetic``.

Batched no-grad extraction, exact top-25 search, Recall@1/5/10/20/25 (per condition where the
dataset has conditions, e.g. Tokyo 24/7 day/sunset/night), optional PCA-whitening fitted on the
training database. Writes ``results.json`` (or ``output=PATH``) and a markdown table in the layout
of the paper's Tables 2/3 next to it; a multirun over checkpoints also writes a combined table in
the sweep directory (see :mod:`src.utils.hydra_callbacks`).
"""
from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

import hydra
import torch
from hydra.utils import instantiate
from omegaconf import DictConfig, OmegaConf

from src.data.images import reset_skipped, skipped_report
from src.utils.errors import DataError
from src.utils.io import atomic_write_text
from src.utils.runtime import cli_errors, require_values, stage


def _device(name: str) -> torch.device:
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    return torch.device(name)


def validate_eval(cfg: DictConfig) -> Path:
    """Every option and the checkpoint's kind, before any work; returns the JSON output path."""
    from src.utils.validate import (check_checkpoint, check_choice, check_int, check_int_list, check_size,
                                    check_writable)

    check_checkpoint(cfg.ckpt_path, "ckpt_path", kinds=("finetune",),
                     hint=": evaluation needs a place model (fine-tune a pretraining checkpoint first with "
                          "python -m src.train backbone.init_from=CKPT)")
    check_size(cfg, "image_size", allow_none=True)
    check_size(cfg, "query_resize", allow_none=True, allow_int=True)
    check_int(cfg, "batch_size", lo=1)
    check_int(cfg, "num_workers", lo=0)
    check_int(cfg, "pca_dim", lo=1, allow_none=True)
    check_int_list(cfg, "recall_ns", lo=1)
    check_choice(cfg, "device", ("auto", "cpu", "cuda"))
    if cfg.device == "cuda" and not torch.cuda.is_available():
        raise DataError(None, "device=cuda: no CUDA device is available (use device=auto or cpu)")
    check_choice(cfg, "search", ("auto", "torch", "numpy", "faiss"))
    check_choice(cfg, "on_error", ("raise", "skip"))
    splits = cfg.data.get("splits") or {}
    if cfg.split not in splits:
        raise DataError(None, f"split={cfg.split}: data={cfg.data.name} has no such split (available: {sorted(splits)})")
    out = Path(str(cfg.output)) if cfg.get("output") else Path(str(cfg.paths.output_dir)) / "results.json"
    if out.suffix.lower() != ".json":
        raise DataError(out, "output: expected a .json path (a markdown table is written next to it)")
    check_writable(out, "output")
    return out


def _no_silent_results(cfg: DictConfig, model, source, pca_source) -> list[str]:
    """Ground truth and PCA size checked before the evaluation: an error when no query can be
    right (recall would be a meaningless 0), warnings (printed, and kept in the JSON) otherwise."""
    from src.retrieval.evaluation import _count_with_positives

    warnings: list[str] = []
    n_pos = _count_with_positives(source)
    where = OmegaConf.select(cfg, f"data.splits.{cfg.split}.mat_path") or source.name
    if source.num_queries and n_pos == 0:
        raise DataError(where, f"no query of split '{cfg.split}' has a database image within posDistThr="
                               f"{source.pos_dist_thr:g} m: Recall@N would be 0 for any model (wrong split, "
                               "coordinates or threshold?)")
    if n_pos < source.num_queries:
        warnings.append(f"{source.num_queries - n_pos} of {source.num_queries} queries have no database image within "
                        f"{source.pos_dist_thr:g} m (they count as misses)")
    if pca_source is not None:
        n_fit = min(10_000, pca_source.num_db)
        used = min(int(cfg.pca_dim), int(model.descriptor_dim), max(1, n_fit - 1))
        if used < int(cfg.pca_dim):
            warnings.append(f"pca_dim={cfg.pca_dim} clipped to {used} (descriptor dim {model.descriptor_dim}, "
                            f"{n_fit} training database images fit the PCA)")
    for w in warnings:
        print(f"[warn] {w}", file=sys.stderr)
    return warnings


def evaluate(cfg: DictConfig) -> dict[str, Any]:
    from src.models.place_model import load_place_model
    from src.retrieval.evaluation import evaluate_source, recall_table_markdown, save_results_json

    require_values(cfg)
    out_path = validate_eval(cfg)
    reset_skipped()  # the report covers this evaluation only (not earlier work in the process)
    timings: dict[str, float] = {}
    ckpt = Path(str(cfg.ckpt_path))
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
    warnings = _no_silent_results(cfg, model, source, pca_source)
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
           **result, "timings_s": {**timings, **result.get("timing", {})}, "skipped_images": skipped_report(),
           "warnings": warnings}
    if out["skipped_images"]["count"]:
        print(f"[warn] {out['skipped_images']['count']} unreadable image(s) skipped (on_error=skip), e.g. "
              f"{out['skipped_images']['files'][0]}", file=sys.stderr)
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

        from src.data.ground_truth import positives_within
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
