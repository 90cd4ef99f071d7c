"""Reference-position voting among the top-25 (the documented tie rule)."""
from __future__ import annotations

import numpy as np
import pytest

from src.retrieval.voting import reference_position, vote, vote_details

A, B, C = np.array([0.0, 0.0]), np.array([100.0, 0.0]), np.array([0.0, 300.0])


def test_most_frequent_location_wins_over_top1():
    cands = np.array([A, B, B + [3, 0], C, B + [0, -4], A + [1, 1]])
    assert vote(cands) == 1  # B appears 3x (within 10 m) vs A 2x; best-ranked member of B's group is rank 1
    np.testing.assert_array_equal(reference_position(cands), B)
    np.testing.assert_allclose(reference_position(cands, mode="mean"), B + [1, -4 / 3])
    d = vote_details(cands)
    assert d.support == 3 and d.members.tolist() == [1, 2, 4]


def test_tie_goes_to_best_rank():
    cands = np.array([C, B, A, B + [2, 0], A + [0, 2]])  # A and B twice each, C once
    assert vote(cands) == 1  # B's members have ranks 1,3; A's 2,4 -> B
    cands = np.array([C, A, B])  # all unique: top-1 wins
    assert vote(cands) == 0
    # explicit ranks override the input order
    assert vote(np.array([A, B]), ranks=np.array([5, 2])) == 1


def test_radius_and_top_limit():
    cands = np.array([A, A + [12, 0], A + [24, 0], B, B])
    assert vote(cands, radius=10.0) == 3            # A-group entries are 12 m apart: B (2x) wins
    assert vote(cands, radius=15.0) == 1            # A+12 sees all three A entries
    assert vote(cands, radius=0.0) == 3
    many = np.array([C] * 1 + [A] * 20 + [B] * 30)  # B only beyond rank 25 partially: 4 inside top 25
    assert vote(many) == 1 and vote_details(many).support == 20
    assert vote(many, top=60) == 21


def test_nan_candidates_ignored_and_errors():
    cands = np.array([[np.nan, np.nan], B, B])
    assert vote(cands) == 1
    with pytest.raises(ValueError):
        vote(np.full((3, 2), np.nan))
    out = [reference_position(c) for c in (np.array([A, B, B]), np.array([C, C, A]))]
    np.testing.assert_array_equal(out, [B, C])
