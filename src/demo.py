"""``python -m src.demo`` (``make demo``): the main job on the embedded default.

Generates the `demo` synthetic city (the `small` city with Pitts30k-like queries; cached after the
first run), initialises MSGC-NetVLAD
(k-means; ``backbone=...`` another, named so in the report), reports test-split Recall@N of the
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
    print(report(result, time.perf_counter() - t0), flush=True)
    if localize_stage and result.get("best_checkpoint"):
        demo_stage(cfg, result["best_checkpoint"])


if __name__ == "__main__":
    main()
