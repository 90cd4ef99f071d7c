"""Billboard sprites: identical trees and lamp posts, and random pedestrians (occluders).

A sprite is a camera-facing vertical rectangle standing on the ground at ``(x, y)`` with a
width and height in metres and an RGBA texture (plus an emissive mask lit at night).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .styles import hsv

TREE, LAMP = 0, 1


@dataclass
class SpriteTexture:
    """RGBA texture (rows top to bottom) of a billboard and its size in metres."""

    rgb: np.ndarray        # (h, w, 3) float32 in [0, 1]
    alpha: np.ndarray      # (h, w) bool
    emissive: np.ndarray   # (h, w) bool: glows at night (lamp heads)
    width: float
    height: float


@dataclass
class Sprite:
    """A billboard placed in the world (used for per-image extras such as pedestrians)."""

    x: float
    y: float
    texture: SpriteTexture


def _grid(h: int, w: int) -> tuple[np.ndarray, np.ndarray]:
    """Normalised texel centres: xx in [-1, 1] left..right, yy in [0, 1] bottom..top."""
    yy = 1.0 - (np.arange(h, dtype=np.float32) + 0.5) / h
    xx = (np.arange(w, dtype=np.float32) + 0.5) / w * 2 - 1
    return np.meshgrid(xx, yy)


def tree_texture(rng: np.random.Generator, width: float = 4.5, height: float = 7.0) -> SpriteTexture:
    """One deciduous tree; the same texture is reused for every tree of the city."""
    h, w = 112, 72
    xx, yy = _grid(h, w)
    rgb = np.zeros((h, w, 3), np.float32)
    trunk = (np.abs(xx) < 0.07 + 0.03 * (yy < 0.1)) & (yy < 0.5)
    canopy = np.zeros((h, w), bool)
    shade = np.zeros((h, w), np.float32)
    for _ in range(22):
        cx, cy = rng.normal(0, 0.35), rng.uniform(0.5, 0.85)
        r = rng.uniform(0.18, 0.32)
        d = ((xx - cx) / 1.0) ** 2 + ((yy - cy) * (w / h) * 2) ** 2
        blob = d < r * r
        canopy |= blob
        shade = np.where(blob, np.maximum(shade, 1 - d / (r * r) * 0.6 + 0.3 * (cy - 0.6)), shade)
    speckle = rng.random((h, w)).astype(np.float32)
    leaf = hsv(0.27, 0.6, 0.38)
    rgb[...] = leaf * (0.55 + 0.45 * shade[..., None]) * (0.85 + 0.3 * speckle[..., None])
    rgb[trunk & ~canopy] = hsv(0.07, 0.5, 0.28)
    return SpriteTexture(np.clip(rgb, 0, 1), canopy | trunk, np.zeros((h, w), bool), width, height)


def lamp_texture(width: float = 1.4, height: float = 6.0) -> SpriteTexture:
    """Street lamp post with an arm and a lamp head (emissive at night)."""
    h, w = 120, 28
    xx, yy = _grid(h, w)
    pole = (np.abs(xx + 0.55) < 0.12) & (yy < 0.95)
    base = (np.abs(xx + 0.55) < 0.22) & (yy < 0.08)
    arm = (xx > -0.6) & (xx < 0.7) & (np.abs(yy - 0.93) < 0.012)
    head = (np.abs(xx - 0.6) < 0.3) & (yy > 0.875) & (yy < 0.93)
    rgb = np.zeros((h, w, 3), np.float32)
    rgb[...] = hsv(0.6, 0.1, 0.22)
    light = head & (yy < 0.895)
    rgb[light] = hsv(0.12, 0.2, 0.9)
    return SpriteTexture(rgb, pole | base | arm | head, light, width, height)


def pedestrian_texture(rng: np.random.Generator) -> SpriteTexture:
    """A random coloured figure (head, torso, legs), about 1.55-1.9 m tall."""
    height = float(rng.uniform(1.55, 1.9))
    width = 0.55 * height / 1.7
    h, w = 48, 16
    xx, yy = _grid(h, w)
    head = (xx / 0.33) ** 2 + ((yy - 0.92) / 0.07) ** 2 < 1
    torso = (np.abs(xx) < 0.75 - 0.1 * (yy < 0.55)) & (yy > 0.48) & (yy < 0.84)
    legs = (np.abs(np.abs(xx) - 0.3) < 0.22) & (yy < 0.5)
    arms = (np.abs(np.abs(xx) - 0.85) < 0.15) & (yy > 0.5) & (yy < 0.82)
    rgb = np.zeros((h, w, 3), np.float32)
    skin = hsv(rng.uniform(0.03, 0.09), rng.uniform(0.3, 0.6), rng.uniform(0.3, 0.9))
    shirt = hsv(rng.uniform(0, 1), rng.uniform(0.2, 1.0), rng.uniform(0.2, 0.95))
    pants = hsv(rng.uniform(0, 1), rng.uniform(0.0, 0.6), rng.uniform(0.1, 0.6))
    rgb[legs] = pants
    rgb[torso | arms] = shirt
    rgb[head] = skin
    hair = head & (yy > 0.94)
    rgb[hair] = hsv(0.08, 0.5, rng.uniform(0.05, 0.4))
    return SpriteTexture(rgb, head | torso | legs | arms, np.zeros((h, w), bool), width, height)
