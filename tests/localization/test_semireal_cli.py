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
