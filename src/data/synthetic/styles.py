"""Procedural facade style families.

A facade is described by a small parameter record (colours, window grid, floors, ground
floor with shop sign or doors, material pattern ...). Each *style family* is a random
generator of such records, so two facades of one style look alike but not identical.
The renderer evaluates the pattern per pixel from these parameters (see ``shading.py``),
so facades have no texture memory and no resolution limit.
"""
from __future__ import annotations

import colorsys
from typing import Callable

import numpy as np

# Material pattern ids evaluated by the shader.
PLAIN, BRICK, PANEL, RIBBING, TIMBER, STRIPES, CHECKER, BANDS, MURAL, HEDGE = range(10)
# Ground floor modes.
GF_SAME, GF_SHOP, GF_DOORS = range(3)

#: Scalar (1 value) parameters of a facade record.
SCALAR_KEYS = ("material", "mat_scale", "floor_h", "ws", "win_w", "win_h", "sill", "frame_t", "margin",
               "shutter", "balcony", "gf_mode", "gf_h", "door_sp", "vsign", "cornice_h", "lit",
               "height")
#: Colour (3 values, RGB in [0, 1]) parameters.
COLOR_KEYS = ("base", "alt", "glass", "frame", "shutter_col", "balcony_col", "sign_col", "glyph_col",
              "door_col", "vsign_col", "cornice_col")


def hsv(h: float, s: float, v: float) -> np.ndarray:
    return np.array(colorsys.hsv_to_rgb(h % 1.0, min(max(s, 0), 1), min(max(v, 0), 1)), dtype=np.float32)


def _default(rng: np.random.Generator) -> dict:
    """Neutral record that styles modify."""
    base = hsv(rng.uniform(0.05, 0.12), rng.uniform(0.1, 0.3), rng.uniform(0.55, 0.8))
    return {
        "material": PLAIN, "mat_scale": 1.0,
        "floor_h": rng.uniform(3.0, 3.5), "floors": int(rng.integers(3, 6)),
        "ws": rng.uniform(2.4, 3.4), "win_w": rng.uniform(0.4, 0.55), "win_h": rng.uniform(0.45, 0.6),
        "sill": rng.uniform(0.25, 0.32), "frame_t": rng.uniform(0.06, 0.14), "margin": rng.uniform(0.5, 1.2),
        "shutter": 0.0, "balcony": 0.0, "gf_mode": GF_DOORS, "gf_h": 0.0,
        "door_sp": rng.uniform(6.0, 12.0), "vsign": 0.0, "cornice_h": rng.uniform(0.3, 0.7),
        "lit": 1.0, "parapet": rng.uniform(0.3, 1.0),
        "base": base, "alt": base * 0.8,
        "glass": hsv(rng.uniform(0.52, 0.62), rng.uniform(0.15, 0.35), rng.uniform(0.25, 0.45)),
        "frame": hsv(0.1, 0.05, rng.uniform(0.85, 0.95)),
        "shutter_col": hsv(rng.uniform(0, 1), 0.5, 0.5), "balcony_col": hsv(0, 0, rng.uniform(0.2, 0.4)),
        "sign_col": hsv(rng.uniform(0, 1), rng.uniform(0.6, 0.95), rng.uniform(0.5, 0.9)),
        "glyph_col": hsv(0, 0, 0.95), "door_col": hsv(rng.uniform(0.02, 0.1), 0.6, rng.uniform(0.15, 0.35)),
        "vsign_col": hsv(rng.uniform(0, 1), 0.9, 0.9), "cornice_col": base * 0.75,
    }


def _shop(p: dict, rng: np.random.Generator) -> None:
    p["gf_mode"] = GF_SHOP
    p["gf_h"] = rng.uniform(3.6, 4.4)
    if rng.random() < 0.5:
        p["glyph_col"] = hsv(0, 0, 0.05) if p["sign_col"].mean() > 0.6 else hsv(0, 0, 0.97)
    else:
        p["glyph_col"] = hsv(rng.uniform(0, 1), 0.3, 0.97)


