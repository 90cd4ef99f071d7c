"""Review 7, localisation outputs as one set: a run that fails part-way (here: the file-size limit, as
``ulimit -f``) leaves the previous run's figures, JSON and table as they were -- it removed the figures first
and kept the JSON naming them -- and no temporary behind; a complete run still replaces the set and drops
a figure it skips."""
from __future__ import annotations

import contextlib
import hashlib
from pathlib import Path

import numpy as np
import pytest

from src.utils.errors import DataError
from tests.imu._fixtures import write_ipin
from tests.localization.test_localize_inputs import _run_recorded, fake_chain  # noqa: F401  (a fixture)

resource = pytest.importorskip("resource")

POSI = [(1.0, 49.46, 11.06), (5.0, 49.46005, 11.06), (9.0, 49.4601, 11.06005), (13.0, 49.46015, 11.0601),
        (17.0, 49.4602, 11.06)]


@contextlib.contextmanager
def file_size_limit(nbytes: int):
    """``ulimit -f``: a write past ``nbytes`` fails (EFBIG; Python ignores SIGXFSZ)."""
    soft, hard = resource.getrlimit(resource.RLIMIT_FSIZE)
    resource.setrlimit(resource.RLIMIT_FSIZE, (int(nbytes), hard))
    try:
        yield
    finally:
        resource.setrlimit(resource.RLIMIT_FSIZE, (soft, hard))


