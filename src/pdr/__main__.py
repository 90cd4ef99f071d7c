"""``python -m src.pdr recording=PATH [format=auto|ipin|ilc|phyphox|csv] [output=out.json]``.

``recording=FOLDER`` (a folder that is not a phyphox export) runs every recording in it and writes
one table (``pdr_folder.md``/``.json``: steps, the true count and its error where the file has one,
distance, p50/p75/max error per file, the means)
and one error CDF (``pdr_folder_cdf.png``) for PDR, MDR-PDR and the phone's own orientation
(:mod:`src.pdr.folder`), into the folder of ``output`` (default: the Hydra run directory).

Runs MDR-PDR on one recording, writes the JSON report atomically (steps, distance, per-step
t/x/y/heading/length, ground-truth errors where the recording has them: per point, mean, 75th
percentile; step-count, distance and loop-closure errors) and a trajectory plot
``<output stem>_trajectory.png`` next to it, and prints a one-line summary. Bad input prints one
``error: ...`` line and exits with code 2. PDR parameters: ``pdr.<field>=value`` (see
``conf/pdr/default.yaml``); presets ``pdr=no_mdr``, ``pdr=paper``, ``pdr=band``, ``pdr=madgwick_no_mdr``,
``pdr=kf_smooth`` / ``pdr=kf_blend`` (offline), ``pdr=kf_hde pdr.hde_axis_deg=<building axis>`` (heuristic drift
elimination, :mod:`src.pdr.hde`) and ``pdr=kf_blend_hde``.
"""
from __future__ import annotations

import hydra
from omegaconf import DictConfig

from src.utils.runtime import cli_errors


@hydra.main(version_base="1.3", config_path="../../conf", config_name="pdr")
@cli_errors
def main(cfg: DictConfig) -> float:
    from src.pdr.job import run

    rep = run(cfg)
    return float(rep.get("distance_m", 0.0))


if __name__ == "__main__":
    main()
