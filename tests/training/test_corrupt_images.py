"""One corrupt-image policy for every reader of training images (src.data.images.read_image).

Every 4th training database image of a copy of the tiny city is overwritten with garbage: the
k-means init, the BatchNorm recalibration, the mining cache and the triplet loader all read
such files. ``on_error_train=skip`` trains through them and reports them; ``raise`` stops at
the first with one line naming it.
"""
from __future__ import annotations

import shutil
from pathlib import Path

import pytest
from omegaconf import open_dict

from src.data.images import reset_skipped
from src.data.sources import load_pitts
from src.train import train
from src.utils.errors import DataError
from tests.conftest import compose_cfg

TINY = ["data.preset=tiny", "callbacks.rich_progress_bar=null", "callbacks.model_summary=null", "logger=csv",
        "task.image_size=[48,64]", "task.netvlad_init.num_descriptors=2000", "task.netvlad_init.num_images=40",
        "task.netvlad_init.cache=false", "task.module.bn_images=16", "trainer.max_epochs=1",
        "trainer.limit_train_batches=2", "test=false"]


@pytest.fixture(scope="module")
def broken_city(tmp_path_factory, tiny_city) -> tuple[Path, list[str]]:
    root = tmp_path_factory.mktemp("broken") / "tiny_seed0"
    shutil.copytree(tiny_city, root)
    src = load_pitts(root / "datasets" / "synthetic_train.mat", root)
    broken = [p for i, p in enumerate(src.db_paths) if i % 4 == 0]
    for p in broken:
        Path(p).write_bytes(b"not an image")
    return root, broken


def _cfg(tmp_path: Path, root: Path, extra: list[str]):
    cfg = compose_cfg("train", TINY + extra, tmp_path)
    with open_dict(cfg):
        cfg.paths.data_dir = str(root.parent.parent)
        cfg.data.root = str(root)
        cfg.data.prepare = None  # the copy is used as it is (prepare would regenerate the broken files)
    return cfg


def test_skip_trains_through_corrupt_images_and_reports_them(tmp_path, broken_city):
    root, broken = broken_city
    reset_skipped()
    result = train(_cfg(tmp_path, root, ["task.datamodule.on_error_train=skip"]))
    assert result["global_step"] == 2
    skipped = result["skipped_images"]
    # the mining cache reads the whole training database: every broken file is counted once
    assert skipped["count"] == len(broken)
    assert set(skipped["files"]) <= set(broken)


def test_raise_names_the_first_corrupt_file(tmp_path, broken_city):
    root, broken = broken_city
    with pytest.raises(DataError, match="corrupt or unreadable image") as err:
        train(_cfg(tmp_path, root, ["task.datamodule.on_error_train=raise"]))
    assert err.value.path in broken


def test_bad_policy_value_is_one_line_naming_the_key(tmp_path, broken_city):
    root, _ = broken_city
    with pytest.raises(DataError, match=r"task.datamodule.on_error_train='ignore'"):
        train(_cfg(tmp_path, root, ["task.datamodule.on_error_train=ignore"]))
