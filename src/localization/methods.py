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
from typing import Any, Mapping, Sequence

import numpy as np

from src.fusion.kalman import FusionConfig, Observation, fuse
from src.utils.trajectory import position_errors
from src.localization.walk import Beacon, Walk

__all__ = ["DEFAULT_FUSED", "run_methods", "error_stats", "ges_outcomes"]

#: fused methods: name -> {"base": "paper" | "fusion", **FusionConfig overrides}. ``paper`` = the
#: paper's position-only KF + GES (the composed config itself when it is one, e.g. ``fusion=paper``,
#: else :func:`src.fusion.kalman.paper_config`); ``fusion`` = the composed config (the project's
#: default filter), skipped when that is the paper's KF already.
DEFAULT_FUSED: dict[str, dict[str, Any]] = {"PDR-VPR (top1)": {"base": "paper", "mode": "top1"},
                                            "PDR-VPR (voted)": {"base": "paper", "mode": "voted"},
                                            "PDR-VPR (GES)": {"base": "paper", "mode": "ges"},
                                            "PDR-VPR (EKF)": {"base": "fusion"}}


def _paper(fusion: FusionConfig) -> FusionConfig:
    if getattr(fusion, "filter", "kf") == "kf":
        return fusion
    from src.fusion.kalman import paper_config

    return paper_config()


def _pdr_config(base: Any, walk: Walk, use_mdr: bool):
    from src.pdr.config import PDRConfig

    d = base.to_dict() if hasattr(base, "to_dict") else {k: v for k, v in dict(base or {}).items() if k != "_target_"}
    d.update(walk.pdr_overrides())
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
        over = dict(spec or {})
        base_kind = over.pop("base", "paper")
        if base_kind == "fusion" and getattr(fusion, "filter", "kf") == "kf":
            continue  # the composed config is the paper's KF: already covered by the paper methods
        cfg = dataclasses.replace(_paper(fusion) if base_kind == "paper" else fusion, **over)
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
