"""How far a *right* visual fix lies from the camera: the fix std of the extended filters (``fix_std``).

A retrieved database image of the right place was taken *near* the query, not at it: in the synthetic
city the nearest database image is 4-5 m away (median), and the demo's MSGC rank-1 hits within 25 m lie a
median 5.6 m off (per-axis RMS 6.3 m on the validation queries). The simulators of the ablations draw the
right place 1 m off (``true_noise``). A filter told the wrong fix std either ignores precise fixes or lets
two imprecise ones turn its heading offset. So ``fix_std`` (conf/localize.yaml) sets the extended filters'
``fusion.obs_std`` from the VPR source itself:

=================================  ==============================================================
source                             ``fix_std: auto``
=================================  ==============================================================
``vpr=model`` (a checkpoint)       per-axis RMS of its rank-1 offsets within 25 m on the city's
                                   *validation* queries (never the test district the walks use);
                                   cached per checkpoint and database (:func:`calibrate_model`)
``vpr=oracle``                     ``vpr.noise``
``vpr=simulated``, semi-real        the simulator's ``true_noise``
``candidates=measured``            the measured retrievals' own rank-1 offsets within 25 m (the
                                   sensor model of that ablation)
real walk with photos              no validation split: ``fusion.obs_std`` as composed
=================================  ==============================================================

A number sets that std; ``null`` keeps ``fusion.obs_std`` as composed. The paper's position-only filter
(``fusion=paper``, and the GES rows of every table) keeps its own fix std: it is the paper's method. The
"PDR-VPR (PF)" row of the semi-real ablations (semi-real, ``candidates=measured``) keeps the fix std it was
chosen with (conf/fusion/pf.yaml, 1.5 m) under ``fix_std: auto`` and ``null``, whichever ``fusion=`` is composed;
a number sets it as every other extended row's (:class:`FixStd` tells the two apart).
"""
from __future__ import annotations

import dataclasses
import hashlib
import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from src.utils.errors import DataError

__all__ = ["FixStd", "fix_std_from_offsets", "calibrate_model", "resolve_fix_std", "apply_fix_std", "extended_rows_fusion",
           "vpr_image_size", "MIN_RIGHT"]

MIN_RIGHT = 10   #: fewer right rank-1 retrievals than this: too few to estimate a std (the composed one is kept)


class FixStd(float):
    """A fix std :func:`resolve_fix_std` resolved (a float): ``given`` True for ``fix_std=<m>``, False for
    ``auto``; ``composed``: the ``fusion.obs_std`` it replaced (set by :func:`apply_fix_std`). The semi-real
    ablation's particle-filter row reads them (:func:`src.localization.semireal.run_semireal`)."""

    def __new__(cls, value: float, given: bool = False, composed: float | None = None) -> "FixStd":
        self = super().__new__(cls, value)
        self.given, self.composed = bool(given), composed
        return self

    def __reduce__(self):
        return FixStd, (float(self), self.given, self.composed)


def fix_std_from_offsets(offsets: np.ndarray, radius: float = 25.0) -> tuple[float, int]:
    """Per-axis RMS (m) of the rank-1 offsets (retrieved minus true position, (Q, 2) or (Q, K, 2)) that lie
    within ``radius`` of the truth, and how many there are (NaN std when none)."""
    off = np.asarray(offsets, dtype=np.float64)
    if off.ndim == 3:
        off = off[:, 0]
    if off.ndim != 2 or off.shape[1] != 2:
        raise ValueError(f"fix_std_from_offsets: offsets must be (Q, 2) or (Q, K, 2), got {off.shape}")
    d2 = np.sum(off ** 2, axis=1)
    right = np.isfinite(d2) & (d2 <= radius * radius)
    n = int(right.sum())
    return (math.sqrt(float(d2[right].mean()) / 2.0) if n else float("nan")), n


def calibrate_model(ckpt_path: str | Path, data_root: str | Path, split: str = "val", image_size=(120, 160),
                    cache_dir: str | Path | None = None, radius: float = 25.0) -> tuple[float, int, int]:
    """``(fix std, right rank-1 retrievals, queries)`` of a checkpoint on the ``split`` queries of the
    synthetic city at ``data_root`` (:func:`fix_std_from_offsets` of
    :func:`src.localization.measured.measure_retrievals`); cached as JSON in ``cache_dir``."""
    from src.localization.measured import measure_retrievals
    from src.localization.observer import load_database

    ckpt = Path(ckpt_path)
    if not ckpt.is_file():
        raise DataError(ckpt, "checkpoint not found (ckpt_path=)")
    st = ckpt.stat()
    db = load_database(data_root, split)
    key = hashlib.sha1(f"{ckpt.resolve()}:{st.st_size}:{st.st_mtime_ns}:{db.key()}:"
                       f"{tuple(image_size) if image_size else None}:{radius}".encode()).hexdigest()[:20]
    cache = Path(cache_dir) / f"fix_std_{key}.json" if cache_dir else None
    if cache is not None and cache.is_file():
        cached = _read_cached(cache)
        if cached is not None:
            return cached
        # a truncated, empty or foreign file at the cache path: recomputed and overwritten below
    m = measure_retrievals(ckpt, data_root, k=1, image_size=image_size, cache_dir=cache_dir, split=split, database=db)
    std, n = fix_std_from_offsets(m.offsets, radius)
    if cache is not None:
        from src.utils.io import atomic_write_json

        atomic_write_json(cache, {"fix_std": std, "right": n, "queries": int(len(m.offsets)), "split": split,
                                  "ckpt": str(ckpt)})
    return std, n, int(len(m.offsets))


