"""The modes of ``python -m src.localize`` (config -> objects -> ablation -> outputs): the simulated walk
(:func:`run_walks`, also the demo's last stage :func:`demo_stage`) and the semi-real ablation on a recording
(:func:`semireal`, also ``python -m src.fusion``)."""
from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import numpy as np
from hydra.utils import instantiate
from omegaconf import DictConfig, OmegaConf

from src.utils.errors import DataError
from src.utils.runtime import require_values

__all__ = ["ensure_city", "load_city_and_database", "run_walks", "demo_stage", "semireal", "mode_of", "MODES",
           "FLAGS", "flag", "check_flags"]

#: ``src.localize``'s modes: a real walk with photos, measured candidates on a recording, the semi-real
#: ablation of a recording (or folder), the simulated city walks
MODES = ("recorded", "measured", "semireal", "walks")


def mode_of(cfg: Any) -> str:
    """Which of :data:`MODES` a ``src.localize`` config runs (a DictConfig or a plain dict of one):
    ``photos=`` / ``database=`` -> recorded, else ``recording=`` with ``candidates=measured`` -> measured,
    ``recording=`` -> semireal, nothing -> walks. :func:`src.localize.localize` dispatches on it and the
    multirun combiner reads it back from a job's saved config."""
    if cfg.get("photos") or cfg.get("database"):
        return "recorded"
    if cfg.get("recording"):
        return "measured" if cfg.get("candidates", "simulated") == "measured" else "semireal"
    return "walks"


#: ``src.localize``'s true/false options, with their values when absent (a config of another app, e.g. a test's)
FLAGS = {"plots": True, "tensorboard": True, "compare_white": True, "oracle": True}


def flag(cfg: DictConfig, key: str) -> bool:
    """The true/false option ``key`` of :data:`FLAGS` (:func:`src.utils.validate.check_bool`: ``plots=no`` is a
    one-line DataError, not a non-empty, i.e. true, string)."""
    from src.utils.validate import check_bool

    return check_bool(cfg, key, default=FLAGS[key])


def check_flags(cfg: DictConfig) -> None:
    """Every :data:`FLAGS` option checked, whichever mode reads it (:func:`src.localize.localize` calls it before
    dispatching, so a real walk's ``plots=no`` is refused too)."""
    for key in FLAGS:
        flag(cfg, key)


#: The end of prepare()'s error for a city generated with other settings at ``data.root`` (conf/localize.yaml
#: has no ``data.prepare.force``).
OTHER_SETTINGS_HINT = ("choose another data.root (the default one is named after data.overrides) or drop "
                       "data.overrides to use that city as it was generated")


def ensure_city(data: Any) -> Path:
    """``data.root``, always through :func:`src.data.synthetic.prepare` (``data.preset/seed/overrides``), as
    ``src.train`` / ``src.evaluate`` do: a no-op when the city there has these settings; generated when absent
    or of an older generator with the same settings; a city of other settings is used as it was generated when
    no ``data.overrides`` are asked for (one line on stderr), else refused with one line naming the knobs."""
    from src.data.synthetic import prepare
    from src.data.synthetic.naming import expand_data_root

    root = Path(str(expand_data_root(data)))   # '~/city': $HOME/city here and for every later read of data.root
    overrides = OmegaConf.to_container(data.overrides, resolve=True) if data.get("overrides") else {}
    try:
        prepare(root, preset=str(data.preset), seed=int(data.seed), overrides=overrides,
                other_settings_hint=OTHER_SETTINGS_HINT)
    except DataError:
        raise
    except ValueError as exc:  # an unknown preset or knob, a knob out of range: one line naming it
        raise DataError(None, f"data: {exc}") from None
    return root


def load_city_and_database(data: Any):
    """The city of ``data.root`` (generated with ``data.preset/seed/overrides`` if absent) and its test database."""
    from src.data.synthetic import load_city
    from src.localization.observer import load_database

    root = ensure_city(data)
    city = load_city(root)
    return city, load_database(root)


