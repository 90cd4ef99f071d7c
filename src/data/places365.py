"""Places365 scene classification data (backbone pre-training).

Two layouts are read.

``layout="torchvision"`` — the official release as ``torchvision.datasets.Places365`` expects it
with ``download=False``::

    root/categories_places365.txt            "/a/airfield 0" per line
    root/places365_train_standard.txt        "/a/airfield/00000001.jpg 0" per line
    root/places365_val.txt                   "Places365_val_00000001.jpg 165" per line
    root/data_256_standard/a/airfield/...    train images, small=True (256x256)  [also data_256/]
    root/data_large_standard/...             train images, small=False           [also data_large/]
    root/val_256/Places365_val_00000001.jpg  val images, small=True
    root/val_large/...                       val images, small=False

torchvision md5-checks ``categories_places365.txt`` and the file list (``check_integrity``) and
raises when they differ from the official files, so any other scene set written in the same
layout (e.g. the project's synthetic scenes) cannot pass it. :class:`Places365FileList`
therefore reads the same layout itself; torchvision's class is used only when both
files pass the integrity check and its image folder exists.

``layout="easyformat"`` — ``places365standard_easyformat``: ``root/{train,val}/<class>/*.jpg``
(read with ``torchvision.datasets.ImageFolder``; classes = the sorted folder names of ``train/``,
for both splits: a class that val lacks shifts no label; a val class folder that train lacks is an
error).

``layout="auto"`` picks torchvision when ``categories_places365.txt`` exists, else easyformat.
"""
from __future__ import annotations

from pathlib import Path
from typing import Callable

from torch.utils.data import Dataset

from src.data.folders import read_text
from src.data.images import load_image
from src.utils.errors import DataError

CATEGORIES = "categories_places365.txt"
FILE_LISTS = {"train-standard": "places365_train_standard.txt", "val": "places365_val.txt"}
TORCHVISION_LAYOUT = ("root/categories_places365.txt, root/places365_train_standard.txt | places365_val.txt, "
                      "images in root/data_256_standard/ (train) or root/val_256/ (val); *_large* for small=False")
EASY_LAYOUT = "root/train/<class>/*.jpg and root/val/<class>/*.jpg"
_SPLIT_ALIASES = {"train": "train-standard", "train-standard": "train-standard", "val": "val",
                  "validation": "val"}


def _norm_split(split: str) -> str:
    try:
        return _SPLIT_ALIASES[split]
    except KeyError:
        raise ValueError(f"Places365 split must be one of {sorted(_SPLIT_ALIASES)}, got {split!r}") from None


def _images_dirs(root: Path, split: str, small: bool) -> list[Path]:
    size = "256" if small else "large"
    if split == "val":
        return [root / f"val_{size}"]
    return [root / f"data_{size}_standard", root / f"data_{size}"]


def _read_categories(path: Path) -> dict[str, int]:
    if not path.is_file():
        raise DataError(path, "Places365 categories file not found", TORCHVISION_LAYOUT)
    out: dict[str, int] = {}
    for ln, line in enumerate(read_text(path, TORCHVISION_LAYOUT).splitlines(), 1):
        if not line.strip():
            continue
        parts = line.split()
        if len(parts) != 2 or not parts[1].lstrip("-").isdigit():
            raise DataError(path, f"line {ln} is {line!r}, expected '<class name> <index>'", TORCHVISION_LAYOUT)
        out[parts[0]] = int(parts[1])
    if not out:
        raise DataError(path, "no categories", TORCHVISION_LAYOUT)
    if sorted(out.values()) != list(range(len(out))):
        raise DataError(path, f"class indices are not 0..{len(out) - 1}", TORCHVISION_LAYOUT)
    return out


class Places365FileList(Dataset):
    """Reader of the official Places365 file-list layout (same items as torchvision's class).

    Items are ``(transform(image), class_index)``. Attributes ``classes`` (names ordered by
    index, e.g. ``"/a/airfield"``; for the official file this equals torchvision's sorted list),
    ``class_to_idx``, ``samples`` / ``imgs`` (path, target) and ``targets``.
    """

    def __init__(self, root: str | Path, split: str = "train-standard", small: bool = True,
                 transform: Callable | None = None, check_files: bool = False):
        self.root = Path(root)
        self.split = _norm_split(split)
        self.small = small
        self.transform = transform
        self.class_to_idx = _read_categories(self.root / CATEGORIES)
        self.classes = sorted(self.class_to_idx, key=self.class_to_idx.__getitem__)
        lst = self.root / FILE_LISTS[self.split]
        if not lst.is_file():
            raise DataError(lst, "Places365 file list not found", TORCHVISION_LAYOUT)
        dirs = _images_dirs(self.root, self.split, small)
        img_dir = next((d for d in dirs if d.is_dir()), None)
        if img_dir is None:
            raise DataError(dirs[0], "Places365 image folder not found", TORCHVISION_LAYOUT)
        self.images_dir = img_dir
        samples = []
        for ln, line in enumerate(read_text(lst, TORCHVISION_LAYOUT).splitlines(), 1):
            if not line.strip():
                continue
            parts = line.split()
            if len(parts) != 2 or not parts[1].isdigit() or int(parts[1]) >= len(self.classes):
                raise DataError(lst, f"line {ln} is {line!r}, expected '<image path> <class index>'",
                                TORCHVISION_LAYOUT)
            samples.append((str(img_dir / parts[0].lstrip("/")), int(parts[1])))
        if not samples:
            raise DataError(lst, "file list is empty", TORCHVISION_LAYOUT)
        if check_files:
            missing = [p for p, _ in samples if not Path(p).is_file()]
            if missing:
                raise DataError(missing[0], f"image not found ({len(missing)} of {len(samples)} missing)",
                                TORCHVISION_LAYOUT)
        self.samples = samples
        self.imgs = samples
        self.targets = [t for _, t in samples]

    def __len__(self) -> int:
        return len(self.samples)

    def __getitem__(self, index: int):
        path, target = self.samples[index]
        img = load_image(path)
        return (self.transform(img) if self.transform is not None else img), target