def _read_cached(cache: Path) -> tuple[float, int, int] | None:
    """``(fix std, right, queries)`` of a cache file of :func:`calibrate_model`; None when it cannot be
    read or parsed or lacks a field (it is then recomputed)."""
    try:
        d = json.loads(cache.read_text())
        std = d["fix_std"]   # null in the JSON when no retrieval was right (strict JSON: NaN is written as null)
        out = (float("nan") if std is None else float(std)), int(d["right"]), int(d["queries"])
    except (OSError, UnicodeDecodeError, ValueError, TypeError, KeyError):
        return None
    return out if out[1] >= 0 and out[2] >= out[1] else None


def vpr_image_size(vpr: Any) -> tuple[int, int] | None:
    """``vpr.image_size`` as the observer runs it: (H, W), or None for the native size (``null``)."""
    size = vpr.get("image_size", (120, 160))
    return tuple(size) if size else None


def resolve_fix_std(value: Any, source: str, *, vpr: dict | None = None, sim: Any = None, offsets: Any = None,
                    ckpt_path: str | None = None, data_root: str | Path | None = None,
                    cache_dir: str | Path | None = None) -> tuple[float | None, str]:
    """The fix std ``fix_std: value`` gives for a VPR ``source`` (``model | oracle | simulated | semireal |
    measured | recorded``) and a one-line note saying where it came from; ``None``: keep the composed one."""
    if value is None:
        return None, "fix std: fusion.obs_std as composed (fix_std=null)"
    if not (isinstance(value, str) and value == "auto"):
        try:
            v = float(value)
        except (TypeError, ValueError):
            raise DataError(None, f"fix_std must be auto, null or a std in metres > 0, got {value!r}") from None
        if not (v > 0 and math.isfinite(v)):
            raise DataError(None, f"fix_std must be auto, null or a std in metres > 0, got {value!r}")
        return FixStd(v, given=True), f"fix std {v:g} m (fix_std={value})"
    std, note = _resolve_auto(source, vpr=vpr, sim=sim, offsets=offsets, ckpt_path=ckpt_path, data_root=data_root,
                              cache_dir=cache_dir)
    return (None if std is None else FixStd(std)), note


def _resolve_auto(source: str, *, vpr: dict | None, sim: Any, offsets: Any, ckpt_path: str | None,
                  data_root: str | Path | None, cache_dir: str | Path | None) -> tuple[float | None, str]:
    """:func:`resolve_fix_std` for ``fix_std: auto``."""
    if source == "oracle":
        v = float((vpr or {}).get("noise", 1.0))
        return (v, f"fix std {v:g} m (auto: the oracle's noise)") if v > 0 else (None, "fix std: fusion.obs_std "
                                                                                  "as composed (oracle noise 0)")
    if source in ("simulated", "semireal"):
        v = float(sim.true_noise) if sim is not None else float(((vpr or {}).get("sim") or {}).get("true_noise", 1.0))
        if v <= 0:
            return None, "fix std: fusion.obs_std as composed (the simulator's true_noise is 0)"
        return v, f"fix std {v:g} m (auto: the simulator's true_noise)"
    if source == "measured":
        v, n = fix_std_from_offsets(offsets)
        if n < MIN_RIGHT:
            return None, f"fix std: fusion.obs_std as composed (auto: only {n} right rank-1 retrievals measured)"
        return v, f"fix std {v:.2f} m (auto: per-axis RMS of {n} measured right rank-1 offsets)"
    if source == "model":
        if not ckpt_path or data_root is None:
            raise DataError(None, "fix_std=auto with vpr=model needs ckpt_path and the city (data.root)")
        v, n, q = calibrate_model(ckpt_path, data_root, image_size=vpr_image_size(vpr or {}),
                                  cache_dir=cache_dir)
        if n < MIN_RIGHT:
            return None, (f"fix std: fusion.obs_std as composed (auto: only {n} of {q} validation queries right at "
                          "rank 1)")
        return v, f"fix std {v:.2f} m (auto: per-axis RMS of the rank-1 offsets of {n} of {q} validation queries right)"
    if source == "recorded":
        return None, "fix std: fusion.obs_std as composed (auto: a real walk has no validation split to calibrate on)"
    raise ValueError(f"resolve_fix_std: unknown source {source!r}")


def extended_rows_fusion(fusion: Any, std: float | None) -> Any:
    """The ablation's extended rows' fusion when the composed one is not an EKF (``fusion=paper`` or ``pf``):
    ``fusion=default`` with the run's fix std; None when ``fusion`` itself is an EKF (imm / ekf)."""
    if getattr(fusion, "filter", "kf") in ("imm", "ekf"):
        return None
    from src.fusion.kalman import default_config

    return apply_fix_std(default_config(), std)


def apply_fix_std(fusion: Any, std: float | None) -> Any:
    """``fusion`` with ``obs_std = std`` for the extended filters (ekf / imm / pf); the paper's position-only
    KF (``filter="kf"``) and ``std=None`` leave it as it is. A :class:`FixStd` is kept as one, with the
    composed ``obs_std`` it replaces."""
    if std is None or getattr(fusion, "filter", "kf") == "kf":
        return fusion
    if isinstance(std, FixStd):
        return dataclasses.replace(fusion, obs_std=FixStd(std, std.given, float(fusion.obs_std)))
    return dataclasses.replace(fusion, obs_std=float(std))
