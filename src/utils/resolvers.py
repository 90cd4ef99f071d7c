"""OmegaConf resolvers the configs use; registered when ``src`` is imported.

``${cwd:}`` is the process's working directory. ``conf/paths/default.yaml`` roots every path at
it instead of ``${hydra:runtime.cwd}``: Hydra's multirun sweeper resolves ``hydra.sweep.dir``
(``${paths.log_dir}/...``) *before* it sets the HydraConfig, so ``hydra:`` interpolations fail
there ("HydraConfig was not set"). Jobs run with ``hydra.job.chdir=false``, so both agree.

``${city_dir:BASE,NAME,SEED,OVERRIDES}`` is the default folder of a synthetic city:
``BASE/NAME_seedSEED`` for the preset as shipped, ``BASE/NAME_seedSEED_<hash>`` once ``OVERRIDES``
(``data.overrides``) changes it (8 hex digits of the SHA-256 of their canonical JSON). Cities with
different settings therefore live side by side: a run with extra overrides (e.g. the README's
``experiment=demo +data.overrides.queries_train=800`` probes) no longer replaces the default city
that ``make demo``, ``src.evaluate`` and ``src.localize`` share (each replacement threw away ~30 s
of rendering and every cached descriptor).
"""
from __future__ import annotations

import hashlib
import json
import os
from typing import Any

from omegaconf import DictConfig, ListConfig, OmegaConf


def city_dir(base: Any, name: Any, seed: Any, overrides: Any = None) -> str:
    """``BASE/NAME_seedSEED`` or, with non-empty ``overrides``, ``BASE/NAME_seedSEED_<8 hex>``."""
    if isinstance(overrides, (DictConfig, ListConfig)):
        overrides = OmegaConf.to_container(overrides, resolve=True)
    folder = f"{name}_seed{seed}"
    if overrides:
        blob = json.dumps(overrides, sort_keys=True, separators=(",", ":"), default=str)
        folder += "_" + hashlib.sha256(blob.encode()).hexdigest()[:8]
    return f"{base}/{folder}"


def register() -> None:
    if not OmegaConf.has_resolver("cwd"):
        OmegaConf.register_new_resolver("cwd", lambda: os.getcwd(), use_cache=False)
    if not OmegaConf.has_resolver("city_dir"):
        OmegaConf.register_new_resolver("city_dir", city_dir, use_cache=False)
