"""Model complexity (paper Table 1): ``python -m src.complexity [output=PATH] [only=[msgc]]``.

FLOPS (MACs) and parameters of the five backbones topped with NetVLAD, in the paper's thop
convention next to the real totals; the counting rules are :mod:`src.models.complexity`. Another
aggregator (``aggregator=<name>``) or backbone options (``models.msgc.widths=...``,
``+backbone@models.<key>=<name>``) are counted too, named from backbone and aggregator; the paper's
figures are shown only for the paper's own configuration (otherwise: "no paper figure").
"""
from __future__ import annotations

import hydra
from omegaconf import DictConfig

from src.models.complexity import run_complexity
from src.utils.runtime import cli_errors
from src.utils.validate import check_sweep_output


@hydra.main(version_base="1.3", config_path="../conf", config_name="complexity")
@cli_errors
def main(cfg: DictConfig) -> None:
    # a multirun (-m only=[msgc],[alexnet]) with a fixed output= would keep only the last job's JSON
    check_sweep_output(cfg, instead="each job prints its table (or give output='${hydra:runtime.output_dir}/"
                                    "complexity.json', the job's own folder)")
    run_complexity(cfg)


if __name__ == "__main__":
    main()
