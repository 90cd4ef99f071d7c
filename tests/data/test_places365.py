"""Places365 in the torchvision file-list layout and the easyformat ImageFolder layout."""
from __future__ import annotations

from pathlib import Path

import pytest
import torch

from src.data.images import make_transform
from src.data.places365 import Places365FileList, build_places365
from src.utils.errors import DataError

from ._vpr_files import write_image

CLASSES = ["/a/airfield", "/b/bakery/shop", "/c/canyon"]


def _torchvision_layout(root: Path) -> None:
    """Same files as the official devkit: categories, file lists, data_256_standard/ and val_256/."""
    root.mkdir(parents=True)
    (root / "categories_places365.txt").write_text("".join(f"{c} {i}\n" for i, c in enumerate(CLASSES)))
    train, val = [], []
    for i, c in enumerate(CLASSES):
        for j in range(2):
            rel = f"{c}/{j + 1:08d}.jpg"
            write_image(root / "data_256_standard" / rel.lstrip("/"), 10 * i + j, hw=(16, 16))
            train.append(f"{rel} {i}")
        name = f"Places365_val_{i + 1:08d}.jpg"
        write_image(root / "val_256" / name, 100 + i, hw=(16, 16))
        val.append(f"{name} {i}")
    (root / "places365_train_standard.txt").write_text("\n".join(train) + "\n")
    (root / "places365_val.txt").write_text("\n".join(val) + "\n")


def test_torchvision_layout_reads_lists(tmp_path):
    root = tmp_path / "places365"
    _torchvision_layout(root)
    tf = make_transform((8, 8))
    ds = build_places365(root, "train", layout="torchvision", transform=tf)
    # our scene set cannot pass torchvision's md5 check -> the equivalent reader is used
    assert isinstance(ds, Places365FileList)
    assert ds.classes == CLASSES and len(ds) == 6 and ds.targets == [0, 0, 1, 1, 2, 2]
    img, target = ds[3]
    assert img.shape == (3, 8, 8) and img.dtype == torch.float32 and target == 1
    assert Path(ds.samples[3][0]) == root / "data_256_standard/b/bakery/shop/00000002.jpg"
    val = build_places365(root, "val", layout="auto", transform=tf)
    assert len(val) == 3 and val.targets == [0, 1, 2] and val[2][1] == 2


def test_torchvision_layout_errors(tmp_path):
    root = tmp_path / "places365"
    _torchvision_layout(root)
    (root / "places365_val.txt").write_text("Places365_val_00000001.jpg\n")
    with pytest.raises(DataError, match="places365_val.txt.*line 1"):
        build_places365(root, "val", layout="torchvision")
    (root / "places365_val.txt").unlink()
    with pytest.raises(DataError, match="places365_val.txt"):
        build_places365(root, "val", layout="torchvision")
    with pytest.raises(DataError, match="data_large_standard"):
        build_places365(root, "train", layout="torchvision", small=False)
    with pytest.raises(DataError, match="not found"):
        build_places365(tmp_path / "absent", "train")


def test_easyformat_layout(tmp_path):
    root = tmp_path / "places365_standard"
    for split, n in (("train", 2), ("val", 1)):
        for i, c in enumerate(["airfield", "bakery-shop", "canyon"]):
            for j in range(n):
                write_image(root / split / c / f"{j:08d}.jpg", i * 10 + j)
    ds = build_places365(root, "train", layout="auto", transform=make_transform((8, 8)))
    assert ds.classes == ["airfield", "bakery-shop", "canyon"] and len(ds) == 6
    img, target = ds[5]
    assert img.shape == (3, 8, 8) and target == 2
    assert len(build_places365(root, "val", layout="easyformat")) == 3
    with pytest.raises(DataError, match="easyformat"):
        build_places365(tmp_path, "val", layout="easyformat")


def test_easyformat_val_uses_the_train_class_indices(tmp_path):
    """A class that val lacks must not shift the labels of the classes after it."""
    root = tmp_path / "places365_standard"
    for i, c in enumerate(["airfield", "beach", "canyon"]):
        write_image(root / "train" / c / "0.jpg", i)
    for i, c in enumerate(["airfield", "canyon"]):  # no beach in val
        write_image(root / "val" / c / "0.jpg", 10 + i)
    tr = build_places365(root, "train", layout="auto")
    va = build_places365(root, "val", layout="auto")
    assert va.classes == tr.classes and va.class_to_idx == tr.class_to_idx
    assert sorted((Path(p).parent.name, t) for p, t in va.samples) == [("airfield", 0), ("canyon", 2)]
    assert va.targets == [0, 2]


def test_easyformat_val_class_missing_from_train_is_one_line(tmp_path):
    root = tmp_path / "places365_standard"
    write_image(root / "train" / "airfield" / "0.jpg", 0)
    write_image(root / "val" / "airfield" / "0.jpg", 1)
    write_image(root / "val" / "zoo" / "0.jpg", 2)
    with pytest.raises(DataError) as err:
        build_places365(root, "val", layout="easyformat")
    msg = str(err.value)
    assert "\n" not in msg and str(root / "val" / "zoo") in msg and "not a class of the train split" in msg
