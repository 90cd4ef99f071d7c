"""Review 10 (extension): a researcher's own backbone / aggregator through every reader of the model.

* B5: a backbone class without ``pretrained`` / ``weights`` / ``init_from`` parameters (base.py's contract is
  ``out_channels``, ``layers()``, ``stages``) is rebuilt by load_place_model, complexity, hubconf and speed
  with its own options, not refused with "weights do not fit model_cfg (... unexpected keyword 'pretrained')".
* B3: src.complexity compares a model with the paper's Table 1 figures only when it is the paper's
  configuration, and names it from its backbone and aggregator (``MSGC-GeMLike``); the demo's report names
  the model and the untrained row from what ran.
* B8: hubconf's ``msgc_netvlad`` refuses a GeM checkpoint in one line naming the aggregator; the generic
  ``place_model`` entry point returns whatever model a checkpoint holds.
* B9: src.bench accepts any conf/backbone/*.yaml name and uses the configured aggregator.
* B10: a TorchScript export to an output path without a suffix is written (torch.jit.save needs a stem).
"""
from __future__ import annotations

from pathlib import Path

import pytest
import torch
import torch.nn as nn
import torch.nn.functional as F
from omegaconf import OmegaConf

from src.models import place_model as pm
from src.models.backbones.base import Backbone
from src.models.place_model import build_place_model, load_place_model
from src.utils.errors import DataError

REPO = Path(__file__).resolve().parents[2]
HERE = __name__  # tests.models.test_review10_extension
PLAIN = {"_target_": f"{HERE}.PlainBackbone", "name": "plain", "width": 4}
NETVLAD = {"_target_": "src.models.netvlad.NetVLAD", "num_clusters": 4, "dim": None}
GEM = {"_target_": f"{HERE}.GeMLike", "dim": None, "p": 3.0}
TINY_MSGC = {"_target_": "src.models.backbones.msgc.MSGCBackbone", "name": "msgc", "stem_channels": [8, 8, 16],
             "widths": [16, 16, 32, 32], "strides": [1, 2, 1, 2], "expansions": [1, 1, 1, 1], "groups": 4}


def _block(cin: int, cout: int) -> nn.Sequential:
    return nn.Sequential(nn.Conv2d(cin, cout, 3, stride=2, padding=1, bias=False), nn.BatchNorm2d(cout), nn.ReLU())


class PlainBackbone(Backbone):
    """Only its own options: no pretrained / weights / init_from (base.py lists none of them as required)."""

    def __init__(self, name: str = "plain", width: int = 4) -> None:
        super().__init__()
        self.block1, self.block2 = _block(3, width), _block(width, 2 * width)
        self.out_channels = 2 * width
        self.stages = {"block1": 0, "block2": 1}

    def layers(self):
        return [("block1", self.block1), ("block2", self.block2)]


class GeMLike(nn.Module):
    """GeM pooling as a user adds it (conf/aggregator/gem.yaml)."""

    def __init__(self, dim: int | None = None, p: float = 3.0) -> None:
        super().__init__()
        self.dim = int(dim)
        self.p = nn.Parameter(torch.ones(1) * float(p))

    @property
    def output_dim(self) -> int:
        return self.dim

    def forward(self, x):
        return F.normalize(x.clamp(min=1e-6).pow(self.p).mean((-2, -1)).pow(1.0 / self.p).flatten(1), dim=1)


@pytest.fixture
def own_classes(monkeypatch):
    """This module's classes count as conf/backbone/*.yaml and conf/aggregator/*.yaml targets (as the YAMLs
    of a user's extension would make them), without adding files to conf/."""
    orig = pm._conf_targets
    extra = {"backbone": {PLAIN["_target_"]}, "aggregator": {GEM["_target_"]}}
    monkeypatch.setattr(pm, "_conf_targets", lambda group: orig(group) | extra.get(group, set()))


def _write_ckpt(path: Path, bcfg: dict, acfg: dict) -> nn.Module:
    torch.manual_seed(0)
    model = build_place_model(bcfg, acfg)
    with torch.no_grad():
        for p in model.parameters():
            p.add_(0.01 * torch.randn_like(p))
    torch.save({"state_dict": {f"model.{k}": v for k, v in model.state_dict().items()},
                "hyper_parameters": {"model_cfg": {"backbone": bcfg, "aggregator": acfg}}}, path)
    return model.eval()


# ------------------------------------------------------------------------------------------- B5 ----

def test_without_weights_sets_only_the_keys_the_config_has_or_the_class_takes():
    from src.models.place_model import without_weights

    assert without_weights(PLAIN) == PLAIN  # the class takes none of them, the config has none
    got = without_weights({**PLAIN, "weights": "/old/w.pt"})  # a key of the config is always reset
    assert got == {**PLAIN, "weights": None}
    msgc = without_weights({k: v for k, v in TINY_MSGC.items()})  # MSGC takes all three
    assert msgc["pretrained"] is False and msgc["weights"] is None and msgc["init_from"] is None
    assert without_weights({"_target_": "src.models.backbones.build_backbone", "name": "msgc"}, pretrained=True) \
        == {"_target_": "src.models.backbones.build_backbone", "name": "msgc", "pretrained": True, "weights": None,
            "init_from": None}


