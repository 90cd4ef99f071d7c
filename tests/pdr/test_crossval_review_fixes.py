"""Review fixes of the cross-validation and of folder mode: route ids, unscorable / too few logs, the
phone column's partial mean, the CDF legend, per-recording options and non-recordings in a folder."""
from __future__ import annotations

import shutil
import sys
from pathlib import Path

import numpy as np
import pytest

from src.pdr.config import PDRConfig
from src.pdr.crossval import (choose_nested_on_all, crossvalidate, loro_splits, nested_crossvalidate, route_of,
                              score_matrix)
from src.utils.errors import DataError
from tests.pdr.synthetic_walk import synthetic_walk

REPO = Path(__file__).resolve().parents[2]
FIX = REPO / "tests" / "fixtures" / "imu"
DATA = REPO / ".." / "shared" / "data" / "imu"


def _ipin_excerpt_to(dst: Path) -> None:
    """The IPIN excerpt with a second POSI point (1.1 m north, inside its IMU span): the excerpt's one POSI
    point is the start, which is never scored, so a log needs a second one to be scored."""
    shutil.copy(FIX / "ipin_excerpt.txt", dst)
    with open(dst, "a") as f:
        f.write("POSI;62.3000;2;49.461326433032;11.110964442580;0;100\n")


#: the file names of ../shared/data/imu (ipin2023/more and ilc2020), with the routes they had before the fix
REAL_ROUTES = {
    **{f"IPIN2023_T3_TrainingTrial{t:02d}_repetition{r:02d}.txt.xz": f"T{t:02d}"
       for t in (1, 2, 3, 4, 22, 23, 26, 27) for r in (1, 2) if (t, r) != (1, 1)},
    "site1_F3_5dda057ec5b77e0006b17442.txt.xz": "site1_F3", "site1_F3_5dda057f9191710006b5713f.txt.xz": "site1_F3",
    "site1_F3_5dda687e9191710006b5748f.txt.xz": "site1_F3", "site2_F1_5dd35c6927889b0006b76848.txt.xz": "site2_F1",
    "site2_F1_5dd35c6944333f00067aa0bc.txt.xz": "site2_F1", "site2_F1_5dd35c6a27889b0006b7684a.txt.xz": "site2_F1",
    "site2_F2_5dd36cb827889b0006b768d8.txt.xz": "site2_F2", "site2_F2_5dd3792c44333f00067aa1c3.txt.xz": "site2_F2",
    "site2_F2_5dd3792c44333f00067aa1c5.txt.xz": "site2_F2", "site2_F4_5dd3a34c44333f00067aa5c0.txt.xz": "site2_F4",
    "site2_F4_5dd3ac5f44333f00067aa66a.txt.xz": "site2_F4", "site2_F4_5dd3b10f44333f00067aa751.txt.xz": "site2_F4",
}


# --- 1. route ids --------------------------------------------------------------------------------------------

def test_route_ids_of_the_real_files_are_unchanged():
    for name, route in REAL_ROUTES.items():
        assert route_of(name) == route
    names = list(REAL_ROUTES)
    assert [r for r, _, _ in loro_splits(names)] == list(dict.fromkeys(REAL_ROUTES.values()))


def test_one_route_is_never_on_both_sides_whatever_the_casing_floor_or_repetition_suffix():
    groups = [["site2_F4_5dd3a34c44333f00067aa5c0", "SITE2_F4_5dd3ac5f44333f00067aa66a", "site2_f4_abc.txt.xz"],
              ["site5_1F_5dd3a34c44333f00067aa5c0", "site5_1f_5dd3ac5f44333f00067aa66a"],
              ["site5_LG1_aaa", "site5_LG1_bbb"], ["site5_B1_aaa", "Site5_b1_bbb"],
              ["walk_A_repetition01.txt", "walk_A_repetition02.txt", "walk_a-rep3.csv"],
              ["IPIN2023_T3_TrainingTrial07_repetition01", "ipin2023_t3_trainingtrial7_rep2"]]
    names = [n for g in groups for n in g]
    folds = loro_splits(names)
    assert len(folds) == len(groups)
    for (route, train, test), g in zip(folds, groups):
        assert [names[i] for i in test] == g and not set(train) & set(test)
    assert [r for r, _, _ in folds] == ["site2_F4", "site5_1F", "site5_LG1", "site5_B1", "walk_A", "T07"]
    # a floor token is not a path id: two floors stay two routes
    assert len(loro_splits(["site5_1F_x", "site5_2F_y"])) == 2
    # the result carries one label per route, the display id of its first file
    m = np.ones((1, len(names)))
    assert crossvalidate(m, names, [{}]).routes[len(groups[0]):][:2] == ["site5_1F", "site5_1F"]
    assert crossvalidate(m, names, [{}]).routes[-5:-3] == ["walk_A", "walk_A"]


