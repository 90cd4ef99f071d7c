"""`python -m src.fusion` config composes and runs on the IPIN recording (skips when absent)."""
from __future__ import annotations

import dataclasses
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hydra import compose, initialize_config_dir

from src.fusion.kalman import FusionConfig, default_config, paper_config, pf_config

REPO = Path(__file__).resolve().parents[2]
IPIN = REPO / "../shared/data/imu/ipin2023/IPIN2023_T3_TrainingTrial01_repetition01.txt"


def _cfg(overrides):
    with initialize_config_dir(config_dir=str(REPO / "conf"), version_base="1.3"):
        return compose(config_name="localize", overrides=overrides)


def test_config_instantiates():
    from hydra.utils import instantiate

    from src.localization.semireal import SimConfig
    from src.fusion.kalman import FusionConfig

    cfg = _cfg(["recording=x", "p=0.9", "fusion.gamma=3.0"])
    f = instantiate(cfg.fusion, _convert_="all")
    s = instantiate(cfg.sim)
    assert isinstance(f, FusionConfig) and f.gamma == 3.0 and f.mode == "ges"
    assert isinstance(s, SimConfig) and s.p == 0.9 and s.k == 25


@pytest.mark.skipif(not IPIN.exists(), reason="IPIN recording (../shared) absent")
def test_cli_writes_json_and_png(tmp_path, capsys):
    from src.localization.cli import semireal as localize

    cfg = _cfg([f"recording={IPIN}", f"output={tmp_path}", "seeds=3", "ps=[0.7]", f"paths.root_dir={tmp_path}",
                f"paths.output_dir={tmp_path}"])
    rep = localize(cfg)
    printed = capsys.readouterr().out
    assert "| PDR-VPR (GES) |" in printed and "| PDR-VPR (EKF) |" in printed and "p = 0.7" in printed
    assert "| oracle |" in printed and "default fusion PDR-VPR (EKF)" in printed
    saved = json.loads((tmp_path / "ablation.json").read_text())
    assert saved["main"]["seeds"] == [0, 1, 2]
    assert saved["table"] == rep["table"]
    assert (tmp_path / "error_cdf.png").stat().st_size > 1000
    assert (tmp_path / "trajectories.png").stat().st_size > 1000


@pytest.mark.parametrize("group, expected", [("default", lambda: default_config()),
                                             ("paper", lambda: paper_config()),
                                             ("pf", lambda: pf_config())])
def test_yaml_defaults_equal_dataclass_defaults(group, expected):
    """conf/fusion/<group>.yaml and the dataclass / paper_config() defaults are the same numbers."""
    from hydra.utils import instantiate

    cfg = _cfg(["recording=x", f"fusion={group}"])
    assert dataclasses.asdict(instantiate(cfg.fusion, _convert_="all")) == dataclasses.asdict(expected())
    from src.localization.semireal import SimConfig

    assert dataclasses.asdict(instantiate(cfg.sim)) == dataclasses.asdict(SimConfig(p=float(cfg.p)))
    assert float(cfg.p) == SimConfig().p


def _run(*args, cwd):
    return subprocess.run([sys.executable, "-m", "src.fusion", *args, f"paths.root_dir={cwd}",
                           f"hydra.run.dir={cwd}/run"], cwd=REPO, capture_output=True, text=True, timeout=120)


@pytest.mark.parametrize("args, words", [(["seeds=0"], ["seeds", ">= 1"]),
                                         (["seeds=-3"], ["seeds"]),
                                         (["ps=[0.5,1.7]"], ["ps", "[0, 1]"]),
                                         (["fusion.filter=ukf"], ["fusion", "filter", "ukf"]),
                                         (["fusion.gate_prob=2"], ["fusion", "gate_prob"])])
def test_cli_bad_fusion_values_one_line_exit_2(tmp_path, args, words):
    rec = tmp_path / "walk.txt"
    rec.write_text("not used: the options are checked first\n")
    p = _run(f"recording={rec}", *args, cwd=tmp_path)
    assert p.returncode == 2, p.stderr
    lines = [l for l in p.stderr.strip().splitlines() if l.strip()]
    assert len(lines) == 1 and lines[0].startswith("error:"), p.stderr
    for w in words:
        assert w in lines[0], lines[0]


SHARED_IPIN = REPO / "../shared/data/imu/ipin2023"
TWO = [SHARED_IPIN / "IPIN2023_T3_TrainingTrial01_repetition01.txt",
       SHARED_IPIN / "more/IPIN2023_T3_TrainingTrial27_repetition01.txt.xz"]


@pytest.mark.skipif(not all(f.exists() for f in TWO), reason="IPIN recordings (../shared) absent")
def test_cli_folder_of_logs_mean_table(tmp_path, capsys):
    """recording=FOLDER: every log (plain or .xz) once, means over the logs, the issue-11 checks."""
    from src.localization.cli import semireal as localize

    logs = tmp_path / "logs"
    (logs / "more").mkdir(parents=True)
    (logs / TWO[0].name).symlink_to(TWO[0].resolve())
    (logs / "more" / TWO[1].name).symlink_to(TWO[1].resolve())
    (logs / "README.md").write_text("not a log\n")
    out = tmp_path / "out"
    cfg = _cfg([f"recording={logs}", f"output={out}", "seeds=2", "ps=[0.7]", "oracle=false", "compare_white=false",
                f"paths.root_dir={tmp_path}", f"paths.output_dir={tmp_path}"])
    rep = localize(cfg)
    printed = capsys.readouterr().out
    assert len(rep["logs"]) == 2 and "over 2 logs" in printed
    for m in ("PDR", "MDR-PDR", "PDR-VPR (GES)", "PDR-VPR (EKF)", "PDR-VPR (PF)"):
        vals = [rep["logs"][n]["0.7"][m] for n in rep["logs"]]
        assert rep["mean"]["0.7"][m] == pytest.approx(np.mean(vals))
    assert "| PDR-VPR (EKF) |" in rep["table"] and "the better pure PDR" in rep["checks"][0]
    saved = json.loads((out / "ablation_all.json").read_text())
    assert saved["mean"] == rep["mean"]
    assert (out / "IPIN2023_T3_TrainingTrial27_repetition01" / "ablation.json").exists()


