"""Leave-one-route-out cross-validation: the split, the selection rule, and (slow) the real figures."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from src.pdr.crossval import GRIDS, choose_on_all, crossvalidate, loro_splits, route_of

DATA = Path(__file__).resolve().parents[2] / ".." / "shared" / "data" / "imu"
MORE = DATA / "ipin2023" / "more"

IPIN_NAMES = [f"IPIN2023_T3_TrainingTrial{t:02d}_repetition{r:02d}.txt.xz"
              for t in (1, 2, 3, 4, 22, 23, 26, 27) for r in (1, 2) if (t, r) != (1, 1)]


def test_route_parsed_from_file_names():
    assert route_of("IPIN2023_T3_TrainingTrial27_repetition02.txt.xz") == "T27"
    assert route_of("/x/IPIN2023_T3_TrainingTrial01_repetition01.txt") == "T01"
    assert route_of("site2_F4_5dd3b10f44333f00067aa751.txt.xz") == "site2_F4"
    assert route_of("aymdi-loop") == "aymdi-loop"


def _check_split(names):
    routes = [route_of(n) for n in names]
    folds = loro_splits(names)
    assert len(folds) == len(set(routes))
    seen = []
    for route, train, test in folds:
        assert set(train).isdisjoint(test) and sorted(train + test) == list(range(len(names)))
        assert {routes[i] for i in test} == {route}
        # never a repetition of the left-out route on the training side
        assert route not in {routes[i] for i in train}
        seen += test
    assert sorted(seen) == list(range(len(names)))           # every log is scored exactly once


def test_split_never_puts_two_repetitions_of_a_route_on_both_sides():
    _check_split(IPIN_NAMES)
    assert len(loro_splits(IPIN_NAMES)) == 8
    shuffled = [IPIN_NAMES[i] for i in np.random.default_rng(0).permutation(len(IPIN_NAMES))]
    _check_split(shuffled)


@pytest.mark.skipif(not MORE.is_dir(), reason="../shared/data/imu/ipin2023/more not present")
def test_split_on_the_shared_files():
    names = sorted(p.name for p in MORE.glob("*.txt*"))
    assert len(names) == 15
    _check_split(names)
    assert sorted(len(t) for _, _, t in loro_splits(names)) == [1] + [2] * 7


def test_selection_uses_only_the_other_routes():
    names = ["Trial01_repetition01", "Trial01_repetition02", "Trial02_repetition01", "Trial03_repetition01"]
    cands = [{"a": 0}, {"a": 1}]
    # candidate 0 is best on T01 only; candidate 1 everywhere else
    m = np.array([[1.0, 1.0, 9.0, 9.0],
                  [5.0, 5.0, 2.0, 2.0]])
    cv = crossvalidate(m, names, cands)
    # T01 is scored with the choice made on T02 + T03 (candidate 1), never with its own best
    assert cv.p75.tolist() == [5.0, 5.0, 9.0, 9.0]
    assert cv.chosen[0] == {"a": 1} and cv.chosen[2] == {"a": 0}
    assert choose_on_all(m, cands) == {"a": 1}


def test_grid_is_well_formed():
    from dataclasses import replace

    from src.pdr.config import PDRConfig

    defaults = PDRConfig()
    for name in GRIDS:
        for ov in GRIDS[name]:
            replace(PDRConfig(), **ov).validate()            # every candidate is a valid config
    for name in ("nested_mdr", "steps"):                     # the historic mdr / mdr_wide grids predate it
        chosen = [ov for ov in GRIDS[name] if all(getattr(defaults, k) == v for k, v in ov.items())]
        assert chosen, f"the shipped default must be one of the {name!r} grid's candidates"



@pytest.mark.slow
@pytest.mark.skipif(not MORE.is_dir(), reason="../shared/data/imu/ipin2023/more not present")
def test_cross_validated_figures_on_the_fifteen_logs():
    """Regression guard for the issue-10 table (python -m src.pdr.crossval --nested)."""
    from dataclasses import replace

    from src.imu import load_recording
    from src.pdr.config import PDRConfig
    from src.pdr.crossval import (IPIN_DECLINATION_DEG, choose_nested_on_all, nested_crossvalidate,
                                  score_matrix)
    from src.pdr.evaluate import evaluate_pdr
    from src.pdr.phone import run_phone_pdr

    recs = [load_recording(p) for p in sorted(MORE.glob("*.txt.xz"))]
    names = [r.name for r in recs]
    base = PDRConfig(heading_mode="absolute", declination_deg=IPIN_DECLINATION_DEG)
    cands, nomdr_cands = GRIDS["nested_mdr"], GRIDS["nested_nomdr"]
    m, m0 = score_matrix(recs, cands, base), score_matrix(recs, nomdr_cands, base)
    mdr, nomdr = nested_crossvalidate(m, names, cands), nested_crossvalidate(m0, names, nomdr_cands)
    phone = np.array([evaluate_pdr(run_phone_pdr(r, base), r)["p75_error_m"] for r in recs])
    old_default = score_matrix(recs, [{"mdr_mode": "band", "mdr_hold_s": 2.0, "gyro_bias_tau_s": 0.0,
                                        "step_rel_threshold": 0.0}], base)[0]
    # the shipped defaults are the nested procedure's choice on all fifteen logs
    fam, best = choose_nested_on_all(m, names, cands)
    assert fam == "kf+adapt" and replace(PDRConfig(), **best) == PDRConfig()
    assert choose_nested_on_all(m0, names, nomdr_cands)[1] == {"mdr_mode": "band", "use_mdr": False, "beta": 0.05,
                                                                 "gyro_bias_tau_s": 20.0}
    # honest figures (nested; 3.99 m vs 3.83 m when written): both beat the phone, MDR does NOT yet
    # beat PDR without MDR by the 0.8x
    assert mdr.mean < np.mean(phone) and nomdr.mean < np.mean(phone)
    assert mdr.mean < 0.65 * np.mean(old_default)
    assert mdr.mean < 4.2 and nomdr.mean < 4.0
    assert mdr.mean / nomdr.mean < 1.1
