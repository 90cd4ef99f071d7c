"""The paper's methods on one walk, all through ``src.pdr.run_pdr`` and ``src.fusion.kalman.fuse``.

* ``PDR``: PDR without magnetic disturbance rejection (``use_mdr=False``), no vision;
* ``MDR-PDR``: with MDR, no vision;
* the fused methods (by default ``PDR-VPR (top1)``, ``PDR-VPR (voted)``, ``PDR-VPR (GES)``):
  MDR-PDR fused with the beacons' candidate lists, each with its overrides of the composed
  :class:`~src.fusion.kalman.FusionConfig` (``fusion=`` picks the filter, e.g. ``fusion=paper``).

Errors are taken at every true step (the walker's step times) and at the checkpoints.
"""
from __future__ import annotations

import dataclasses
import sys
from typing import Any, Mapping, Sequence

import numpy as np

from src.fusion.kalman import FusionConfig, Observation, fuse
from src.utils.trajectory import position_errors
from src.localization.walk import Beacon, Walk

__all__ = ["DEFAULT_FUSED", "METHOD_BASES", "method_config", "check_methods", "walk_pdr_settings", "note_both_tracks",
           "run_methods", "error_stats", "ges_outcomes"]

#: fused methods: name -> {"base": "paper" | "fusion", **FusionConfig overrides}. ``paper`` = the
#: paper's position-only KF + GES (the composed config itself when it is one, e.g. ``fusion=paper``,
#: else :func:`src.fusion.kalman.paper_config`); ``fusion`` = the composed config (the project's
#: default filter), skipped when that is the paper's KF already.
DEFAULT_FUSED: dict[str, dict[str, Any]] = {"PDR-VPR (top1)": {"base": "paper", "mode": "top1"},
                                            "PDR-VPR (voted)": {"base": "paper", "mode": "voted"},
                                            "PDR-VPR (GES)": {"base": "paper", "mode": "ges"},
                                            "PDR-VPR (EKF)": {"base": "fusion"}}


#: the ``base`` values of a fused method
METHOD_BASES = ("paper", "fusion")


def _paper(fusion: FusionConfig) -> FusionConfig:
    if getattr(fusion, "filter", "kf") == "kf":
        return fusion
    from src.fusion.kalman import paper_config

    return paper_config()


def method_config(fusion: Any, spec: Mapping[str, Any] | None, name: str | None = None) -> Any:
    """The FusionConfig of one fused method: ``base: paper`` = the paper's position-only KF + GES (the
    composed config when it is one, else :func:`src.fusion.kalman.paper_config`), ``base: fusion`` = the
    composed config (None, skipped, when that is the paper's KF already), with the other keys of ``spec``
    as overrides. A base other than those, a spec that is not a mapping or an override that is not a
    FusionConfig field: :class:`DataError` naming ``methods.<name>``."""
    from src.utils.errors import DataError

    key = "methods" if name is None else f"methods.{name}"
    if spec is not None and not isinstance(spec, Mapping):
        raise DataError(None, f"{key} must be a mapping {{base: paper | fusion, <FusionConfig overrides>}}, "
                              f"got {spec!r}")
    over = dict(spec or {})
    kind = over.pop("base", "paper")
    if kind not in METHOD_BASES:
        raise DataError(None, f"{key}: base must be 'paper' or 'fusion', got {kind!r}")
    is_kf = getattr(fusion, "filter", "kf") == "kf"
    if kind == "fusion" and is_kf:
        return None  # the composed config is the paper's KF: already covered by the paper methods
    base = fusion if kind == "fusion" else _paper(fusion)
    if dataclasses.is_dataclass(base):
        known = {f.name for f in dataclasses.fields(base)}
        unknown = sorted(set(over) - known)
        if unknown:
            raise DataError(None, f"{key}: {unknown[0]!r} is not a FusionConfig setting")
    try:
        return dataclasses.replace(base, **over)
    except (TypeError, ValueError) as exc:
        raise DataError(None, f"{key}: {exc}".splitlines()[0]) from None


def check_methods(fusion: Any, fused: Mapping[str, Mapping[str, Any]] | None) -> None:
    """Validate every fused method up front (:func:`method_config`)."""
    from src.utils.errors import DataError

    if fused is None:
        return
    if not isinstance(fused, Mapping):
        raise DataError(None, f"methods must be a mapping name -> {{base: paper | fusion, ...}}, got {fused!r}")
    for name, spec in fused.items():
        method_config(fusion, spec, str(name))


def _same(a: Any, b: Any) -> bool:
    try:
        if isinstance(b, (list, tuple)):
            return len(a) == len(b) and bool(np.allclose(np.asarray(a, dtype=np.float64), np.asarray(b, float)))
        if isinstance(b, float):
            return not isinstance(a, bool) and abs(float(a) - b) <= 1e-9
    except (TypeError, ValueError):
        return False
    return a == b


#: one line on stderr when the composed ``pdr.use_mdr`` is false (:func:`note_both_tracks`)
BOTH_TRACKS_NOTE = ("note: pdr.use_mdr=false changes nothing in src.localize / src.fusion: they always run both PDR "
                    "tracks (rows PDR and MDR-PDR) and fuse the MDR-PDR; ext_base=PDR (semi-real ablation, "
                    "recording=...) makes the extended filters fuse the track without MDR")