def test_find_recordings_and_log_names_keep_every_log(tmp_path):
    """Same-named logs in two subfolders, x.txt beside x.csv, trial.rep01/02: every log once, a unique name each
    (only a plain and a compressed copy of one path are one log)."""
    import lzma

    from src.localization.semireal import find_recordings, log_names

    for rel in ("phoneA/walk.txt", "phoneB/walk.txt", "trial.rep01.txt", "trial.rep02.txt", "x.txt", "x.csv",
                "more/T01.txt", "notes.md"):
        (tmp_path / rel).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / rel).write_text("x")
    (tmp_path / "more" / "T01.txt.xz").write_bytes(lzma.compress(b"x"))   # the same log compressed: once
    (tmp_path / "more" / "T02.txt.xz").write_bytes(lzma.compress(b"x"))
    files = find_recordings(tmp_path)
    rel = [f.relative_to(tmp_path).as_posix() for f in files]
    assert rel == ["more/T01.txt", "more/T02.txt.xz", "trial.rep01.txt", "trial.rep02.txt", "phoneA/walk.txt",
                   "phoneB/walk.txt", "x.csv", "x.txt"]                    # by file name, as before
    assert log_names(tmp_path, files) == ["T01", "T02", "trial.rep01", "trial.rep02", "phoneA/walk.txt",
                                          "phoneB/walk.txt", "x.csv", "x.txt"]


def test_log_names_refuses_a_name_two_logs_would_share(tmp_path):
    from src.localization.semireal import find_recordings, log_names
    from src.utils.errors import DataError

    for rel in ("x.txt", "x.csv", "x.txt.csv"):   # x.txt.csv's own name is x.txt, x.txt's fallback too
        (tmp_path / rel).write_text("x")
    with pytest.raises(DataError, match=r"two logs would both be named 'x\.txt'"):
        log_names(tmp_path, find_recordings(tmp_path))


def test_run_folder_writes_one_output_folder_per_log(tmp_path, monkeypatch):
    """Each log's ablation.json in its own folder, one table row each (trial.rep01 and trial.rep02 both wrote
    trial/ablation.json; phoneA/walk.txt was dropped; x.txt and x.csv were one row)."""
    import src.localization.semireal as sr

    logs = tmp_path / "logs"
    for rel in ("phoneA/walk.txt", "phoneB/walk.txt", "trial.rep01.txt", "trial.rep02.txt", "x.txt", "x.csv"):
        (logs / rel).parent.mkdir(parents=True, exist_ok=True)
        (logs / rel).write_text("x")
    seen = {}

    def one_log(f, out, *a, **k):   # stands in for the PDR + ablation of one log (run_folder writes its report)
        rel = Path(f).relative_to(logs).as_posix()
        seen[rel] = out
        value = float(len(seen))
        return {"name": Path(f).stem, "log": rel, "sweep": {"0.7": {"methods": {m: {"p75_mean": value} for m in
                                                                    ("PDR", "MDR-PDR", sr.DEFAULT_METHOD)}}}}

    monkeypatch.setattr(sr, "run_recording", one_log)
    out = tmp_path / "out"
    rep = sr.run_folder(logs, out, FusionConfig(), sr.SimConfig(), seeds=1, ps=[0.7], oracle=False)
    written = {json.loads(p.read_text())["log"]: p.parent.relative_to(out).as_posix()
               for p in out.rglob("ablation.json")}
    assert written == {"phoneA/walk.txt": "phoneA/walk.txt", "phoneB/walk.txt": "phoneB/walk.txt",
                       "trial.rep01.txt": "trial.rep01", "trial.rep02.txt": "trial.rep02", "x.csv": "x.csv",
                       "x.txt": "x.txt"}
    assert set(seen.values()) == {None}     # the logs' files are written together, once every log has run
    assert sorted(rep["logs"]) == sorted(written.values()) and len(set(written.values())) == 6
    assert rep["mean"]["0.7"]["PDR"] == pytest.approx(3.5)   # the mean over all six logs


@pytest.mark.skipif(not IPIN.exists(), reason="IPIN recording (../shared) absent")
def test_split_leaving_nothing_to_observe_is_one_line_naming_the_recording(tmp_path, monkeypatch):
    """sim.obs_offset past the last ground-truth point: a DataError naming the log, before the PDR runs
    (was a plain ValueError from inside the ablation)."""
    import src.pdr.pipeline as pipeline
    from src.localization.cli import semireal
    from src.utils.errors import DataError

    def no_pdr(*a, **k):
        raise AssertionError("the PDR ran before the split was checked")

    monkeypatch.setattr(pipeline, "run_pdr_pair", no_pdr)
    cfg = _cfg([f"recording={IPIN}", f"output={tmp_path}", "seeds=1", "ps=[0.7]", "sim.obs_offset=1000",
                f"paths.root_dir={tmp_path}", f"paths.output_dir={tmp_path}"])
    with pytest.raises(DataError, match=rf"{IPIN.name}: semi-real split of \d+ ground-truth points leaves no "
                                        r"observation or no held-out point \(obs_every=2, obs_offset=1000\)") as ei:
        semireal(cfg)
    assert "\n" not in str(ei.value)
