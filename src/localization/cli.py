"""The simulated-walk mode of ``python -m src.localize`` (config -> objects -> ablation -> outputs)."""
from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import numpy as np
from hydra.utils import instantiate
from omegaconf import DictConfig, OmegaConf

from src.utils.errors import DataError

__all__ = ["load_city_and_database", "run_walks", "demo_stage"]


def load_city_and_database(data: Any, need_db: bool = True):
    """The city of ``data.root`` (generated with ``data.preset/seed/overrides`` if absent) and its test database."""
    from src.data.synthetic import load_city, prepare, read_manifest
    from src.localization.observer import load_database

    root = Path(str(data.root))
    if read_manifest(root) is None:
        overrides = OmegaConf.to_container(data.overrides, resolve=True) if data.get("overrides") else {}
        prepare(root, preset=str(data.preset), seed=int(data.seed), overrides=overrides)
    city = load_city(root)
    db = load_database(root) if need_db else None
    return city, db


def run_walks(cfg: DictConfig) -> dict[str, Any]:
    """Run the simulated-walk ablation described by ``cfg`` (conf/localize.yaml); prints the table."""
    from src.fusion.kalman import FusionConfig
    from src.localization.ablation import markdown_table, run_ablation, write_outputs
    from src.localization.observer import build_observer
    from src.localization.walk import WalkConfig

    t0 = time.perf_counter()
    vpr = OmegaConf.to_container(cfg.vpr, resolve=True)
    if vpr.get("kind") == "model" and not vpr.get("ckpt_path"):
        raise DataError(None, "vpr=model needs ckpt_path=<checkpoint> (or vpr=oracle / vpr=simulated)")
    city, db = load_city_and_database(cfg.data)
    walk_cfg: WalkConfig = instantiate(cfg.walk, _convert_="all")
    fusion: FusionConfig = instantiate(cfg.fusion, _convert_="all")
    pdr = OmegaConf.to_container(cfg.pdr, resolve=True)
    observer = build_observer(vpr, db, seed=int(walk_cfg.seed), cache_dir=Path(str(cfg.paths.cache_dir)) / "localize_db")
    t_setup = time.perf_counter() - t0
    seeds = [int(walk_cfg.seed) + i for i in range(int(cfg.walks))]
    if not seeds:
        raise DataError(None, "walks must be >= 1")
    fused = OmegaConf.to_container(cfg.methods, resolve=True) if cfg.get("methods") is not None else None
    rep = run_ablation(city, observer, walk_cfg, seeds, pdr, fusion, fused, db_xy=db.xy if db is not None else None,
                       needs_images=vpr.get("kind") == "model")
    rep["timings_s"]["setup_s"] = t_setup
    rep["ckpt_path"] = vpr.get("ckpt_path")
    rep["vpr"] = vpr.get("kind")
    rep["data_root"] = str(cfg.data.root)
    out = Path(str(cfg.output)) if cfg.get("output") else Path(str(cfg.paths.output_dir))
    files = write_outputs(rep, out, city, db_xy=db.xy if db is not None else None, plots=bool(cfg.plots),
                          tensorboard=bool(cfg.get("tensorboard", True)))
    rep["files"] = files
    rep["timings_s"]["total_s"] = time.perf_counter() - t0
    print(f"# End-to-end localisation: {len(seeds)} simulated walk(s) through the test district "
          f"(vpr={vpr.get('kind')}{', ' + str(vpr.get('ckpt_path')) if vpr.get('ckpt_path') else ''})")
    print(markdown_table(rep))
    for k, v in files.items():
        print(f"{k}: {v}")
    return rep


def demo_stage(cfg: DictConfig, ckpt: str, overrides: tuple[str, ...] = ()) -> dict:
    """End-to-end localisation with the trained checkpoint on ``localize_walks`` (3) default test-district walks."""
    from hydra import compose

    t0 = time.perf_counter()
    out = Path(str(cfg.paths.output_dir)) / "localize"
    lcfg = compose(config_name="localize", overrides=[f"ckpt_path={ckpt}", f"data.root={cfg.data.root}",
                                                      f"walks={int(cfg.get('localize_walks', 3))}",
                                                      f"output={out}", f"paths.root_dir={cfg.paths.root_dir}",
                                                      *overrides])
    rep = run_walks(lcfg)
    metres = "/".join(f"{s['distance_m']:.0f}" for s in rep["per_seed"])
    print(f"[stage] localize (end to end, {len(rep['per_seed'])} walk(s) of {metres} m) done in "
          f"{time.perf_counter() - t0:.1f} s", flush=True)
    return rep
