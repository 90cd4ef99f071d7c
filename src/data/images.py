"""Image decoding, transforms and a path-list Dataset with a corrupt-image policy.

``make_transform`` builds a torchvision *transforms v2* pipeline::

    PIL / numpy RGB HxWx3 uint8  ->  tensor  ->  resize  ->  float32 in [0, 1]  ->  ImageNet normalisation

``ImageListDataset(paths, transform, on_error="raise"|"skip")`` decodes with PIL (cv2 as a
fallback for files PIL cannot parse; a file cut short or with broken data is unreadable, not decoded
by cv2 with its missing part filled in). With ``on_error="raise"`` a corrupt or missing file raises one
:class:`~src.utils.errors.DataError` naming it; with ``"skip"`` the item is ``None``, the path is
recorded for :func:`skipped_images` / :func:`skipped_report` -- also when it was read in a DataLoader
worker process (``num_workers > 0``): a worker writes its skips to a folder of the process that built
the dataset, which that process reads back -- and :func:`collate_skip_none` drops such items from a
batch. (``dataset.skipped``, the dataset's own list, only holds the skips of the process it lives in.)
"""
from __future__ import annotations

import json
import logging
import os
import shutil
import tempfile
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np
import torch
from PIL import Image, ImageOps
from torch.utils.data import Dataset, default_collate
from torchvision.transforms import v2

from src.data.folders import HEIF_SUFFIXES, HEIF_UNSUPPORTED
from src.utils.errors import DataError

log = logging.getLogger(__name__)

IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)


#: PIL's errors for the data of a file it can parse being cut short or broken (``ImageFile.load``)
_DAMAGED = ("image file is truncated", "broken data stream", "unrecognized data stream contents")


_HEIF_OPENER: bool | None = None   # pillow-heif's opener registered (None: not tried yet)


def _heif_opener() -> bool:
    """Register pillow-heif's HEIC/HEIF opener with Pillow, once; False when it is not installed."""
    global _HEIF_OPENER
    if _HEIF_OPENER is None:
        try:
            from pillow_heif import register_heif_opener

            register_heif_opener()
            _HEIF_OPENER = True
        except Exception:  # noqa: BLE001 - not installed (or broken): HEIC files are unsupported
            _HEIF_OPENER = False
    return _HEIF_OPENER


def load_image(path: str | Path) -> Image.Image:
    """Decode ``path`` as an RGB PIL image; raise :class:`DataError` naming it if unreadable.

    HEIC/HEIF photos are read through pillow-heif when it is installed; without it such a file is one
    DataError line saying so (not "corrupt")."""
    path = Path(path)
    if not path.is_file():
        raise DataError(path, "image file not found")
    heif = path.suffix.lower() in HEIF_SUFFIXES
    if heif:
        _heif_opener()  # pillow-heif's opener, where installed
    try:
        with Image.open(path) as im:
            im.load()
            # a phone photo stored sideways with an EXIF Orientation tag is shown upright by every viewer
            # (and by cv2.imread): describe it as it is seen (in place: no copy of an untagged image)
            ImageOps.exif_transpose(im, in_place=True)
            return _to_rgb8(im)
    except Exception as exc:  # PIL raises OSError, SyntaxError, ValueError, DecompressionBombError ...
        pil_err = f"{type(exc).__name__}: {exc}"
        if isinstance(exc, OSError) and str(exc).startswith(_DAMAGED):
            # a format PIL reads, whose data end early or are broken: cv2 would decode what is there and fill
            # the rest (libjpeg: grey rows), a wrong image described as a good one; unreadable, like any other
            raise DataError(path, f"corrupt or unreadable image ({pil_err}); the file is cut short or damaged: "
                                  "copy it again") from None
    try:  # cv2 reads a few files PIL cannot parse at all (formats or variants PIL lacks), never damaged ones
        import cv2

        arr = cv2.imread(str(path), cv2.IMREAD_COLOR)
        if arr is not None and arr.size:
            return Image.fromarray(cv2.cvtColor(arr, cv2.COLOR_BGR2RGB))
    except Exception:  # pragma: no cover - cv2 missing or crashing
        pass
    if heif and not _heif_opener():
        raise DataError(path, HEIF_UNSUPPORTED)
    raise DataError(path, f"corrupt or unreadable image ({pil_err})")


