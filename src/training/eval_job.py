"""The evaluation job of ``python -m src.evaluate``: load the model, prepare the split, Recall@N, reports.

Batched no-grad extraction, exact top-25 search, Recall@1/5/10/20/25 (per condition where the
dataset has conditions, e.g. Tokyo 24/7 day/sunset/night; 12-cutout NMS where it has panoramas)
through :func:`src.retrieval.evaluation.evaluate_source` -- the scoring that training validation
uses too -- optional PCA-whitening fitted on the training database. Writes ``results.json`` (or
``output=PATH``) and a markdown table in the layout of the paper's Tables 2/3 next to it.
"""
from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

import numpy as np
import torch
from omegaconf import DictConfig, OmegaConf

from src.data.images import reset_skipped, skipped_report
from src.training.stages import place_sources, prepare_dataset
from src.training.validation import validate_eval
from src.utils.validate import check_sweep_output
from src.utils.errors import DataError
from src.utils.io import atomic_write_text, output_set
from src.utils.runtime import require_values, stage


def _device(name: str) -> torch.device:
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    return torch.device(name)


def _no_silent_results(cfg: DictConfig, model, source, pca_source) -> list[str]:
    """Ground truth and PCA size checked before the evaluation: an error when no query can be
    right (recall would be a meaningless 0), PCA and query-scale warnings (printed, and kept in the JSON). Queries
    without positives are warned about after the evaluation (:func:`_positives_warnings`), counted
    over the queries actually evaluated."""
    from src.retrieval.evaluation import count_with_positives

    warnings: list[str] = []
    where = OmegaConf.select(cfg, f"data.splits.{cfg.split}.mat_path") or source.name
    try:
        n_pos = count_with_positives(source)
    except ValueError as exc:  # e.g. NaN positions of a source built in code: one line, not a traceback
        raise DataError(where, str(exc)) from None
    if source.num_queries and n_pos == 0:
        raise DataError(where, f"no query of split '{cfg.split}' has a database image within posDistThr="
                               f"{source.pos_dist_thr:g} m: Recall@N would be 0 for any model (wrong split, "
                               "coordinates or threshold?)")
    if pca_source is not None:
        n_fit = min(10_000, pca_source.num_db)
        used = min(int(cfg.pca_dim), int(model.descriptor_dim), max(1, n_fit - 1))
        if used < int(cfg.pca_dim):
            warnings.append(f"pca_dim={cfg.pca_dim} clipped to {used} (descriptor dim {model.descriptor_dim}, "
                            f"{n_fit} training database images fit the PCA)")
    scale = _query_scale_warning(cfg.get("query_resize"), cfg.get("image_size"))
    if scale:
        warnings.append(scale)
    for w in warnings:
        print(f"[warn] {w}", file=sys.stderr)
    return warnings


def _query_scale_warning(query_resize: Any, image_size: Any) -> str | None:
    """An integer ``query_resize`` (queries resized to that long side, :func:`src.retrieval.tokyo.query_transform`)
    with an ``image_size`` whose long side differs: queries and database images are compared at different
    scales (Tokyo 24/7: ``query_resize=640`` is meant for the native 640x480 database cutouts)."""
    if not isinstance(query_resize, int) or isinstance(query_resize, bool) or not image_size:
        return None
    long_side = max(int(v) for v in image_size)
    if long_side == query_resize:
        return None
    return (f"query_resize={query_resize} gives queries a long side of {query_resize} px but image_size="
            f"{[int(v) for v in image_size]} gives database images {long_side} px ({query_resize / long_side:.2g}x "
            f"the scale): pass image_size=null (native database size) or query_resize={long_side}")


def _positives_warnings(result: dict[str, Any], pos_dist_thr: float) -> list[str]:
    """Warnings on the evaluated queries (skipped ones excluded, as in ``result``'s counts)."""
    n_q, n_pos = int(result["num_queries"]), int(result["num_queries_with_positives"])
    skipped = int(result.get("skipped", {}).get("queries", 0)) + int(result.get("skipped", {}).get("db", 0))
    after = " after skipping unreadable images" if skipped else ""
    warnings = []
    if n_q and n_pos == 0:
        warnings.append(f"none of the {n_q} evaluated queries has a database image within {pos_dist_thr:g} m{after}: "
                        "Recall@N is 0 for any model")
    elif n_pos < n_q:
        warnings.append(f"{n_q - n_pos} of {n_q} evaluated queries have no database image within "
                        f"{pos_dist_thr:g} m{after} (they count as misses)")
    for w in warnings:
        print(f"[warn] {w}", file=sys.stderr)
    return warnings