# --- 2. recordings without ground-truth points ----------------------------------------------------------------

def test_a_recording_without_ground_truth_points_is_a_one_line_error():
    rec = synthetic_walk(duration_s=6.0, name="aymdi-loop")
    rec.source = "/data/aymdi-loop"
    assert rec.gt_points is None
    with pytest.raises(DataError, match=r"^/data/aymdi-loop: no ground-truth points \(POSI / waypoints\): cannot be scored$"):
        score_matrix([rec], [{}], PDRConfig(heading_mode="absolute"))


def test_headroom_benchmark_without_ground_truth_points_is_a_one_line_error(tmp_path, capsys):
    sys.path.insert(0, str(REPO / "benchmarks"))
    try:
        import pdr_headroom
    finally:
        sys.path.remove(str(REPO / "benchmarks"))
    rec = synthetic_walk(duration_s=6.0)
    rec.source = "walk.csv"
    with pytest.raises(DataError, match="walk.csv: no ground-truth points"):
        pdr_headroom.headroom(rec, PDRConfig(), PDRConfig())
    # the script: one line on stderr, exit 2, no table started
    folder = tmp_path / "f"
    folder.mkdir()
    _ipin_excerpt_to(folder / "IPIN2023_T3_TrainingTrial01_repetition01.txt")
    t = np.arange(0, 5, 0.01)
    (folder / "walk.csv").write_text("".join(f"{x:.2f},0.1,0.2,9.8\n" for x in t))
    with pytest.raises(SystemExit) as e:
        pdr_headroom.main(["--folder", str(folder)])
    out, err = capsys.readouterr()
    assert e.value.code == 2 and out == ""
    assert err.strip().splitlines() == [f"error: {folder / 'walk.csv'}: no ground-truth points (POSI / waypoints): "
                                        "cannot be scored"]


# --- 3. too few routes ----------------------------------------------------------------------------------------

def test_too_few_routes_are_a_data_error_naming_the_routes():
    one = ["IPIN2023_T3_TrainingTrial27_repetition01", "IPIN2023_T3_TrainingTrial27_repetition02"]
    m = np.array([[5.0, 5.0], [1.0, 1.0]])
    cands = [{"mdr_mode": "band"}, {"mdr_mode": "kf"}]
    with pytest.raises(DataError, match=r"needs at least 2 routes, found 1: T27 \(2 files\)"):
        crossvalidate(m, one, cands)
    with pytest.raises(DataError, match="needs at least 2 routes, found 1"):
        choose_nested_on_all(m, one, cands)
    two = ["IPIN2023_T3_TrainingTrial01_repetition01", "IPIN2023_T3_TrainingTrial02_repetition01"]
    with pytest.raises(DataError, match=r"needs at least 3 routes, found 2: T01 \(1 file\), T02 \(1 file\)"):
        nested_crossvalidate(m, two, cands)
    # enough routes: no error, every log scored
    three = two + ["IPIN2023_T3_TrainingTrial03_repetition01"]
    assert np.all(np.isfinite(nested_crossvalidate(np.ones((2, 3)), three, cands).p75))
    assert np.all(np.isfinite(crossvalidate(m, two, cands).p75))


def test_crossval_cli_with_one_route_stops_before_scoring(tmp_path):
    import subprocess

    folder = tmp_path / "one"
    folder.mkdir()
    for r in (1, 2):
        _ipin_excerpt_to(folder / f"IPIN2023_T3_TrainingTrial27_repetition{r:02d}.txt")
    p = subprocess.run([sys.executable, "-m", "src.pdr.crossval", f"folder={folder}", f"hydra.run.dir={tmp_path / 'h'}"],
                       cwd=REPO, capture_output=True, text=True, timeout=120)
    err = [x for x in p.stderr.splitlines() if x.strip()]
    assert p.returncode == 2 and err == [f"error: {folder}: leave-one-route-out cross-validation needs at least 2 "
                                         "routes, found 1: T27 (2 files)"]


def test_crossval_cli_unwritable_out_stops_before_scoring(tmp_path):
    import subprocess

    folder = tmp_path / "two"
    folder.mkdir()
    for t in (1, 2):
        shutil.copy(FIX / "ipin_excerpt.txt", folder / f"IPIN2023_T3_TrainingTrial0{t}_repetition01.txt")
    (tmp_path / "a_file.json").write_text("{}\n")
    out = tmp_path / "a_file.json" / "cv.json"  # its parent is a file
    p = subprocess.run([sys.executable, "-m", "src.pdr.crossval", f"folder={folder}", "grid=none", f"out={out}",
                        f"hydra.run.dir={tmp_path / 'h'}"], cwd=REPO, capture_output=True, text=True, timeout=120)
    err = [x for x in p.stderr.splitlines() if x.strip()]
    assert p.returncode == 2 and err == [f"error: {out}: out: cannot create it, {tmp_path / 'a_file.json'} is a "
                                         "file, not a folder"], p.stderr
    assert "| " not in p.stdout  # no table: nothing was scored
    assert (tmp_path / "a_file.json").read_text() == "{}\n"


