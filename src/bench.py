"""CPU inference speed of the place models: ``python -m src.bench [speed=quick] [output=PATH] [+aggregator=NAME]``.

images/s per model and setting (``conf/speed/``), timed interleaved on a shared machine; the
method is :mod:`src.models.speed`.
"""
from __future__ import annotations

import hydra
from omegaconf import DictConfig

from src.models.speed import run_speed
from src.utils.runtime import cli_errors
from src.utils.validate import check_sweep_output


@hydra.main(version_base="1.3", config_path="../conf", config_name="bench")
@cli_errors
def main(cfg: DictConfig) -> None:
    # a multirun (-m speed=quick,full) with a fixed output= would keep only the last job's records
    check_sweep_output(cfg, instead="each job prints its table (or give output='${hydra:runtime.output_dir}/"
                                    "bench.json', the job's own folder)")
    run_speed(cfg)


if __name__ == "__main__":
    main()