def note_both_tracks(pdr: Any) -> str | None:
    """Print :data:`BOTH_TRACKS_NOTE` on stderr (and return it) when ``pdr`` (PDRConfig or its mapping)
    sets ``use_mdr`` false: the localisation apps run :func:`src.pdr.pipeline.run_pdr_pair` (both tracks, each
    with its own ``use_mdr``), so the setting would otherwise be ignored without a word. None otherwise."""
    use = pdr.get("use_mdr", True) if isinstance(pdr, Mapping) else getattr(pdr, "use_mdr", True)
    if use is not False:
        return None
    print(BOTH_TRACKS_NOTE, file=sys.stderr)
    return BOTH_TRACKS_NOTE


def walk_pdr_settings(base: Any, walk_overrides: Mapping[str, Any]) -> dict[str, Any]:
    """``base`` (PDRConfig or its mapping) with the settings the walk's simulated phone defines
    (``walk_overrides``: forward axis, declination, heading mode). A value the user set to something
    other than the walk's (i.e. not PDRConfig's default) is a :class:`DataError` naming ``pdr.<key>``.
    ``use_mdr`` false: one note on stderr (:func:`note_both_tracks`; every walk runs both tracks)."""
    d = _walk_settings(base, walk_overrides)
    note_both_tracks(base)
    return d


def _walk_settings(base: Any, walk_overrides: Mapping[str, Any]) -> dict[str, Any]:
    from src.pdr.config import PDRConfig
    from src.utils.errors import DataError

    d = base.to_dict() if hasattr(base, "to_dict") else {k: v for k, v in dict(base or {}).items() if k != "_target_"}
    defaults = {f.name: f.default for f in dataclasses.fields(PDRConfig)}
    for key, need in walk_overrides.items():
        if key not in d or _same(d[key], need) or _same(d[key], defaults.get(key)):
            continue
        hint = " (set walk.declination_deg to change the walk's field)" if key == "declination_deg" else ""
        raise DataError(None, f"pdr.{key}={d[key]!r}: the simulated walk's phone defines it as {need!r}; "
                              f"leave pdr.{key} unset (or give the walk's value){hint}")
    d.update(walk_overrides)
    return d


def _pdr_config(base: Any, walk: Walk, use_mdr: bool):
    from src.pdr.config import PDRConfig

    d = _walk_settings(base, walk.pdr_overrides())   # (the use_mdr note: once, up front, walk_pdr_settings)
    d["use_mdr"] = use_mdr
    return PDRConfig.from_dict(d)


def run_methods(walk: Walk, candidates: Sequence[np.ndarray], pdr: Any, fusion: FusionConfig,
                fused: Mapping[str, Mapping[str, Any]] | None = None) -> dict[str, dict[str, Any]]:
    """Trajectories of every method: ``{name: {"t", "xy", "fusion" (FusionResult or None)}}``.

    ``candidates[j]`` is the ranked (K, 2) list of ``walk.beacons[j]``; observations are keyed by
    the beacon time (applied at the next PDR step).
    """
    from src.pdr.pipeline import run_pdr

    out: dict[str, dict[str, Any]] = {}
    res = {}
    for name, mdr in (("PDR", False), ("MDR-PDR", True)):
        r = run_pdr(walk.recording, _pdr_config(pdr, walk, mdr))
        res[name] = r
        out[name] = {"t": np.concatenate([[r.start_t], r.step_t]), "xy": r.xy, "fusion": None, "pdr": r}
    obs = [Observation(np.asarray(c, dtype=np.float64), t=float(b.t)) for b, c in zip(walk.beacons, candidates)]
    base = res["MDR-PDR"]
    for name, spec in (fused if fused is not None else DEFAULT_FUSED).items():
        cfg = method_config(fusion, spec, str(name))
        if cfg is None:
            continue  # the composed config is the paper's KF: already covered by the paper methods
        fr = fuse(base, obs, cfg, start_t=float(base.start_t), alt=res["PDR"])
        out[name] = {"t": fr.t, "xy": fr.xy, "fusion": fr, "pdr": None}
    return out


def error_stats(walk: Walk, traj: Mapping[str, Any]) -> dict[str, Any]:
    """Errors of one trajectory at every true step and at the checkpoints, with p50/p75/p95."""
    e_step = position_errors(traj["t"], traj["xy"], walk.step_t, walk.step_xy)
    gt = walk.recording.gt_points
    e_cp = position_errors(traj["t"], traj["xy"], gt[1:, 0], gt[1:, 1:3])
    q = (50, 75, 95)
    return {"steps": {f"p{p}": float(v) for p, v in zip(q, np.percentile(e_step, q))},
            "checkpoints": {f"p{p}": float(v) for p, v in zip(q, np.percentile(e_cp, q))},
            "errors_steps": e_step, "errors_checkpoints": e_cp}


def ges_outcomes(beacons: Sequence[Beacon], candidates: Sequence[np.ndarray], fr: Any, radius: float = 25.0
                 ) -> dict[str, int]:
    """GES decisions: accepted (right = the used candidate within ``radius`` of the truth) and
    rejected (right = rank 1 was wrong, i.e. farther than ``radius``)."""
    acc = acc_ok = rej = rej_ok = 0
    for b, c, r, s in zip(beacons, candidates, fr.used_rank, fr.obs_step):
        if s < 0:
            continue
        if r >= 0:
            acc += 1
            acc_ok += int(np.linalg.norm(c[r] - b.xy) <= radius)
        else:
            rej += 1
            rej_ok += int(np.linalg.norm(c[0] - b.xy) > radius)
    return {"accepted": acc, "accepted_right": acc_ok, "rejected": rej, "rejected_right": rej_ok}