# --- 4. the phone column's mean over fewer files ------------------------------------------------------------

def test_partial_mean_cell_says_over_how_many_files():
    from src.pdr.crossval.report import _cell, _mean_cell

    assert _mean_cell(np.array([5.0, np.nan, 6.62])) == "5.81 (2 of 3 files)"
    assert _mean_cell(np.array([5.0, 6.62])) == "5.81"
    assert _mean_cell(np.array([np.nan, np.nan])) == "-"
    assert _cell(np.nan) == "-" and _cell(1.234) == "1.23"


def test_single_level_table_marks_the_phone_mean_of_fewer_logs(tmp_path, capsys):
    from types import SimpleNamespace

    from src.pdr.crossval.report import single_level

    folder = tmp_path / "logs"
    folder.mkdir()
    # the excerpt plus a second surveyed point 1 s after its first (so the p75s are not all 0); log 3 without AHRS
    lines = (FIX / "ipin_excerpt.txt").read_text().splitlines(keepends=True) + ["POSI;62.41;2;49.461322;11.110970;0;100\n"]
    for t, ahrs in ((1, True), (2, True), (3, False)):
        (folder / f"IPIN2023_T3_TrainingTrial0{t}_repetition01.txt").write_text(
            "".join(x for x in lines if ahrs or not x.startswith("AHRS")))
    single_level(SimpleNamespace(folder=str(folder), grid="none", declination=3.5, limit=None, out=None))
    rows = [x for x in capsys.readouterr().out.splitlines() if x.startswith("| ")]
    assert len(rows) == 5   # the header, three logs, the mean
    head = [c.strip() for c in rows[0].strip("|").split("|")]
    phone = head.index("phone's own orientation p75 (m)")
    cells = {r.split("|")[1].strip(): [c.strip() for c in r.strip("|").split("|")] for r in rows[1:]}
    assert cells["IPIN2023_T3_TrainingTrial03_repetition01"][phone] == "-"
    v = float(cells["IPIN2023_T3_TrainingTrial01_repetition01"][phone])
    assert v > 0 and cells["IPIN2023_T3_TrainingTrial02_repetition01"][phone] == f"{v:.2f}"
    assert cells["**mean**"][phone] == f"{v:.2f} (2 of 3 files)"
    # the other columns are over all three logs, unmarked
    assert all("of 3" not in c for i, c in enumerate(cells["**mean**"]) if i != phone)


# --- 5. the CDF legend -----------------------------------------------------------------------------------------

def test_cdf_legend_gives_the_pooled_and_the_table_p75(tmp_path, monkeypatch):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from src.pdr.folder import _plot_cdf

    def row(method, errors):
        return {"method": method, "heading_mode": "absolute", "errors_m": errors, "steps": 1, "distance_m": 1.0,
                "p50_m": float(np.median(errors)), "p75_m": float(np.percentile(errors, 75)), "max_m": max(errors)}

    # A: one long file of small errors and one short file of large ones; B: the other way round
    rows = [row("A", [1.0] * 20), row("A", [9.0] * 2), row("B", [3.0] * 2), row("B", [4.0] * 20)]
    figs = []
    real_close = plt.close
    monkeypatch.setattr(plt, "close", lambda fig=None: (figs.append(fig), real_close(fig)))
    _plot_cdf(rows, tmp_path / "cdf.png")   # run_folder passes the summary it tabulates; the default is the same
    labels = figs[0].axes[0].get_legend_handles_labels()[1]
    # pooled p75: A 1.00 < B 4.00; mean per-file p75 (the table's): A 5.00 > B 3.50. Both are said, and named.
    assert labels == ["A [absolute]: p75 of all points 1.00 m; mean per-file p75 5.00 m (2 files)",
                      "B [absolute]: p75 of all points 4.00 m; mean per-file p75 3.50 m (2 files)"]


# --- 6. per-recording ground-truth options in folder mode -------------------------------------------------------

def _fixture_folder(tmp_path: Path) -> Path:
    folder = tmp_path / "walks"
    folder.mkdir()
    shutil.copy(FIX / "ipin_excerpt.txt", folder / "IPIN2023_T3_TrainingTrial01_repetition01.txt")
    shutil.copy(FIX / "ilc_excerpt.txt.bz2", folder / "site2_F1_5dd35c6944333f00067aa0bc.txt.bz2")
    return folder