def run_walks(cfg: DictConfig) -> dict[str, Any]:
    """Run the simulated-walk ablation described by ``cfg`` (conf/localize.yaml); prints the table."""
    from src.fusion.kalman import FusionConfig
    from src.localization.ablation import markdown_table, run_ablation, write_outputs
    from src.localization.methods import check_methods
    from src.localization.observer import build_observer
    from src.localization.walk import WalkConfig

    from src.utils.validate import check_int, check_output_dir

    t0 = time.perf_counter()
    check_flags(cfg)
    out = check_output_dir(cfg)
    check_int(cfg, "walks", lo=1)     # before the city and database load (walks=1.5 was cut to 1)
    check_int(cfg, "walk.seed", lo=0)  # -1 crashed in the walk simulation, leaving a run folder (any seed >= 0 feeds SeedSequence)
    vpr = OmegaConf.to_container(cfg.vpr, resolve=True)
    if vpr.get("kind") == "model" and not vpr.get("ckpt_path"):
        raise DataError(None, "vpr=model needs ckpt_path=<checkpoint> (or vpr=oracle / vpr=simulated)")
    walk_cfg: WalkConfig = _build(cfg, "walk")
    fusion: FusionConfig = _build(cfg, "fusion")
    pdr = OmegaConf.to_container(cfg.pdr, resolve=True)
    _check_walk_pdr(pdr, walk_cfg)
    fused = OmegaConf.to_container(cfg.methods, resolve=True) if cfg.get("methods") is not None else None
    check_methods(fusion, fused)
    city, db = load_city_and_database(cfg.data)
    cache = Path(str(cfg.paths.cache_dir)) / "localize_db"
    # built with the first walk's seed; run_ablation reseeds it with each walk's own seed
    observer = build_observer(vpr, db, seed=int(walk_cfg.seed), cache_dir=cache)
    from src.localization.fix_noise import apply_fix_std, resolve_fix_std

    std, note = resolve_fix_std(cfg.get("fix_std"), str(vpr.get("kind")), vpr=vpr, ckpt_path=vpr.get("ckpt_path"),
                                data_root=str(cfg.data.root), cache_dir=cache)
    fusion = apply_fix_std(fusion, std)
    if std is not None and fusion.filter == "kf":
        note += f"; not used: fusion=paper keeps its own fix std {fusion.obs_std:g} m"
    t_setup = time.perf_counter() - t0
    seeds = [int(walk_cfg.seed) + i for i in range(int(cfg.walks))]
    rep = run_ablation(city, observer, walk_cfg, seeds, pdr, fusion, fused, db_xy=db.xy,
                       needs_images=vpr.get("kind") == "model")
    rep["timings_s"]["setup_s"] = t_setup
    rep["fix_std"], rep["fix_std_note"] = fusion.obs_std, note
    rep["ckpt_path"] = vpr.get("ckpt_path")
    rep["vpr"] = vpr.get("kind")
    rep["data_root"] = str(cfg.data.root)
    files = write_outputs(rep, out, city, db_xy=db.xy, plots=flag(cfg, "plots"), tensorboard=flag(cfg, "tensorboard"))
    rep["files"] = files
    rep["timings_s"]["total_s"] = time.perf_counter() - t0
    print(f"# End-to-end localisation: {len(seeds)} simulated walk(s) through the test district "
          f"(vpr={vpr.get('kind')}{', ' + str(vpr.get('ckpt_path')) if vpr.get('ckpt_path') else ''})")
    print(markdown_table(rep))
    print(note)
    for k, v in files.items():
        print(f"{k}: {v}")
    return rep


def _check_walk_pdr(pdr: Any, walk_cfg: Any) -> None:
    """The ``pdr`` settings with the walk's phone (:func:`src.localization.methods.walk_pdr_settings`), checked
    before any walk is simulated: a conflicting or invalid value -> one line naming ``pdr.<key>``."""
    from src.localization.methods import walk_pdr_settings
    from src.localization.walk import walk_pdr_overrides
    from src.pdr.config import PDRConfig

    d = walk_pdr_settings(pdr, walk_pdr_overrides(walk_cfg))
    try:
        PDRConfig.from_dict(d)
    except (TypeError, ValueError) as exc:
        raise DataError(None, f"pdr: {exc}".splitlines()[0]) from None


