"""The embedded synthetic city: a procedural street-level world and its datasets.

Default dataset of the project (the real Pitts30k / Tokyo 24/7 / Places365 cannot be
downloaded here). Quick use::

    from src.data.synthetic import SyntheticCity, Pose, prepare
    city = SyntheticCity.generate(seed=0, preset="small")
    img = city.render(Pose(x, y, yaw, pitch=0.0), condition="night", width=224, height=168)
    root = prepare("data/synthetic/small_seed0", preset="small", seed=0)   # Pitts30k layout

Conventions: ``x`` = east, ``y`` = north (metres, local frame); ``yaw`` radians
counter-clockwise from east (0 = east, pi/2 = north); ``pitch`` radians, positive = up; eye
height 1.6 m. Dataset UTM values = local + ``UTM_OFFSET`` (585000 E, 4477000 N).
"""
from .city import SPLITS, Pose, Region, SyntheticCity
from .config import (CONDITIONS, GENERATOR_VERSION, UTM_OFFSET, config_hash, make_config, preset_config,
                     preset_names)
from .dataset import CONDITION_PATTERN, QUERIES_DIR, generate, load_city, prepare, read_manifest
from .effects import LIGHTING, Effects, sample_effects, sample_pedestrians
from .render import camera_geometry
from .sprites import Sprite, SpriteTexture, pedestrian_texture

__all__ = [
    "CONDITIONS", "CONDITION_PATTERN", "Effects", "GENERATOR_VERSION", "LIGHTING", "Pose", "QUERIES_DIR",
    "Region", "SPLITS", "Sprite", "SpriteTexture", "SyntheticCity", "UTM_OFFSET", "camera_geometry",
    "config_hash", "generate", "load_city", "make_config", "pedestrian_texture", "prepare", "preset_config",
    "preset_names", "read_manifest", "sample_effects", "sample_pedestrians",
]
