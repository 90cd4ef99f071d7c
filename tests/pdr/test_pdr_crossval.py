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
    """Regression guard for the issue-10 table (python -m src.pdr.crossval nested=true)."""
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
    assert fam == "kf" and replace(PDRConfig(), **best) == PDRConfig()
    assert choose_nested_on_all(m0, names, nomdr_cands)[1] == {"mdr_mode": "band", "use_mdr": False, "beta": 0.05,
                                                                 "gyro_bias_tau_s": 20.0}
    # honest figures (nested, session 23, declination 4.0): MDR-PDR 4.42 m, PDR without MDR 3.84 m,
    # phone 4.58 m. The MDR claim does NOT hold on unseen routes without the building's axis: the inner
    # level picks a one-candidate strategy (magdip, paper) for two of the eight routes. PDR without MDR
    # beats the phone.
    assert nomdr.mean < mdr.mean < np.mean(phone)
    assert mdr.mean < np.mean(old_default)
    assert 3.6 < nomdr.mean < 4.1 and 4.1 < mdr.mean < 4.8
    assert sorted(set(mdr.family)) == ["kf", "magdip", "paper"]
    assert set(nomdr.family) == {"madgwick_no_mdr"}
    # single-level leave-one-route-out on the same fixed grid (the strategy never chosen on the
    # inner level): 3.79 m, no better than without MDR
    assert abs(crossvalidate(m, names, cands).mean - nomdr.mean) < 0.2


def _check_nested(names):
    from src.pdr.crossval import nested_splits

    routes = [route_of(n) for n in names]
    outer = nested_splits(names)
    assert len(outer) == len(set(routes))
    for route, train, test, inner in outer:
        assert {routes[i] for i in test} == {route} and route not in {routes[i] for i in train}
        assert sorted(train + test) == list(range(len(names)))
        assert len(inner) == len({routes[i] for i in train})
        for iroute, itrain, itest in inner:
            # the inner level sees only the outer training logs, and never splits a route either
            assert set(itrain) | set(itest) == set(train) and set(itrain).isdisjoint(itest)
            assert {routes[i] for i in itest} == {iroute} and iroute not in {routes[i] for i in itrain}
            assert route not in {routes[i] for i in itrain + itest}


def test_nested_split_never_splits_a_route_at_either_level():
    _check_nested(IPIN_NAMES)
    _check_nested([IPIN_NAMES[i] for i in np.random.default_rng(1).permutation(len(IPIN_NAMES))])


@pytest.mark.skipif(not MORE.is_dir(), reason="../shared/data/imu/ipin2023/more not present")
def test_nested_split_on_the_shared_files():
    _check_nested(sorted(p.name for p in MORE.glob("*.txt*")))


def test_nested_inner_level_prefers_the_family_that_generalises():
    from src.pdr.crossval import nested_crossvalidate

    names = [f"Trial{r:02d}_repetition01" for r in range(4)]
    # family "x": candidate r is perfect on route r, bad elsewhere (the training mean flatters it:
    # 6.7 on three routes); family "y": one candidate at 7 everywhere
    m = np.full((5, 4), 10.0)
    for r in range(4):
        m[r, r] = 0.0
    m[4] = 7.0
    cands = [{"a": r} for r in range(5)]
    fams = {"x": [0, 1, 2, 3], "y": [4]}
    plain = crossvalidate(m, names, cands)
    assert plain.p75.tolist() == [10.0] * 4                      # argmin of the training mean overfits
    nested = nested_crossvalidate(m, names, cands, fams)
    assert nested.family == ["y"] * 4 and nested.p75.tolist() == [7.0] * 4
    assert nested.inner["T00"] == {"x": 10.0, "y": 7.0}


