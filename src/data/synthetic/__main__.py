"""``python -m src.data.synthetic [root=DIR] preset=small seed=0 [workers=2] [force=true] [KNOB=VALUE ...]``

Generates (or reuses, when the config is unchanged) the synthetic-city datasets under ``root``
(default: ``${paths.data_dir}/synthetic/<preset>_seed<seed>[_<hash>]``, i.e. ``data/synthetic/...`` under
``$PDR_VPR_ROOT`` or the working directory: the folder ``data=synthetic`` uses for the same settings) and prints a summary (``conf/synthetic.yaml``). ``KNOB`` is any key of ``preset_config(preset)``,
in Hydra's override syntax (``db_spacing=20.0``, ``'condition_mix={day:1.0}'``); the job is
:func:`src.data.synthetic.job.generate_city`.
"""
from __future__ import annotations

import hydra
from omegaconf import DictConfig

from src.data.synthetic.job import generate_city
from src.utils.runtime import cli_errors


@hydra.main(version_base="1.3", config_path="../../../conf", config_name="synthetic")
@cli_errors
def main(cfg: DictConfig) -> None:
    generate_city(cfg)


if __name__ == "__main__":
    main()
