"""check_float: a finite number, else one line naming the key."""
from __future__ import annotations

import pytest
from omegaconf import OmegaConf

from src.utils.errors import DataError
from src.utils.validate import check_float


@pytest.mark.parametrize("text", ["inf", "-inf", "nan"])
def test_non_finite_values_are_rejected_naming_the_key(text):
    cfg = OmegaConf.from_dotlist([f"opt.lr={text}"])  # how Hydra parses lr=inf
    with pytest.raises(DataError, match=r"^opt\.lr=.*: expected a finite number") as e:
        check_float(cfg, "opt.lr")
    assert "\n" not in str(e.value)
    with pytest.raises(DataError, match=r"^opt\.lr="):
        check_float(cfg, "opt.lr", lo=0.0, lo_open=True)


def test_finite_values_pass():
    cfg = OmegaConf.create({"lr": 1e-3, "n": 2})
    assert check_float(cfg, "lr", lo=0.0, lo_open=True) == 1e-3 and check_float(cfg, "n") == 2.0


@pytest.mark.parametrize("app", ["retrieve", "localize"])
def test_a_fixed_output_folder_in_a_multirun_is_refused(monkeypatch, tmp_path, app):
    """``src.retrieve -m ... output=DIR`` / ``src.localize -m ... output=DIR``: every job wrote the same
    folder, each overwriting the previous job's results (check_output_dir is their shared check)."""
    from hydra.core.hydra_config import HydraConfig

    from src.utils.validate import check_output_dir, in_multirun
    from tests.conftest import compose_cfg

    monkeypatch.setattr(HydraConfig.instance(), "cfg", HydraConfig.instance().cfg)  # undone at teardown
    cfg = compose_cfg(app, [f"output={tmp_path / 'shared'}", "hydra.mode=MULTIRUN"], tmp_path)
    assert in_multirun()
    with pytest.raises(DataError, match=r"^output=.*shared: in a multirun \(-m\) every job would write this same output"):
        check_output_dir(cfg)
    assert not (tmp_path / "shared").exists()
    cfg.output = str(tmp_path / "out" / "mine")      # inside the job's own folder: distinct per job
    assert check_output_dir(cfg) == tmp_path / "out" / "mine"
    single = compose_cfg(app, [f"output={tmp_path / 'shared'}", "hydra.mode=RUN"], tmp_path)
    assert check_output_dir(single) == tmp_path / "shared"
