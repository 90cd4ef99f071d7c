"""`python -m src.fusion` config composes and runs on the IPIN recording (skips when absent)."""
from __future__ import annotations

import json
from pathlib import Path

import pytest
from hydra import compose, initialize_config_dir

REPO = Path(__file__).resolve().parents[2]
IPIN = REPO / "../shared/data/imu/ipin2023/IPIN2023_T3_TrainingTrial01_repetition01.txt"


def _cfg(overrides):
    with initialize_config_dir(config_dir=str(REPO / "conf"), version_base="1.3"):
        return compose(config_name="localize", overrides=overrides)


def test_config_instantiates():
    from hydra.utils import instantiate

    from src.fusion.ablation import SimConfig
    from src.fusion.kalman import FusionConfig

    cfg = _cfg(["recording=x", "p=0.9", "fusion.gamma=3.0"])
    f = instantiate(cfg.fusion, _convert_="all")
    s = instantiate(cfg.sim)
    assert isinstance(f, FusionConfig) and f.gamma == 3.0 and f.mode == "ges"
    assert isinstance(s, SimConfig) and s.p == 0.9 and s.k == 25


@pytest.mark.skipif(not IPIN.exists(), reason="IPIN recording (../shared) absent")
def test_cli_writes_json_and_png(tmp_path, capsys):
    from src.fusion.__main__ import localize

    cfg = _cfg([f"recording={IPIN}", f"output={tmp_path}", "seeds=3", "ps=[0.7]", f"paths.root_dir={tmp_path}",
                f"paths.output_dir={tmp_path}"])
    rep = localize(cfg)
    printed = capsys.readouterr().out
    assert "| PDR-VPR (GES) |" in printed and "p = 0.7" in printed
    saved = json.loads((tmp_path / "ablation.json").read_text())
    assert saved["main"]["seeds"] == [0, 1, 2]
    assert saved["table"] == rep["table"]
    assert (tmp_path / "error_cdf.png").stat().st_size > 1000
    assert (tmp_path / "trajectories.png").stat().st_size > 1000
