"""Heuristic drift elimination (src/pdr/hde.py): corrects a drifting heading on axis-aligned legs,
leaves turns and diagonals alone, estimates the axis itself, batch = streaming."""
from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from src.pdr.config import PDRConfig
from src.pdr.hde import DriftEliminator, axis_of_points, drift_eliminated
from src.pdr.online import StreamingPDR
from src.pdr.pipeline import run_pdr
from tests.pdr.synthetic_walk import synthetic_walk
from tests.pdr.test_pdr_streaming import _batch_table, _feed, _stream_table

AXIS = 20.0  # deg CCW from east


def _rectangle_walk(drift_deg_per_step: float, legs: int = 12, steps_per_leg: int = 30, seed: int = 0):
    """True headings: legs along AXIS + k * 90 deg (left turns); measured = true + linear drift + noise."""
    rng = np.random.default_rng(seed)
    true = np.concatenate([np.full(steps_per_leg, math.radians(AXIS + 90.0 * (k % 4))) for k in range(legs)])
    n = true.size
    meas = true + math.radians(drift_deg_per_step) * np.arange(n) + math.radians(1.0) * rng.standard_normal(n)
    return true, (meas + math.pi) % (2 * math.pi) - math.pi, np.full(n, 0.7)


def _err_deg(a, b):
    return np.degrees(np.abs((a - b + math.pi) % (2 * math.pi) - math.pi))


@pytest.mark.parametrize("axis", [AXIS, AXIS + 90.0, AXIS - 270.0, None])
def test_drift_on_axis_aligned_legs_is_removed(axis):
    # 0.1 deg a step: 36 deg off by the end without HDE
    true, meas, length = _rectangle_walk(0.1)
    cfg = PDRConfig(hde=True, hde_axis_deg=axis, hde_gain=0.2, hde_snap_deg=15.0)
    out = DriftEliminator(cfg)(meas, length)
    raw_err, hde_err = _err_deg(meas, true), _err_deg(out, true)
    assert raw_err[-30:].mean() > 30.0
    # any of the axis's four directions; estimated on the way (None) the axis takes in some of the drift
    bound = 3.0 if axis is not None else 6.0
    assert hde_err[-30:].mean() < bound + 1.0
    assert np.median(hde_err) < bound


def test_turns_and_diagonal_legs_are_left_alone():
    rng = np.random.default_rng(1)
    # a 45 deg diagonal leg (25 deg from either axis: outside the 15 deg snap band), then a slow curve
    diag = np.full(40, math.radians(AXIS + 45.0)) + math.radians(0.5) * rng.standard_normal(40)
    curve = math.radians(AXIS + 45.0) + np.cumsum(np.full(40, math.radians(6.0)))
    h = (np.concatenate([diag, curve]) + math.pi) % (2 * math.pi) - math.pi
    out = DriftEliminator(PDRConfig(hde=True, hde_axis_deg=AXIS))(h, np.full(h.size, 0.7))
    assert np.max(_err_deg(out, h)) < 1e-9


def test_batches_give_the_same_floats_as_one_call():
    _, meas, length = _rectangle_walk(0.1, seed=3)
    cfg = PDRConfig(hde=True)
    one = DriftEliminator(cfg)(meas, length)
    d = DriftEliminator(cfg)
    cuts = [0, 1, 7, 8, 50, 123, 200, meas.size]
    parts = np.concatenate([d(meas[a:b], length[a:b]) for a, b in zip(cuts[:-1], cuts[1:])])
    assert np.array_equal(one, parts)
    assert d.correction != 0.0


def test_axis_of_points_of_a_rotated_rectangle():
    c, s = math.cos(math.radians(AXIS)), math.sin(math.radians(AXIS))
    rect = np.array([[0, 0], [40, 0], [40, 15], [0, 15], [0, 0]], float) @ np.array([[c, s], [-s, c]])
    axis, coherence = axis_of_points(rect)
    assert axis == pytest.approx(AXIS, abs=1e-9)
    assert coherence == pytest.approx(1.0)
    r = 10.0 / math.sqrt(2.0)
    diag = np.array([[0, 0], [10, 0], [10 + r, r]], float)   # 0 and 45 deg, equally long: no axis fits both
    assert axis_of_points(diag)[1] == pytest.approx(0.0, abs=1e-9)
    with pytest.raises(ValueError, match="two distinct points"):
        axis_of_points(np.zeros((3, 2)))


@pytest.fixture(scope="module")
def walk():
    return synthetic_walk(duration_s=60.0, psi0=0.3, yaw_rate=0.0, disturbance=(20.0, 35.0, (5.0, 20.0, 8.0)),
                          noise={"acc": 0.3, "gyr": 0.01, "mag": 0.5}, seed=7)


def test_run_pdr_with_hde_equals_streaming_and_the_post_pass(walk):
    cfg = PDRConfig(heading_mode="absolute", declination_deg=3.5, hde=True, hde_axis_deg=math.degrees(0.3) + 4.0,
                    hde_gain=0.5)
    res = run_pdr(walk, cfg)
    plain = run_pdr(walk, replace(cfg, hde=False))
    assert res.n_steps > 60
    # HDE moved the headings (the axis is 4 deg off the walk's), positions follow the corrected headings
    assert np.max(np.abs(res.heading - plain.heading)) > math.radians(1.0)
    step = res.xy[1:] - res.xy[:-1]
    assert np.allclose(np.arctan2(step[:, 1], step[:, 0]), res.heading)
    post = drift_eliminated(plain, cfg)
    assert np.array_equal(post.heading, res.heading) and np.array_equal(post.xy, res.xy)
    rng = np.random.default_rng(0)
    steps = _feed(StreamingPDR(cfg, walk.fs), walk, list(rng.integers(1, 400, size=40)))
    assert np.array_equal(_stream_table(steps), _batch_table(res))


@pytest.mark.parametrize("kw, msg", [({"hde": 1}, "hde must be true or false"),
                                     ({"hde_gain": 1.5}, "hde_gain must be in"),
                                     ({"hde_gain": 0.0}, "hde_gain must be > 0"),
                                     ({"hde_window": 0}, "hde_window must be a whole number"),
                                     ({"hde_window": 2.5}, "hde_window must be a whole number"),
                                     ({"hde_axis_deg": float("nan")}, "hde_axis_deg must be degrees"),
                                     ({"hde_snap_deg": -1.0}, "hde_snap_deg must be > 0"),
                                     ({"hde_min_length_m": -1.0}, "hde_min_length_m must be >= 0")])
def test_config_errors(kw, msg):
    with pytest.raises(ValueError, match=msg):
        PDRConfig(**kw)