PASSED_PATHS = ("root_dir", "data_dir", "cache_dir")  # the demo's folders the end-to-end stage uses too


def demo_stage(cfg: DictConfig, ckpt: str, overrides: tuple[str, ...] = ()) -> dict:
    """End-to-end localisation with the trained checkpoint on ``localize_walks`` (3) default test-district walks
    (the demo's city and ``paths``: its root, data and cache folders)."""
    from hydra import compose

    from src.utils.overrides import hydra_quote as q

    t0 = time.perf_counter()
    out = Path(str(cfg.paths.output_dir)) / "localize"
    # quoted: a multirun job folder (<num>_<override_dirname>) holds '=' and ','
    lcfg = compose(config_name="localize", overrides=[f"ckpt_path={q(ckpt)}", f"data.root={q(cfg.data.root)}",
                                                      f"walks={int(cfg.get('localize_walks', 3))}",
                                                      f"output={q(out)}",
                                                      *(f"paths.{k}={q(cfg.paths[k])}" for k in PASSED_PATHS
                                                        if cfg.paths.get(k) is not None), *overrides])
    rep = run_walks(lcfg)
    metres = "/".join(f"{s['distance_m']:.0f}" for s in rep["per_seed"])
    print(f"[stage] localize (end to end, {len(rep['per_seed'])} walk(s) of {metres} m) done in "
          f"{time.perf_counter() - t0:.1f} s", flush=True)
    return rep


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


def semireal(cfg: DictConfig) -> dict:
    """The semi-real ablation mode of ``python -m src.localize recording=IMU`` (also ``python -m src.fusion``)."""
    from src.localization.semireal import DEFAULT_METHOD, run_recording

    require_values(cfg)
    if cfg.get("recording") in (None, ""):
        raise DataError(None, "recording is required: python -m src.localize recording=PATH (an IMU recording "
                              "with ground-truth points)")
    _check_options(cfg)
    check_flags(cfg)
    from src.imu.loader import reader_kwargs
    from src.utils.validate import check_output_dir

    reader = reader_kwargs(cfg)   # allow_gaps, max_gap_s, units / acc_unit ...: as python -m src.pdr

    rec = Path(str(cfg.recording))
    if not rec.exists():
        raise DataError(rec, "recording not found")
    out = check_output_dir(cfg)
    fusion = _build(cfg, "fusion")
    sim = _build(cfg, "sim")
    from src.localization.fix_noise import apply_fix_std, extended_rows_fusion, resolve_fix_std

    std, note = resolve_fix_std(cfg.get("fix_std"), "semireal", sim=sim)
    ext_fusion = extended_rows_fusion(fusion, std)
    fusion = apply_fix_std(fusion, std)
    print(note)
    pdr = OmegaConf.to_container(cfg.pdr, resolve=True) if cfg.get("pdr") else {}
    pdr = {k: v for k, v in pdr.items() if k != "_target_"}  # conf/pdr group (PDRConfig fields)
    if rec.is_dir():
        return _folder(cfg, rec, out, fusion, sim, pdr, ext_fusion, reader)
    rep = run_recording(rec, out, fusion, sim, seeds=int(cfg.seeds), ps=[float(p) for p in cfg.ps],
                        pdr_overrides=pdr, plots=flag(cfg, "plots"), compare_white=flag(cfg, "compare_white"),
                        oracle=flag(cfg, "oracle"), ext_base=str(cfg.get("ext_base", "MDR-PDR")),
                        ext_fusion=ext_fusion, reader=reader)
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


def _folder(cfg: DictConfig, rec: Path, out: Path, fusion, sim, pdr, ext_fusion=None, reader=None) -> dict:
    from src.localization.semireal import run_folder

    rep = run_folder(rec, out, fusion, sim, seeds=int(cfg.seeds), ps=[float(p) for p in cfg.ps], pdr_overrides=pdr,
                     compare_white=flag(cfg, "compare_white"), oracle=flag(cfg, "oracle"),
                     ext_base=str(cfg.get("ext_base", "MDR-PDR")), ext_fusion=ext_fusion, reader=reader)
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