def _to_rgb8(im: Image.Image) -> Image.Image:
    """8-bit RGB of a decoded image. PIL's ``convert("RGB")`` clips 16-bit and 32-bit integer
    greyscale (``I;16*``, ``I``) at 255 and truncates float (``F``) images, so those are scaled first:
    16-bit by 255/65535, float by 255 when its values lie within [0, 1], else like 8-bit (clipped)."""
    mode = im.mode
    if mode.startswith("I;16") or mode in ("I", "F"):
        a = np.asarray(im, dtype=np.float64)
        if mode.startswith("I;16") or (mode == "I" and a.size and a.max() > 255):
            a = a * (255.0 / 65535.0)
        elif mode == "F" and a.size and np.nanmin(a) >= 0.0 and np.nanmax(a) <= 1.0:
            a = a * 255.0
        a = np.nan_to_num(np.clip(np.rint(a), 0, 255)).astype(np.uint8)
        return Image.fromarray(a, mode="L").convert("RGB")
    return im.convert("RGB")


class ResizeLongSide(torch.nn.Module):
    """Resize so that the longer image side equals ``size`` (aspect ratio kept)."""

    def __init__(self, size: int, antialias: bool = True):
        super().__init__()
        self.size = int(size)
        self.antialias = antialias

    def forward(self, img: torch.Tensor) -> torch.Tensor:
        h, w = img.shape[-2:]
        s = self.size / max(h, w)
        return v2.functional.resize(img, [max(1, round(h * s)), max(1, round(w * s))], antialias=self.antialias)

    def extra_repr(self) -> str:
        return f"size={self.size}"


def make_transform(image_size: Sequence[int] | int | None = None, train: bool = False,
                   mean: Sequence[float] = IMAGENET_MEAN, std: Sequence[float] = IMAGENET_STD,
                   long_side: int | None = None, jitter: float = 0.0,
                   random_crop_scale: Sequence[float] | None = None, hflip: bool = False) -> v2.Compose:
    """ImageNet-normalised tensor pipeline for PIL images or RGB ``uint8`` HxWx3 arrays.

    Parameters
    ----------
    image_size : ``(H, W)`` to resize to (an int gives a square); None keeps the size.
    train : enable the augmentations below (they are ignored when False).
    long_side : instead of ``image_size``, resize so that the longer side is ``long_side``
        (aspect kept); e.g. 640 for Tokyo 24/7 queries to match the 640x480 database cutouts.
    jitter : ColorJitter strength (brightness/contrast/saturation) when training.
    random_crop_scale : e.g. ``(0.35, 1.0)``: RandomResizedCrop to ``image_size`` when training
        (classification pre-training); None = plain resize.
    hflip : random horizontal flip when training.

    Returns
    -------
    callable ``img -> FloatTensor (3, H, W)``.
    """
    if isinstance(image_size, int):
        image_size = (image_size, image_size)
    if image_size is not None and long_side is not None:
        raise ValueError("give image_size or long_side, not both")
    ops: list[Any] = [v2.ToImage()]
    size = None if image_size is None else [int(image_size[0]), int(image_size[1])]
    if train and random_crop_scale is not None:
        if size is None:
            raise ValueError("random_crop_scale needs image_size")
        ops.append(v2.RandomResizedCrop(size, scale=tuple(random_crop_scale), antialias=True))
    elif size is not None:
        ops.append(v2.Resize(size, antialias=True))
    elif long_side is not None:
        ops.append(ResizeLongSide(long_side))
    if train and hflip:
        ops.append(v2.RandomHorizontalFlip())
    if train and jitter > 0:
        ops.append(v2.ColorJitter(brightness=jitter, contrast=jitter, saturation=jitter))
    ops += [v2.ToDtype(torch.float32, scale=True), v2.Normalize(mean=list(mean), std=list(std))]
    return v2.Compose(ops)


