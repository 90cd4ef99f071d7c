"""What the block-propagating filters (EKF, particle filter) share: ``step()`` as a one-step ``run()``."""
from __future__ import annotations

from typing import Iterable

import numpy as np


class BlockRunFilter:
    """Mixin: a filter whose ``run(length, heading, heading_var, lists_by_step)`` fuses a block of
    steps gets the streaming ``step(...) -> StepOutcome`` as a block of one step (same code path,
    so streaming equals batch)."""

    def step(self, length: float, heading: float, heading_var: float,
             candidate_lists: Iterable[np.ndarray] = ()):
        """Fuse one PDR step and the candidate lists observed on it (returns a ``StepOutcome``)."""
        from src.fusion.kalman import StepOutcome

        lists = list(candidate_lists)
        r = self.run(np.array([length], dtype=np.float64), np.array([heading], dtype=np.float64),
                     np.array([heading_var], dtype=np.float64), {0: lists} if lists else {})
        return StepOutcome(r["xy"][0].copy(), r["cov"][0].copy(), float(r["thresholds"][0]), bool(r["accepted"][0]),
                           r["ranks"].get(0, []))