def test_a_backbone_without_weight_options_is_reloaded_from_its_checkpoint(tmp_path, own_classes):
    ref = _write_ckpt(tmp_path / "plain.ckpt", PLAIN, NETVLAD)
    model = load_place_model(tmp_path / "plain.ckpt")
    x = torch.randn(2, 3, 32, 48)
    with torch.no_grad():
        torch.testing.assert_close(model(x), ref(x))


def test_complexity_counts_a_backbone_without_weight_options():
    from src.models.complexity import complexity_table

    r = complexity_table({"plain": PLAIN}, NETVLAD, (64, 64))["plain"]
    assert r["descriptor_dim"] == 4 * 8 and r["local_dim"] == 8 and not r["paper_config"]


def test_hub_place_model_entry_point_loads_any_backbone_and_aggregator(tmp_path, own_classes):
    ref = _write_ckpt(tmp_path / "plain_gem.ckpt", PLAIN, GEM)
    model = torch.hub.load(str(REPO), "place_model", source="local", ckpt=str(tmp_path / "plain_gem.ckpt"))
    assert not model.training and isinstance(model.aggregator, GeMLike) and model.descriptor_dim == 8
    x = torch.randn(1, 3, 32, 32)
    with torch.no_grad():
        torch.testing.assert_close(model(x), ref(x))
    with pytest.raises(DataError, match="give ckpt="):
        torch.hub.load(str(REPO), "place_model", source="local")


# ------------------------------------------------------------------------------------------- B8 ----

def test_msgc_netvlad_refuses_a_gem_checkpoint_naming_its_aggregator(tmp_path, own_classes):
    _write_ckpt(tmp_path / "msgc_gem.ckpt", TINY_MSGC, GEM)
    with pytest.raises(DataError) as e:
        torch.hub.load(str(REPO), "msgc_netvlad", source="local", ckpt=str(tmp_path / "msgc_gem.ckpt"))
    msg = str(e.value)
    assert "\n" not in msg and "GeMLike aggregator" in msg and "not NetVLAD" in msg and "place_model" in msg
    model = torch.hub.load(str(REPO), "place_model", source="local", ckpt=str(tmp_path / "msgc_gem.ckpt"))
    assert isinstance(model.aggregator, GeMLike) and model.descriptor_dim == 32
    _write_ckpt(tmp_path / "plain.ckpt", PLAIN, NETVLAD)  # another backbone: pointed at the generic one
    with pytest.raises(DataError, match=r"holds a plain model, not msgc \(load it with the place_model entry"):
        torch.hub.load(str(REPO), "msgc_netvlad", source="local", ckpt=str(tmp_path / "plain.ckpt"))


def test_hubconf_docstring_documents_the_generic_entry_point():
    text = (REPO / "hubconf.py").read_text()
    assert '"place_model", source="local", ckpt=' in text and "place_model(ckpt=...)" in text


# ------------------------------------------------------------------------------------------- B3 ----

def without_weights(cfg: dict) -> dict:
    return {**cfg, "pretrained": False, "weights": None, "init_from": None}  # conf/backbone/msgc.yaml has them


def _conf_cfg(group: str, name: str) -> dict:
    return OmegaConf.to_container(OmegaConf.load(REPO / "conf" / group / f"{name}.yaml"), resolve=True)


def test_paper_figures_only_for_the_papers_configuration():
    from src.models.complexity import is_paper_config

    msgc, netvlad = without_weights(_conf_cfg("backbone", "msgc")), _conf_cfg("aggregator", "netvlad")
    paper = build_place_model(msgc, netvlad)
    assert is_paper_config(paper, "msgc")
    assert not is_paper_config(build_place_model(msgc, GEM), "msgc")  # aggregator=gem under the label msgc
    assert not is_paper_config(build_place_model({**msgc, "widths": [64, 128, 256, 512]}, netvlad), "msgc")
    paper.aggregator = build_place_model(TINY_MSGC, {**netvlad, "num_clusters": 32}).aggregator
    assert not is_paper_config(paper, "msgc")  # K=32: another NetVLAD
    assert not is_paper_config(build_place_model(TINY_MSGC, netvlad), "msgc")  # other MSGC options


def test_complexity_of_msgc_gem_has_no_paper_figure_and_is_named_so(capsys):
    from src.models.complexity import markdown_table, run_complexity

    cfg = OmegaConf.create({"models": {"msgc": _conf_cfg("backbone", "msgc")}, "aggregator": GEM,
                            "input_size": [224, 224], "output": None, "only": None, "num_threads": 1})
    r = run_complexity(cfg)["msgc"]
    assert not {"paper_macs", "paper_params", "macs_rel_err", "params_rel_err"} & set(r)
    assert r["aggregator"] == "GeMLike" and r["paper_config"] is False
    out = capsys.readouterr().out
    row = [ln for ln in out.splitlines() if ln.startswith("| MSGC")]
    assert len(row) == 1 and row[0].startswith("| MSGC-GeMLike |") and row[0].split("|")[4].strip() == "-"
    assert "MSGC-GeMLike: no paper figure" in out
    assert markdown_table({"msgc": {**r, "aggregator": "NetVLAD"}}).splitlines()[-1].startswith("| MSGC-NetVLAD |")