def test_nested_choice_never_depends_on_the_outer_test_route():
    from src.pdr.crossval import nested_crossvalidate

    rng = np.random.default_rng(0)
    names = IPIN_NAMES
    cands = [{"mdr_mode": "kf", "mdr_kf_drift_dps": q} for q in (0.1, 0.3, 1.0)] + \
            [{"mdr_mode": "band", "beta": b} for b in (0.02, 0.05)] + [{"mdr_mode": "paper"}]
    m = rng.uniform(1.0, 6.0, (len(cands), len(names)))
    ref = nested_crossvalidate(m, names, cands)
    assert set(ref.family) <= {"band", "kf", "paper"}
    routes = [route_of(n) for n in names]
    for r in set(routes):
        cols = [i for i, x in enumerate(routes) if x == r]
        m2 = m.copy()
        m2[:, cols] = rng.uniform(0.0, 10.0, (len(cands), len(cols)))    # rewrite the left-out route's scores
        other = nested_crossvalidate(m2, names, cands)
        for i in cols:
            assert other.chosen[i] == ref.chosen[i] and other.family[i] == ref.family[i]
            assert other.p75[i] == m2[cands.index(ref.chosen[i]), i]


def test_nested_cli_bad_folder_is_one_line(tmp_path):
    import subprocess
    import sys

    from tests.conftest import REPO

    r = subprocess.run([sys.executable, "-m", "src.pdr.crossval", "nested=true", f"folder={tmp_path / 'nope'}",
                        f"hydra.run.dir={tmp_path / 'run'}"], cwd=REPO, capture_output=True, text=True, timeout=300)
    err = [line for line in r.stderr.strip().splitlines() if line.strip()]
    assert r.returncode == 2 and len(err) == 1 and "nope" in err[0]


@pytest.mark.skipif(not MORE.is_dir(), reason="../shared/data/imu/ipin2023/more not present")
def test_nested_cli_table_and_json(capsys, tmp_path):
    import json

    from src.pdr.crossval.report import nested
    from tests.conftest import compose_cfg

    out = tmp_path / "nested.json"
    cfg = compose_cfg("crossval", [f"folder={MORE}", "nested=true", "limit=2", f"out={out}"], tmp_path)
    rep = nested(cfg)
    text = capsys.readouterr().out
    assert text.count("| IPIN2023_T3_TrainingTrial") == 15 and "| **mean** |" in text
    assert np.isfinite(rep["mdr_mean"]) and np.isfinite(rep["nomdr_mean"])
    d = json.loads(out.read_text())
    assert "the same filter, MDR off p75 (m)" in text and "the paper's ablation" in text
    same = d["same_filter_mdr_off"]
    assert len(same) == 15 and all(np.isfinite(same)) and rep["same_filter_mdr_off_mean"] == pytest.approx(np.mean(same))
    # the column is the fold's own MDR choice with the magnetometer never down-weighted, recomputed here directly
    from dataclasses import replace

    from src.imu import load_recording
    from src.pdr.config import PDRConfig
    from src.pdr.evaluate import evaluate_pdr
    from src.pdr.pipeline import run_pdr

    i = 3
    rec = load_recording(sorted(MORE.glob("*.txt*"))[i])
    assert rec.name == d["names"][i]
    base = PDRConfig(heading_mode="absolute", declination_deg=cfg.declination, hde_axis_deg=cfg.hde_axis)
    cfg_off = replace(base, **{**d["MDR-PDR"]["chosen"][i], "use_mdr": False})
    assert not cfg_off.use_mdr
    assert same[i] == pytest.approx(evaluate_pdr(run_pdr(rec, cfg_off), rec)["p75_error_m"], abs=1e-9)
    for label in ("MDR-PDR", "PDR without MDR"):
        assert len(d[label]["p75"]) == 15 and all(np.isfinite(d[label]["p75"]))
        # every log of a route is scored with the same choice, made without that route
        for r in set(d["routes"]):
            idx = [i for i, x in enumerate(d["routes"]) if x == r]
            assert len({json.dumps(d[label]["chosen"][i], sort_keys=True) for i in idx}) == 1
            assert r in d[label]["inner"]


