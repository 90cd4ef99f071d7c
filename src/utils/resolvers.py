"""OmegaConf resolvers the configs use; registered when ``src`` is imported.

``${cwd:}`` is the process's working directory. ``conf/paths/default.yaml`` roots every path at
it instead of ``${hydra:runtime.cwd}``: Hydra's multirun sweeper resolves ``hydra.sweep.dir``
(``${paths.log_dir}/...``) *before* it sets the HydraConfig, so ``hydra:`` interpolations fail
there ("HydraConfig was not set"). Jobs run with ``hydra.job.chdir=false``, so both agree.

``${city_dir:...}`` (the default folder of a synthetic city) is :func:`src.data.synthetic.naming.city_dir`,
registered by ``src/__init__.py`` (the city's settings live in the data layer, above this one).
"""
from __future__ import annotations

import os

from omegaconf import OmegaConf


def register() -> None:
    if not OmegaConf.has_resolver("cwd"):
        OmegaConf.register_new_resolver("cwd", lambda: os.getcwd(), use_cache=False)
