"""Deployment export: ``python -m src.export ckpt_path=CKPT format=onnx [output=PATH]``.

A fine-tuned place model as an ONNX (onnxruntime parity checked) or TorchScript descriptor model;
the layout of its input and output is :mod:`src.models.export`.
"""
from __future__ import annotations

import hydra
from omegaconf import DictConfig

from src.models.export import run_export
from src.utils.runtime import cli_errors


@hydra.main(version_base="1.3", config_path="../conf", config_name="export")
@cli_errors
def main(cfg: DictConfig) -> None:
    run_export(cfg)


if __name__ == "__main__":
    main()