@pytest.mark.slow
@pytest.mark.skipif(not MORE.is_dir(), reason="../shared/data/imu/ipin2023/more not present")
def test_nested_figures_with_the_offline_smoother():
    """Regression guard for the smoother (python -m src.pdr.crossval nested=true grid=nested_mdr_smooth):
    nested MDR-PDR 3.52 m against 3.84 m without MDR (session 23, declination 4.0); every fold picks kf;
    the all-logs choice is the pdr=kf_smooth preset."""
    from dataclasses import replace

    from omegaconf import OmegaConf

    from src.imu import load_recording
    from src.pdr.config import PDRConfig
    from src.pdr.crossval import IPIN_DECLINATION_DEG, choose_nested_on_all, nested_crossvalidate, score_matrix

    recs = [load_recording(p) for p in sorted(MORE.glob("*.txt.xz"))]
    names = [r.name for r in recs]
    base = PDRConfig(heading_mode="absolute", declination_deg=IPIN_DECLINATION_DEG)
    cands = GRIDS["nested_mdr_smooth"]
    m = score_matrix(recs, cands, base)
    mdr = nested_crossvalidate(m, names, cands)
    nomdr = nested_crossvalidate(score_matrix(recs, GRIDS["nested_nomdr"], base), names, GRIDS["nested_nomdr"])
    assert set(mdr.family) == {"kf"} and all(c.get("mdr_kf_smooth") for c in mdr.chosen)
    assert 3.3 < mdr.mean < 3.7 and mdr.mean < 0.95 * nomdr.mean
    fam, best = choose_nested_on_all(m, names, cands)
    preset = OmegaConf.load(Path(__file__).resolve().parents[2] / "conf" / "pdr" / "kf_smooth.yaml")
    want = {k: v for k, v in OmegaConf.to_container(preset).items() if k != "defaults"}
    assert fam == "kf" and replace(PDRConfig(), **best) == replace(PDRConfig(), **want)


def test_constrained_rule_keeps_training_logs_within_max_worse_of_the_reference():
    from src.pdr.crossval import _argmin_within, nested_crossvalidate

    names = [f"Trial{r:02d}_repetition01" for r in range(4)]
    ref = np.array([[3.0, 3.0, 3.0, 3.0], [9.0, 9.0, 9.0, 9.0]])   # the reference is ITS best row: 3 m
    m = np.array([[1.0, 1.0, 1.0, 5.5],     # lowest mean, but 2.5 m worse than the reference on log 3
                  [2.0, 2.0, 2.0, 3.5],     # within 1 m everywhere
                  [0.5, 0.5, 0.5, 9.0]])
    assert _argmin_within(m, [0, 1, 2], [0, 1, 2, 3]) == 0
    assert _argmin_within(m, [0, 1, 2], [0, 1, 2, 3], ref, 1.0) == 1
    assert _argmin_within(m, [0, 1, 2], [0, 1, 2], ref, 1.0) == 2        # log 3 not in the training set
    assert _argmin_within(m, [0, 2], [0, 1, 2, 3], ref, 1.0) == 0        # none feasible: smallest worst excess
    cands = [{"mdr_mode": "kf", "i": i} for i in range(3)]
    plain = nested_crossvalidate(m, names, cands)
    cons = nested_crossvalidate(m, names, cands, ref=ref, max_worse=1.0)
    # the fold that leaves route T03 out never sees log 3: both rules pick row 2 there
    assert plain.chosen[3] == cons.chosen[3] == cands[2]
    # the other folds train on log 3: the constrained rule avoids rows 0 and 2
    assert [c["i"] for c in plain.chosen[:3]] == [0, 0, 0] and [c["i"] for c in cons.chosen[:3]] == [1, 1, 1]


def test_max_worse_config_errors_are_one_line(tmp_path):
    import subprocess
    import sys

    from tests.conftest import REPO

    for extra, word in ((["nested=true", "max_worse=-1"], "max_worse"), (["max_worse=1.0"], "nested=true")):
        r = subprocess.run([sys.executable, "-m", "src.pdr.crossval", *extra, f"folder={tmp_path / 'nope'}",
                            f"hydra.run.dir={tmp_path / 'run'}"], cwd=REPO, capture_output=True, text=True, timeout=300)
        err = [line for line in r.stderr.strip().splitlines() if line.strip()]
        assert r.returncode == 2 and len(err) == 1 and word in err[0], r.stderr


