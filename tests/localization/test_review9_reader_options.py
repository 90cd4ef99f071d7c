"""Review 9 (C1): ``python -m src.localize`` has the reader options of ``python -m src.pdr`` (``allow_gaps``,
``max_gap_s``, ``units``, ``acc_unit`` / ``gyr_unit`` / ``mag_unit``), so the readers' shared hints ("pass
allow_gaps=True to interpolate across", "pass acc_unit='g' to convert") name options it has: a recording with a
gap goes through the semi-real ablation with ``allow_gaps=true`` (single log and folder), a recorded walk's CSV in
g without header units is read with ``acc_unit=g``, and a bad value is refused before any work."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from omegaconf import OmegaConf

from src.utils.errors import DataError
from tests.conftest import compose_cfg
from tests.imu._fixtures import smooth_signals, write_ipin

REPO = Path(__file__).resolve().parents[2]
POSI = [(1.0, 49.46, 11.06), (5.0, 49.46005, 11.06), (9.0, 49.4601, 11.06005), (13.0, 49.46015, 11.0601),
        (17.0, 49.4602, 11.06)]
FAST = ["seeds=1", "ps=[0.7]", "plots=false", "compare_white=false", "oracle=false"]
GAP = r"accelerometer has a gap of 2\.\d+ s after t=.*pass allow_gaps=True to interpolate across"


def _gap_log(path: Path) -> Path:
    """A 20-s GetSensorData log with 5 ground-truth points and no ACCE line between 10 and 12 s."""
    return write_ipin(path, duration=20.0, posi=POSI,
                      mutate=lambda kind, rows: [r for r in rows if kind != "ACCE" or not 10.0 < r[0] < 12.0])


def _cfg(tmp_path: Path, over: list[str]):
    return compose_cfg("localize", over, tmp_path)


def test_localize_has_the_reader_options_of_pdr():
    """The same names and defaults as conf/pdr.yaml (the hints are literally right in both commands)."""
    keys = ("allow_gaps", "max_gap_s", "units", "acc_unit", "gyr_unit", "mag_unit")
    pdr, loc = OmegaConf.load(REPO / "conf/pdr.yaml"), OmegaConf.load(REPO / "conf/localize.yaml")
    assert {k: loc[k] for k in keys} == {k: pdr[k] for k in keys} == {
        "allow_gaps": False, "max_gap_s": 0.5, "units": None, "acc_unit": None, "gyr_unit": None, "mag_unit": None}


def test_semireal_gap_refused_without_allow_gaps_and_run_with_it(tmp_path):
    from src.localize import localize

    log = _gap_log(tmp_path / "walk.txt")
    with pytest.raises(DataError, match=GAP):
        localize(_cfg(tmp_path / "a", [f"recording={log}", *FAST]))
    rep = localize(_cfg(tmp_path / "b", [f"recording={log}", *FAST, "allow_gaps=true"]))
    assert rep["gt_points"] == 5 and "| PDR-VPR (GES) |" in rep["table"]
    assert rep["main"]["methods"]["MDR-PDR"]["p75_mean"] > 0
    # max_gap_s reaches the reader too: a bound above the gap accepts it without allow_gaps
    rep = localize(_cfg(tmp_path / "c", [f"recording={log}", *FAST, "max_gap_s=3"]))
    assert rep["gt_points"] == 5


def test_semireal_folder_reads_every_log_with_the_reader_options(tmp_path):
    from src.localize import localize

    logs = tmp_path / "logs"
    logs.mkdir()
    write_ipin(logs / "a.txt", duration=20.0, posi=POSI)
    _gap_log(logs / "b.txt")
    with pytest.raises(DataError, match=r"b\.txt: " + GAP):
        localize(_cfg(tmp_path / "a", [f"recording={logs}", *FAST]))
    rep = localize(_cfg(tmp_path / "b", [f"recording={logs}", *FAST, "allow_gaps=true"]))
    assert set(rep["logs"]) == {"a", "b"}


def _g_csv(path: Path, duration: float = 6.0) -> Path:
    """A CSV with its accelerometer in g and header names without units (acc_x .. mag_z)."""
    t = np.arange(0.0, duration, 0.01)
    acc, gyr, mag = smooth_signals(t)
    rows = ["t,acc_x,acc_y,acc_z,gyr_x,gyr_y,gyr_z,mag_x,mag_y,mag_z"]
    rows += [",".join(f"{v:.6f}" for v in (ti, *(a / 9.80665), *g, *m)) for ti, a, g, m in zip(t, acc, gyr, mag)]
    path.write_text("\n".join(rows) + "\n")
    return path


def test_recorded_walk_csv_in_g_read_with_acc_unit(tmp_path, monkeypatch):
    """Without acc_unit=g the reader refuses the data (its hint names acc_unit); with it the recording is read
    in m/s^2 and the walk goes on to the database (here absent: the next error names it)."""
    import src.imu.loader as loader
    import src.retrieval.folder_search as fs
    from src.localization.recorded import run

    csv = _g_csv(tmp_path / "walk.csv")
    monkeypatch.setattr(fs, "load_model", lambda ckpt, device: object())
    real, read = loader.load_recording, []
    monkeypatch.setattr(loader, "load_recording", lambda *a, **k: read.append(real(*a, **k)) or read[-1])
    base = [f"recording={csv}", f"photos={tmp_path / 'photos'}", f"database={tmp_path / 'db'}", "ckpt_path=x.ckpt",
            "recorded.start_xy=[0,0]"]
    with pytest.raises(DataError, match=r"walk\.csv: accelerometer .* look like g.*pass acc_unit='g' to convert"):
        run(_cfg(tmp_path / "a", base))
    assert not read
    with pytest.raises(DataError) as ei:
        run(_cfg(tmp_path / "b", base + ["acc_unit=g"]))
    assert "db" in str(ei.value) and "accelerometer" not in str(ei.value)
    rec = read[-1]
    assert rec.meta["units_in"]["acc"] == "g"
    assert np.median(np.linalg.norm(rec.acc, axis=1)) == pytest.approx(9.81, abs=0.2)


@pytest.mark.parametrize("bad, match", [("allow_gaps=no", r"^allow_gaps='no': expected true or false$"),
                                        ("max_gap_s=0", r"^max_gap_s=0: expected a finite number > 0$"),
                                        ("units={gyro: deg/s}", r"units: unknown sensor key 'gyro'"),
                                        ("acc_unit=furlong", r"^acc_unit='furlong': unknown unit")])
@pytest.mark.parametrize("mode", ["semireal", "measured", "recorded", "walks"])
def test_bad_reader_option_refused_before_any_work(tmp_path, monkeypatch, mode, bad, match):
    """Every mode: the value is refused before the recording, a checkpoint, the model or the city is read (none
    of them exists here, so any of those would fail with another error)."""
    import src.retrieval.folder_search as fs
    from src.localize import localize

    def no_model(*a, **k):
        raise AssertionError("the model was loaded before the reader options were checked")

    monkeypatch.setattr(fs, "load_model", no_model)
    over = {"semireal": ["recording=/nowhere/walk.txt"],
            "measured": ["recording=/nowhere/walk.txt", "candidates=measured", "ckpt_path=/nowhere/x.ckpt"],
            "recorded": ["recording=/nowhere/walk.txt", "photos=/nowhere/p", "database=/nowhere/db",
                         "ckpt_path=/nowhere/x.ckpt"],
            "walks": ["ckpt_path=/nowhere/x.ckpt"]}[mode]
    with pytest.raises(DataError, match=match):
        localize(_cfg(tmp_path, over + [bad]))


@pytest.mark.parametrize("entry", ["semireal", "measured", "recorded"])
def test_each_mode_checks_the_reader_options_itself(tmp_path, monkeypatch, entry):
    """The mode functions (also reached without src.localize.localize, e.g. cli.semireal) check them too."""
    import src.retrieval.folder_search as fs
    from src.localization.cli import semireal
    from src.localization.measured import run_measured
    from src.localization.recorded import run

    log = write_ipin(tmp_path / "walk.txt", duration=20.0, posi=POSI)
    monkeypatch.setattr(fs, "load_model", lambda *a, **k: pytest.fail("model loaded"))
    over = {"semireal": [f"recording={log}"],
            "measured": [f"recording={log}", "candidates=measured", "ckpt_path=/nowhere/x.ckpt"],
            "recorded": [f"recording={log}", "photos=/nowhere/p", "database=/nowhere/db", "ckpt_path=x"]}[entry]
    fn = {"semireal": semireal, "measured": run_measured, "recorded": run}[entry]
    with pytest.raises(DataError, match=r"^allow_gaps='no': expected true or false$"):
        fn(_cfg(tmp_path, over + ["allow_gaps=no"]))


def test_reader_kwargs_shared_with_pdr(tmp_path):
    """One function builds the reader's options for both commands: the same dict from either config."""
    from src.imu.loader import reader_kwargs

    over = ["allow_gaps=true", "max_gap_s=1.5", "units={gyr: deg/s}", "acc_unit=g"]
    pdr = compose_cfg("pdr", ["recording=x.txt", *over], tmp_path / "p")
    loc = compose_cfg("localize", ["recording=x.txt", *over], tmp_path / "l")
    want = {"allow_gaps": True, "max_gap_s": 1.5, "units": {"gyr": "deg/s", "acc": "g"}}
    assert reader_kwargs(pdr) == reader_kwargs(loc) == want
