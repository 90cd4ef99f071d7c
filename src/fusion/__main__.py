"""``python -m src.fusion recording=PATH [p=0.7 seeds=20 output=DIR]``: semi-real fusion ablation.

Prints the markdown table of 75th-percentile errors (PDR, MDR-PDR, PDR-VPR without GES
(top1 / voted) and PDR-VPR with GES; mean ± std over seeds, one column per rank-1 probability
``ps``) and writes ``ablation.json``, ``error_cdf.png`` and ``trajectories.png`` to ``output``
(default: the Hydra run directory). Any field of ``conf/fusion/default.yaml`` or ``sim`` can be
overridden, e.g. ``fusion.gamma=3 sim.obs_every=3``.
"""
from __future__ import annotations

from pathlib import Path

import hydra
from hydra.utils import instantiate
from omegaconf import DictConfig, OmegaConf

from src.utils.errors import DataError
from src.utils.runtime import cli_errors, require_values


def localize(cfg: DictConfig) -> dict:
    from src.fusion.ablation import run_recording

    require_values(cfg)
    rec = Path(str(cfg.recording))
    if not rec.exists():
        raise DataError(rec, "recording not found")
    fusion = instantiate(cfg.fusion, _convert_="all")
    sim = instantiate(cfg.sim)
    out = Path(str(cfg.output)) if cfg.get("output") else Path(str(cfg.paths.output_dir))
    pdr = OmegaConf.to_container(cfg.pdr, resolve=True) if cfg.get("pdr") else {}
    pdr = {k: v for k, v in pdr.items() if k != "_target_"}  # conf/pdr group (PDRConfig fields)
    rep = run_recording(rec, out, fusion, sim, seeds=int(cfg.seeds), ps=[float(p) for p in cfg.ps],
                        pdr_overrides=pdr, plots=bool(cfg.plots), compare_white=bool(cfg.compare_white))
    main = rep["main"]
    print(f"# Semi-real fusion ablation: {rep['name']} ({rep['gt_points']} ground-truth points; observations at "
          f"{main['obs_points']}, scored at {main['held_out']})")
    print(rep["table"])
    print(f"p = {sim.p:g}: rank-1 right in {100 * main['rank1_correct_rate']:.0f} % of the lists; GES accepted "
          f"{100 * main['ges_accept_rate']:.0f} % of them, the right place in "
          f"{100 * main['ges_used_right_place_rate']:.0f} % of its updates")
    for k in ("json", "cdf_png", "trajectory_png"):
        if k in rep:
            print(f"{k}: {rep[k]}")
    return rep


@hydra.main(version_base="1.3", config_path="../../conf", config_name="localize")
@cli_errors
def main(cfg: DictConfig) -> float:
    rep = localize(cfg)
    return float(rep["main"]["methods"]["PDR-VPR (GES)"]["p75_mean"])


if __name__ == "__main__":
    main()