def _nested_with_hde(grid: str):
    """Nested leave-one-route-out of ``grid`` against ``nested_nomdr_hde`` on the fifteen logs, with the
    building axis of conf/crossval.yaml: ``(matrix, names, candidates, MDR result, no-MDR result)``."""
    from omegaconf import OmegaConf

    from src.imu import load_recording
    from src.pdr.config import PDRConfig
    from src.pdr.crossval import IPIN_DECLINATION_DEG, nested_crossvalidate, score_matrix

    recs = [load_recording(p) for p in sorted(MORE.glob("*.txt.xz"))]
    names = [r.name for r in recs]
    conf = OmegaConf.load(Path(__file__).resolve().parents[2] / "conf" / "crossval.yaml")
    base = PDRConfig(heading_mode="absolute", declination_deg=IPIN_DECLINATION_DEG, hde_axis_deg=float(conf.hde_axis))
    cands, nom_cands = GRIDS[grid], GRIDS["nested_nomdr_hde"]
    m = score_matrix(recs, cands, base)
    mdr = nested_crossvalidate(m, names, cands)
    nomdr = nested_crossvalidate(score_matrix(recs, nom_cands, base), names, nom_cands)
    return m, names, cands, mdr, nomdr


@pytest.mark.slow
@pytest.mark.skipif(not MORE.is_dir(), reason="../shared/data/imu/ipin2023/more not present")
def test_nested_figures_of_the_causal_filter_with_heuristic_drift_elimination():
    """python -m src.pdr.crossval nested=true grid=nested_mdr_hde (axis 21.1 deg): the causal grid with HDE on
    both sides. Session 23 (declination 4.0): MDR-PDR 2.50 m against 2.36 m without MDR (1.06x), worst log
    +5.95 m (T03 repetition 2: its fold picks 10 deg/uT, which coasts until HDE snaps a diagonal stretch), every fold kf + HDE;
    the all-logs choice is the pdr=kf_hde preset. (With the wrong declination 3.5 used until session 22:
    2.06 against 2.44 m, worst log +0.21 m: the folds' choices are that fragile.)"""
    from dataclasses import replace

    from src.pdr.config import PDRConfig
    from src.pdr.crossval import choose_nested_on_all

    m, names, cands, mdr, nomdr = _nested_with_hde("nested_mdr_hde")
    assert set(mdr.family) == {"kf+hde"}
    assert 2.2 < mdr.mean < 2.8 and 2.1 < nomdr.mean < 2.6
    worst = int(np.argmax(mdr.p75 - nomdr.p75))
    assert "Trial03_repetition02" in names[worst] and mdr.p75[worst] - nomdr.p75[worst] > 4.0
    fam, best = choose_nested_on_all(m, names, cands)
    assert fam == "kf+hde"
    assert replace(PDRConfig.preset("kf_hde"), hde_axis_deg=None) == replace(PDRConfig(), **best)


@pytest.mark.slow
@pytest.mark.skipif(not MORE.is_dir(), reason="../shared/data/imu/ipin2023/more not present")
def test_nested_figures_with_heuristic_drift_elimination():
    """python -m src.pdr.crossval nested=true grid=nested_mdr_blend_hde (axis 21.1 deg, conf/crossval.yaml):
    HDE on both sides. Session 23 (declination 4.0): MDR-PDR 2.19 m against 2.36 m without MDR (0.93x), worst
    log +0.65 m; the all-logs choice is the pdr=kf_blend_hde preset."""
    from dataclasses import replace

    from src.pdr.config import PDRConfig
    from src.pdr.crossval import choose_nested_on_all

    m, names, cands, mdr, nomdr = _nested_with_hde("nested_mdr_blend_hde")
    assert all(f.endswith("+hde") for f in mdr.family + nomdr.family)   # every fold of both sides takes HDE
    assert mdr.mean < 2.5 and mdr.mean < nomdr.mean < 2.8                # 3.31 / 3.84 m without HDE
    assert np.max(mdr.p75 - nomdr.p75) <= 1.0
    fam, best = choose_nested_on_all(m, names, cands)
    assert fam == "blend+hde"
    assert replace(PDRConfig.preset("kf_blend_hde"), hde_axis_deg=None) == replace(PDRConfig(), **best)
