"""``python -m src.fusion recording=PATH [p=0.7 seeds=20 output=DIR]``: semi-real fusion ablation.

``recording=FOLDER`` runs every IMU log under the folder (plain or .xz) and prints the table of
means over the logs, a per-log table and the checks of issue 11 (``ablation_all.json``).

Prints the markdown table of 75th-percentile errors (PDR, MDR-PDR, the paper's PDR-VPR without
GES (top1 / voted) and with GES, the default extended filter ``PDR-VPR (EKF)``, the particle
filter and the offline RTS-smoothed EKF; mean ± std over seeds, one column per rank-1
probability ``ps`` plus the oracle) and writes ``ablation.json``, ``error_cdf.png`` and ``trajectories.png`` to ``output``
(default: the Hydra run directory). Any field of ``conf/fusion/default.yaml`` or ``sim`` can be
overridden, e.g. ``fusion.heading_rw=0.05 sim.obs_every=3`` (the extended filters' rows);
``fusion=paper fusion.gamma=3`` sets the paper rows' parameters instead; ``ext_base=PDR`` fuses the
extended filters with the PDR without MDR.
"""
from __future__ import annotations

from pathlib import Path

import hydra
from hydra.utils import instantiate
from omegaconf import DictConfig, OmegaConf

from src.utils.errors import DataError
from src.utils.runtime import cli_errors, require_values


def _check_options(cfg: DictConfig) -> None:
    """One clear line for a bad ablation option (seeds, p, ps)."""
    try:
        seeds = int(cfg.seeds)
    except (TypeError, ValueError):
        raise DataError(None, f"seeds must be a whole number >= 1, got {cfg.seeds!r}") from None
    if seeds < 1 or float(cfg.seeds) != seeds:
        raise DataError(None, f"seeds must be a whole number >= 1, got {cfg.seeds!r}")
    try:
        ps = [float(p) for p in ([cfg.p] + list(cfg.ps))]
    except (TypeError, ValueError):
        raise DataError(None, f"p and ps must be probabilities in [0, 1], got p={cfg.p!r} ps={cfg.ps!r}") from None
    if str(cfg.get("ext_base", "MDR-PDR")) not in ("PDR", "MDR-PDR"):
        raise DataError(None, f"ext_base must be PDR or MDR-PDR (the PDR the extended filters fuse), "
                              f"got {cfg.ext_base!r}")
    if not all(0.0 <= p <= 1.0 for p in ps):
        raise DataError(None, f"p and ps must be probabilities in [0, 1], got p={cfg.p!r} ps={list(cfg.ps)!r}")


def _build(cfg: DictConfig, key: str):
    """Instantiate ``cfg.<key>`` (a dataclass); a bad value -> DataError naming the key."""
    try:
        return instantiate(cfg[key], _convert_="all")
    except Exception as e:  # hydra wraps the dataclass' ValueError in InstantiationException
        cause = e
        while cause.__cause__ is not None:
            cause = cause.__cause__
        raise DataError(None, f"{key}: {cause}".splitlines()[0]) from None


def localize(cfg: DictConfig) -> dict:
    from src.fusion.ablation import DEFAULT_METHOD, run_recording

    require_values(cfg)
    if cfg.get("recording") in (None, ""):
        raise DataError(None, "recording is required: python -m src.fusion recording=PATH (an IMU recording "
                              "with ground-truth points)")
    _check_options(cfg)
    rec = Path(str(cfg.recording))
    if not rec.exists():
        raise DataError(rec, "recording not found")
    fusion = _build(cfg, "fusion")
    sim = _build(cfg, "sim")
    out = Path(str(cfg.output)) if cfg.get("output") else Path(str(cfg.paths.output_dir))
    pdr = OmegaConf.to_container(cfg.pdr, resolve=True) if cfg.get("pdr") else {}
    pdr = {k: v for k, v in pdr.items() if k != "_target_"}  # conf/pdr group (PDRConfig fields)
    if rec.is_dir():
        return _folder(cfg, rec, out, fusion, sim, pdr)
    rep = run_recording(rec, out, fusion, sim, seeds=int(cfg.seeds), ps=[float(p) for p in cfg.ps],
                        pdr_overrides=pdr, plots=bool(cfg.plots), compare_white=bool(cfg.compare_white),
                        oracle=bool(cfg.get("oracle", True)), ext_base=str(cfg.get("ext_base", "MDR-PDR")))
    main = rep["main"]
    print(f"# Semi-real fusion ablation: {rep['name']} ({rep['gt_points']} ground-truth points; observations at "
          f"{main['obs_points']}, scored at {main['held_out']})")
    print(rep["table"])
    print(f"p = {sim.p:g}: rank-1 right in {100 * main['rank1_correct_rate']:.0f} % of the lists; GES accepted "
          f"{100 * main['ges_accept_rate']:.0f} % of them, the right place in "
          f"{100 * main['ges_used_right_place_rate']:.0f} % of its updates")
    m = main["methods"]
    print(f"default fusion {DEFAULT_METHOD}: {m[DEFAULT_METHOD]['p75_mean']:.2f} m vs the better pure PDR "
          f"{min(m['PDR']['p75_mean'], m['MDR-PDR']['p75_mean']):.2f} m (p75 mean over seeds, p = {sim.p:g})")
    for k in ("json", "cdf_png", "trajectory_png"):
        if k in rep:
            print(f"{k}: {rep[k]}")
    return rep


def _folder(cfg: DictConfig, rec: Path, out: Path, fusion, sim, pdr) -> dict:
    from src.fusion.ablation import run_folder

    rep = run_folder(rec, out, fusion, sim, seeds=int(cfg.seeds), ps=[float(p) for p in cfg.ps], pdr_overrides=pdr,
                     compare_white=bool(cfg.compare_white), oracle=bool(cfg.get("oracle", True)),
                     ext_base=str(cfg.get("ext_base", "MDR-PDR")))
    print(f"# Semi-real fusion ablation over {len(rep['logs'])} logs of {rec}")
    print(rep["table"])
    print()
    print(rep["per_log_table"])
    print()
    for line in rep["checks"]:
        print(line)
    if "json" in rep:
        print(f"json: {rep['json']}")
    return rep


@hydra.main(version_base="1.3", config_path="../../conf", config_name="localize")
@cli_errors
def main(cfg: DictConfig) -> float:
    rep = localize(cfg)
    from src.fusion.ablation import DEFAULT_METHOD

    if "mean" in rep:  # a folder of recordings
        return float(rep["mean"][f"{float(cfg.p):g}"][DEFAULT_METHOD])
    return float(rep["main"]["methods"][DEFAULT_METHOD]["p75_mean"])


if __name__ == "__main__":
    main()
