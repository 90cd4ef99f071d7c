"""Training entry point: ``python -m src.train [overrides]``.

Examples
--------
python -m src.train backbone=msgc                                  # triplet fine-tuning on the embedded city
python -m src.train task=pretrain backbone=msgc                    # scene-classification pretraining
python -m src.train -m backbone=vgg16,alexnet,mobilenetv3,ghostnet,msgc backbone.trainable_from=null  # Hydra multirun
python -m src.train ckpt_path=logs/train/runs/<run>/checkpoints/last.ckpt  # resume

The stages (dataset, optional pretraining stage, k-means NetVLAD init, fit, test, metrics.json)
are :mod:`src.training.pipeline`'s.
"""
from __future__ import annotations

import json
from typing import Any

import hydra
from omegaconf import DictConfig

from src.training.pipeline import run
from src.utils.runtime import cli_errors


def train(cfg: DictConfig) -> dict[str, Any]:
    """Fit (and test) the configured task; returns the final metrics."""
    return run(cfg)


@hydra.main(version_base="1.3", config_path="../conf", config_name="train")
@cli_errors
def main(cfg: DictConfig) -> float | None:
    result = train(cfg)
    print(json.dumps({"metrics": result["metrics"], "output_dir": result["output_dir"]}, indent=2))
    return result["metrics"].get(str(cfg.task.monitor))


if __name__ == "__main__":
    main()
