"""``python -m src.demo`` (``make demo``): the main job on the embedded default.

Generates the `demo` synthetic city (the `small` city with Pitts30k-like queries; cached after the
first run), initialises MSGC-NetVLAD
(k-means; ``backbone=...`` / ``aggregator=...`` another, named so in the report from its backbone and its
aggregator's class, the untrained row saying whether the k-means init ran), reports test-split Recall@N of the
untrained model, trains it with the NetVLAD triplet protocol, reports Recall@N of the trained model
side by side, the time of each stage and where the TensorBoard logs are. Any ``python -m src.train``
override works here too.

The last stage is the product's chain end to end (``python -m src.localize``): three ~1.5 km walks
through the city's test district with the trained model in the loop (PDR, MDR-PDR, PDR-VPR without /
with GES; mean ± std over walk seeds 0-2, ``+localize_walks=N`` for another count), in the demo's
folders (``paths.*``: its cache too); ``+localize_stage=false`` skips it.
"""
from __future__ import annotations

import time

import hydra
from omegaconf import DictConfig

from src.training.pipeline import run as train
from src.utils.runtime import cli_errors
from src.utils.validate import check_bool, check_int


def model_info(cfg: DictConfig) -> dict:
    """What the report names the model by: ``aggregator`` (the class name of ``cfg.aggregator._target_``) and
    ``kmeans_init`` (whether :func:`src.training.stages.init_finetune` ran the k-means init: enabled, not
    resuming, and an aggregator with ``init_from_centroids`` such as NetVLAD; skipped for e.g. GeM)."""
    from hydra.utils import get_class

    from src.models.complexity import aggregator_name

    target = str(cfg.aggregator._target_)
    try:
        has_init = callable(getattr(get_class(target), "init_from_centroids", None))
    except Exception:  # noqa: BLE001 - the training built it, so this does not happen; never claim k-means then
        has_init = False
    init_cfg = cfg.task.get("netvlad_init")
    ran = bool(init_cfg is not None and init_cfg.enabled and cfg.get("ckpt_path") is None and has_init)
    return {"aggregator": aggregator_name(target), "kmeans_init": ran}


@hydra.main(version_base="1.3", config_path="../conf", config_name="demo")
@cli_errors
def main(cfg: DictConfig) -> None:
    from src.localization.cli import demo_stage
    from src.training.report import report

    # checked before the training, not after it: +localize_stage=no is an error (not a true string),
    # +localize_walks=abc one line
    localize_stage = check_bool(cfg, "localize_stage", default=True)
    if "localize_walks" in cfg:
        check_int(cfg, "localize_walks", lo=1)
    t0 = time.perf_counter()
    result = train(cfg)
    print(report({**result, **model_info(cfg)}, time.perf_counter() - t0), flush=True)
    if localize_stage and result.get("best_checkpoint"):
        demo_stage(cfg, result["best_checkpoint"])


if __name__ == "__main__":
    main()
