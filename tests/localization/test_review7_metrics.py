"""Review 7, localisation figures: the semi-real split never scores the start point, a repeated photo in a
times CSV is an error, beacon recall is pooled over the walks, the measured table keeps its rows apart."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from src.utils.errors import DataError
from tests.conftest import compose_cfg
from tests.imu._fixtures import write_ipin

#: five surveyed points of a 20 s log (lat, lon near the IPIN venue), the first one the start
POSI = [(1.0, 49.46, 11.06), (5.0, 49.46005, 11.06), (9.0, 49.4601, 11.06005), (13.0, 49.46015, 11.0601),
        (17.0, 49.4602, 11.06)]


# ------------------------------------------------------------------ 1. the start point is never scored
def test_split_with_an_offset_never_holds_out_the_start():
    from src.localization.semireal import SimConfig, _split

    obs, held = _split(10, SimConfig(obs_offset=1))
    assert obs.tolist() == [1, 3, 5, 7, 9] and held.tolist() == [2, 4, 6, 8]
    obs, held = _split(10, SimConfig())                       # the default: unchanged
    assert obs.tolist() == [0, 2, 4, 6, 8] and held.tolist() == [1, 3, 5, 7, 9]
    obs, held = _split(7, SimConfig(obs_every=3, obs_offset=2))
    assert obs.tolist() == [2, 5] and held.tolist() == [1, 3, 4, 6]


def test_semireal_with_an_offset_scores_no_zero_error_at_the_start(tmp_path):
    """obs_offset=1 scored point 0, where every track starts (error 0 by construction), pulling every p75 down."""
    from src.imu.loader import load_recording
    from src.fusion.kalman import default_config
    from src.localization.semireal import SimConfig, run_semireal
    from src.pdr.pipeline import PDRConfig, run_pdr_pair

    rec = load_recording(write_ipin(tmp_path / "walk.txt", duration=20.0, posi=POSI))
    pdrs = run_pdr_pair(rec, PDRConfig())
    res = run_semireal(pdrs, np.asarray(rec.gt_points), SimConfig(obs_offset=1), default_config(), [0],
                       compare_white=False, extended=False)
    assert res["obs_points"] == [1, 3] and res["held_out"] == [2, 4]
    assert len(res["methods"]["PDR"]["errors"]) == 2 and min(res["methods"]["PDR"]["errors"]) > 0.0


# ------------------------------------------------------------------ 2. a photo listed twice in the times CSV
def test_photo_times_csv_with_a_repeated_photo_is_an_error(tmp_path):
    from src.localization.recorded import RecordedConfig, photo_times

    csv = tmp_path / "times.csv"
    csv.write_text("name,t\na.jpg,10\nb.jpg,12\n\na.jpg,99\n")
    cfg = RecordedConfig(photo_times=str(csv))
    with pytest.raises(DataError, match=r"^" + str(csv).replace(".", r"\.")
                       + r": photo 'a\.jpg' has two rows \(lines 2 and 5\); keep one \(expected: CSV header"):
        photo_times(["a.jpg", "b.jpg"], [str(tmp_path / "a.jpg"), str(tmp_path / "b.jpg")], cfg)
    csv.write_text("name,t\na.jpg,10\nb.jpg,12\n")                          # one row each: as before
    assert photo_times(["a.jpg", "b.jpg"], ["", ""], cfg).tolist() == [10.0, 12.0]


# ------------------------------------------------------------------ 3. beacon recall pooled over the walks
class _HalfRight:
    """A VPR source: rank 1 at the beacon for walk seed 0; for the other seeds only the first covered beacon
    right, the others 500 m off. Keeps what it answered (seed -> [(covered, right)])."""

    def __init__(self, seed: int = 0, log: dict | None = None):
        self.seed, self.log = seed, {} if log is None else log

    def __call__(self, beacons, images):
        out, got, first = [], [], True
        for b in beacons:
            right = self.seed == 0 or (b.covered and first)
            first = first and not b.covered
            out.append(np.tile(b.xy if right else b.xy + 500.0, (25, 1)))
            got.append((bool(b.covered), bool(right)))
        self.log[self.seed] = got
        return out


@pytest.fixture(scope="module")
def walks(tiny_city):
    """Two short walks of the tiny city with the :class:`_HalfRight` lists, and the log of its answers."""
    from src.data.synthetic import load_city
    from src.fusion.kalman import default_config
    from src.localization.ablation import run_ablation
    from src.localization.observer import load_database
    from src.localization.walk import WalkConfig

    city, db = load_city(tiny_city), load_database(tiny_city)
    log: dict = {}
    rep = run_ablation(city, _HalfRight(log=log), WalkConfig(length_m=120), [0, 1], {}, default_config(),
                       {"PDR-VPR (GES)": {"base": "paper", "mode": "ges"}}, db_xy=db.xy, keep_first=False)
    return rep, log, city, db


def test_beacon_recall_is_pooled_over_the_walks(walks):
    from src.localization.ablation import markdown_table

    rep, log, _, _ = walks
    cov = sum(c for seed in log.values() for c, _ in seed)
    right_cov = sum(c and r for seed in log.values() for c, r in seed)
    n, right = sum(len(s) for s in log.values()), sum(r for s in log.values() for _, r in s)
    assert cov > 0
    assert rep["beacon_counts"] == {"beacons": n, "covered": cov, "right": right, "right_covered": right_cov}
    assert rep["beacon_recall_covered"] == pytest.approx(right_cov / cov)      # not the mean of the two rates
    assert rep["beacon_recall_all"] == pytest.approx(right / n)
    rates = [sum(c and r for c, r in s) / sum(c for c, _ in s) for s in log.values() if any(c for c, _ in s)]
    assert rep["beacon_recall_covered_mean_of_walks"] == pytest.approx(np.mean(rates))
    assert rep["beacon_recall_covered_mean_of_walks"] != pytest.approx(rep["beacon_recall_covered"])
    line = markdown_table(rep).splitlines()[-1]
    assert (f"Beacon recall (rank 1 within 25 m, pooled over the walks): {100 * right_cov / cov:.1f} % "
            f"({right_cov} of {cov}) of the covered beacons, {100 * right / n:.1f} % ({right} of {n}) of all") in line


def test_beacon_recall_without_a_covered_beacon_is_not_a_number_but_said(walks):
    """No database image near any beacon: no covered beacon in any walk -> recall n/a, not 'nan %'."""
    from src.fusion.kalman import default_config
    from src.localization.ablation import markdown_table, run_ablation
    from src.localization.walk import WalkConfig

    _, _, city, _ = walks
    rep = run_ablation(city, _HalfRight(), WalkConfig(length_m=120), [0], {}, default_config(),
                       {"PDR-VPR (GES)": {"base": "paper", "mode": "ges"}}, db_xy=np.array([[1e6, 1e6]]),
                       keep_first=False)
    assert rep["beacon_counts"]["covered"] == 0 and rep["beacon_counts"]["beacons"] > 0
    assert np.isnan(rep["beacon_recall_covered"]) and rep["beacon_recall_covered_mean_of_walks"] is None
    assert "n/a (0 of 0) of the covered beacons, 100.0 %" in markdown_table(rep)


# ------------------------------------------------------------------ 4. the measured table's row names
def _measured_args(logs: Path, npz: Path, tmp_path: Path) -> list[str]:
    return [f"recording={logs}", "candidates=measured", f"measured_retrievals={npz}", "seeds=1",
            "compare_white=false", f"output={tmp_path / 'out'}"]


@pytest.mark.parametrize("names, prefix, rows", [
    (["T1", "T10"], "", ["T1", "T10"]),                                   # was "T1" and "0"
    (["IPIN_T1", "IPIN_T10"], "IPIN_", ["T1", "T10"]),
    (["Trial23_repetition01", "Trial23_repetition02"], "Trial23_", ["repetition01", "repetition02"]),
    (["phoneA/walk.txt", "phoneB/walk.txt"], "", ["phoneA/walk.txt", "phoneB/walk.txt"]),
    (["a/x", "a/y"], "a/", ["x", "y"]),
    (["run_", "run_b"], "", ["run_", "run_b"]),                           # a row would be empty: nothing cut
    (["only_one"], "", ["only_one"])])
def test_row_names_cut_only_at_a_separator(names, prefix, rows):
    from src.localization.measured import row_names

    assert row_names(names) == (prefix, rows)


def test_measured_table_keeps_t1_and_t10_apart(tmp_path, capsys):
    from src.localization.measured import MeasuredRetrievals, run_measured

    logs = tmp_path / "logs"
    logs.mkdir()
    for name in ("T1", "T10"):
        write_ipin(logs / f"{name}.txt", duration=20.0, posi=POSI)
    npz = tmp_path / "m.npz"
    MeasuredRetrievals(np.random.default_rng(0).normal(0.0, 3.0, (20, 25, 2)), model="m").save(npz)
    rep = run_measured(compose_cfg("localize", _measured_args(logs, npz, tmp_path), tmp_path))
    rows = [ln.split(" | ")[0] for ln in rep["table"].splitlines()]
    assert rows[0] == "| log" and rows[2:4] == ["| T1", "| T10"] and list(rep["logs"]) == ["T1", "T10"]
    assert rep["table"] in capsys.readouterr().out


def test_measured_table_names_the_cut_prefix(tmp_path):
    from src.localization.measured import MeasuredRetrievals, run_measured

    logs = tmp_path / "logs"
    logs.mkdir()
    for name in ("Trial23_repetition01", "Trial23_repetition02"):
        write_ipin(logs / f"{name}.txt", duration=20.0, posi=POSI)
    npz = tmp_path / "m.npz"
    MeasuredRetrievals(np.random.default_rng(0).normal(0.0, 3.0, (20, 25, 2)), model="m").save(npz)
    rep = run_measured(compose_cfg("localize", _measured_args(logs, npz, tmp_path), tmp_path))
    rows = [ln.split(" | ")[0] for ln in rep["table"].splitlines()]
    assert rows[0] == "| log (Trial23_…)" and rows[2:4] == ["| repetition01", "| repetition02"]
