"""Training augmentation aimed at what the capture conditions change.

Day, sunset and night differ in exposure, white balance, tone curve (gamma), sensor noise and
motion blur; street-level queries also differ from the database by a little framing (position and
yaw) and by pedestrians in front of the camera. :class:`ConditionAugment` applies random draws of
exactly those to a float RGB image in [0, 1] (before the ImageNet normalisation):

* **condition shift** -- with probability ``p_night`` a night-like rendering (linear light scaled
  by a factor in ``night_exposure``, warm sodium-lamp tint, strong noise), else with probability
  ``p_sunset`` a sunset-like one (warm white balance, darker), else a mild day jitter;
* **exposure** (``2 ** N(0, exposure_std)``), **white balance** (per-channel gain
  ``1 + N(0, wb_std)``), **gamma** (uniform in ``gamma``), applied to every image;
* **blur** (Gaussian, probability ``blur_prob``, sigma up to ``blur_sigma_max`` px at 160 px width)
  and **noise** (Gaussian, std up to ``noise_max`` DN of 255; night draws more);
* **occluders**: up to ``occluder_max`` upright flat-coloured boxes (pedestrian-like) with
  probability ``occluder_prob``.

:func:`make_train_transform` prepends the geometric part (``RandomResizedCrop`` with a scale in
``crop_scale`` and an aspect-ratio jitter, i.e. a small shift/zoom of the framing) and appends the
normalisation, giving a drop-in replacement of :func:`src.data.images.make_transform` for
training. Every draw comes from ``torch``'s generator (seeded by Lightning), from an explicit
``generator`` (tests), or -- inside :func:`seeded_draws` -- from a generator of that image's own:
the thread pool of a training step (:class:`~src.training.image_loader.ThreadedImageLoader`) draws
one seed per image in the main thread, in index order, so that the images' random draws do not
depend on which thread runs first (torch's global generator is shared by the threads).
"""
from __future__ import annotations

import math
import threading
from contextlib import contextmanager
from typing import Any, Iterator, Mapping, Sequence

import torch
import torch.nn.functional as F
from torchvision.transforms import v2

from src.data.images import IMAGENET_MEAN, IMAGENET_STD, ImageListDataset, read_image

#: linear-light approximation of the sRGB tone curve used by the condition shifts
_GAMMA = 2.2


_local = threading.local()


@contextmanager
def seeded_draws(seed: int) -> Iterator[torch.Generator]:
    """Within the block, the augmentation ops of *this thread* draw from a ``torch.Generator`` seeded
    with ``seed`` (instead of torch's global generator or their own ``generator``)."""
    g = torch.Generator().manual_seed(int(seed))
    prev = getattr(_local, "generator", None)
    _local.generator = g
    try:
        yield g
    finally:
        _local.generator = prev


def current_generator(default: torch.Generator | None = None) -> torch.Generator | None:
    """The generator of the enclosing :func:`seeded_draws` block of this thread, else ``default``
    (``None``: torch's global generator)."""
    g = getattr(_local, "generator", None)
    return default if g is None else g


def draws_seeded(dataset: Any) -> bool:
    """Whether a dataset's transforms hold an op that draws from :func:`current_generator`
    (:class:`ConditionAugment`, this module's :class:`RandomResizedCrop`). Only then does an image
    loader draw per-image seeds, so a run without augmentation consumes torch's global generator
    exactly as it did before per-image seeding."""
    def ops(tf: Any) -> Iterator[Any]:
        if tf is None:
            return
        yield tf
        for sub in getattr(tf, "transforms", None) or ():
            yield from ops(sub)

    for tf in (getattr(dataset, "transform", None), getattr(dataset, "query_transform", None)):
        if any(isinstance(op, (ConditionAugment, RandomResizedCrop)) for op in ops(tf)):
            return True
    return False


def _uniform(lo: float, hi: float, g: torch.Generator | None) -> float:
    return float(lo + (hi - lo) * torch.rand((), generator=g))


def _normal(std: float, g: torch.Generator | None) -> float:
    return float(torch.randn((), generator=g) * std)


def gaussian_blur(img: torch.Tensor, sigma: float) -> torch.Tensor:
    """Separable Gaussian blur of a ``(C, H, W)`` float image (reflect padding)."""
    if sigma <= 0:
        return img
    r = max(1, int(math.ceil(2.5 * sigma)))
    x = torch.arange(-r, r + 1, dtype=img.dtype)
    k = torch.exp(-0.5 * (x / sigma) ** 2)
    k = k / k.sum()
    c = img.shape[0]
    out = F.pad(img[None], (r, r, 0, 0), mode="reflect")
    out = F.conv2d(out, k.view(1, 1, 1, -1).expand(c, 1, 1, -1), groups=c)
    out = F.pad(out, (0, 0, r, r), mode="reflect")
    out = F.conv2d(out, k.view(1, 1, -1, 1).expand(c, 1, -1, 1), groups=c)
    return out[0]