def snapshot(folder: Path) -> dict[str, str]:
    """Every file under ``folder`` (relative path -> md5)."""
    return {p.relative_to(folder).as_posix(): hashlib.md5(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*")) if p.is_file()}


def fails_keeping(out: Path, run) -> None:
    """``run()`` under a file-size limit below the largest figure fails; ``out`` is left exactly as it was."""
    before = snapshot(out)
    assert before
    limit = max((out / n).stat().st_size for n in before if n.endswith(".png")) // 2   # a figure fails
    with pytest.raises((DataError, OSError)), file_size_limit(limit):
        run()
    assert snapshot(out) == before                         # the previous set whole, no temporary left


# ------------------------------------------------------------------ semi-real (semireal.run_recording)
def test_semireal_failed_rerun_keeps_the_previous_set(tmp_path):
    from src.fusion.kalman import default_config
    from src.localization.semireal import SimConfig, run_recording

    log = write_ipin(tmp_path / "walk.txt", duration=20.0, posi=POSI)
    out = tmp_path / "out"

    def run(p=0.7, plots=True):
        return run_recording(log, out, default_config(), SimConfig(p=p), seeds=1, ps=(p,), plots=plots,
                             compare_white=False, oracle=False)

    rep = run()
    assert set(snapshot(out)) == {"ablation.json", "error_cdf.png", "trajectories.png"}
    assert rep["cdf_png"] == str(out / "error_cdf.png") and rep["json"] == str(out / "ablation.json")
    fails_keeping(out, lambda: run(p=0.3))
    run(p=0.3, plots=False)                                 # a complete run without figures drops the old ones
    assert set(snapshot(out)) == {"ablation.json"}


# ------------------------------------------------------------------ recorded walk (recorded.localize_recorded)
def test_recorded_failed_rerun_keeps_the_previous_set(fake_chain, tmp_path):  # noqa: F811
    out = tmp_path / "out"
    rep = _run_recorded(tmp_path, out=out, plots=True)
    assert set(snapshot(out)) == {"recorded.json", "recorded.md", "trajectory.png"}
    assert rep["trajectory_png"] == str(out / "trajectory.png")
    fails_keeping(out, lambda: _run_recorded(tmp_path, out=out, plots=True, start_xy=[3.0, 0.0]))
    _run_recorded(tmp_path, out=out, plots=False)
    assert set(snapshot(out)) == {"recorded.json", "recorded.md"}


# ------------------------------------------------------------------ simulated walks (ablation.write_outputs)
@pytest.fixture(scope="module")
def walk_report(tiny_city):
    from src.data.synthetic import load_city
    from src.fusion.kalman import default_config
    from src.localization.ablation import run_ablation
    from src.localization.observer import OracleVPR, load_database
    from src.localization.walk import WalkConfig

    city, db = load_city(tiny_city), load_database(tiny_city)
    rep = run_ablation(city, OracleVPR(), WalkConfig(length_m=120), [0], {}, default_config(),
                       {"PDR-VPR (GES)": {"base": "paper", "mode": "ges"}}, db_xy=db.xy)
    return rep, city, db


def test_walk_outputs_failed_rerun_keeps_the_previous_set(walk_report, tmp_path):
    from src.localization.ablation import write_outputs

    rep, city, db = walk_report
    out = tmp_path / "out"
    files = write_outputs(rep, out, city, db_xy=db.xy)
    names = set(snapshot(out))
    assert {"localize.json", "localize.md", "error_cdf.png", "trajectories.png"} <= names
    assert any(n.startswith("tensorboard/events.out.tfevents.") for n in names)
    assert files["tensorboard"] == str(out / "tensorboard") and files["cdf_png"] == str(out / "error_cdf.png")
    fails_keeping(out, lambda: write_outputs(rep, out, city, db_xy=db.xy))


def test_walk_outputs_replace_the_events_and_keep_other_files(walk_report, tmp_path):
    """A complete rerun: the previous event file is replaced by this run's, a file of the user's in
    tensorboard/ or beside the outputs stays; without figures or TensorBoard those are removed."""
    from src.localization.ablation import write_outputs

    rep, city, db = walk_report
    out = tmp_path / "out"
    write_outputs(rep, out, city, db_xy=db.xy)
    old = sorted((out / "tensorboard").glob("events.out.tfevents.*"))
    assert len(old) == 1
    (out / "tensorboard" / "notes.txt").write_text("mine")
    (out / "mine.txt").write_text("mine")
    write_outputs(rep, out, city, db_xy=db.xy)
    new = sorted((out / "tensorboard").glob("events.out.tfevents.*"))
    assert len(new) == 1 and new != old and (out / "tensorboard" / "notes.txt").read_text() == "mine"
    write_outputs(rep, out, city, db_xy=db.xy, plots=False, tensorboard=False)
    assert set(snapshot(out)) == {"localize.json", "localize.md", "mine.txt", "tensorboard/notes.txt"}
    (out / "tensorboard" / "notes.txt").unlink()
    write_outputs(rep, out, city, db_xy=db.xy, plots=True, tensorboard=True)
    write_outputs(rep, out, city, db_xy=db.xy, plots=False, tensorboard=False)
    assert not (out / "tensorboard").exists() and (out / "mine.txt").is_file()
    assert not list(out.glob(".tmp-*"))


def test_a_users_folder_named_like_an_output_is_kept(walk_report, tmp_path):
    """A folder of the user's that bears the name of an output this run does not write is not a stale
    output: it was removed with its contents (rmtree) when the run skipped that figure."""
    from src.localization.ablation import write_outputs

    rep, city, db = walk_report
    out = tmp_path / "out"
    (out / "trajectories.png").mkdir(parents=True)
    (out / "trajectories.png" / "mine.txt").write_text("keep")
    write_outputs(rep, out, city, db_xy=db.xy, plots=False, tensorboard=False)
    assert (out / "trajectories.png" / "mine.txt").read_text() == "keep"
    assert (out / "localize.json").is_file()


def test_tensorboard_failure_never_fails_the_run(walk_report, tmp_path, monkeypatch, capsys):
    """Moving the event files into tensorboard/ fails (e.g. tensorboard/ on another filesystem and no space
    there): a warning, and every other output written -- the staged event file had made the whole set fail."""
    import src.localization.ablation as ab

    rep, city, db = walk_report
    out = tmp_path / "out"

    def no_move(src, dst):
        raise OSError(28, "No space left on device", str(dst))

    monkeypatch.setattr(ab.shutil, "move", no_move)
    files = ab.write_outputs(rep, out, city, db_xy=db.xy)
    assert "TensorBoard logging skipped" in capsys.readouterr().out
    assert "tensorboard" not in files
    assert {"localize.json", "localize.md", "error_cdf.png", "trajectories.png"} <= set(snapshot(out))
    assert not list(out.rglob(".tmp-*"))
