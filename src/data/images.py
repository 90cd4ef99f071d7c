"""Image decoding, transforms and a path-list Dataset with a corrupt-image policy.

``make_transform`` builds a torchvision *transforms v2* pipeline::

    PIL / numpy RGB HxWx3 uint8  ->  tensor  ->  resize  ->  float32 in [0, 1]  ->  ImageNet normalisation

``ImageListDataset(paths, transform, on_error="raise"|"skip")`` decodes with PIL (cv2 as a
fallback for files PIL cannot parse; a file cut short or with broken data is unreadable, not decoded
by cv2 with its missing part filled in). With ``on_error="raise"`` a corrupt or missing file raises one
:class:`~src.utils.errors.DataError` naming it; with ``"skip"`` the item is ``None``, the path is
appended to ``dataset.skipped`` (only visible in the main process when ``num_workers=0``) and
:func:`collate_skip_none` drops such items from a batch.
"""
from __future__ import annotations

import logging
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np
import torch
from PIL import Image, ImageOps
from torch.utils.data import Dataset, default_collate
from torchvision.transforms import v2

from src.utils.errors import DataError

log = logging.getLogger(__name__)

IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)


#: PIL's errors for the data of a file it can parse being cut short or broken (``ImageFile.load``)
_DAMAGED = ("image file is truncated", "broken data stream", "unrecognized data stream contents")


def load_image(path: str | Path) -> Image.Image:
    """Decode ``path`` as an RGB PIL image; raise :class:`DataError` naming it if unreadable."""
    path = Path(path)
    if not path.is_file():
        raise DataError(path, "image file not found")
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


def check_on_error(value: str, key: str = "on_error") -> str:
    """``value`` if it is a valid corrupt-image policy, else a DataError naming the config key."""
    if value not in ON_ERROR_CHOICES:
        raise DataError(None, f"{key}={value!r}: must be one of {', '.join(ON_ERROR_CHOICES)}")
    return value


def read_image(path: str | Path, on_error: str = "raise") -> Image.Image | None:
    """The one place that decides what an unreadable image does: raise, or skip (``None``) and record it."""
    try:
        return load_image(path)
    except DataError as err:
        if on_error != "skip":
            raise
        if str(path) not in _SKIPPED:
            log.warning("skipping %s", err)
        _SKIPPED[str(path)] = err.problem
        return None


def skipped_images() -> dict[str, str]:
    """Images skipped so far in this process (path -> problem), e.g. for a run's metrics.json.

    With DataLoader worker processes (``num_workers > 0``) the workers' skips are not seen here.
    """
    return dict(_SKIPPED)


def reset_skipped() -> None:
    _SKIPPED.clear()


def skipped_report() -> dict[str, Any]:
    """``{"count": n, "files": [first 20 paths]}`` of the skipped images (for JSON outputs)."""
    files = sorted(_SKIPPED)
    return {"count": len(files), "files": files[:20]}


class ImageListDataset(Dataset):
    """Images from a list of paths; item ``(tensor CxHxW float, index)``.

    Parameters
    ----------
    paths : image paths.
    transform : callable applied to the decoded RGB PIL image (default :func:`make_transform`).
    on_error : ``"raise"`` -> :class:`DataError` naming the file; ``"skip"`` -> the item is
        ``None`` and the path is recorded in :attr:`skipped` (use :func:`collate_skip_none`).
    """

    def __init__(self, paths: Sequence[str | Path], transform: Callable | None = None,
                 on_error: str = "raise"):
        check_on_error(on_error)
        self.paths = [str(p) for p in paths]
        self.transform = transform if transform is not None else make_transform()
        self.on_error = on_error
        self.skipped: list[str] = []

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
