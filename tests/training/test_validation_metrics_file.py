"""Paths review, bug 7: ``src.train metrics_file=`` is checked before any work (it was written only after fit and
test, so an unwritable target ended a full training run with exit 2 and its run folder removed)."""
from __future__ import annotations

import os

import pytest

from src.training.validation import validate_train
from src.utils.errors import DataError
from tests.conftest import compose_cfg


def _cfg(tmp_path, *opts):
    return compose_cfg("train", ["data.preset=tiny", *opts], tmp_path)


def test_metrics_file_that_is_a_folder_is_refused_before_training(tmp_path):
    (tmp_path / "existing_dir").mkdir()
    with pytest.raises(DataError) as e:
        validate_train(_cfg(tmp_path, f"metrics_file={tmp_path / 'existing_dir'}"))
    assert str(e.value) == f"{tmp_path / 'existing_dir'}: metrics_file is a folder, expected a file path"


def test_metrics_file_under_a_file_or_an_unwritable_folder_is_refused(tmp_path, monkeypatch):
    (tmp_path / "a_file").write_text("")
    with pytest.raises(DataError, match=r"metrics_file: cannot create it, .*a_file is a file, not a folder"):
        validate_train(_cfg(tmp_path, f"metrics_file={tmp_path / 'a_file' / 'm.json'}"))
    ro = tmp_path / "ro"
    ro.mkdir()
    real = os.access
    monkeypatch.setattr(os, "access", lambda p, mode, *a, **k: False if os.path.realpath(p) == str(ro)
                        else real(p, mode, *a, **k))   # root passes a chmod: simulated
    with pytest.raises(DataError, match=rf"^{ro / 'm.json'}: metrics_file: folder {ro} is not writable$"):
        validate_train(_cfg(tmp_path, f"metrics_file={ro / 'm.json'}"))


def test_default_relative_and_no_metrics_file_pass(tmp_path):
    validate_train(_cfg(tmp_path))                           # metrics.json in the (not yet created) run folder
    validate_train(_cfg(tmp_path, "metrics_file=sub/m.json"))
    validate_train(_cfg(tmp_path, "metrics_file=null"))
    (tmp_path / "out").mkdir()
    (tmp_path / "out" / "metrics.json").mkdir()              # relative to the run folder, as the run writes it
    with pytest.raises(DataError, match=r"out/metrics\.json: metrics_file is a folder"):
        validate_train(_cfg(tmp_path))
