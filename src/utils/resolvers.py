"""OmegaConf resolvers the configs use; registered when ``src`` is imported.

``${cwd:}`` is the process's working directory. ``conf/paths/default.yaml`` roots every path at
it instead of ``${hydra:runtime.cwd}``: Hydra's multirun sweeper resolves ``hydra.sweep.dir``
(``${paths.log_dir}/...``) *before* it sets the HydraConfig, so ``hydra:`` interpolations fail
there ("HydraConfig was not set"). Jobs run with ``hydra.job.chdir=false``, so both agree.
"""
from __future__ import annotations

import os

from omegaconf import OmegaConf


def register() -> None:
    if not OmegaConf.has_resolver("cwd"):
        OmegaConf.register_new_resolver("cwd", lambda: os.getcwd(), use_cache=False)
