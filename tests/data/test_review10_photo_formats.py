"""Review images-10, bug 3: a folder of phone photos kept only .jpg .jpeg .png .bmp .tif .tiff .webp, so
AVIF photos (which the installed Pillow decodes) and HEIC photos (which need pillow-heif) were left out
without a word -- Recall@N over 3 of 6 photos. AVIF is now listed where Pillow reads it; a format this
installation cannot decode is left out with one ``[warn]`` line naming it, and a folder (or a file) of
only such photos is one error line saying why."""
from __future__ import annotations

import numpy as np
import pytest
from PIL import Image

from src.data import folders
from src.data.folders import heif_plugin_installed, list_images, load_folder
from src.data.images import load_image
from src.utils.errors import DataError

from ._vpr_files import write_image

no_heif = pytest.mark.skipif(heif_plugin_installed(), reason="pillow-heif installed: HEIC photos are read")


def _avif(path, seed=0):
    arr = np.random.default_rng(seed).integers(0, 255, (12, 16, 3), dtype=np.uint8)
    Image.fromarray(arr).save(path, quality=90)
    return path


def _heic(path):  # an ISO-BMFF 'ftypheic' header: what an iPhone writes; the rest does not matter here
    path.write_bytes(b"\x00\x00\x00\x18ftypheic\x00\x00\x00\x00mif1heic" + b"\x00" * 64)
    return path


@pytest.fixture
def phone_folder(tmp_path):
    q = tmp_path / "q"
    for i in (0, 3):
        write_image(q / f"IMG_000{i}.jpg", i)
    _heic(q / "IMG_0002.HEIC")
    if folders._READS_AVIF:
        _avif(q / "IMG_0001.avif")
    (q / "notes.txt").write_text("not a photo")
    return q


@pytest.mark.skipif(not folders._READS_AVIF, reason="the installed Pillow does not read AVIF")
def test_avif_photos_are_listed_and_read(phone_folder):
    names = [p.name for p in list_images(phone_folder, [])]
    assert "IMG_0001.avif" in names
    im = load_image(phone_folder / "IMG_0001.avif")
    assert im.mode == "RGB" and im.size == (16, 12)
    assert load_folder(phone_folder / "IMG_0001.avif").names == ["IMG_0001.avif"]


@no_heif
def test_heic_photos_are_left_out_with_a_warning(phone_folder, capsys):
    readable = 3 if folders._READS_AVIF else 2
    f = load_folder(phone_folder, what="queries")
    assert len(f) == readable and not any(n.endswith(".HEIC") for n in f.names)
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"[warn] queries: 1 of {readable + 1} photos in {phone_folder.resolve()} left out, of a format "
                   "it cannot read: IMG_0002.HEIC: HEIC/HEIF is not supported (install pillow-heif, or convert "
                   "the photos to JPEG)"]
    # list_images alone (e.g. the @UTM layout's folders) says so too; given a list, it leaves that to the caller
    left: list = []
    assert len(list_images(phone_folder, left)) == readable and [p.name for p in left] == ["IMG_0002.HEIC"]
    assert capsys.readouterr().err == ""
    list_images(phone_folder)
    assert "1 photo(s) left out" in capsys.readouterr().err


@no_heif
def test_only_heic_photos_is_one_clear_error(tmp_path):
    q = tmp_path / "q"
    q.mkdir()
    _heic(q / "IMG_0002.HEIC")
    _heic(q / "IMG_0005.heif")
    with pytest.raises(DataError) as ei:
        load_folder(q, what="queries")
    msg = str(ei.value)
    assert "\n" not in msg and "queries: no images it can read; 2 HEIC/HEIF files (e.g. IMG_0002.HEIC): " \
                               "HEIC/HEIF is not supported (install pillow-heif" in msg
    with pytest.raises(DataError, match=r"IMG_0002\.HEIC: queries: HEIC/HEIF is not supported"):
        load_folder(q / "IMG_0002.HEIC", what="queries")
    # the reader itself (a dbStruct naming a .heic file) says the same, not "corrupt"
    with pytest.raises(DataError, match=r"IMG_0002\.HEIC: HEIC/HEIF is not supported") as ei:
        load_image(q / "IMG_0002.HEIC")
    assert "corrupt" not in str(ei.value)
    # a JPEG under a .heic name is read by its content, as before
    jpg = write_image(tmp_path / "x.jpg", 1)
    assert load_image(jpg.rename(tmp_path / "x.heic")).size == (16, 12)