def test_demo_report_names_the_aggregator_and_whether_kmeans_ran():
    from src.training.report import report

    base = {"data": "synthetic", "metrics": {"test/R@1": 30.0}, "untrained_metrics": {"test/R@1": 10.0},
            "timings_s": {"fit": 1.0}, "output_dir": "/out", "best_checkpoint": "/out/best.ckpt"}
    text = report({**base, "backbone": "tinycnn", "aggregator": "GeM", "kmeans_init": False}, 1.0).splitlines()
    assert "| tinycnn-GeM | R@1 |" in text and "| untrained (random init, GeM, no k-means init) | 10.0 |" in text
    text = report({**base, "backbone": "msgc", "aggregator": "NetVLAD", "kmeans_init": True}, 1.0).splitlines()
    assert "| MSGC-NetVLAD | R@1 |" in text and "| untrained (random init, k-means NetVLAD) | 10.0 |" in text


@pytest.mark.parametrize("target, enabled, ckpt, want", [
    ("src.models.netvlad.NetVLAD", True, None, {"aggregator": "NetVLAD", "kmeans_init": True}),
    ("src.models.netvlad.NetVLAD", False, None, {"aggregator": "NetVLAD", "kmeans_init": False}),
    ("src.models.netvlad.NetVLAD", True, "last.ckpt", {"aggregator": "NetVLAD", "kmeans_init": False}),
    (GEM["_target_"], True, None, {"aggregator": "GeMLike", "kmeans_init": False}),  # skipped for GeM
])
def test_demo_model_info_from_the_run_config(target, enabled, ckpt, want):
    from src.demo import model_info

    cfg = OmegaConf.create({"aggregator": {"_target_": target}, "ckpt_path": ckpt,
                            "task": {"netvlad_init": {"enabled": enabled}}})
    assert model_info(cfg) == want


# ------------------------------------------------------------------------------------------- B9 ----

@pytest.fixture
def bench_conf(tmp_path, monkeypatch):
    """A conf/ with a user's backbone YAML (plain) next to msgc, for src.models.speed."""
    from src.models import speed

    (tmp_path / "backbone").mkdir()
    (tmp_path / "aggregator").mkdir()
    OmegaConf.save(OmegaConf.create(PLAIN), tmp_path / "backbone" / "plain.yaml")
    OmegaConf.save(OmegaConf.create(TINY_MSGC), tmp_path / "backbone" / "msgc.yaml")
    OmegaConf.save(OmegaConf.create(NETVLAD), tmp_path / "aggregator" / "netvlad.yaml")
    monkeypatch.setattr(speed, "_CONF", tmp_path)
    return speed


def _speed_cfg(models, aggregator=None):
    cfg = {"speed": {"models": models, "sizes": [[32, 32]], "batches": [1], "formats": ["nchw"], "dtypes": ["fp32"],
                     "threads": 1, "repeats": 1, "min_time": 0.0}, "output": None}
    if aggregator is not None:
        cfg["aggregator"] = aggregator
    return OmegaConf.create(cfg)


def test_bench_takes_any_backbone_yaml_and_the_configured_aggregator(bench_conf, capsys):
    assert bench_conf.model_names() == ["msgc", "plain", "msgc-fused"]
    res = bench_conf.run_speed(_speed_cfg(["plain", "msgc-fused"], aggregator=GEM))
    assert {r["model"] for r in res} == {"plain", "msgc-fused"} and {r["aggregator"] for r in res} == {"GeMLike"}
    assert "each with the GeMLike aggregator" in capsys.readouterr().out
    models = bench_conf.build_models(["plain"])  # no aggregator: NetVLAD, as before
    assert type(models["plain"].aggregator).__name__ == "NetVLAD"
    with pytest.raises(DataError, match="speed.models: 'resnet18' is not one of msgc, plain, msgc-fused"):
        bench_conf.run_speed(_speed_cfg(["resnet18"]))
    with pytest.raises(DataError, match="aggregator: NetVLAD: num_clusters must be positive"):
        bench_conf.run_speed(_speed_cfg(["plain"], aggregator={**NETVLAD, "num_clusters": 0}))


# ------------------------------------------------------------------------------------------ B10 ----

def test_torchscript_export_to_a_path_without_a_suffix(tmp_path):
    from src.models.export import export_model

    model = build_place_model(PLAIN, NETVLAD).eval()
    out = tmp_path / "model_ts"
    info = export_model(model, out, "torchscript", image_size=(32, 32))
    assert info["path"] == str(out) and info["max_cosine_distance"] < 1e-4
    assert sorted(p.name for p in tmp_path.iterdir()) == ["model_ts"]  # no temporary left behind
    x = torch.randn(1, 3, 32, 32)
    with torch.no_grad():
        torch.testing.assert_close(torch.jit.load(str(out))(x), model(x))
