"""Review 7: the PDR is scored at the ground-truth points after the start (never at the start point, whose
error is 0 by construction), like the walk metric and the ILC baseline; a negative learned magnetic dip
(an iOS-convention accelerometer, or a southern-hemisphere site) is a warning."""
from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from src.localization.methods import error_stats
from src.pdr.crossval import require_ground_truth, score_matrix
from src.pdr.evaluate import evaluate_pdr, point_errors
from src.pdr.pipeline import PDRConfig, run_pdr
from src.utils.errors import DataError
from tests.pdr.synthetic_walk import synthetic_walk

from tests.conftest import load_benchmark

REPO = Path(__file__).resolve().parents[2]

#: surveyed points [t, east, north] of a 20 s walk east at ~1 m/s, the first one the start
GT = np.array([[2.0, 0.0, 0.0], [7.0, 5.5, 0.3], [12.0, 10.2, -0.4], [17.0, 15.9, 0.8], [19.5, 18.0, 0.0]])


@pytest.fixture(scope="module")
def walk():
    return replace(synthetic_walk(duration_s=20.0, psi0=0.0, noise={"acc": 0.05, "gyr": 0.002, "mag": 0.3}),
                   gt_points=GT)


def test_the_start_point_is_not_scored(walk):
    res = run_pdr(walk, PDRConfig(heading_mode="initial", initial_heading=0.0))
    assert res.start_t == GT[0, 0] and np.array_equal(res.xy[0], GT[0, 1:3])
    ev = evaluate_pdr(res, walk)
    e = np.linalg.norm(res.position_at(GT[1:, 0]) - GT[1:, 1:3], axis=1)   # the points after the start
    assert len(ev["point_errors_m"]) == len(GT) - 1 == 4
    np.testing.assert_allclose(ev["point_errors_m"], e, rtol=0, atol=1e-12)
    np.testing.assert_allclose(point_errors(res, GT), e, rtol=0, atol=1e-12)
    assert min(ev["point_errors_m"]) > 0.0
    assert ev["p75_error_m"] == pytest.approx(np.percentile(e, 75), abs=1e-12)
    assert ev["mean_error_m"] == pytest.approx(np.mean(e), abs=1e-12)
    assert ev["max_error_m"] == pytest.approx(np.max(e), abs=1e-12)


def test_one_definition_with_the_walk_metric(walk):
    """src.localization.methods.error_stats scores its checkpoints at gt[1:]: the same figures."""
    res = run_pdr(walk, PDRConfig(heading_mode="initial", initial_heading=0.0))
    ev = evaluate_pdr(res, walk)
    traj = {"t": np.concatenate([[res.start_t], res.step_t]), "xy": res.xy}
    fake_walk = SimpleNamespace(recording=walk, step_t=res.step_t, step_xy=res.xy[1:])
    cp = error_stats(fake_walk, traj)
    np.testing.assert_allclose(cp["errors_checkpoints"], ev["point_errors_m"], rtol=0, atol=1e-12)
    assert cp["checkpoints"]["p75"] == pytest.approx(ev["p75_error_m"], abs=1e-12)


def test_a_single_point_is_the_start_only_nothing_to_score(walk):
    one = replace(walk, gt_points=GT[:1])
    res = run_pdr(one, PDRConfig(heading_mode="initial"))
    ev = evaluate_pdr(res, one)
    assert point_errors(res, one.gt_points).shape == (0,)
    assert not {"point_errors_m", "p75_error_m", "mean_error_m", "max_error_m"} & set(ev)
    assert ev["distance_between_gt_m"] == 0.0
    # the cross-validation reads evaluate_pdr's p75: a log with only its start point is a one-line error
    one.source = "/logs/one_point.txt"
    msg = r"^/logs/one_point.txt: only 1 ground-truth point \(POSI / waypoints\), the start: no point after it to score$"
    with pytest.raises(DataError, match=msg):
        require_ground_truth([walk, one])
    with pytest.raises(DataError, match=msg):
        score_matrix([one], [{}], PDRConfig(heading_mode="initial"))


def _ilc_baseline(monkeypatch):
    return load_benchmark("ilc_baseline.py", monkeypatch)


