"""Image decoding, transforms and the corrupt-image policy."""
from __future__ import annotations

import numpy as np
import pytest
import torch
from PIL import Image
from torch.utils.data import DataLoader

from src.data.images import IMAGENET_MEAN, IMAGENET_STD, ImageListDataset, collate_skip_none, load_image, make_transform
from src.utils.errors import DataError

from ._vpr_files import write_image


def test_make_transform_resize_and_normalise():
    arr = np.zeros((30, 40, 3), np.uint8)
    arr[..., 0] = 255  # pure red
    out = make_transform((12, 20))(Image.fromarray(arr))
    assert out.dtype == torch.float32 and out.shape == (3, 12, 20)
    expected = [(1 - IMAGENET_MEAN[0]) / IMAGENET_STD[0], -IMAGENET_MEAN[1] / IMAGENET_STD[1],
                -IMAGENET_MEAN[2] / IMAGENET_STD[2]]
    np.testing.assert_allclose(out.mean((1, 2)).numpy(), expected, atol=1e-5)
    # numpy HWC input gives the same as PIL, and None keeps the size
    np.testing.assert_allclose(make_transform((12, 20))(arr).numpy(), out.numpy(), atol=1e-6)
    assert make_transform(None)(arr).shape == (3, 30, 40)
    # long-side resize keeps the aspect ratio (Tokyo queries 3264x2448 -> 640x480)
    assert make_transform(long_side=640)(np.zeros((2448, 3264, 3), np.uint8)).shape == (3, 480, 640)
    assert make_transform(long_side=8)(np.zeros((40, 30, 3), np.uint8)).shape == (3, 8, 6)


def test_train_augmentations_change_pixels_but_not_shape():
    arr = np.random.default_rng(0).integers(0, 255, (32, 32, 3), dtype=np.uint8)
    torch.manual_seed(0)
    tf = make_transform((16, 16), train=True, jitter=0.4, random_crop_scale=(0.3, 1.0), hflip=True)
    a, b = tf(arr), tf(arr)
    assert a.shape == b.shape == (3, 16, 16) and not torch.allclose(a, b)
    # train=False ignores the augmentation switches: deterministic
    ev = make_transform((16, 16), train=False, jitter=0.4, random_crop_scale=(0.3, 1.0), hflip=True)
    assert torch.equal(ev(arr), ev(arr))


def test_load_image_png_and_jpg(tmp_path):
    for ext in (".png", ".jpg"):
        p = write_image(tmp_path / f"a{ext}", 0, hw=(5, 7))
        im = load_image(p)
        assert im.mode == "RGB" and im.size == (7, 5)


def _paths_with_corrupt(tmp_path):
    good = [write_image(tmp_path / f"g{i}.jpg", i) for i in range(3)]
    bad = tmp_path / "corrupt.jpg"
    bad.write_bytes(b"\xff\xd8\xff\xe0 definitely not a jpeg")
    return [str(good[0]), str(bad), str(good[1]), str(tmp_path / "missing.png"), str(good[2])]


def test_corrupt_image_raise_names_the_file(tmp_path):
    paths = _paths_with_corrupt(tmp_path)
    ds = ImageListDataset(paths, make_transform((8, 8)), on_error="raise")
    img, idx = ds[0]
    assert img.shape == (3, 8, 8) and idx == 0
    with pytest.raises(DataError, match="corrupt.jpg"):
        ds[1]
    with pytest.raises(DataError, match="missing.png"):
        ds[3]


def test_corrupt_image_skip_and_collate(tmp_path):
    paths = _paths_with_corrupt(tmp_path)
    ds = ImageListDataset(paths, make_transform((8, 8)), on_error="skip")
    batches = list(DataLoader(ds, batch_size=2, collate_fn=collate_skip_none))
    idx = torch.cat([b[1] for b in batches if b is not None]).tolist()
    assert idx == [0, 2, 4]
    assert ds.skipped == [paths[1], paths[3]]
    assert all(b[0].shape[1:] == (3, 8, 8) for b in batches if b is not None)
    assert collate_skip_none([None, None]) is None
    with pytest.raises(ValueError):
        ImageListDataset(paths, on_error="ignore")


def test_collate_mixed_sizes_returns_list(tmp_path):
    a = write_image(tmp_path / "a.png", 0, hw=(6, 8))
    b = write_image(tmp_path / "b.png", 1, hw=(8, 6))
    ds = ImageListDataset([a, b], make_transform(None))
    images, idx = collate_skip_none([ds[0], ds[1]])
    assert isinstance(images, list) and images[0].shape == (3, 6, 8) and images[1].shape == (3, 8, 6)
    assert idx.tolist() == [0, 1]


def test_high_bit_depth_and_float_images_keep_their_range(tmp_path):
    """16-bit greyscale (I;16) is scaled to 8 bits, float images in [0, 1] by 255: PIL's plain
    convert("RGB") would clip the one to white and truncate the other to black."""
    ramp = np.linspace(0, 65535, 64 * 48).reshape(48, 64).astype(np.uint16)
    Image.fromarray(ramp).save(tmp_path / "g16.png")
    assert Image.open(tmp_path / "g16.png").mode.startswith("I")
    a = np.asarray(load_image(tmp_path / "g16.png"))
    assert a.shape == (48, 64, 3) and a.dtype == np.uint8
    np.testing.assert_allclose(a[..., 0].astype(float), ramp / 257.0, atol=0.6)
    f = (ramp / 65535.0).astype(np.float32)
    Image.fromarray(f, mode="F").save(tmp_path / "f.tif")
    b = np.asarray(load_image(tmp_path / "f.tif"))
    np.testing.assert_allclose(b[..., 1].astype(float), f * 255.0, atol=0.6)
    assert b.max() == 255 and b.min() == 0