def evaluate(cfg: DictConfig) -> dict[str, Any]:
    """Evaluate ``cfg.ckpt_path`` on ``cfg.data``'s split ``cfg.split``; returns the written result.

    In a multirun (``-m``) a fixed ``output=`` is refused (:func:`src.utils.validate.check_sweep_output`)."""
    from src.models.place_model import load_place_model
    from src.retrieval.evaluation import evaluate_source, recall_table_markdown, save_results_json

    require_values(cfg)
    check_sweep_output(cfg)
    out_path, info = validate_eval(cfg)
    reset_skipped()  # the report covers this evaluation only (not earlier work in the process)
    timings: dict[str, float] = {}
    ckpt = Path(str(cfg.ckpt_path))
    with stage("load model", timings):
        model = load_place_model(ckpt, loaded=info["ckpt"]).to(_device(cfg.device)).eval()  # read once, by validate_eval
    prepare_dataset(cfg.data, timings)
    sources = place_sources(cfg.data, [cfg.split, "train"] if cfg.get("pca_dim") else [cfg.split])
    source = sources[cfg.split]
    if cfg.get("pca_dim") and "train" not in sources:
        raise DataError(None, f"pca_dim needs a training database; data={cfg.data.name} has no train split")
    pca_source = sources.get("train") if cfg.get("pca_dim") else None
    warnings = _no_silent_results(cfg, model, source, pca_source)
    image_size = tuple(cfg.image_size) if cfg.get("image_size") else None
    with stage(f"evaluate {cfg.data.name}/{cfg.split}", timings):
        result = evaluate_source(model, source, image_size=image_size, batch_size=int(cfg.batch_size),
                                 ns=tuple(cfg.recall_ns), pca_fit_source=pca_source,
                                 pca_dim=cfg.get("pca_dim"), query_resize=cfg.get("query_resize"),
                                 on_error=str(cfg.on_error), device=_device(cfg.device),
                                 num_workers=int(cfg.num_workers), backend=str(cfg.search))
    warnings += _positives_warnings(result, source.pos_dist_thr)
    name = str(info.get("backbone") or "model")
    predictions, correct = result.pop("predictions", None), result.pop("correct", None)
    out = {"model": name, "checkpoint": str(ckpt), "data": str(cfg.data.name), "split": str(cfg.split),
           **result, "pca_dim": int(cfg.pca_dim) if cfg.get("pca_dim") else None, "timings_s": {**timings, **result.get("timing", {})}, "skipped_images": skipped_report(),
           "warnings": warnings}
    if out["skipped_images"]["count"]:
        print(f"[warn] {out['skipped_images']['count']} unreadable image(s) skipped (on_error=skip), e.g. "
              f"{out['skipped_images']['files'][0]}", file=sys.stderr)
    table = recall_table_markdown({name: out})
    with output_set() as put:  # one set: a failed or interrupted write keeps the previous run's JSON and table
        save_results_json(put(out_path), out)
        atomic_write_text(put(out_path.with_suffix(".md")), table + "\n")
    if cfg.get("log_tensorboard"):
        _log_tensorboard(Path(cfg.paths.output_dir) / "tensorboard", source, out, predictions, correct)
    print(table)
    print(f"results: {out_path}")
    return out


def _log_tensorboard(logdir: Path, source, out: dict, predictions, correct) -> None:
    try:
        from torch.utils.tensorboard import SummaryWriter

        from src.retrieval.visualize import recall_curve_figure, topk_grid

        writer = SummaryWriter(str(logdir))
        for k, v in out["recall"].items():
            writer.add_scalar(f"eval/{k}", v, 0)
        writer.add_figure("eval/recall_curve", recall_curve_figure(out["recall"]), 0)
        if predictions is not None and correct is not None:
            pred, hit = np.asarray(predictions)[:8, :5], np.asarray(correct)[:8, :5]
            grid = np.asarray(topk_grid(source.q_paths[: len(pred)], source.db_paths, pred, hit, k=5))
            writer.add_image("eval/top5", grid, 0, dataformats="HWC" if grid.shape[-1] == 3 else "CHW")
        writer.close()
    except Exception as exc:  # a convenience; never fail an evaluation for it
        print(f"[warn] TensorBoard logging skipped: {exc}")
