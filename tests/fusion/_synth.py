"""Synthetic PDR-result stand-in for the fusion tests (dataclass with the PDRResult fields used)."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class FakePDR:
    step_t: np.ndarray
    length: np.ndarray
    heading: np.ndarray
    heading_var: np.ndarray
    xy: np.ndarray


def make_pdr(lengths, headings, heading_vars, start=(0.0, 0.0), dt=0.5, t0=0.0) -> FakePDR:
    lengths = np.asarray(lengths, dtype=float)
    headings = np.asarray(headings, dtype=float)
    heading_vars = np.broadcast_to(np.asarray(heading_vars, dtype=float), lengths.shape).copy()
    steps = lengths[:, None] * np.c_[np.cos(headings), np.sin(headings)]
    xy = np.vstack([np.asarray(start, float), np.asarray(start, float) + np.cumsum(steps, axis=0)])
    step_t = t0 + dt * np.arange(1, len(lengths) + 1)
    return FakePDR(step_t, lengths, headings, heading_vars, xy)


def straight_walk(n=20, length=0.7, heading=0.0, heading_var=0.01, **kw) -> FakePDR:
    return make_pdr(np.full(n, length), np.full(n, heading), heading_var, **kw)
