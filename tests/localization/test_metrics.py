"""Localisation metrics on hand-computed cases."""
from __future__ import annotations

import numpy as np
import pytest

from src.localization.metrics import cdf_at, empirical_cdf, percentile, summarize
from src.utils.trajectory import interpolate_trajectory, position_errors


def test_interpolation_and_errors_by_hand():
    t = np.array([0.0, 1.0, 3.0])
    xy = np.array([[0.0, 0.0], [2.0, 0.0], [2.0, 4.0]])
    np.testing.assert_allclose(interpolate_trajectory(t, xy, [0.5, 2.0, 3.0]), [[1.0, 0.0], [2.0, 2.0], [2.0, 4.0]])
    np.testing.assert_allclose(interpolate_trajectory(t, xy, 2.5), [2.0, 3.0])
    np.testing.assert_allclose(interpolate_trajectory(t, xy, [-1.0, 9.0]), [[0.0, 0.0], [2.0, 4.0]])  # clamped
    e = position_errors(t, xy, [0.5, 2.0], [[1.0, 3.0], [5.0, 6.0]])
    np.testing.assert_allclose(e, [3.0, 5.0])


def test_percentile_75_by_hand():
    # sorted 1,2,3,4,10: index 0.75*4 = 3 -> 4 ; for 1..4: index 2.25 -> 3 + 0.25*(4-3) = 3.25
    assert percentile([10, 1, 3, 2, 4]) == pytest.approx(4.0)
    assert percentile([4, 3, 2, 1]) == pytest.approx(3.25)
    assert percentile([7.0]) == 7.0
    with pytest.raises(ValueError):
        percentile([])


def test_empirical_cdf_by_hand():
    x, f = empirical_cdf([3.0, 1.0, 2.0, 2.0])
    np.testing.assert_allclose(x, [1, 2, 2, 3])
    np.testing.assert_allclose(f, [0.25, 0.5, 0.75, 1.0])
    assert cdf_at([3.0, 1.0, 2.0, 2.0], 2.0) == 0.75
    assert cdf_at([3.0, 1.0, 2.0, 2.0], 0.5) == 0.0
    np.testing.assert_allclose(cdf_at([1, 2, 3, 4], [1.5, 4.0]), [0.25, 1.0])


def test_summarize_and_bad_input():
    s = summarize([3.0, 4.0])
    assert s["n"] == 2 and s["mean"] == 3.5 and s["rmse"] == pytest.approx(np.sqrt(12.5)) and s["max"] == 4.0
    assert s["p75"] == pytest.approx(3.75)
    with pytest.raises(ValueError, match="non-decreasing"):
        interpolate_trajectory([0.0, 2.0, 1.0], np.zeros((3, 2)), 0.5)
    with pytest.raises(ValueError, match="ground-truth"):
        position_errors([0.0, 1.0], np.zeros((2, 2)), [0.5, 0.6], np.zeros((3, 2)))


def test_cdf_at_rejects_non_finite_errors():
    with pytest.raises(ValueError, match="non-finite"):
        cdf_at([1.0, 2.0, float("nan")], 5.0)


def test_percentile_and_summarize_reject_non_finite_errors():
    """A NaN error (a bad truth point, a lost track) was a table of nan; now an error."""
    for bad in ([1.0, float("nan"), 3.0], [1.0, float("inf")]):
        with pytest.raises(ValueError, match="percentile: 1 non-finite errors"):
            percentile(bad)
        with pytest.raises(ValueError, match="summarize: 1 non-finite errors"):
            summarize(bad)


def test_simulated_observer_wrong_places_lie_beyond_the_recall_radius():
    """vpr=simulated: a wrong rank 1 is never a neighbouring database image within 25 m (which would be
    right by the recall definition), and an uncovered beacon gets neither the right place nor near misses."""
    from src.localization.observer import SimulatedVPR
    from src.localization.semireal import SimConfig
    from src.localization.walk import Beacon

    gx, gy = np.meshgrid(np.arange(0.0, 400.0, 8.0), np.arange(0.0, 400.0, 40.0))   # streets of db images
    places = np.c_[gx.ravel(), gy.ravel()]
    rng = np.random.default_rng(0)
    mk = lambda i, covered: Beacon(0.0, places[rng.integers(len(places))] + rng.normal(0, 2.0, 2), 0.0, 0.0, 1.6,
                                   "day", i, covered)
    covered = [mk(i, True) for i in range(300)]
    for p in (0.0, 0.7):
        lists = SimulatedVPR(SimConfig(p=p), places, seed=1)(covered)
        r1 = np.mean([np.linalg.norm(c[0] - b.xy) <= 25.0 for b, c in zip(covered, lists)])
        assert abs(r1 - p) < 0.07, (p, r1)
    uncovered = [mk(i, False) for i in range(300)]
    lists = SimulatedVPR(SimConfig(p=0.7), places, seed=1)(uncovered)
    d = np.array([np.linalg.norm(c - b.xy, axis=1).min() for b, c in zip(uncovered, lists)])
    assert d.min() > 25.0
