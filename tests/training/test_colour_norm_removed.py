"""`task.datamodule.colour_norm` (removed): a training config that sets it fails before any work with one
line naming the key and pointing to the model's `input_norm`; `input_norm` itself passes the check."""
from __future__ import annotations

import pytest

from src.training.validation import validate_train
from src.utils.errors import DataError
from tests.conftest import compose_cfg


def test_old_config_with_colour_norm_is_one_line_error(tmp_path):
    cfg = compose_cfg("train", ["experiment=demo", "task.datamodule.colour_norm={}"], tmp_path)
    with pytest.raises(DataError, match=r"^task.datamodule.colour_norm was removed.*use input_norm=\{\}") as err:
        validate_train(cfg)
    assert "\n" not in str(err.value)


def test_input_norm_config_passes_validation(tmp_path):
    validate_train(compose_cfg("train", ["experiment=demo"], tmp_path))  # the demo sets input_norm: {}
