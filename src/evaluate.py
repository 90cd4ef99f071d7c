"""Evaluation entry point: ``python -m src.evaluate ckpt_path=... data=pitts30k|tokyo247|synthetic``.

Batched no-grad extraction, exact top-25 search, Recall@1/5/10/20/25 (per condition where the
dataset has conditions, e.g. Tokyo 24/7 day/sunset/night), optional PCA-whitening fitted on the
training database. Writes ``results.json`` (or ``output=PATH``) and a markdown table in the layout
of the paper's Tables 2/3 next to it; a multirun over checkpoints also writes a combined table in
the sweep directory (see :mod:`src.utils.hydra_callbacks`). The job is
:func:`src.training.eval_job.evaluate`.
"""
from __future__ import annotations

import hydra
from omegaconf import DictConfig

from src.training.eval_job import evaluate
from src.utils.runtime import cli_errors
from src.utils.validate import check_bool

__all__ = ["evaluate", "main"]


@hydra.main(version_base="1.3", config_path="../conf", config_name="eval")
@cli_errors
def main(cfg: DictConfig) -> float:
    check_bool(cfg, "log_tensorboard", default=False)   # before any work: log_tensorboard=no is an error, not true
    out = evaluate(cfg)
    return float(out["recall"].get("R@1", 0.0))


if __name__ == "__main__":
    main()
