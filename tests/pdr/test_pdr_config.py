"""conf/pdr.yaml + conf/pdr/*.yaml compose, instantiate PDRConfig, and match its defaults."""
from __future__ import annotations

from dataclasses import asdict

import pytest
from hydra.utils import instantiate
from omegaconf import OmegaConf

from src.pdr.config import PDRConfig
from tests.conftest import CONF, compose_cfg


@pytest.mark.parametrize("option", sorted(p.stem for p in (CONF / "pdr").glob("*.yaml")))
def test_pdr_options_compose_and_instantiate(option, tmp_path):
    cfg = compose_cfg("pdr", ["recording=x", f"pdr={option}"], tmp_path)
    top = {k: cfg[k] for k in cfg if k != "hydra"}
    OmegaConf.to_container(OmegaConf.create(top), resolve=True, throw_on_missing=False)
    pc = instantiate(cfg.pdr, _convert_="all")
    assert isinstance(pc, PDRConfig)
    assert pc.use_mdr == (option not in ("no_mdr", "madgwick_no_mdr"))
    assert pc.mdr_mode == {"paper": "paper", "band": "band", "madgwick_no_mdr": "band"}.get(option, "kf")


def test_default_yaml_matches_dataclass_defaults(tmp_path):
    cfg = compose_cfg("pdr", ["recording=x"], tmp_path)
    from_yaml = asdict(instantiate(cfg.pdr, _convert_="all"))
    assert from_yaml == asdict(PDRConfig())


@pytest.mark.parametrize("option", sorted(p.stem for p in (CONF / "pdr").glob("*.yaml")))
def test_preset_outside_hydra_equals_the_composed_one(option, tmp_path):
    """PDRConfig.preset (for benchmarks) follows the defaults chain exactly as pdr=<option> composes it."""
    cfg = compose_cfg("pdr", ["recording=x", f"pdr={option}"], tmp_path)
    assert asdict(PDRConfig.preset(option)) == asdict(instantiate(cfg.pdr, _convert_="all"))
    assert PDRConfig.preset(option, beta=0.2).beta == 0.2


def test_unknown_preset_is_one_line():
    with pytest.raises(ValueError, match=r"pdr preset 'nope': no .*nope.yaml \(presets: \["):
        PDRConfig.preset("nope")
