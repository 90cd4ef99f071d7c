"""The miner's radii: the training split's own (sqrt(nonTrivPosDistSqThr), posDistThr) unless set.

conf/task/finetune.yaml leaves ``mining.pos_thr`` / ``neg_thr`` null, so that a split whose dbStruct
gives other radii than Pittsburgh's 10 / 25 m is mined with its own: a place that is an evaluation
positive is never mined as a negative.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from omegaconf import OmegaConf

from src.data.datamodules import VPRDataModule
from src.data.sources import PlaceSource
from src.utils.errors import DataError

REPO = Path(__file__).resolve().parents[2]


def _source() -> PlaceSource:
    # training positives within 15 m, evaluation positives (and no negatives) within 30 m
    db = np.array([[0.0, 0.0], [12.0, 0.0], [27.0, 0.0], [100.0, 0.0]])
    return PlaceSource("custom", ["a", "b", "c", "d"], ["q"], db, np.array([[0.0, 0.0]]),
                       pos_dist_thr=30.0, train_pos_thr=15.0)


def _negatives(miner) -> list[int]:
    return np.flatnonzero(np.isin(np.arange(miner.num_db), miner.potential_positives[0], invert=True)).tolist()


def _configured_mining() -> dict:
    cfg = OmegaConf.load(REPO / "conf" / "task" / "finetune.yaml")
    return {k: v for k, v in cfg.datamodule.mining.items() if k != "margin"}  # margin interpolates the loss


def test_shipped_config_mines_with_the_split_radii():
    miner = VPRDataModule({"train": _source()}, mining=_configured_mining()).miner
    assert (miner.pos_thr, miner.neg_thr) == (15.0, 30.0)
    assert miner.positives[0].tolist() == [0, 1]
    assert _negatives(miner) == [3]            # c (27 m) is an evaluation positive: never a negative


def test_set_radii_override_and_none_keeps_the_split_value():
    miner = VPRDataModule({"train": _source()}, mining={"pos_thr": 10.0, "neg_thr": None}).miner
    assert (miner.pos_thr, miner.neg_thr) == (10.0, 30.0)
    assert miner.positives[0].tolist() == [0] and _negatives(miner) == [3]


def test_neg_thr_below_the_split_pos_thr_is_one_line():
    dm = VPRDataModule({"train": _source()}, mining={"neg_thr": 12.0})
    with pytest.raises(DataError, match=r"split 'custom': mining\.neg_thr=12\.0 is below mining\.pos_thr=15\.0"):
        dm.miner
