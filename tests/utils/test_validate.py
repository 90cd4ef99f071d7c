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
