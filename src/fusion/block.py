"""What the block-propagating filters (EKF, particle filter) share: ``step()`` as a one-step ``run()``."""
from __future__ import annotations

from typing import Iterable

import numpy as np


class BlockRunFilter:
    """Mixin: a filter whose ``run(length, heading, heading_var, lists_by_step)`` fuses a block of
    steps gets the streaming ``step(...) -> StepOutcome`` as a block of one step (same code path,
    so streaming equals batch)."""

    num_steps: int

    def _block_inputs(self, length, heading, heading_var) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The step arrays of a ``run()`` as float64 vectors; ``ValueError`` naming the first bad step."""
        L = np.asarray(length, dtype=np.float64).ravel()
        psi = np.asarray(heading, dtype=np.float64).ravel()
        hv = np.asarray(heading_var, dtype=np.float64).ravel()
        bad = ~(np.isfinite(L) & np.isfinite(psi) & np.isfinite(hv)) | (L < 0) | (hv < 0)
        if bad.any():
            i = int(np.argmax(bad))
            raise ValueError(f"{type(self).__name__}.step {self.num_steps + i}: bad step (length={L[i]!r}, "
                             f"heading={psi[i]!r}, heading_var={hv[i]!r})")
        return L, psi, hv

    @staticmethod
    def _block_output(m: int) -> dict:
        """The result layout of ``run()`` for ``m`` steps (``thresholds`` NaN where a filter has none)."""
        return {"xy": np.empty((m, 2)), "cov": np.empty((m, 2, 2)), "state": np.empty((m, 4)),
                "accepted": np.zeros(m, dtype=bool), "thresholds": np.full(m, np.nan), "ranks": {}}

    def step(self, length: float, heading: float, heading_var: float,
             candidate_lists: Iterable[np.ndarray] = ()):
        """Fuse one PDR step and the candidate lists observed on it (returns a ``StepOutcome``)."""
        from src.fusion.kalman import StepOutcome

        lists = list(candidate_lists)
        r = self.run(np.array([length], dtype=np.float64), np.array([heading], dtype=np.float64),
                     np.array([heading_var], dtype=np.float64), {0: lists} if lists else {})
        return StepOutcome(r["xy"][0].copy(), r["cov"][0].copy(), float(r["thresholds"][0]), bool(r["accepted"][0]),
                           r["ranks"].get(0, []))
