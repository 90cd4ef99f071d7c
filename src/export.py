"""Deployment export: ``python -m src.export ckpt_path=CKPT format=onnx [output=PATH]``.

A fine-tuned place model as an ONNX (onnxruntime parity checked) or TorchScript descriptor model;
the layout of its input and output is :mod:`src.models.export`.
"""
from __future__ import annotations

import hydra
from omegaconf import DictConfig

from src.models.export import run_export
from src.utils.runtime import cli_errors
from src.utils.validate import check_sweep_output


@hydra.main(version_base="1.3", config_path="../conf", config_name="export")
@cli_errors
def main(cfg: DictConfig) -> None:
    # a multirun (-m ckpt_path=A,B or format=onnx,torchscript) with a fixed output= would keep only the last model
    check_sweep_output(cfg, instead="each job writes beside its checkpoint (ckpt_path with .onnx / .pt)")
    run_export(cfg)


if __name__ == "__main__":
    main()
