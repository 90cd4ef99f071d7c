"""Review 8: a JPEG cut short (a copy or upload that broke off) was decoded by the cv2 fallback with its
missing rows filled in grey and used as a good image -- ``on_error=raise`` did not raise, ``on_error=skip``
did not skip. A file PIL can parse but whose data end early or are broken is now unreadable like any other;
the fallback still reads complete files of formats PIL cannot parse (here Radiance HDR)."""
from __future__ import annotations

import numpy as np
import pytest
from PIL import Image

from src.data.images import ImageListDataset, collate_skip_none, load_image, read_image, reset_skipped, skipped_images
from src.utils.errors import DataError


def _jpeg(path, size=(120, 160)):
    rng = np.random.default_rng(0)
    Image.fromarray(rng.integers(0, 255, (*size, 3), dtype=np.uint8)).save(path, quality=90)
    return path


def test_truncated_jpeg_is_unreadable_and_honours_on_error(tmp_path):
    full = _jpeg(tmp_path / "full.jpg")
    data = full.read_bytes()
    cut = tmp_path / "IMG_cut.jpg"
    cut.write_bytes(data[: int(len(data) * 0.3)])               # 30 % arrived
    with pytest.raises(DataError, match=r"IMG_cut\.jpg: corrupt or unreadable image \(OSError: image file is "
                                        r"truncated.*cut short or damaged") as ei:
        load_image(cut)
    assert "\n" not in str(ei.value)
    reset_skipped()
    try:
        assert read_image(cut, "skip") is None and str(cut) in skipped_images()
        ds = ImageListDataset([str(full), str(cut)], on_error="skip")
        batch = collate_skip_none([ds[0], ds[1]])
        assert ds.skipped == [str(cut)] and batch[1].tolist() == [0]
    finally:
        reset_skipped()
    with pytest.raises(DataError, match=r"IMG_cut\.jpg"):
        ImageListDataset([str(cut)], on_error="raise")[0]


def test_broken_jpeg_data_is_unreadable(tmp_path):
    data = bytearray(_jpeg(tmp_path / "full.jpg").read_bytes())
    n = len(data)
    data[n // 3: n // 3 + 200] = b"\xff" * 200                  # a damaged stretch in the middle
    bad = tmp_path / "bad.jpg"
    bad.write_bytes(bytes(data))
    with pytest.raises(DataError, match=r"bad\.jpg: corrupt or unreadable image \(OSError: broken data stream"):
        load_image(bad)


def test_complete_images_and_the_cv2_fallback_still_read(tmp_path):
    cv2 = pytest.importorskip("cv2")
    full = _jpeg(tmp_path / "full.jpg")
    assert np.asarray(load_image(full)).shape == (120, 160, 3)
    hdr = tmp_path / "x.hdr"                                   # PIL cannot identify Radiance HDR; cv2 reads it
    assert cv2.imwrite(str(hdr), np.random.default_rng(1).random((12, 16, 3)).astype(np.float32))
    with pytest.raises(Exception):
        Image.open(hdr)
    assert np.asarray(load_image(hdr)).shape == (12, 16, 3)