#: The two answers to an unreadable image, everywhere (training, BatchNorm recalibration, k-means
#: init, mining cache, validation, evaluation): ``raise`` -> one DataError naming the file;
#: ``skip`` -> the item is dropped, counted and reported (:func:`skipped_images`).
ON_ERROR_CHOICES = ("raise", "skip")

_SKIPPED: dict[str, str] = {}

#: ``(pid, folder)``: where DataLoader workers of this process's datasets record the images they skip
_RECORD: tuple[int, str] | None = None


def check_on_error(value: str, key: str = "on_error") -> str:
    """``value`` if it is a valid corrupt-image policy, else a DataError naming the config key."""
    if value not in ON_ERROR_CHOICES:
        raise DataError(None, f"{key}={value!r}: must be one of {', '.join(ON_ERROR_CHOICES)}")
    return value


def _record_dir() -> str:
    """This process's folder for the skips of DataLoader workers (its name chosen on first use; the folder
    itself is made by the first worker that records a skip, and removed at this process's exit), so that a
    run without a skip in a worker leaves nothing in the temporary folder, even when it ends without running
    its exit handlers (``os._exit``, a killed process).

    Each :class:`ImageListDataset` carries it to its workers (forked or spawned): a worker process has
    its own copy of ``_SKIPPED``, which the process iterating the DataLoader never sees."""
    global _RECORD
    if _RECORD is None or _RECORD[0] != os.getpid():   # a forked child does not share its parent's folder
        import atexit
        import uuid

        folder = os.path.join(tempfile.gettempdir(), f"pdr-vpr-skipped-{os.getpid()}-{uuid.uuid4().hex}")
        _RECORD = (os.getpid(), folder)
        atexit.register(_remove_record, os.getpid(), folder)
    return _RECORD[1]


def _remove_record(pid: int, folder: str) -> None:
    if os.getpid() == pid:  # never a worker's exit removing its parent's folder
        shutil.rmtree(folder, ignore_errors=True)


def _worker_record(dataset: Any) -> str | None:
    """The record folder of the dataset a DataLoader worker reads (also inside ``Subset`` / ``ConcatDataset``)."""
    todo, seen = [dataset], 0
    while todo and seen < 64:
        d = todo.pop(0)
        seen += 1
        folder = getattr(d, "_skip_record", None)
        if isinstance(folder, str):
            return folder
        todo += [x for x in [getattr(d, "dataset", None), *getattr(d, "datasets", ())] if x is not None]
    return None


def _record_name(path: str) -> str:
    import hashlib

    return hashlib.sha1(path.encode("utf-8", "surrogatepass")).hexdigest() + ".json"


def _worker_skips() -> dict[str, str]:
    """The skips DataLoader workers recorded for this process's datasets (path -> problem)."""
    if _RECORD is None or _RECORD[0] != os.getpid():
        return {}
    out: dict[str, str] = {}
    try:
        names = sorted(os.listdir(_RECORD[1]))
    except OSError:
        return {}
    for name in names:
        try:
            with open(os.path.join(_RECORD[1], name), encoding="utf-8") as f:
                path, problem = json.load(f)
        except (OSError, ValueError, TypeError):  # being written, or cut short by a worker killed meanwhile
            continue
        out[str(path)] = str(problem)
    return out


