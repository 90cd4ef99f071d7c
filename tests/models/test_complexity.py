"""Paper Table 1 complexity under the thop convention, from the repository's configs."""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from src.models.complexity import PAPER_TABLE1, complexity_table

REPO = Path(__file__).resolve().parents[2]


def _compose(overrides=()):
    from hydra import compose, initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra

    GlobalHydra.instance().clear()
    with initialize_config_dir(config_dir=str(REPO / "conf"), version_base="1.3"):
        cfg = compose(config_name="complexity", overrides=list(overrides))
    GlobalHydra.instance().clear()
    return cfg


def _table(names):
    from omegaconf import OmegaConf

    cfg = _compose()
    models = {k: v for k, v in OmegaConf.to_container(cfg.models).items() if k in names}
    return complexity_table(models, OmegaConf.to_container(cfg.aggregator))


@pytest.fixture(scope="module")
def results():
    """All models but VGG16 (its thop pass at 224 is the slow one, see the slow test)."""
    import torch

    n = torch.get_num_threads()
    torch.set_num_threads(1)  # counts do not depend on threads; 1 thread is robust on a busy machine
    try:
        res = _table({"alexnet", "mobilenetv3", "ghostnet", "msgc"})
    finally:
        torch.set_num_threads(n)
    return json.loads(json.dumps(res))  # as written to JSON


def _check_paper(r, name):
    macs, params = PAPER_TABLE1[name]
    assert r["macs_224"] == pytest.approx(macs, rel=5e-3)
    assert r["params_paper"] == pytest.approx(params, rel=5e-3)


@pytest.mark.parametrize("name", ["alexnet", "mobilenetv3", "ghostnet"])
def test_baselines_reproduce_paper_within_half_percent(results, name):
    _check_paper(results[name], name)


@pytest.mark.parametrize("name", ["alexnet", "mobilenetv3"])
def test_torchvision_baselines_match_to_printed_digits(results, name):
    macs, params = PAPER_TABLE1[name]
    assert round(results[name]["macs_224"], 2) == pytest.approx(macs, abs=0.011)
    assert round(results[name]["params_paper"], 2) == params


@pytest.mark.slow
def test_vgg16_reproduces_paper_and_conv5_freezing():
    r = _table({"vgg16"})["vgg16"]
    _check_paper(r, "vgg16")
    assert round(r["macs_224"], 2) == pytest.approx(15353.05, abs=0.011) and round(r["params_paper"], 2) == 14.75
    # NetVLAD protocol freezing from conv/vgg16.yaml: conv5_1..conv5_3 + NetVLAD (conv + centroids)
    assert r["params_trainable"] == pytest.approx((3 * (512 * 512 * 9 + 512) + 64 * 512 * 2 + 64) / 1e6)
    assert r["params_total"] - r["params_paper"] == pytest.approx(64 * 512 / 1e6, abs=1e-9)


def test_msgc_hits_targets(results):
    r = results["msgc"]
    assert r["macs_224"] == pytest.approx(181.24, rel=0.03)
    assert r["params_paper"] == pytest.approx(1.11, rel=0.02)
    assert round(r["params_paper"], 2) == 1.11


def test_convention_excludes_only_centroids_and_reports_real_totals(results):
    for name, r in results.items():
        k_times_d = r["descriptor_dim"] / 1e6  # NetVLAD centroids: K*D parameters
        counted = r.get("params_paper_ref_impl", r["params_paper"])
        assert r["params_total"] - counted == pytest.approx(k_times_d, abs=1e-9)
        assert r["descriptor_dim"] == 64 * r["local_dim"]
        assert r["macs_224_total"] > r["macs_224"]
    assert results["msgc"]["params_trainable"] == pytest.approx(results["msgc"]["params_total"])
    # the reference GhostNet implementation's SE pool and BN close most of the gap to the paper
    g = results["ghostnet"]
    assert abs(g["macs_224_ref_impl"] - 156.31) < abs(g["macs_224"] - 156.31)
    assert round(g["macs_224_ref_impl"], 2) == 156.31  # BatchNormAct2d at thop's 4 MACs per element
    assert g["params_paper_ref_impl"] - g["params_paper"] == pytest.approx(2 * 960 / 1e6)  # BatchNormAct2d


def test_cli_prints_markdown_table(tmp_path):
    out = tmp_path / "c.json"
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    proc = subprocess.run([sys.executable, "-m", "src.complexity", "only=[msgc]", f"output={out}"], cwd=tmp_path,
                          capture_output=True, text=True, timeout=120, env=env)
    assert proc.returncode == 0, proc.stderr
    assert "| MSGC-NetVLAD |" in proc.stdout and "FLOPS (M)" in proc.stdout
    data = json.loads(out.read_text())
    assert set(data) == {"msgc"}
    assert {"macs_224", "params_paper", "params_total", "params_trainable", "descriptor_dim"} <= set(data["msgc"])
    assert sorted(p.name for p in tmp_path.iterdir()) == ["c.json"]  # no Hydra run dirs left behind


def _msgc_cfgs(**over):
    from omegaconf import OmegaConf

    cfg = _compose()
    bcfg = OmegaConf.to_container(cfg.models.msgc)
    bcfg.update(over)
    return {"msgc": bcfg}, OmegaConf.to_container(cfg.aggregator)


@pytest.mark.parametrize("over, problem", [({"groups": 5}, "groups=5 must divide"),
                                           ({"trainable_from": "block9"}, "trainable_from")])
def test_bad_backbone_option_is_one_line_naming_the_models_key(over, problem):
    """A bad architecture option is a DataError (the CLI's one line, exit 2), not a traceback."""
    from src.utils.errors import DataError

    models, agg = _msgc_cfgs(**over)
    with pytest.raises(DataError) as e:
        complexity_table(models, agg, (64, 64))
    msg = str(e.value)
    assert msg.startswith("models.msgc: ") and problem in msg and "\n" not in msg


def test_other_input_size_is_not_compared_with_the_papers_224_figures():
    from src.models.complexity import markdown_table

    models, agg = _msgc_cfgs()
    r = complexity_table(models, agg, (96, 128))["msgc"]
    assert r["input_size"] == [96, 128]
    assert not {"paper_macs", "paper_params", "macs_rel_err", "params_rel_err"} & set(r)
    assert r["macs_224"] < PAPER_TABLE1["msgc"][0] / 3  # the MACs at 96x128, not at 224x224
    row = markdown_table({"msgc": r}).splitlines()[-1]
    assert row.split("|")[4].strip() == "-"  # no paper column at this size


def test_reference_rule_counts_batchnormact_as_thop_counts_an_affine_batchnorm():
    """thop: 4 MACs per element for an affine BatchNorm (2 to normalise, 2 for scale and shift)."""
    import torch.nn as nn
    from timm.layers import BatchNormAct2d

    from src.models.complexity import thop_counts, timm_reference_rules

    class Net(nn.Module):
        def __init__(self, bn):
            super().__init__()
            self.conv, self.bn = nn.Conv2d(3, 8, 1, bias=False), bn

        def forward(self, x):
            return self.bn(self.conv(x))

    conv_macs = 8 * 3 * 10 * 12
    plain, _ = thop_counts(Net(nn.BatchNorm2d(8)), (10, 12))
    assert plain == conv_macs + 4 * 8 * 10 * 12
    timm_bn, _ = thop_counts(Net(BatchNormAct2d(8)), (10, 12), timm_reference_rules())
    assert timm_bn == plain
