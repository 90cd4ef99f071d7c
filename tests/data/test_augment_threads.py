"""Augmented triplet images are reproducible with a thread pool (src.training.image_loader), and the
per-image generators leave the augmentation's distribution as it was (the same draws, in order)."""
from __future__ import annotations

import numpy as np
import torch
from PIL import Image
from torchvision.transforms import v2

from src.data.augment import ConditionAugment, RandomResizedCrop, make_train_transform, seeded_draws
from src.data.images import ImageListDataset
from src.training.image_loader import ThreadedImageLoader


def _images(tmp_path, n: int = 48) -> list[str]:
    rng = np.random.default_rng(0)
    paths = []
    for i in range(n):
        p = tmp_path / f"{i:03d}.png"
        Image.fromarray((rng.random((120, 160, 3)) * 255).astype(np.uint8)).save(p)
        paths.append(str(p))
    return paths


def _load(paths, threads: int, seed: int = 0) -> torch.Tensor:
    tf = make_train_transform((48, 64), {})  # the default condition augmentation + random crop
    torch.manual_seed(seed)
    loader = ThreadedImageLoader(lambda p: ImageListDataset(p, tf), threads=threads)
    return torch.stack(loader.load(paths))


def test_same_seed_same_augmented_batch_with_two_threads(tmp_path):
    paths = _images(tmp_path)
    runs = [_load(paths, threads=2) for _ in range(5)]
    for r in runs[1:]:
        assert torch.equal(runs[0], r), "same seed, other augmented images (draws depend on thread scheduling)"
    assert torch.equal(runs[0], _load(paths, threads=1)), "the thread count changes the images"
    assert not torch.equal(runs[0], _load(paths, threads=2, seed=1)), "another seed gives the same images"
    assert not torch.equal(runs[0][0], runs[0][1])  # every image draws its own augmentation


def test_per_image_generator_gives_the_same_draws_as_before():
    """Inside seeded_draws(s) the ops draw exactly what they drew from torch's global generator seeded
    with s: same ops, same parameter ranges, same distribution."""
    img = torch.rand(3, 60, 80, generator=torch.Generator().manual_seed(3))
    aug = ConditionAugment()
    crop_new = RandomResizedCrop([24, 32], scale=(0.7, 1.0), ratio=(1.2, 1.47), antialias=True)
    crop_old = v2.RandomResizedCrop([24, 32], scale=(0.7, 1.0), ratio=(1.2, 1.47), antialias=True)
    for s in range(20):
        torch.manual_seed(s)
        old_aug = aug(img.clone())
        torch.manual_seed(s)
        old_crop = crop_old.make_params([img])
        torch.manual_seed(12345)  # the global generator no longer matters
        with seeded_draws(s):
            new_aug = aug(img.clone())
        with seeded_draws(s):
            new_crop = crop_new.make_params([img])
        assert torch.equal(old_aug, new_aug)
        assert old_crop == new_crop
    # outside seeded_draws: the global generator, as before
    torch.manual_seed(7)
    a = crop_new.make_params([img])
    torch.manual_seed(7)
    assert a == crop_old.make_params([img])


def test_loading_without_augmentation_leaves_the_global_generator_alone(tmp_path):
    """Per-image seeds are drawn only when a transform draws from them: without augmentation a run
    consumes torch's global generator as before (the demo's fine-tuning figures stay reproducible)."""
    from src.data.augment import draws_seeded
    from src.data.images import make_transform

    paths = _images(tmp_path, n=6)
    plain = ThreadedImageLoader(lambda p: ImageListDataset(p, make_transform((48, 64), train=True)), threads=2)
    torch.manual_seed(7)
    state = torch.get_rng_state()
    plain.load(paths)
    assert torch.equal(torch.get_rng_state(), state)
    assert not draws_seeded(ImageListDataset(paths, make_transform((48, 64), train=True)))
    assert draws_seeded(ImageListDataset(paths, make_train_transform((48, 64), {})))
    assert draws_seeded(ImageListDataset(paths, make_train_transform((48, 64), {"crop_scale": None})))
