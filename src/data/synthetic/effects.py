"""Appearance conditions (day / sunset / night) and per-image photometric effects.

``LIGHTING`` holds the illumination of each condition (sky gradient, ambient and sun light,
fog, lit windows and street lamps at night). :class:`Effects` are the random camera effects
applied after rendering (exposure, white balance, blur, sensor noise); pedestrians are
occluding billboards placed in front of the camera. All random draws take an explicit
``numpy.random.Generator`` so that datasets are reproducible from their seed.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Mapping

import numpy as np

from .sprites import Sprite, pedestrian_texture


@dataclass(frozen=True)
class Lighting:
    sky_top: tuple[float, float, float]
    sky_horizon: tuple[float, float, float]
    ambient: tuple[float, float, float]
    sun: tuple[float, float, float]
    sun_azimuth: float          # rad, CCW from east, direction *towards* the sun
    sun_elevation: float        # rad
    fog: tuple[float, float, float]
    fog_distance: float         # m (e-folding distance)
    night: bool
    lit_windows: float          # multiplier of the config's night_lit_windows
    lamp: tuple[float, float, float]  # street-lamp light colour x gain
    glow: tuple[float, float, float] = (0.0, 0.0, 0.0)  # sun glow in the sky
    gain: float = 1.0           # camera auto-exposure gain (night phones brighten, noise grows)


LIGHTING: dict[str, Lighting] = {
    "day": Lighting((0.30, 0.52, 0.86), (0.78, 0.86, 0.95), (0.56, 0.58, 0.63), (0.52, 0.50, 0.44),
                    np.deg2rad(-50.0), np.deg2rad(50.0), (0.78, 0.84, 0.92), 260.0, False, 0.0,
                    (0.0, 0.0, 0.0)),
    "sunset": Lighting((0.20, 0.18, 0.40), (0.98, 0.56, 0.32), (0.30, 0.26, 0.36), (0.95, 0.55, 0.28),
                       np.deg2rad(195.0), np.deg2rad(6.0), (0.80, 0.52, 0.42), 200.0, False, 0.35,
                       (0.25, 0.18, 0.10), (0.6, 0.35, 0.1)),
    "night": Lighting((0.008, 0.010, 0.028), (0.07, 0.06, 0.075), (0.045, 0.05, 0.07), (0.0, 0.0, 0.0),
                      0.0, -0.5, (0.05, 0.045, 0.055), 130.0, True, 1.0, (1.0, 0.74, 0.42), gain=1.5),
}


@dataclass
class Effects:
    """Photometric camera effects applied to a rendered image.

    ``exposure`` multiplies the linear image; ``white_balance`` per-channel gains;
    ``blur_sigma`` Gaussian blur in pixels (0 = none); ``noise_sigma`` sensor noise std in
    DN of 255 (``None`` = the condition's default from the city config ``noise``).
    """

    exposure: float = 1.0
    white_balance: tuple[float, float, float] = (1.0, 1.0, 1.0)
    blur_sigma: float = 0.0
    noise_sigma: float | None = None

    @classmethod
    def clean(cls) -> "Effects":
        """No effect at all (no noise): exact renderer output."""
        return cls(noise_sigma=0.0)


def sample_effects(rng: np.random.Generator, cfg: Mapping[str, Any], width: int) -> Effects:
    """Random query effects from the config knobs (exposure/white balance/blur jitter)."""
    exposure = float(2.0 ** rng.normal(0.0, cfg["exposure_jitter"]))
    wb = tuple(float(v) for v in np.clip(1.0 + rng.normal(0.0, cfg["white_balance_jitter"], 3), 0.7, 1.3))
    blur = 0.0
    if rng.random() < cfg["blur_prob"]:
        blur = float(rng.uniform(0.4, 1.0) * cfg["blur_sigma_max"] * width / 160.0)
    return Effects(exposure=exposure, white_balance=wb, blur_sigma=blur, noise_sigma=None)


def sample_pedestrians(rng: np.random.Generator, x: float, y: float, yaw: float, fov_deg: float,
                       count: int, near: float = 1.5, far: float = 8.0) -> list[Sprite]:
    """``count`` random pedestrians standing ``near``..``far`` m in front of the camera, in view."""
    out = []
    half = np.deg2rad(fov_deg) / 2 * 0.85
    for _ in range(count):
        d = float(rng.uniform(near, far))
        a = float(yaw + rng.uniform(-half, half))
        out.append(Sprite(x + d * np.cos(a), y + d * np.sin(a), pedestrian_texture(rng)))
    return out


def finish(img: np.ndarray, effects: Effects | None, default_noise: float, seed: int,
           noise_bank: np.ndarray | None = None) -> np.ndarray:
    """Channel-first float RGB ``(3, H, W)`` in [0, 1] -> ``(H, W, 3)`` uint8.

    Applies exposure, white balance, blur and sensor noise (std in DN; seeded by ``seed``).
    ``noise_bank`` is an optional long array of N(0, 1) samples to slice the noise from
    (fast); the slice offset is derived from ``seed``.
    """
    import cv2

    eff = effects or Effects()
    gains = np.asarray(eff.white_balance, np.float32) * np.float32(eff.exposure * 255.0)
    _, H, W = img.shape
    out = np.empty((H, W, 3), np.float32)
    for c in range(3):
        ch = img[c]
        if eff.blur_sigma > 0:
            ch = cv2.GaussianBlur(ch, (0, 0), eff.blur_sigma)
        out[..., c] = ch * gains[c]
    sigma = default_noise if eff.noise_sigma is None else eff.noise_sigma
    if sigma > 0:
        n = out.size
        if noise_bank is not None and n <= len(noise_bank) // 2:
            h = np.random.SeedSequence([int(seed) & 0xFFFFFFFF, 99]).generate_state(1)[0]
            off = int(h) % (len(noise_bank) - n)
            nz = noise_bank[off:off + n].reshape(out.shape)
        else:
            rng = np.random.default_rng(np.random.SeedSequence([int(seed) & 0xFFFFFFFF, 99]))
            nz = rng.standard_normal(out.shape, dtype=np.float32)
        out += nz * np.float32(sigma)
    out += 0.5
    np.clip(out, 0, 255, out=out)
    return out.astype(np.uint8)