class ConditionAugment(torch.nn.Module):
    """Random condition shift + camera effects + occluders on a ``(3, H, W)`` float image in [0, 1].

    See the module docstring for the parameters; ``p = 0`` / ``std = 0`` disables a part, and
    :meth:`identity` gives a no-op (for tests). The output stays in [0, 1].
    """

    def __init__(self, p_night: float = 0.25, p_sunset: float = 0.25,
                 night_exposure: Sequence[float] = (0.04, 0.25), exposure_std: float = 0.4,
                 wb_std: float = 0.08, gamma: Sequence[float] = (0.75, 1.35), blur_prob: float = 0.3,
                 blur_sigma_max: float = 1.5, noise_max: float = 6.0, night_noise_max: float = 12.0,
                 occluder_prob: float = 0.3, occluder_max: int = 2, generator: torch.Generator | None = None):
        super().__init__()
        for name, p in (("p_night", p_night), ("p_sunset", p_sunset), ("blur_prob", blur_prob),
                        ("occluder_prob", occluder_prob)):
            if not 0.0 <= float(p) <= 1.0:
                raise ValueError(f"augment.{name} must lie in [0, 1], got {p}")
        if float(p_night) + float(p_sunset) > 1.0:
            raise ValueError(f"augment.p_night + augment.p_sunset must be <= 1, got {p_night} + {p_sunset}")
        lo, hi = (float(v) for v in night_exposure)
        if not 0.0 < lo <= hi <= 1.0:
            raise ValueError(f"augment.night_exposure must be 0 < lo <= hi <= 1, got {list(night_exposure)}")
        g_lo, g_hi = (float(v) for v in gamma)
        if not 0.0 < g_lo <= g_hi:
            raise ValueError(f"augment.gamma must be 0 < lo <= hi, got {list(gamma)}")
        self.p_night, self.p_sunset = float(p_night), float(p_sunset)
        self.night_exposure = (lo, hi)
        self.exposure_std, self.wb_std = float(exposure_std), float(wb_std)
        self.gamma = (g_lo, g_hi)
        self.blur_prob, self.blur_sigma_max = float(blur_prob), float(blur_sigma_max)
        self.noise_max, self.night_noise_max = float(noise_max), float(night_noise_max)
        self.occluder_prob, self.occluder_max = float(occluder_prob), int(occluder_max)
        self.generator = generator

    @classmethod
    def identity(cls) -> "ConditionAugment":
        return cls(p_night=0.0, p_sunset=0.0, exposure_std=0.0, wb_std=0.0, gamma=(1.0, 1.0), blur_prob=0.0,
                   noise_max=0.0, night_noise_max=0.0, occluder_prob=0.0)

    def forward(self, img: torch.Tensor) -> torch.Tensor:
        if img.ndim != 3 or img.shape[0] != 3 or not img.is_floating_point():
            raise ValueError(f"ConditionAugment expects a float (3, H, W) image in [0, 1], got "
                             f"{tuple(img.shape)} {img.dtype}")
        g = current_generator(self.generator)
        _, h, w = img.shape
        x = img.clamp(0, 1) ** _GAMMA  # ~linear light
        u = float(torch.rand((), generator=g))
        gains = torch.ones(3)
        noise_max = self.noise_max
        if u < self.p_night:
            # night: little ambient light, warm street lamps, a phone brightening a noisy frame
            gains = torch.tensor([1.0, 0.82, 0.6]) * _uniform(*self.night_exposure, g)
            noise_max = self.night_noise_max
        elif u < self.p_night + self.p_sunset:
            gains = torch.tensor([1.0, _uniform(0.7, 0.9, g), _uniform(0.45, 0.75, g)]) * _uniform(0.4, 0.9, g)
        exposure = 2.0 ** _normal(self.exposure_std, g) if self.exposure_std > 0 else 1.0
        wb = 1.0 + torch.randn(3, generator=g) * self.wb_std if self.wb_std > 0 else torch.ones(3)
        x = x * (gains * wb.clamp(0.6, 1.4) * exposure).view(3, 1, 1)
        x = x.clamp(0, 1) ** (1.0 / (_GAMMA * _uniform(*self.gamma, g)))
        if self.blur_prob > 0 and float(torch.rand((), generator=g)) < self.blur_prob:
            x = gaussian_blur(x, _uniform(0.3, 1.0, g) * self.blur_sigma_max * w / 160.0)
        if self.occluder_prob > 0 and self.occluder_max > 0 and float(torch.rand((), generator=g)) < self.occluder_prob:
            n = int(torch.randint(1, self.occluder_max + 1, (), generator=g))
            for _ in range(n):
                bw = max(1, int(_uniform(0.06, 0.2, g) * w))
                bh = max(1, int(_uniform(0.35, 0.9, g) * h))
                x0 = int(torch.randint(0, max(1, w - bw + 1), (), generator=g))
                y0 = h - bh - int(torch.randint(0, max(1, h // 8), (), generator=g))
                colour = torch.rand(3, generator=g) * (float(x.mean()) * 2 + 0.05)
                x[:, max(0, y0):max(0, y0) + bh, x0:x0 + bw] = colour.clamp(0, 1).view(3, 1, 1)
        if noise_max > 0:
            sigma = _uniform(0.0, noise_max, g) / 255.0
            x = x + torch.randn(x.shape, generator=g) * sigma
        return x.clamp(0, 1)

    def extra_repr(self) -> str:
        return (f"p_night={self.p_night}, p_sunset={self.p_sunset}, exposure_std={self.exposure_std}, "
                f"wb_std={self.wb_std}, gamma={self.gamma}, blur_prob={self.blur_prob}, "
                f"occluder_prob={self.occluder_prob}")


class RandomResizedCrop(v2.RandomResizedCrop):
    """``torchvision.transforms.v2.RandomResizedCrop`` whose draws come from :func:`current_generator`
    (or ``generator``): the same crop distribution (torchvision's algorithm, the same calls with a
    ``generator``); without either, torchvision's own draws from the global generator."""

    def __init__(self, *args: Any, generator: torch.Generator | None = None, **kwargs: Any):
        super().__init__(*args, **kwargs)
        self.generator = generator

    def make_params(self, flat_inputs: list[Any]) -> dict[str, Any]:
        g = current_generator(self.generator)
        if g is None:
            return super().make_params(flat_inputs)
        from torchvision.transforms.v2._utils import query_size

        height, width = query_size(flat_inputs)
        area = height * width
        log_ratio = self._log_ratio
        for _ in range(10):
            target_area = area * torch.empty(1).uniform_(self.scale[0], self.scale[1], generator=g).item()
            aspect_ratio = torch.exp(torch.empty(1).uniform_(float(log_ratio[0]), float(log_ratio[1]),
                                                             generator=g)).item()
            w = int(round(math.sqrt(target_area * aspect_ratio)))
            h = int(round(math.sqrt(target_area / aspect_ratio)))
            if 0 < w <= width and 0 < h <= height:
                i = int(torch.randint(0, height - h + 1, size=(1,), generator=g).item())
                j = int(torch.randint(0, width - w + 1, size=(1,), generator=g).item())
                return dict(top=i, left=j, height=h, width=w)
        in_ratio = float(width) / float(height)  # fallback: central crop (as torchvision)
        if in_ratio < min(self.ratio):
            w, h = width, int(round(width / min(self.ratio)))
        elif in_ratio > max(self.ratio):
            h, w = height, int(round(height * max(self.ratio)))
        else:
            w, h = width, height
        return dict(top=(height - h) // 2, left=(width - w) // 2, height=h, width=w)


#: keys of an ``augment`` config mapping besides those of :class:`ConditionAugment`
GEOMETRIC_KEYS = ("crop_scale", "crop_ratio")


def augment_option_names() -> set[str]:
    """The keys ``augment`` may hold: :class:`ConditionAugment`'s keywords and :data:`GEOMETRIC_KEYS`."""
    import inspect

    return (set(inspect.signature(ConditionAugment.__init__).parameters) - {"self", "generator"}) | set(GEOMETRIC_KEYS)


def make_train_transform(image_size: Sequence[int] | int, augment: Mapping[str, Any] | None = None,
                         mean: Sequence[float] = IMAGENET_MEAN, std: Sequence[float] = IMAGENET_STD,
                         generator: torch.Generator | None = None, hflip: bool = False,
                         jitter: float = 0.0) -> v2.Compose:
    """Training pipeline: decode -> RandomResizedCrop -> float -> :class:`ConditionAugment` -> normalise.

    ``augment`` holds ``crop_scale`` (default ``(0.7, 1.0)``; null = plain resize), ``crop_ratio``
    (aspect-ratio range relative to the target's, default ``(0.9, 1.1)``) and any
    :class:`ConditionAugment` keyword. Unknown keys raise ``ValueError`` naming them.
    ``hflip`` / ``jitter`` add, right after the crop, the random horizontal flip and the ColorJitter
    of :func:`src.data.images.make_transform` (scene pretraining; off for the triplet images). These
    two draw from torch's global generator, not from :func:`current_generator`.
    """
    if isinstance(image_size, int):
        image_size = (image_size, image_size)
    if image_size is None:
        raise ValueError("augmentation needs a fixed image_size (H, W)")
    cfg = dict(augment or {})
    allowed = augment_option_names()
    unknown = sorted(set(cfg) - allowed)
    if unknown:
        raise ValueError(f"unknown augment option(s) {unknown}; valid: {sorted(allowed)}")
    size = [int(image_size[0]), int(image_size[1])]
    scale = cfg.pop("crop_scale", (0.7, 1.0))
    ratio = cfg.pop("crop_ratio", (0.9, 1.1))
    ops: list[Any] = [v2.ToImage()]
    if scale is None:
        ops.append(v2.Resize(size, antialias=True))
    else:
        aspect = size[1] / size[0]
        ops.append(RandomResizedCrop(size, scale=tuple(float(s) for s in scale),
                                     ratio=(aspect * float(ratio[0]), aspect * float(ratio[1])), antialias=True,
                                     generator=generator))
    if hflip:
        ops.append(v2.RandomHorizontalFlip())
    if jitter > 0:
        ops.append(v2.ColorJitter(brightness=jitter, contrast=jitter, saturation=jitter))
    ops += [v2.ToDtype(torch.float32, scale=True), ConditionAugment(generator=generator, **cfg),
            v2.Normalize(mean=list(mean), std=list(std))]
    return v2.Compose(ops)


#: which triplet images :func:`make_train_transform` augments (``task.datamodule.augment_target``)
AUGMENT_TARGETS = ("all", "queries")


class QueryAugmentDataset(ImageListDataset):
    """Triplet images where only the *queries* are augmented (``augment_target: queries``).

    The database stays as it was captured (by day), so that positives and negatives look like the
    mining cache that chose them, while the query side sees the condition shifts it meets at test
    time. ``query_paths`` are the training queries; every other path gets ``other_transform``.
    """

    def __init__(self, paths: Sequence[str], query_paths: set[str], query_transform: Any,
                 other_transform: Any, on_error: str = "raise"):
        super().__init__(paths, other_transform, on_error=on_error)
        self.query_paths = query_paths
        self.query_transform = query_transform

    def __getitem__(self, index: int):
        path = self.paths[index]
        img = read_image(path, self.on_error)
        if img is None:
            self.skipped.append(path)
            return None
        tf = self.query_transform if path in self.query_paths else self.transform
        return tf(img), index


class InstanceColourNorm(torch.nn.Module):
    """Per-image, per-channel standardisation to fixed target statistics (a grey-world colour constancy).

    Sunset and night mostly scale the channels (white balance, exposure): each channel of the image
    is shifted and scaled to the ``mean`` / ``std`` of a typical daytime view (in [0, 1] units;
    defaults: the synthetic city's day database at 160x120), so that a tinted or dark query reaches
    the network with the statistics of the daytime database. Works on ImageNet-normalised tensors
    ``(..., 3, H, W)`` (``norm_mean`` / ``norm_std``: that normalisation), i.e. after
    :func:`src.data.images.make_transform` or :func:`make_train_transform`; ``eps`` (in [0, 1] units)
    keeps a flat image from being amplified into noise.
    """

    def __init__(self, mean: Sequence[float] = (0.35, 0.37, 0.37), std: Sequence[float] = (0.16, 0.16, 0.18),
                 eps: float = 0.02, norm_mean: Sequence[float] = IMAGENET_MEAN,
                 norm_std: Sequence[float] = IMAGENET_STD):
        super().__init__()
        if len(mean) != 3 or len(std) != 3 or min(float(s) for s in std) <= 0 or float(eps) <= 0:
            raise ValueError(f"colour_norm: mean and std need 3 values (std > 0) and eps > 0, got "
                             f"mean={list(mean)}, std={list(std)}, eps={eps}")
        ns = torch.tensor([float(v) for v in norm_std]).view(3, 1, 1)
        nm = torch.tensor([float(v) for v in norm_mean]).view(3, 1, 1)
        self.register_buffer("target_mean", (torch.tensor([float(v) for v in mean]).view(3, 1, 1) - nm) / ns)
        self.register_buffer("target_std", torch.tensor([float(v) for v in std]).view(3, 1, 1) / ns)
        self.register_buffer("eps", float(eps) / ns)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        mu = x.mean(dim=(-2, -1), keepdim=True)
        sd = x.std(dim=(-2, -1), keepdim=True)
        return (x - mu) / (sd + self.eps) * self.target_std + self.target_mean