@pytest.mark.parametrize("opt", ["gt_steps=40", "gt_distance=12.5"])
def test_folder_mode_refuses_one_recordings_ground_truth(tmp_path, opt):
    from src.pdr.job import run
    from tests.conftest import compose_cfg

    folder = _fixture_folder(tmp_path)
    cfg = compose_cfg("pdr", [f"recording={folder}", opt, "plot=false"], tmp_path)
    key = opt.split("=")[0]
    with pytest.raises(DataError, match=f"^{folder}: {key}: one recording's ground truth, not applied to every file"):
        run(cfg)
    assert not (tmp_path / "out" / "pdr_folder.json").exists()
    from src.pdr.folder import run_folder

    with pytest.raises(DataError, match=f"{key}: one recording's ground truth"):
        run_folder(folder, PDRConfig(), tmp_path / "o", plot=False, **{key: 40})


def test_folder_mode_closed_loop_adds_the_loop_closure_and_keeps_each_files_ground_truth(tmp_path):
    from src.pdr.folder import run_folder

    folder = _fixture_folder(tmp_path)
    plain = run_folder(folder, PDRConfig(), tmp_path / "a", plot=False)
    loop = run_folder(folder, PDRConfig(), tmp_path / "b", plot=False, gt_closed_loop=True)
    keys = ("file", "method", "heading_mode", "steps", "gt_steps", "p50_m", "p75_m", "max_m", "errors_m")
    assert [{k: r[k] for k in keys} for r in loop["rows"]] == [{k: r[k] for k in keys} for r in plain["rows"]]
    assert all(r["loop_closure_m"] is None for r in plain["rows"]) and "loop closure" not in plain["table"]
    assert all(r["loop_closure_m"] is not None and r["loop_closure_m"] >= 0 for r in loop["rows"])
    head, sep, first = loop["table"].splitlines()[:3]
    assert head.endswith("| loop closure (m) |") and head.count("|") == sep.count("|") == first.count("|")


# --- 7. which files of a folder are recordings ----------------------------------------------------------------------

def test_folder_skips_non_recordings_with_a_warning_and_keeps_the_recordings(tmp_path, capsys):
    from src.pdr.folder import recording_paths, recordings_in

    folder = _fixture_folder(tmp_path)
    (folder / "README.txt").write_text("Notes: walked on Monday, phone in hand, slow pace.\nSecond line.\n")
    (folder / "notes.csv").write_text("date,who,where,what\nmonday,me,site2,walk\n")
    (folder / "walk.csv").write_text("t,ax,ay,az\n" + "".join(f"{i / 100:.2f},0.1,0.2,9.8\n" for i in range(300)))
    (folder / "notes.md").write_text("not a recording by its type: ignored\n")
    paths = recording_paths(folder)
    assert [p.name for p in paths] == ["IPIN2023_T3_TrainingTrial01_repetition01.txt",
                                       "site2_F1_5dd35c6944333f00067aa0bc.txt.bz2", "walk.csv"]
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"warning: {folder / n}: not a recording (no IPIN, ILC, phyphox or sensor-CSV content); skipped"
                   for n in ("README.txt", "notes.csv")]
    assert [rec.name for _, rec in recordings_in(folder)] == [
        "IPIN2023_T3_TrainingTrial01_repetition01", "site2_F1_5dd35c6944333f00067aa0bc", "walk"]


def test_a_recognised_file_that_fails_to_load_is_still_an_error(tmp_path):
    from src.pdr.folder import recordings_in

    folder = _fixture_folder(tmp_path)
    (folder / "site2_F2_broken.txt").write_text("1574420000000\tTYPE_ACCELEROMETER\t0.1\n")
    with pytest.raises(DataError, match="site2_F2_broken.txt"):
        list(recordings_in(folder))


def test_a_folder_with_only_notes_has_no_recordings(tmp_path, capsys):
    from src.pdr.folder import recording_paths

    (tmp_path / "README.txt").write_text("just notes\n")
    with pytest.raises(DataError, match="no recordings in the folder"):
        recording_paths(tmp_path)
    assert "README.txt: not a recording" in capsys.readouterr().err


@pytest.mark.parametrize("sub,n", [("ipin2023/more", 15), ("ilc2020", 12)])
def test_every_real_log_is_still_found(sub, n, capsys):
    from src.pdr.folder import recording_paths

    folder = DATA / sub
    if not folder.is_dir():
        pytest.skip(f"{folder} not present")
    paths = recording_paths(folder)
    assert len(paths) == n and {p.name for p in paths} <= set(REAL_ROUTES)
    assert capsys.readouterr().err == ""
