"""The kernel's atan2 and polynomial sin / cos (src/pdr/fastmath.py) against numpy, to a few ulp."""
from __future__ import annotations

import math

import numba as nb
import numpy as np

from src.pdr.fastmath import atan2, sincos_half_turn


@nb.njit(cache=False)
def _atan2_all(y, x, out):  # pragma: no cover - numba
    for i in range(y.shape[0]):
        out[i] = atan2(y[i], x[i])


@nb.njit(cache=False)
def _sincos_all(x, s, c):  # pragma: no cover - numba
    for i in range(x.shape[0]):
        s[i], c[i] = sincos_half_turn(x[i])


def test_atan2_matches_numpy_over_every_octant_and_scale():
    rng = np.random.default_rng(0)
    n = 200_000
    y = rng.normal(size=n) * 10.0 ** rng.uniform(-6, 6, n)
    x = rng.normal(size=n) * 10.0 ** rng.uniform(-6, 6, n)
    # octant boundaries and the reduction switch (|y|/|x| = 0.66) exactly
    y = np.r_[y, 0.0, 0.0, -0.0, 1.0, -1.0, 1.0, 0.66, -0.66, 1.0, 1e-300]
    x = np.r_[x, 1.0, -1.0, -1.0, 0.0, 0.0, 1.0, 1.0, -1.0, -1.0, 1.0]
    out = np.empty_like(y)
    _atan2_all(y, x, out)
    ref = np.arctan2(y, x)
    assert np.abs(out - ref).max() <= 4 * np.spacing(np.pi)
    assert np.array_equal(np.signbit(out[ref == 0]), np.signbit(ref[ref == 0]))
    out1 = np.empty(1)
    _atan2_all(np.array([np.nan]), np.array([1.0]), out1)
    assert np.isnan(out1[0])


def test_sincos_matches_numpy_on_the_half_turn_and_beyond():
    rng = np.random.default_rng(1)
    x = np.r_[rng.uniform(-math.pi / 2, math.pi / 2, 100_000), -math.pi / 2, 0.0, math.pi / 2, 2.0, -7.0]
    sn, cs = np.empty_like(x), np.empty_like(x)
    _sincos_all(x, sn, cs)
    assert np.abs(sn - np.sin(x)).max() <= 4 * np.spacing(1.0)
    assert np.abs(cs - np.cos(x)).max() <= 4 * np.spacing(1.0)
