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


def noisy_walk_with_lists(seed=0, n=80):
    """A wandering walk and 15 top-25 candidate lists at random times (right place + 1 m noise,
    0-2 gross outliers at the top ranks): the shared case of the streaming = batch tests."""
    rng = np.random.default_rng(seed)
    pdr = make_pdr(rng.uniform(0.5, 0.9, n), np.cumsum(rng.normal(0, 0.1, n)), rng.uniform(0, 0.02, n),
                   start=(2.0, -3.0), dt=0.55, t0=10.0)
    obs = []
    for t in np.sort(rng.uniform(10.0, 10.0 + 0.55 * n + 2.0, 15)):
        i = min(int(np.searchsorted(pdr.step_t, t)), n)
        c = pdr.xy[i] + rng.normal(0, 1.0, (25, 2))
        c[: rng.integers(0, 3)] += rng.uniform(-40, 40, 2)  # some gross outliers at the top ranks
        obs.append((float(t), c))
    return pdr, obs
