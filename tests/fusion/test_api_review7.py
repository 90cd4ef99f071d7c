"""Review 7 (api): a step field that is no number (heading=None) and a FusionConfig value of the wrong type are one
ValueError line naming it, not a raw TypeError; FusionConfig.seed is an integer in [0, 2**32 - 1], checked before
any work (fusion.seed=-1 crashed seconds into a run)."""
from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from src.fusion.kalman import FusionConfig, default_config, make_filter, paper_config, pf_config
from src.fusion.streaming import StreamingLocalizer
from src.utils.errors import DataError
from tests.conftest import compose_cfg


def _step(**over):
    return SimpleNamespace(**{"t": 1.0, "length": 0.7, "heading": 0.0, "heading_var": 0.01, **over})


@pytest.mark.parametrize("field, v", [("heading", None), ("length", "abc"), ("heading_var", [0.1, 0.2])])
def test_push_step_names_the_step_and_the_field_that_is_no_number(field, v):
    loc = StreamingLocalizer(None, paper_config(), 100.0, start_xy=(0, 0))
    loc.push_candidates(0.5, np.zeros((3, 2)))
    with pytest.raises(ValueError, match=rf"^StreamingLocalizer\.push_step: step 0 {field} must be a number, got"):
        loc.push_step(_step(**{field: v}))
    assert loc.num_steps == 0 and len(loc._pending) == 1          # refused: nothing consumed
    loc.push_step(_step())
    assert loc.num_steps == 1 and loc.result().used_rank[0] >= -1


def test_push_step_names_a_bad_alt_step_field():
    loc = StreamingLocalizer(None, default_config(), 100.0, start_xy=(0, 0))
    with pytest.raises(ValueError, match=r"^StreamingLocalizer\.push_step: alt_step 0 heading must be a number"):
        loc.push_step(_step(), _step(heading=None))
    with pytest.raises(ValueError, match=r"alt_step 0 lacks a field"):
        loc.push_step(_step(), SimpleNamespace(length=0.7))
    loc.push_step(_step(), _step())
    assert loc.num_steps == 1


@pytest.mark.parametrize("kw, match", [(dict(obs_std="2"), r"obs_std must be a number, got '2'"),
                                       (dict(gamma=None), r"gamma must be a number, got None"),
                                       (dict(top_k=True), r"top_k must be a number"),
                                       (dict(max_gate_m="15"), r"max_gate_m must be a number or null"),
                                       (dict(seed="abc"), r"seed must be a number"),
                                       (dict(seed=-1), r"seed must be an integer in \[0, 4294967295\], got -1"),
                                       (dict(seed=2**32), r"seed must be an integer in \[0, 4294967295\]"),
                                       (dict(seed=1.5), r"seed must be an integer")])
def test_fusion_config_type_errors_are_one_line(kw, match):
    with pytest.raises(ValueError, match=rf"^FusionConfig\.{match}") as exc:
        FusionConfig(**kw)
    assert "\n" not in str(exc.value)


def test_fusion_config_takes_numpy_numbers_and_the_seed_range():
    cfg = FusionConfig(obs_std=np.float32(2.0), seed=np.int64(7), heading_std0=None)
    assert cfg.seed == 7 and type(cfg.seed) is int
    make_filter(pf_config(seed=2**32 - 1, particles=10), (0.0, 0.0))      # the particle filter takes the largest
    make_filter(pf_config(seed=0, particles=10), (0.0, 0.0))


@pytest.mark.parametrize("seed", ["-1", "abc"])
def test_localize_checks_fusion_seed_before_the_city_loads(tmp_path, seed):
    from src.localization.cli import run_walks

    missing = tmp_path / "no_city_here"
    cfg = compose_cfg("localize", ["walk=short", f"data.root={missing}", "vpr=oracle", "fusion=pf",
                                   f"fusion.seed={seed}"], tmp_path)
    with pytest.raises(DataError, match=r"^fusion: FusionConfig\.seed must be"):
        run_walks(cfg)
    assert not missing.exists()


@pytest.mark.parametrize("field", ["particles", "top_k"])
def test_fusion_config_counts_must_be_whole(field):
    """A count given as 1000.7 was cut to 1000 without a word."""
    with pytest.raises(ValueError, match=f"FusionConfig.{field} must be an integer >= {2 if field == 'particles' else 1}"):
        FusionConfig(**{field: 10.7})
    assert getattr(FusionConfig(**{field: 10.0}), field) == 10


def test_particle_filter_needs_two_particles():
    """Review 9: with one particle the weight is renormalised to 1 after every list, so no fix could move the
    track, while the result reported the fixes as accepted (rank 0)."""
    with pytest.raises(ValueError, match=r"FusionConfig.particles must be an integer >= 2"):
        FusionConfig(filter="pf", particles=1)
    assert FusionConfig(filter="pf", particles=2).particles == 2
