"""Fixtures of the bad-input catalogue: checkpoints of each kind and broken dataset layouts."""
from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest
import scipy.io
import torch

from src.data.dbstruct import load_dbstruct, save_dbstruct
from src.utils.runtime import to_dict
from tests.conftest import compose_cfg


@pytest.fixture(scope="session")
def ckpts(tmp_path_factory) -> dict[str, Path]:
    """A real (untrained) MSGC place-model checkpoint in the Lightning layout, and wrong ones."""
    from src.models.place_model import build_place_model

    d = tmp_path_factory.mktemp("ckpts")
    cfg = compose_cfg("train", [], d)
    model_cfg = {"backbone": to_dict(cfg.backbone), "aggregator": to_dict(cfg.aggregator)}
    model = build_place_model(dict(model_cfg["backbone"]), dict(model_cfg["aggregator"]))
    sd = {f"model.{k}": v for k, v in model.state_dict().items()}
    out = {"finetune": d / "msgc.ckpt", "vgg16": d / "vgg16.ckpt", "pretrain": d / "pretrain.ckpt",
           "plain": d / "plain.pt", "garbage": d / "garbage.ckpt", "missing": d / "nowhere.ckpt"}
    torch.save({"state_dict": sd, "hyper_parameters": {"model_cfg": model_cfg}, "global_step": 0, "epoch": 0},
               out["finetune"])
    vgg_cfg = {"backbone": {**model_cfg["backbone"], "name": "vgg16"}, "aggregator": model_cfg["aggregator"]}
    torch.save({"state_dict": {"model.x": torch.zeros(1)}, "hyper_parameters": {"model_cfg": vgg_cfg}}, out["vgg16"])
    torch.save({"state_dict": {"backbone.x": torch.zeros(1)},
                "hyper_parameters": {"backbone_cfg": model_cfg["backbone"], "num_classes": 5}}, out["pretrain"])
    torch.save({k: v for k, v in model.backbone.state_dict().items()}, out["plain"])
    out["garbage"].write_bytes(b"\x80\x04 this is not a checkpoint" * 10)
    return out


def _pitts_copy(city: Path, root: Path) -> Path:
    """The tiny city in the Pitts30k layout (images linked, .mat files renamed copies)."""
    (root / "datasets").mkdir(parents=True)
    for entry in city.iterdir():
        if entry.name != "datasets":
            (root / entry.name).symlink_to(entry)
    for split in ("train", "val", "test"):
        shutil.copy(city / "datasets" / f"synthetic_{split}.mat", root / "datasets" / f"pitts30k_{split}.mat")
    return root


def _struct(path: Path) -> dict:
    st = scipy.io.loadmat(str(path))["dbStruct"]
    return dict(zip(st.dtype.names, st.item()))


@pytest.fixture(scope="session")
def pitts(tmp_path_factory, tiny_city) -> dict[str, Path]:
    """Pitts30k-layout roots: ``ok`` and broken variants, each named after what is wrong."""
    base = tmp_path_factory.mktemp("pitts")
    roots = {name: _pitts_copy(tiny_city, base / name) for name in
             ("ok", "renamed", "reordered_wrong_type", "no_positives", "no_train_positives", "garbage_mat",
              "missing_test")}
    # a field renamed (utmQ -> utm_q), the others in order
    f = _struct(roots["renamed"] / "datasets" / "pitts30k_test.mat")
    f = {("utm_q" if k == "utmQ" else k): v for k, v in f.items()}
    scipy.io.savemat(str(roots["renamed"] / "datasets" / "pitts30k_test.mat"), {"dbStruct": f})
    # fields reordered, and the database positions swapped with the database names
    f = _struct(roots["reordered_wrong_type"] / "datasets" / "pitts30k_test.mat")
    f["utmDb"], f["dbImageFns"] = f["dbImageFns"], f["utmDb"]
    f = dict(reversed(list(f.items())))
    scipy.io.savemat(str(roots["reordered_wrong_type"] / "datasets" / "pitts30k_test.mat"), {"dbStruct": f})
    # queries 10 km away from every database image
    for name, split in (("no_positives", "test"), ("no_train_positives", "train")):
        p = roots[name] / "datasets" / f"pitts30k_{split}.mat"
        db = load_dbstruct(p)
        db.utm_q = db.utm_q + np.array([10_000.0, 0.0])
        save_dbstruct(db, p)
    (roots["garbage_mat"] / "datasets" / "pitts30k_test.mat").write_bytes(b"MATLAB 5.0 MAT-file, garbage")
    (roots["missing_test"] / "datasets" / "pitts30k_test.mat").unlink()
    return roots
