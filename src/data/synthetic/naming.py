"""Folder names of synthetic cities: the ``${city_dir:BASE,NAME,SEED,OVERRIDES}`` resolver.

The default folder of a synthetic city:
``BASE/NAME_seedSEED`` for the preset as shipped, ``BASE/NAME_seedSEED_<hash>`` once ``OVERRIDES``
(``data.overrides``) changes it (8 hex digits of the SHA-256 of the canonical JSON of the knobs that
then differ from the preset, so ``800`` and ``800.0``, or an override equal to the preset's value,
name the same folder as the city they make). Cities with
different settings therefore live side by side: a run with extra overrides (e.g. the README's
``experiment=demo +data.overrides.queries_train=800`` probes) no longer replaces the default city
that ``make demo``, ``src.evaluate`` and ``src.localize`` share (each replacement threw away ~30 s
of rendering and every cached descriptor).
"""
from __future__ import annotations

import hashlib
import json
from typing import Any

from omegaconf import DictConfig, ListConfig, OmegaConf

from .config import RUNTIME_KEYS, make_config, preset_config, preset_names


def city_dir(base: Any, name: Any, seed: Any, overrides: Any = None) -> str:
    """``BASE/NAME_seedSEED``, or ``BASE/NAME_seedSEED_<8 hex>`` when ``overrides`` change the city.

    The hash is of the settings that differ from the preset once the overrides are applied the
    way the city applies them (:func:`src.data.synthetic.config.make_config`: ``800.0`` is the
    integer knob ``800``, a value equal to the preset's changes nothing), so one city has one
    folder. The preset is ``NAME`` or, for a prefixed name (``paper_small``), the preset it ends
    with. Overrides the city rejects (an unknown key, a bad value) are hashed as given; generating
    that city then reports the error.
    """
    if isinstance(overrides, (DictConfig, ListConfig)):
        overrides = OmegaConf.to_container(overrides, resolve=True)
    folder = f"{name}_seed{seed}"
    if overrides:
        diff = _settings_changed(str(name), seed, overrides)
        if diff is None:
            diff = overrides
        if diff:
            blob = json.dumps(diff, sort_keys=True, separators=(",", ":"), default=str)
            folder += "_" + hashlib.sha256(blob.encode()).hexdigest()[:8]
    return f"{base}/{folder}"


def _settings_changed(name: str, seed: Any, overrides: Any) -> dict[str, Any] | None:
    """The knobs whose value ``overrides`` changes from preset ``name``'s (canonical); None if not a city's."""
    names = preset_names()
    preset = name if name in names else next(
        (p for p in sorted(names, key=len, reverse=True) if name.endswith("_" + p)), None)
    if preset is None or not isinstance(overrides, dict):
        return None
    try:
        cfg = make_config(preset, seed, overrides)
    except Exception:   # any value the city rejects: hashed as given, the city's generation names it
        return None
    base = preset_config(preset)
    return {k: v for k, v in cfg.items() if k in base and k not in RUNTIME_KEYS and v != base[k]}


def expand_data_root(data: Any) -> str | None:
    """Expand a leading ``~`` of ``data.root`` (a composed ``data`` node) once, in the node itself, so that every
    later reader -- the city's ``prepare``, the split loaders, the run's record -- sees the same folder
    (``data.root='~/city'`` is ``$HOME/city`` everywhere, never a folder literally named ``~``). Returns the
    (expanded) root, or None when the node has none or it cannot be resolved yet (left as it is: its reader
    reports that). A plain mapping or another object is read, not changed."""
    import os

    from omegaconf import open_dict, read_write
    from omegaconf.errors import OmegaConfBaseException

    try:
        root = data.get("root") if hasattr(data, "get") else getattr(data, "root", None)
    except OmegaConfBaseException:   # an interpolation that does not resolve: its reader's error, as before
        return None
    if root is None:
        return None
    root = str(root)
    expanded = os.path.expanduser(root)
    if expanded != root and isinstance(data, DictConfig):
        with read_write(data), open_dict(data):
            data.root = expanded
    return expanded
