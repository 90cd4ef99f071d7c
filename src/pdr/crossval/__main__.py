"""``python -m src.pdr.crossval [nested=true] [folder=DIR] [grid=mdr] [out=cv.json]`` (conf/crossval.yaml)."""
from __future__ import annotations

import hydra
from omegaconf import DictConfig

from src.utils.errors import DataError
from src.utils.runtime import cli_errors
from src.utils.validate import check_bool, check_float, check_int, check_sweep_output, check_writable


@hydra.main(version_base="1.3", config_path="../../../conf", config_name="crossval")
@cli_errors
def main(cfg: DictConfig) -> float:
    from src.pdr.crossval import GRIDS
    from src.pdr.crossval.report import nested, single_level

    if str(cfg.grid) not in GRIDS:
        raise DataError(None, f"grid={cfg.grid!r} is not one of {sorted(GRIDS)}")
    # before the logs load: limit=-2 would cut the grid's last two candidates, abc a traceback after loading
    is_nested = check_bool(cfg, "nested")
    check_int(cfg, "limit", lo=0)
    check_float(cfg, "declination")
    check_float(cfg, "hde_axis", allow_none=True)
    mw = cfg.get("max_worse", None)
    if mw is not None and (isinstance(mw, bool) or not isinstance(mw, (int, float)) or not mw >= 0):
        raise DataError(None, f"max_worse={mw!r}: must be a number of metres >= 0, or null (plain lowest-mean rule)")
    if mw is not None and not is_nested:
        raise DataError(None, "max_worse is a rule of the nested procedure: use it with nested=true")
    # a multirun (-m grid=mdr,mdr_smooth) with a fixed out= would keep only the last job's table
    check_sweep_output(cfg, key="out", instead="each job prints its table (or give "
                                               "out='${paths.output_dir}/cv.json', the job's own folder)")
    if cfg.out:  # before any scoring: a cross-validation never ends on an unwritable out=
        check_writable(str(cfg.out), "out")
    if is_nested:
        return float(nested(cfg)["mdr_mean"])
    return float(single_level(cfg)["mean"])


if __name__ == "__main__":
    main()