def brick_row(p, rng):
    p["material"] = BRICK
    p["base"] = hsv(rng.uniform(0.0, 0.06), rng.uniform(0.5, 0.75), rng.uniform(0.4, 0.6))
    p["alt"] = hsv(0.08, 0.1, 0.75)  # mortar
    p["floors"] = int(rng.integers(3, 6))
    p["win_w"], p["win_h"] = rng.uniform(0.35, 0.45), rng.uniform(0.5, 0.62)
    p["cornice_col"] = hsv(0.1, 0.1, 0.85)


def shop_street(p, rng):
    p["base"] = hsv(rng.uniform(0, 1), rng.uniform(0.1, 0.45), rng.uniform(0.5, 0.85))
    p["floors"] = int(rng.integers(2, 5))
    _shop(p, rng)


def glass_office(p, rng):
    p["base"] = hsv(0.6, 0.05, rng.uniform(0.5, 0.7))
    p["glass"] = hsv(rng.uniform(0.45, 0.62), rng.uniform(0.3, 0.6), rng.uniform(0.3, 0.55))
    p["floors"] = int(rng.integers(8, 18))
    p["floor_h"] = rng.uniform(3.6, 4.0)
    p["ws"] = rng.uniform(1.4, 2.0)
    p["win_w"], p["win_h"], p["sill"] = rng.uniform(0.85, 0.93), rng.uniform(0.8, 0.9), 0.05
    p["frame_t"] = 0.05
    p["frame"] = hsv(0.6, 0.05, rng.uniform(0.3, 0.8))
    p["margin"] = 0.2
    p["gf_mode"] = GF_SAME
    p["cornice_col"] = p["frame"]


def concrete_block(p, rng):
    p["material"] = PANEL
    p["mat_scale"] = rng.uniform(2.5, 4.0)
    g = rng.uniform(0.5, 0.7)
    p["base"] = hsv(0.1, 0.05, g)
    p["alt"] = hsv(0.1, 0.05, g * 0.8)
    p["floors"] = int(rng.integers(5, 10))
    p["win_w"], p["win_h"] = rng.uniform(0.7, 1.0), rng.uniform(0.35, 0.45)
    p["frame"] = hsv(0, 0, 0.3)


def stucco_house(p, rng):
    p["base"] = hsv(rng.uniform(0.05, 0.18), rng.uniform(0.15, 0.4), rng.uniform(0.8, 0.95))
    p["floors"] = int(rng.integers(2, 4))
    p["shutter"] = 1.0
    p["shutter_col"] = hsv(rng.choice([0.33, 0.58, 0.0, 0.1]), rng.uniform(0.4, 0.7), rng.uniform(0.3, 0.6))
    p["door_sp"] = rng.uniform(8, 14)


def victorian(p, rng):
    p["base"] = hsv(rng.choice([0.35, 0.95, 0.6, 0.08]), rng.uniform(0.3, 0.55), rng.uniform(0.25, 0.45))
    p["floors"] = 3
    p["floor_h"] = rng.uniform(3.6, 4.2)
    p["win_w"], p["win_h"] = rng.uniform(0.3, 0.38), rng.uniform(0.6, 0.7)
    p["frame"] = hsv(0.12, 0.2, 0.9)
    p["frame_t"] = 0.16
    p["cornice_h"] = rng.uniform(0.8, 1.2)
    p["cornice_col"] = hsv(0.12, 0.2, 0.9)


def warehouse(p, rng):
    p["material"] = BRICK
    p["base"] = hsv(rng.uniform(0.05, 0.1), rng.uniform(0.35, 0.5), rng.uniform(0.45, 0.65))
    p["alt"] = hsv(0.1, 0.1, 0.6)
    p["floors"] = int(rng.integers(2, 5))
    p["floor_h"] = rng.uniform(4.0, 5.0)
    p["ws"] = rng.uniform(4.0, 5.5)
    p["win_w"], p["win_h"] = rng.uniform(0.55, 0.7), rng.uniform(0.5, 0.6)
    p["frame"] = hsv(0.0, 0.0, 0.15)
    p["frame_t"] = 0.12
    p["door_sp"] = rng.uniform(10, 16)
    p["door_col"] = hsv(rng.uniform(0, 1), 0.5, 0.45)


