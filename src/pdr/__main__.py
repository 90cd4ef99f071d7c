"""``python -m src.pdr recording=PATH [format=auto|ipin|phyphox|csv] [output=out.json]``.

Runs MDR-PDR on one recording, writes the JSON report atomically (steps, distance, per-step
t/x/y/heading/length, ground-truth errors where the recording has them: per point, mean, 75th
percentile; step-count, distance and loop-closure errors) and a trajectory plot
``<output stem>_trajectory.png`` next to it, and prints a one-line summary. Bad input prints one
``error: ...`` line and exits with code 2. PDR parameters: ``pdr.<field>=value`` (see
``conf/pdr/default.yaml``); presets ``pdr=no_mdr`` and ``pdr=paper``.
"""
from __future__ import annotations

from pathlib import Path
from typing import Any

import hydra
from hydra.utils import instantiate
from omegaconf import DictConfig, OmegaConf

from src.utils.runtime import cli_errors, require_values


def run(cfg: DictConfig) -> dict[str, Any]:
    """Load, run PDR, write outputs; returns the report."""
    from src.imu.loader import load_recording
    from src.pdr.pipeline import run_pdr
    from src.pdr.report import summary_line, write_outputs

    require_values(cfg)
    kw: dict[str, Any] = {"fs": float(cfg.fs), "allow_gaps": bool(cfg.allow_gaps), "max_gap_s": float(cfg.max_gap_s)}
    units = OmegaConf.to_container(cfg.units, resolve=True) if cfg.get("units") else {}
    for sensor in ("acc", "gyr", "mag"):
        if cfg.get(f"{sensor}_unit"):
            units[sensor] = cfg.get(f"{sensor}_unit")
    if units:
        kw["units"] = {str(k): str(v) for k, v in units.items()}
    if cfg.get("gt_steps") is not None:
        kw["gt_steps"] = int(cfg.gt_steps)
    if cfg.get("gt_distance") is not None:
        kw["gt_distance"] = float(cfg.gt_distance)
    if cfg.get("closed_loop"):
        kw["gt_closed_loop"] = True
    if cfg.get("csv_layout"):
        kw["layout"] = str(cfg.csv_layout)
    rec = load_recording(str(cfg.recording), format=str(cfg.format), **kw)
    pdr_cfg = instantiate(cfg.pdr, _convert_="all")
    res = run_pdr(rec, pdr_cfg)
    out = Path(str(cfg.output)) if cfg.get("output") else Path(str(cfg.paths.output_dir)) / "pdr.json"
    rep = write_outputs(rec, res, out, plot=bool(cfg.plot))
    print(summary_line(rep))
    print(f"json: {rep['json']}")
    if "plot" in rep:
        print(f"plot: {rep['plot']}")
    return rep


@hydra.main(version_base="1.3", config_path="../../conf", config_name="pdr")
@cli_errors
def main(cfg: DictConfig) -> float:
    rep = run(cfg)
    return float(rep["distance_m"])


if __name__ == "__main__":
    main()