def test_ilc_baseline_scores_the_waypoints_after_the_first(monkeypatch):
    b = _ilc_baseline(monkeypatch)
    # a track standing still at waypoint 0; waypoints 1..3 at 1, 2, 3 m: p75 of (1, 2, 3) = 2.5 (with the
    # start's 0 it was p75 of (0, 1, 2, 3) = 2.25)
    way_t = np.array([0.0, 1.0, 2.0, 3.0])
    way_xy = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 2.0], [-3.0, 0.0]])
    t_steps = np.array([0.5, 1.5, 2.5])
    xy = np.zeros((4, 2))
    assert b.p75_at_waypoints(t_steps, xy, way_t, way_xy) == pytest.approx(2.5, abs=1e-12)


# --- an accelerometer reading -g up (iOS CoreMotion) -----------------------------------------------------------

DIP_WARNING = ("the magnetic dip is negative ({:.1f} deg): the accelerometer sign may be flipped (iOS convention), "
               "or the site is in the southern hemisphere")


def test_negated_accelerometer_warns_about_the_negative_dip():
    w = synthetic_walk(duration_s=20.0, yaw_rate=0.05, noise={"acc": 0.05, "gyr": 0.002, "mag": 0.3})
    assert run_pdr(w, PDRConfig()).meta["warnings"] == []
    ios = replace(w, acc=-w.acc)
    res = run_pdr(ios, PDRConfig())
    assert res.mdr_reference.i_ref < 0
    assert res.meta["warnings"] == ["synthetic: " + DIP_WARNING.format(np.degrees(res.mdr_reference.i_ref))]
    assert "-65.0 deg" in res.meta["warnings"][0]


def test_southern_hemisphere_dip_warns_too_but_a_given_reference_does_not():
    south = synthetic_walk(duration_s=20.0, dip_deg=-40.0, yaw_rate=0.05)
    res = run_pdr(south, PDRConfig())
    assert [x for x in res.meta["warnings"] if "magnetic dip is negative (-40.0 deg)" in x]
    # a reference the user gives is their statement about the site: no warning
    given = run_pdr(south, PDRConfig(mdr_ref="given", mdr_m_ref=48.0, mdr_i_ref_deg=-40.0))
    assert given.mdr_reference.source == "given" and given.mdr_reference.i_ref < 0
    assert not [x for x in given.meta["warnings"] if "magnetic dip" in x]


def test_reader_warnings_reach_the_report(tmp_path):
    """A reader's warning (a declared unit whose data look implausible) is among input_warnings, so the
    CLI's JSON report carries it, not only the log line."""
    from src.imu.streams import Stream, build_recording
    from src.pdr.pipeline import input_warnings, run_pdr
    from src.pdr.config import PDRConfig

    t = np.arange(0, 20, 0.01)
    acc = np.c_[np.zeros_like(t), np.zeros_like(t), 9.81 + np.sin(2 * np.pi * 1.8 * t)]
    rng = np.random.default_rng(1)
    gyr = rng.normal(0.0, 8.0, (t.size, 3))          # fast but possible rad/s: kept, with a warning
    rec = build_recording({"acc": Stream(t, acc), "gyr": Stream(t, gyr), "mag": None}, name="w",
                          units={"gyr": "rad/s"})
    assert rec.meta["warnings"]
    cfg = PDRConfig(heading_mode="initial")
    w = input_warnings(rec, cfg, run_pdr(rec, cfg))
    assert any("was declared" in x for x in w)


def test_a_track_started_elsewhere_is_scored_at_every_point():
    """start='recording' starts the PDR at the first sample, at the origin: the first surveyed point then
    carries a real error and is scored (it was dropped whatever the start)."""
    from src.imu.loader import load_recording
    from src.pdr.config import PDRConfig
    from src.pdr.evaluate import point_errors, started_at_first_point
    from src.pdr.pipeline import run_pdr

    rec = load_recording(Path(__file__).resolve().parents[1] / "fixtures" / "imu" / "ipin_excerpt.txt")
    gt = rec.gt_points
    at_gt = run_pdr(rec, PDRConfig())
    elsewhere = run_pdr(rec, PDRConfig(start="recording"))
    assert started_at_first_point(at_gt, gt) and not started_at_first_point(elsewhere, gt)
    assert point_errors(at_gt, gt).shape == (len(gt) - 1,)
    e = point_errors(elsewhere, gt)
    assert e.shape == (len(gt),) and e[0] > 0.0