def modern_panel(p, rng):
    p["material"] = PANEL
    p["mat_scale"] = rng.uniform(1.2, 2.0)
    g = rng.uniform(0.8, 0.95)
    p["base"] = hsv(0.6, 0.03, g)
    p["alt"] = hsv(0.6, 0.03, g * 0.85)
    p["floors"] = int(rng.integers(4, 8))
    p["ws"] = rng.uniform(3.0, 4.5)
    p["win_w"], p["win_h"] = rng.uniform(0.45, 0.6), rng.uniform(0.55, 0.65)
    p["frame"] = hsv(0.0, 0.0, 0.2)
    p["gf_mode"] = GF_SAME


def tiled_tower(p, rng):
    p["material"] = CHECKER
    p["mat_scale"] = rng.uniform(0.4, 0.7)
    p["base"] = hsv(rng.uniform(0.08, 0.14), rng.uniform(0.15, 0.3), rng.uniform(0.7, 0.85))
    p["alt"] = p["base"] * 0.92
    p["floors"] = int(rng.integers(9, 15))
    p["floor_h"] = rng.uniform(2.9, 3.2)
    p["ws"] = rng.uniform(2.0, 2.6)
    p["win_w"], p["win_h"] = rng.uniform(0.35, 0.5), rng.uniform(0.4, 0.5)
    p["balcony"] = float(rng.random() < 0.5)
    _shop(p, rng)


def neon_arcade(p, rng):
    p["base"] = hsv(rng.uniform(0, 1), rng.uniform(0.1, 0.3), rng.uniform(0.35, 0.6))
    p["floors"] = int(rng.integers(4, 8))
    p["vsign"] = 1.0
    p["vsign_col"] = hsv(rng.uniform(0, 1), rng.uniform(0.7, 1), rng.uniform(0.7, 1))
    _shop(p, rng)
    p["lit"] = 1.6


def stone_civic(p, rng):
    p["material"] = BANDS
    p["mat_scale"] = rng.uniform(0.5, 0.9)
    p["base"] = hsv(rng.uniform(0.09, 0.13), rng.uniform(0.1, 0.25), rng.uniform(0.7, 0.85))
    p["alt"] = p["base"] * 0.85
    p["floors"] = int(rng.integers(3, 6))
    p["floor_h"] = rng.uniform(4.5, 5.5)
    p["ws"] = rng.uniform(3.0, 4.0)
    p["win_w"], p["win_h"] = rng.uniform(0.3, 0.4), rng.uniform(0.6, 0.7)
    p["frame_t"] = 0.2
    p["frame"] = p["base"] * 0.7
    p["cornice_h"] = rng.uniform(1.2, 2.0)
    p["cornice_col"] = p["base"] * 0.9
    p["gf_mode"] = GF_SAME


def townhouse(p, rng):
    p["material"] = BRICK if rng.random() < 0.5 else PLAIN
    p["base"] = hsv(rng.uniform(0, 1), rng.uniform(0.2, 0.5), rng.uniform(0.35, 0.7))
    p["alt"] = hsv(0.1, 0.05, 0.8)
    p["floors"] = int(rng.integers(3, 5))
    p["ws"] = rng.uniform(2.0, 2.6)
    p["door_sp"] = rng.uniform(5.0, 7.0)
    p["door_col"] = hsv(rng.uniform(0, 1), rng.uniform(0.5, 0.9), rng.uniform(0.25, 0.6))


def parking_garage(p, rng):
    g = rng.uniform(0.55, 0.75)
    p["base"] = hsv(0.1, 0.04, g)
    p["floors"] = int(rng.integers(3, 7))
    p["floor_h"] = rng.uniform(2.8, 3.2)
    p["win_w"], p["win_h"], p["sill"] = 1.2, rng.uniform(0.45, 0.55), 0.3  # continuous openings
    p["glass"] = hsv(0, 0, 0.08)
    p["frame_t"] = 0.0
    p["gf_mode"] = GF_SAME
    p["lit"] = 0.3