def _record_skip(path: str, problem: str) -> bool:
    """Record a skip; True if it is the first of this image (to be logged). In a DataLoader worker
    process the skip goes to the record folder of the process that built the dataset: one file per
    image, created exclusively (the first worker to meet an image records it), written before the
    item is returned."""
    from torch.utils.data import get_worker_info

    first = path not in _SKIPPED
    _SKIPPED[path] = problem
    info = get_worker_info()
    if info is None:  # the reading process itself: one of its workers may have met the image before
        return first and not (_RECORD is not None and _RECORD[0] == os.getpid()
                              and os.path.exists(os.path.join(_RECORD[1], _record_name(path))))
    folder = _worker_record(info.dataset)
    if folder is None:
        return first
    try:
        os.makedirs(folder, mode=0o700, exist_ok=True)   # the first skip in a worker makes it
        fd = os.open(os.path.join(folder, _record_name(path)), os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644)
    except FileExistsError:  # another worker, or an earlier loader, recorded it
        return False
    except OSError as exc:  # pragma: no cover - the folder removed under a running loader
        log.warning("could not record the skip of %s for the main process: %s", path, exc)
        return first
    with os.fdopen(fd, "w", encoding="utf-8") as f:
        f.write(json.dumps([path, problem]))
    return first


def read_image(path: str | Path, on_error: str = "raise") -> Image.Image | None:
    """The one place that decides what an unreadable image does: raise, or skip (``None``) and record it
    (in a DataLoader worker, also for the process that iterates the loader: :func:`skipped_images`);
    each image is logged once."""
    try:
        return load_image(path)
    except DataError as err:
        if on_error != "skip":
            raise
        if _record_skip(str(path), err.problem):
            log.warning("skipping %s", err)
        return None


def skipped_images() -> dict[str, str]:
    """Images skipped so far in this process (path -> problem), e.g. for a run's metrics.json; with
    those skipped in the DataLoader worker processes (``num_workers > 0``) of its datasets."""
    return {**_worker_skips(), **_SKIPPED}


def reset_skipped() -> None:
    """Forget the skips so far (this process's and its workers'): the next report covers what follows."""
    _SKIPPED.clear()
    if _RECORD is not None and _RECORD[0] == os.getpid():
        try:
            names = os.listdir(_RECORD[1])
        except OSError:
            names = []
        for name in names:
            try:
                os.remove(os.path.join(_RECORD[1], name))
            except OSError:
                pass


def skipped_report() -> dict[str, Any]:
    """``{"count": n, "files": [first 20 paths]}`` of the skipped images (for JSON outputs)."""
    files = sorted(skipped_images())
    return {"count": len(files), "files": files[:20]}


class ImageListDataset(Dataset):
    """Images from a list of paths; item ``(tensor CxHxW float, index)``.

    Parameters
    ----------
    paths : image paths.
    transform : callable applied to the decoded RGB PIL image (default :func:`make_transform`).
    on_error : ``"raise"`` -> :class:`DataError` naming the file; ``"skip"`` -> the item is
        ``None`` (use :func:`collate_skip_none`) and the path is recorded for :func:`skipped_images`,
        whatever the DataLoader's ``num_workers``, and in :attr:`skipped` (this process's reads only).
    """

    def __init__(self, paths: Sequence[str | Path], transform: Callable | None = None,
                 on_error: str = "raise"):
        check_on_error(on_error)
        self.paths = [str(p) for p in paths]
        self.transform = transform if transform is not None else make_transform()
        self.on_error = on_error
        self.skipped: list[str] = []
        # where its DataLoader workers record skips for this (the building) process; see read_image
        self._skip_record = _record_dir() if on_error == "skip" else None

    def __len__(self) -> int:
        return len(self.paths)

    def __getitem__(self, index: int) -> tuple[torch.Tensor, int] | None:
        path = self.paths[index]
        img = read_image(path, self.on_error)
        if img is None:
            self.skipped.append(path)
            return None
        return self.transform(img), index


def collate_skip_none(batch: list) -> Any:
    """``default_collate`` without the ``None`` items; ``None`` if the whole batch was skipped.

    If the remaining images differ in size (no resize in the transform) the images are returned
    as a list of tensors instead of being stacked: ``(list[Tensor], LongTensor indices)``.
    """
    batch = [b for b in batch if b is not None]
    if not batch:
        return None
    shapes = {tuple(b[0].shape) for b in batch}
    if len(shapes) > 1:
        return [b[0] for b in batch], torch.as_tensor([b[1] for b in batch], dtype=torch.long)
    return default_collate(batch)
