"""The job of ``python -m src.data.synthetic``: prepare the city from a (Hydra) config, print a summary."""
from __future__ import annotations

import os
import time
from typing import Any

from omegaconf import OmegaConf

from src.utils.errors import DataError

RUNNER_KEYS = ("root", "preset", "seed", "workers", "force", "progress", "paths")


def default_base(cfg: Any) -> str:
    """The folder of the default roots (``root=null``), ``<base>/<preset>_seed<seed>[_<hash>]``: the one
    ``data=synthetic`` reads (conf/data/synthetic.yaml), ``${paths.data_dir}/synthetic`` -- under
    ``$PDR_VPR_ROOT`` when it is set, else the working directory (conf/paths/default.yaml) -- and the same
    for a config without the ``paths`` group."""
    data_dir = OmegaConf.select(cfg, "paths.data_dir", default=None) if OmegaConf.is_config(cfg) else None
    if data_dir is None:   # as conf/paths/default.yaml: ${oc.env:PDR_VPR_ROOT,${cwd:}}/data
        data_dir = os.path.join(os.environ.get("PDR_VPR_ROOT", os.getcwd()), "data")
    return os.path.join(str(data_dir), "synthetic")

#: What to do about a city generated with other settings at ``root`` (the end of prepare()'s error).
OTHER_SETTINGS_HINT = ("choose another root= (the default one is named after the settings) "
                       "or pass force=true to replace it")


def generate_city(cfg: Any) -> dict[str, Any]:
    """Generate (or reuse) the city under ``cfg.root``; every key but :data:`RUNNER_KEYS` is a knob of
    :func:`~src.data.synthetic.config.preset_config` (null: the preset's value). ``root=null`` is the
    folder ``data=synthetic`` uses for these settings, ``${paths.data_dir}/synthetic/<preset>_seed<seed>[_<hash>]``
    (:func:`default_base`, :func:`~src.data.synthetic.naming.city_dir`; ``$PDR_VPR_ROOT`` moves it as it moves
    data=synthetic's). Returns the manifest."""
    from src.utils.validate import check_bool, check_int

    from .config import preset_config
    from .dataset import prepare, read_manifest
    from .naming import city_dir

    plain = OmegaConf.to_container(cfg, resolve=True)
    knobs = {k: v for k, v in plain.items() if k not in RUNNER_KEYS and v is not None}
    check_int(cfg, "seed", lo=0)
    check_int(cfg, "workers", lo=1)
    progress, force = check_bool(cfg, "progress"), check_bool(cfg, "force")
    try:
        preset_config(str(cfg.preset))
        root = city_dir(default_base(cfg), cfg.preset, cfg.seed, knobs) if cfg.root is None else str(cfg.root)
        t0 = time.perf_counter()
        path = prepare(root, preset=str(cfg.preset), seed=int(cfg.seed), overrides=knobs,
                       workers=int(cfg.workers), progress=progress, force=force,
                       other_settings_hint=OTHER_SETTINGS_HINT)
    except DataError:
        raise
    except ValueError as exc:  # an unknown preset or knob, a knob out of range: one line naming it
        raise DataError(None, str(exc)) from None
    m = read_manifest(path) or {}
    have = m.get("config") or {}
    if (have.get("preset"), have.get("seed")) != (str(cfg.preset), int(cfg.seed)):
        # prepare() keeps a city generated with other settings when no knob was asked for; the CLI asked
        # for a preset and a seed, so another city there is an error, not a silent reuse
        raise DataError(path, f"holds the synthetic city {have.get('preset')!r} seed {have.get('seed')}, not "
                              f"{str(cfg.preset)!r} seed {int(cfg.seed)}; {OTHER_SETTINGS_HINT}")
    print_summary(m, path, str(have.get("preset")), int(have.get("seed")), time.perf_counter() - t0)
    return m


def print_summary(m: dict[str, Any], path: Any, preset: str, seed: int, seconds: float) -> None:
    c = m.get("config", {})
    print(f"synthetic city '{preset}' seed {seed} at {path} ({seconds:.1f} s this call; "
          f"generated in {m.get('generation_seconds', '?')} s; hash {m.get('hash', '?')[:12]})")
    print(f"  images {c.get('image_width')}x{c.get('image_height')}, fov {c.get('fov_deg')} deg, "
          f"db every {c.get('db_spacing')} m x {c.get('db_yaws')} yaws")
    for split, s in m.get("splits", {}).items():
        conds = ", ".join(f"{k} {v}" for k, v in s["query_conditions"].items())
        print(f"  {split:5s}: {s['db_places']:4d} places, {s['db_images']:5d} db images, {s['queries']:4d} queries "
              f"({conds})  -> {s['mat']}")
    p = m.get("places365", {})
    if p:
        print(f"  places365: {len(p['classes'])} classes, {p['train_images']} train / {p['val_images']} val "
              f"images ({p['image_size']} px) -> {p['root']}/")
