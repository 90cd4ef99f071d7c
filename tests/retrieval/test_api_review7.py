"""Review 7 (api): an exact index holds its own copy of the database; voting refuses candidates that are not
(K, 2); torch.hub names a scene-pretraining checkpoint as such."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from src.retrieval.search import ExactIndex, build_index
from src.retrieval.voting import reference_position, vote_details
from src.utils.errors import DataError

REPO = Path(__file__).resolve().parents[2]


def _db_and_queries():
    rng = np.random.default_rng(0)
    db = rng.normal(size=(200, 16)).astype(np.float32)
    return db, db[:5] + np.float32(0.01) * rng.normal(size=(5, 16)).astype(np.float32)


@pytest.mark.parametrize("make", [lambda a: ExactIndex(a), lambda a: build_index(a, kind="exact"),
                                  lambda a: (idx := ExactIndex(), idx.add(a))[0]])
def test_exact_index_is_unchanged_when_the_caller_reuses_its_array(make):
    db, q = _db_and_queries()
    mine = db.copy()                     # float32, C-contiguous: ascontiguousarray handed it back as is
    index = make(mine)
    before = index.search(q, 3)
    mine[:] = 0.0                        # the caller refills its buffer
    after = index.search(q, 3)
    assert np.array_equal(before[1], after[1]) and np.array_equal(before[0], after[0])
    assert np.array_equal(after[1][:, 0], np.arange(5))


def test_exact_index_converts_other_inputs_once():
    db, q = _db_and_queries()
    index = ExactIndex(db.astype(np.float64))
    assert index.search(q, 1)[1][:, 0].tolist() == list(range(5))


CANDS = np.array([[10.0, 0.0], [11.0, 1.0], [200.0, 300.0], [201.0, 301.0], [202.0, 299.0]])


@pytest.mark.parametrize("bad", [CANDS.T, np.c_[CANDS, np.zeros(5)][:4], CANDS.ravel(), CANDS[None]])
def test_voting_refuses_candidates_that_are_not_k_by_2(bad):
    with pytest.raises(ValueError, match=r"must be \(K, 2\).*got shape"):
        reference_position(bad)
    with pytest.raises(ValueError, match=r"must be \(K, 2\)"):
        vote_details(bad)


def test_voting_takes_k_by_2_and_a_single_row():
    assert reference_position(CANDS).tolist() == [200.0, 300.0]
    assert reference_position(np.array([3.0, 4.0])).tolist() == [3.0, 4.0]
    with pytest.raises(ValueError, match="no finite candidate positions"):
        reference_position(np.zeros((0, 2)))


TINY_MSGC = {"_target_": "src.models.backbones.msgc.MSGCBackbone", "name": "msgc", "stem_channels": [8, 8, 16],
             "widths": [16, 16, 32, 32], "strides": [1, 2, 1, 2], "expansions": [1, 1, 1, 1], "groups": 4}


@pytest.mark.parametrize("layout", ["lightning", "backbone.pt"])
def test_hub_names_a_scene_pretraining_checkpoint(tmp_path, layout):
    """It said "hyper_parameters lack model_cfg"; the task=pretrain checkpoint (and the backbone.pt it
    exports) hold the backbone only."""
    from hydra.utils import instantiate

    sd = instantiate(TINY_MSGC).state_dict()
    path = tmp_path / "last.ckpt"
    if layout == "lightning":
        torch.save({"state_dict": {f"backbone.{k}": v for k, v in sd.items()},
                    "hyper_parameters": {"backbone_cfg": TINY_MSGC, "num_classes": 5}}, path)
    else:
        torch.save({"backbone_cfg": TINY_MSGC, "state_dict": sd}, path)
    with pytest.raises(DataError, match=r"last\.ckpt: a scene-pretraining checkpoint \(task=pretrain\)") as exc:
        torch.hub.load(str(REPO), "msgc_netvlad", source="local", ckpt=str(path))
    assert "\n" not in str(exc.value)


def test_hub_keeps_its_message_for_other_checkpoints(tmp_path):
    path = tmp_path / "plain.pt"
    torch.save({"x": torch.zeros(1)}, path)
    with pytest.raises(DataError, match="not a Lightning checkpoint"):
        torch.hub.load(str(REPO), "msgc_netvlad", source="local", ckpt=str(path))


def test_empty_exact_index_search_says_so():
    from src.retrieval.search import ExactIndex

    with pytest.raises(ValueError, match="the index is empty"):
        ExactIndex().search(np.zeros((1, 4), np.float32), 1)