def mixed_use(p, rng):
    p["base"] = hsv(rng.uniform(0, 1), rng.uniform(0.15, 0.35), rng.uniform(0.6, 0.85))
    p["floors"] = int(rng.integers(4, 7))
    p["balcony"] = 1.0
    p["balcony_col"] = hsv(0, 0, rng.uniform(0.1, 0.3))
    _shop(p, rng)


def apartment_block(p, rng):
    p["material"] = BANDS
    p["mat_scale"] = rng.uniform(0.3, 0.5)
    p["base"] = hsv(rng.uniform(0.05, 0.6), rng.uniform(0.05, 0.2), rng.uniform(0.75, 0.92))
    p["alt"] = hsv(rng.uniform(0, 1), rng.uniform(0.3, 0.6), rng.uniform(0.4, 0.7))
    p["floors"] = int(rng.integers(6, 11))
    p["floor_h"] = rng.uniform(2.8, 3.1)
    p["balcony"] = float(rng.random() < 0.7)
    p["gf_mode"] = GF_DOORS


def corrugated_metal(p, rng):
    p["material"] = RIBBING
    p["mat_scale"] = rng.uniform(0.25, 0.4)
    p["base"] = hsv(rng.uniform(0, 1), rng.uniform(0.1, 0.5), rng.uniform(0.45, 0.75))
    p["floors"] = int(rng.integers(2, 3))
    p["floor_h"] = rng.uniform(4.5, 6.0)
    p["ws"] = rng.uniform(6.0, 9.0)
    p["win_w"], p["win_h"] = rng.uniform(0.2, 0.35), rng.uniform(0.2, 0.3)
    p["sill"] = 0.6
    p["door_sp"] = rng.uniform(12, 20)
    p["door_col"] = hsv(0, 0, 0.3)
    p["lit"] = 0.3


def timber_frame(p, rng):
    p["material"] = TIMBER
    p["mat_scale"] = rng.uniform(1.0, 1.6)
    p["base"] = hsv(0.12, rng.uniform(0.05, 0.15), rng.uniform(0.85, 0.95))
    p["alt"] = hsv(0.07, rng.uniform(0.5, 0.7), rng.uniform(0.15, 0.3))
    p["floors"] = int(rng.integers(2, 4))
    p["win_w"], p["win_h"] = rng.uniform(0.3, 0.4), rng.uniform(0.4, 0.5)
    p["frame"] = p["alt"]


def art_deco(p, rng):
    p["material"] = STRIPES
    p["mat_scale"] = rng.uniform(0.8, 1.5)
    p["base"] = hsv(rng.uniform(0.08, 0.6), rng.uniform(0.1, 0.3), rng.uniform(0.7, 0.9))
    p["alt"] = hsv(rng.uniform(0, 1), rng.uniform(0.3, 0.6), rng.uniform(0.4, 0.7))
    p["floors"] = int(rng.integers(6, 12))
    p["ws"] = rng.uniform(2.0, 2.8)
    p["win_w"], p["win_h"] = rng.uniform(0.3, 0.4), rng.uniform(0.6, 0.7)
    p["cornice_h"] = rng.uniform(1.5, 2.5)
    p["cornice_col"] = p["alt"]
    p["gf_mode"] = GF_SAME


def checker_tile(p, rng):
    p["material"] = CHECKER
    p["mat_scale"] = rng.uniform(1.0, 2.0)
    p["base"] = hsv(rng.uniform(0, 1), rng.uniform(0.2, 0.5), rng.uniform(0.6, 0.9))
    p["alt"] = hsv(rng.uniform(0, 1), rng.uniform(0.2, 0.5), rng.uniform(0.3, 0.6))
    p["floors"] = int(rng.integers(3, 7))
    p["gf_mode"] = GF_SAME


def pastel_row(p, rng):
    p["base"] = hsv(rng.uniform(0, 1), rng.uniform(0.25, 0.45), rng.uniform(0.8, 0.95))
    p["floors"] = int(rng.integers(2, 4))
    p["ws"] = rng.uniform(2.0, 2.8)
    p["frame"] = hsv(0, 0, 0.97)
    p["frame_t"] = 0.15
    p["cornice_col"] = hsv(0, 0, 0.97)
    p["door_sp"] = rng.uniform(4.5, 7.0)
    p["door_col"] = hsv(rng.uniform(0, 1), rng.uniform(0.5, 0.9), rng.uniform(0.35, 0.7))


