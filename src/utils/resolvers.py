"""OmegaConf resolvers the configs use; registered when ``src`` is imported.

``${cwd:}`` is the process's working directory. ``conf/paths/default.yaml`` roots every path at
it instead of ``${hydra:runtime.cwd}``: Hydra's multirun sweeper resolves ``hydra.sweep.dir``
(``${paths.log_dir}/...``) *before* it sets the HydraConfig, so ``hydra:`` interpolations fail
there ("HydraConfig was not set"). Jobs run with ``hydra.job.chdir=false``, so both agree: a
``hydra.job.chdir=true`` on the command line is refused with one line before the job
(:func:`src.utils.runtime.refuse_chdir`; the interpolations resolve inside the job, where ``${cwd:}`` would be
the run folder).

``${city_dir:...}`` (the default folder of a synthetic city) is :func:`src.data.synthetic.naming.city_dir`,
registered by ``src/__init__.py`` (the city's settings live in the data layer, above this one).

``${short_dirname:TEXT}`` is :func:`short_dirname`: a multirun job folder's override part
(``conf/hydra/default.yaml``: ``${hydra.job.num}_${short_dirname:${hydra.job.override_dirname}}``) as
it is up to :data:`DIRNAME_MAX` bytes, else cut there with a hash of the whole, so that a sweep with many
overrides does not fail on the file-name limit (255 bytes).
"""
from __future__ import annotations

import hashlib
import os

from omegaconf import OmegaConf

DIRNAME_MAX = 120  # bytes (UTF-8) of a job folder's override part


def short_dirname(text: object, limit: int = DIRNAME_MAX) -> str:
    """``text`` itself when it has at most ``limit`` bytes (UTF-8); else its first characters, ``~`` and 8 hex
    digits of the SHA-1 of the whole text, ``limit`` bytes in all (two long names that share their start get
    different folders; ``.hydra/overrides.yaml`` in the folder lists every override)."""
    text = "" if text is None else str(text)
    raw = text.encode("utf-8")
    if len(raw) <= limit:
        return text
    digest = hashlib.sha1(raw).hexdigest()[:8]
    head = raw[:max(0, limit - len(digest) - 1)].decode("utf-8", errors="ignore")
    return f"{head}~{digest}"


def register() -> None:
    if not OmegaConf.has_resolver("cwd"):
        OmegaConf.register_new_resolver("cwd", lambda: os.getcwd(), use_cache=False)
    if not OmegaConf.has_resolver("short_dirname"):
        OmegaConf.register_new_resolver("short_dirname", short_dirname, use_cache=False)