def _torchvision_ok(root: Path, split: str, small: bool) -> bool:
    """True when torchvision's Places365 (download=False) would accept ``root``."""
    from torchvision.datasets import Places365
    from torchvision.datasets.utils import check_integrity

    cat, cat_md5 = Places365._CATEGORIES_META
    lst, lst_md5 = Places365._FILE_LIST_META[split]
    size = "256" if small else "large"
    img_dir = root / (f"val_{size}" if split == "val" else f"data_{size}_standard")
    return (check_integrity(str(root / cat), cat_md5) and check_integrity(str(root / lst), lst_md5)
            and img_dir.is_dir())


def _pil_loader(path: str):
    return load_image(path)


def build_places365(root: str | Path, split: str = "train", layout: str = "auto",
                    transform: Callable | None = None, small: bool = True) -> Dataset:
    """Places365 as a torch Dataset with ``.classes`` and ``.targets``.

    Parameters
    ----------
    root : dataset root (see the module docstring for both layouts).
    split : ``"train"`` / ``"train-standard"`` or ``"val"``.
    layout : ``"torchvision"``, ``"easyformat"`` or ``"auto"``.
    transform : applied to the RGB PIL image.
    small : torchvision layout only: the 256x256 release (``*_256*`` folders).
    """
    root = Path(root).expanduser()
    split = _norm_split(split)
    if layout not in ("auto", "torchvision", "easyformat"):
        raise ValueError(f"layout must be auto, torchvision or easyformat, got {layout!r}")
    if not root.is_dir():
        raise DataError(root, "Places365 root folder not found",
                        f"{TORCHVISION_LAYOUT}; or (easyformat) {EASY_LAYOUT}")
    if layout == "auto":
        layout = "torchvision" if (root / CATEGORIES).is_file() else "easyformat"
    if layout == "torchvision":
        if _torchvision_ok(root, split, small):
            from torchvision.datasets import Places365

            return Places365(str(root), split=split, small=small, download=False, transform=transform,
                             loader=_pil_loader)
        return Places365FileList(root, split=split, small=small, transform=transform)
    folder = root / ("train" if split == "train-standard" else "val")
    if not folder.is_dir():
        raise DataError(folder, "Places365 easyformat split folder not found", EASY_LAYOUT)
    from torchvision.datasets import ImageFolder

    if split == "train-standard":
        try:
            return ImageFolder(str(folder), transform=transform, loader=_pil_loader)
        except (FileNotFoundError, RuntimeError) as exc:
            raise DataError(folder, f"no class folders with images ({exc})", EASY_LAYOUT) from None
    # val: the train split's class indices, so that the labels mean the same classes in both splits
    train_folder = root / "train"
    if not train_folder.is_dir():
        raise DataError(train_folder, "Places365 easyformat train folder not found: the val labels are the "
                                      "train split's class indices", EASY_LAYOUT)
    train_classes = _class_folders(train_folder)
    if not train_classes:
        raise DataError(train_folder, "no class folders", EASY_LAYOUT)
    extra = [c for c in _class_folders(folder) if c not in set(train_classes)]
    if extra:
        raise DataError(folder / extra[0], f"val class folder {extra[0]!r} is not a class of the train split "
                                           f"({train_folder}; {len(extra)} such folder(s)): it has no label",
                        EASY_LAYOUT)
    class_to_idx = {c: i for i, c in enumerate(train_classes)}

    class _TrainClasses(ImageFolder):
        def find_classes(self, directory: str) -> tuple[list[str], dict[str, int]]:
            return list(train_classes), dict(class_to_idx)

    try:
        ds = _TrainClasses(str(folder), transform=transform, loader=_pil_loader, allow_empty=True)
    except (FileNotFoundError, RuntimeError) as exc:
        raise DataError(folder, f"no class folders with images ({exc})", EASY_LAYOUT) from None
    if not ds.samples:
        raise DataError(folder, "no images in the class folders", EASY_LAYOUT)
    return ds


def _class_folders(folder: Path) -> list[str]:
    """The class names of an easyformat split: its sub-folders, sorted (as ImageFolder)."""
    return sorted(e.name for e in folder.iterdir() if e.is_dir())
