"""Condition augmentation (src.data.augment): what each part changes, and what it must not."""
from __future__ import annotations

import numpy as np
import pytest
import torch
from PIL import Image

from src.data.augment import ConditionAugment, gaussian_blur, make_train_transform


def _scene(h: int = 48, w: int = 64) -> torch.Tensor:
    """A daylight-like test image: bright sky band, textured mid-grey facade, dark street."""
    g = torch.Generator().manual_seed(0)
    img = torch.empty(3, h, w)
    img[:, : h // 3] = torch.tensor([0.55, 0.7, 0.9]).view(3, 1, 1)
    img[:, h // 3:] = 0.45 + 0.2 * torch.rand(1, h - h // 3, w, generator=g)
    img[:, -h // 6:] = 0.25
    return img


def _aug(**kw) -> ConditionAugment:
    base = dict(p_night=0.0, p_sunset=0.0, exposure_std=0.0, wb_std=0.0, gamma=(1.0, 1.0), blur_prob=0.0,
                noise_max=0.0, night_noise_max=0.0, occluder_prob=0.0)
    base.update(kw)
    return ConditionAugment(generator=torch.Generator().manual_seed(1), **base)


def test_identity_is_a_no_op_and_output_stays_in_range():
    img = _scene()
    torch.testing.assert_close(ConditionAugment.identity()(img.clone()), img, atol=1e-5, rtol=0)
    out = ConditionAugment(generator=torch.Generator().manual_seed(3))(img.clone())
    assert out.shape == img.shape and out.dtype == torch.float32
    assert float(out.min()) >= 0.0 and float(out.max()) <= 1.0


def test_night_shift_darkens_warms_and_adds_noise():
    img = _scene()
    night = _aug(p_night=1.0, night_noise_max=12.0)(img.clone())
    assert float(night.mean()) < 0.5 * float(img.mean())
    # sodium-lamp tint: red kept more than blue, relative to the input's own balance
    r_over_b_in = float(img[0].mean() / img[2].mean())
    r_over_b_out = float(night[0].mean() / night[2].mean())
    assert r_over_b_out > 1.2 * r_over_b_in
    # noise: a flat region is no longer flat
    flat_in = img[:, : img.shape[1] // 3].std(dim=(1, 2))
    flat_out = _aug(p_night=1.0, noise_max=0.0, night_noise_max=12.0, night_exposure=(0.9, 1.0))(img.clone())
    assert float(flat_out[:, : img.shape[1] // 3].std(dim=(1, 2)).mean()) > float(flat_in.mean()) + 1e-3


def test_sunset_shift_is_warm_and_exposure_gamma_are_monotone():
    img = _scene()
    sunset = _aug(p_sunset=1.0)(img.clone())
    assert float(sunset[0].mean() - sunset[2].mean()) > float(img[0].mean() - img[2].mean()) + 0.05
    # exposure and gamma keep the order of pixel values (a global tone change, not a scramble)
    for kw in (dict(exposure_std=0.8), dict(gamma=(0.6, 0.6)), dict(gamma=(1.6, 1.6))):
        out = _aug(**kw)(img.clone())
        a, b = img[1].flatten(), out[1].flatten()
        order = torch.argsort(a)
        diffs = b[order][1:] - b[order][:-1]
        assert float(diffs.min()) >= -1e-5, kw
        assert not torch.allclose(out, img, atol=1e-3), kw


def test_blur_lowers_high_frequencies_and_keeps_the_mean():
    img = _scene()
    out = gaussian_blur(img, 1.5)
    assert out.shape == img.shape
    assert abs(float(out.mean()) - float(img.mean())) < 0.01
    hf = lambda x: float((x[:, :, 1:] - x[:, :, :-1]).abs().mean())
    assert hf(out) < 0.6 * hf(img)
    torch.testing.assert_close(gaussian_blur(img, 0.0), img)


def test_occluders_cover_upright_boxes():
    img = torch.full((3, 48, 64), 0.5)
    out = _aug(occluder_prob=1.0, occluder_max=1)(img.clone())
    changed = (out - img).abs().sum(0) > 1e-4
    assert changed.any()
    rows, cols = torch.nonzero(changed, as_tuple=True)
    # one box: taller than wide, touching the lower part of the frame
    assert int(rows.max() - rows.min() + 1) > int(cols.max() - cols.min() + 1)
    assert int(rows.max()) >= 48 - 48 // 8 - 1


def test_draws_are_reproducible_with_a_generator_and_vary_without_one():
    img = _scene()
    a = ConditionAugment(generator=torch.Generator().manual_seed(5))(img.clone())
    b = ConditionAugment(generator=torch.Generator().manual_seed(5))(img.clone())
    torch.testing.assert_close(a, b)
    outs = [ConditionAugment()(img.clone()) for _ in range(4)]
    assert any(not torch.allclose(outs[0], o) for o in outs[1:])


def test_bad_options_fail_with_the_key_named():
    with pytest.raises(ValueError, match="p_night"):
        ConditionAugment(p_night=1.5)
    with pytest.raises(ValueError, match="p_night \\+ augment.p_sunset"):
        ConditionAugment(p_night=0.7, p_sunset=0.5)
    with pytest.raises(ValueError, match="night_exposure"):
        ConditionAugment(night_exposure=(0.5, 0.1))
    with pytest.raises(ValueError, match="unknown augment option.*'brightness'"):
        make_train_transform((24, 32), {"brightness": 0.3})
    with pytest.raises(ValueError, match="float \\(3, H, W\\)"):
        ConditionAugment()(torch.zeros(3, 4, 4, dtype=torch.uint8))


def test_train_transform_shape_normalisation_and_geometric_jitter():
    arr = (np.random.default_rng(0).random((60, 80, 3)) * 255).astype(np.uint8)
    tf = make_train_transform((24, 32), {"p_night": 0.0, "p_sunset": 0.0, "exposure_std": 0.0, "wb_std": 0.0,
                                         "gamma": (1.0, 1.0), "blur_prob": 0.0, "noise_max": 0.0,
                                         "occluder_prob": 0.0, "crop_scale": None})
    from src.data.images import make_transform

    # photometric parts off and no crop: identical to the evaluation transform
    torch.testing.assert_close(tf(Image.fromarray(arr)), make_transform((24, 32))(Image.fromarray(arr)))
    torch.manual_seed(0)
    crop = make_train_transform((24, 32), {"crop_scale": (0.5, 0.6)})
    a, b = crop(Image.fromarray(arr)), crop(Image.fromarray(arr))
    assert a.shape == (3, 24, 32) and not torch.allclose(a, b)