STYLES: list[tuple[str, Callable]] = [
    ("brick_row", brick_row), ("shop_street", shop_street), ("glass_office", glass_office),
    ("concrete_block", concrete_block), ("stucco_house", stucco_house), ("victorian", victorian),
    ("warehouse", warehouse), ("modern_panel", modern_panel), ("tiled_tower", tiled_tower),
    ("neon_arcade", neon_arcade), ("stone_civic", stone_civic), ("townhouse", townhouse),
    ("parking_garage", parking_garage), ("mixed_use", mixed_use), ("apartment_block", apartment_block),
    ("corrugated_metal", corrugated_metal), ("timber_frame", timber_frame), ("art_deco", art_deco),
    ("checker_tile", checker_tile), ("pastel_row", pastel_row),
]
STYLE_NAMES = [name for name, _ in STYLES]
LANDMARK_STYLE = len(STYLES)        # style id of landmark facades
HEDGE_STYLE = len(STYLES) + 1       # style id of park hedges


def sample_facade(style: int, rng: np.random.Generator) -> dict:
    """Random parameter record for one facade of style ``style`` (index into STYLES)."""
    p = _default(rng)
    STYLES[style][1](p, rng)
    if p["gf_mode"] == GF_SHOP:   # taller shop ground floor, then regular floors
        p["height"] = p["gf_h"] + (p["floors"] - 1) * p["floor_h"] + p["parapet"]
    else:
        p["height"] = p["floors"] * p["floor_h"] + p["parapet"]
    return p


def sample_landmark(rng: np.random.Generator) -> dict:
    """A unique, tall, vividly patterned facade (mural / striped tower)."""
    p = _default(rng)
    p["material"] = MURAL if rng.random() < 0.6 else STRIPES
    h = rng.uniform(0, 1)
    p["base"] = hsv(h, rng.uniform(0.7, 1.0), rng.uniform(0.7, 0.95))
    p["alt"] = hsv(h + rng.uniform(0.3, 0.7), rng.uniform(0.7, 1.0), rng.uniform(0.5, 0.9))
    p["mat_scale"] = rng.uniform(2.5, 4.5)
    p["floors"] = int(rng.integers(9, 15))
    p["floor_h"] = rng.uniform(3.2, 3.8)
    p["ws"] = rng.uniform(3.5, 5.0)
    p["win_w"], p["win_h"] = rng.uniform(0.15, 0.25), rng.uniform(0.3, 0.4)
    p["cornice_h"] = rng.uniform(3.0, 5.0)
    p["cornice_col"] = hsv(h + 0.5, 0.9, 0.9)
    p["gf_mode"] = GF_SAME
    p["height"] = p["floors"] * p["floor_h"] + p["parapet"]
    return p


def hedge(rng: np.random.Generator) -> dict:
    p = _default(rng)
    p["material"] = HEDGE
    p["base"] = hsv(rng.uniform(0.25, 0.32), rng.uniform(0.5, 0.7), rng.uniform(0.25, 0.35))
    p["alt"] = p["base"] * 0.7
    p["floors"] = 0
    p["win_w"] = 0.0
    p["gf_mode"] = GF_SAME
    p["cornice_h"] = 0.0
    p["lit"] = 0.0
    p["height"] = rng.uniform(1.0, 1.3)
    return p


def pack(records: list[dict]) -> dict[str, np.ndarray]:
    """Stack records into per-key arrays: scalars ``(n,)`` float32, colours ``(n, 3)`` float32."""
    out: dict[str, np.ndarray] = {}
    for k in SCALAR_KEYS:
        out[k] = np.array([r[k] for r in records], dtype=np.float32)
    for k in COLOR_KEYS:
        out[k] = np.clip(np.array([r[k] for r in records], dtype=np.float32).reshape(-1, 3), 0, 1)
    out["material"] = out["material"].astype(np.int32)
    out["gf_mode"] = out["gf_mode"].astype(np.int32)
    return out
