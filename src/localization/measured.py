"""Candidate lists drawn from the MEASURED retrievals of a trained model (semi-real ablation source).

:func:`measure_retrievals` runs a checkpoint on the city's test queries (the same images and
search as ``src.evaluate``) and keeps, per query, the offsets of its top-K retrieved database
positions from the query's true position. :class:`MeasuredCandidates` re-applies those offsets at
the observation points of a real recording (e.g. the IPIN surveyed points): real inertial errors
meet the network's real error distribution -- right places at their measured offsets, wrong places
where the network put them -- instead of hand-set probabilities. It is a drop-in ``candidates``
source of :func:`src.fusion.ablation.run_semireal` (``callable(gt_points, sim, seed) ->
(observations, true_rank)``, observation points chosen exactly as the simulator chooses them).
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from src.fusion.kalman import Observation

__all__ = ["MeasuredRetrievals", "measure_retrievals", "MeasuredCandidates"]


@dataclass
class MeasuredRetrievals:
    """Per test query: top-K offsets (Q, K, 2) in metres (retrieved minus true position)."""

    offsets: np.ndarray
    model: str = ""

    @property
    def recall_at_1(self) -> float:
        return float(np.mean(np.linalg.norm(self.offsets[:, 0], axis=1) <= 25.0))

    def save(self, path: str | Path) -> None:
        from src.utils.io import atomic_write_with

        atomic_write_with(path, lambda tmp: np.savez(open(tmp, "wb"), offsets=self.offsets, model=self.model))

    @classmethod
    def load(cls, path: str | Path) -> "MeasuredRetrievals":
        d = np.load(path)
        return cls(np.asarray(d["offsets"], dtype=np.float64), str(d["model"]))


def measure_retrievals(ckpt_path: str | Path, data_root: str | Path, k: int = 25, image_size=(120, 160),
                       cache_dir: str | Path | None = None, max_queries: int | None = None) -> MeasuredRetrievals:
    """Top-K offsets of ``ckpt_path`` on the test queries of the synthetic city at ``data_root``."""
    from src.data.images import load_image
    from src.data.sources import load_pitts
    from src.data.synthetic import UTM_OFFSET
    from src.localization.observer import ModelVPR, load_database

    root = Path(data_root)
    db = load_database(root)
    src = load_pitts(root / "datasets" / "synthetic_test.mat", root)
    q_xy = src.utm_q - np.asarray(UTM_OFFSET)
    n = len(src.q_paths) if max_queries is None else min(int(max_queries), len(src.q_paths))
    vpr = ModelVPR(ckpt_path, db, k=k, image_size=image_size, cache_dir=cache_dir)
    images = [np.asarray(load_image(p).convert("RGB")) for p in src.q_paths[:n]]
    idx = vpr.search(vpr.describe(images))
    return MeasuredRetrievals(db.xy[idx] - q_xy[:n, None, :], model=str(ckpt_path))


class MeasuredCandidates:
    """``candidates`` source of :func:`src.fusion.ablation.run_semireal` from measured retrievals.

    At each observation point ``g`` a test query is drawn at random (seeded) and its top-K list is
    ``g + offsets``; the true rank is the first candidate within ``radius`` (25 m) of ``g``.
    """

    def __init__(self, measured: MeasuredRetrievals, radius: float = 25.0):
        self.offsets = np.asarray(measured.offsets, dtype=np.float64)
        self.radius = float(radius)

    def __call__(self, gt_points: np.ndarray, sim: Any, seed: int) -> tuple[list[Observation], np.ndarray]:
        from src.fusion.ablation import _split

        gt = np.asarray(gt_points, dtype=np.float64)
        obs_idx, _ = _split(len(gt), sim)
        rng = np.random.default_rng(np.random.SeedSequence([int(seed), 2323]))
        out, ranks = [], []
        k = min(int(sim.k), self.offsets.shape[1])
        for j in obs_idx:
            off = self.offsets[int(rng.integers(len(self.offsets))), :k]
            out.append(Observation(gt[j, 1:3] + off, t=float(gt[j, 0])))
            ok = np.flatnonzero(np.linalg.norm(off, axis=1) <= self.radius)
            ranks.append(int(ok[0]) if len(ok) else -1)
        return out, np.asarray(ranks, dtype=np.int64)
