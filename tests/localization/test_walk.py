"""The simulated city walk is a consistent measuring instrument (fast, tiny city)."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from src.localization.walk import WalkConfig, city_dipoles, dipole_field, simulate_walk


@pytest.fixture(scope="module")
def city():
    from src.data.synthetic import SyntheticCity

    return SyntheticCity.generate(seed=0, preset="tiny")


@pytest.fixture(scope="module")
def walk(city):
    return simulate_walk(city, WalkConfig(seed=1, length_m=160.0, park=False, lakeside=False, stop_prob=0.5))


def _pdr(walk, **over):
    from src.pdr.config import PDRConfig
    from src.pdr.pipeline import run_pdr

    return run_pdr(walk.recording, PDRConfig(**{**walk.pdr_overrides(), **over}))


def test_recording_layout_and_truth(walk):
    rec = walk.recording
    assert rec.fs == 100.0 and rec.acc.shape == rec.gyr.shape == rec.mag.shape == (rec.n, 3)
    assert walk.xy.shape == (rec.n, 2) and len(walk.step_t) == len(walk.step_length) == len(walk.step_xy)
    np.testing.assert_allclose(walk.distance, rec.gt_distance, rtol=1e-9)
    assert 150.0 < walk.distance < 200.0
    # standing still at the start: gravity only, gyro = bias + noise
    still = slice(0, int(3 * rec.fs))
    assert abs(np.linalg.norm(rec.acc[still], axis=1).mean() - 9.80665) < 0.05
    assert np.abs(rec.gyr[still].mean(0)).max() < 0.02
    # cadence inside the configured band
    f = 1.0 / np.diff(walk.step_t)
    assert np.median(f) > 1.6 and np.median(f) < 2.1


def test_pdr_detects_every_step_and_true_heading_length_return_the_route(walk):
    res = _pdr(walk)
    assert res.n_steps == len(walk.step_t)                      # step count = the gait's
    dt = np.abs(res.step_t - walk.step_t)                       # at the gait's peaks (the first step after
    assert np.median(dt) < 0.02 and dt.max() < 0.5              # standing ramps up and is found earlier)
    # dead reckoning with the TRUE step lengths and headings at the detected steps
    d = walk.step_length[:, None] * np.c_[np.cos(walk.step_heading), np.sin(walk.step_heading)]
    xy = walk.recording.gt_points[0, 1:3] + np.cumsum(d, axis=0)
    err = np.linalg.norm(xy - walk.step_xy, axis=1)
    assert err.max() < 0.01 * walk.distance
    # Weinberg-consistent vertical acceleration: the PDR's own lengths recover the distance
    assert abs(res.distance / walk.distance - 1.0) < 0.05


def test_disturbances_fixed_in_the_city_and_where_placed(city, walk):
    pos, mom = city_dipoles(city, walk.cfg)
    pos2, mom2 = city_dipoles(city, dataclasses.replace(walk.cfg, seed=99))
    np.testing.assert_array_equal(pos, pos2)                    # the same for every walk
    np.testing.assert_array_equal(mom, mom2)
    assert len(pos) > 10
    # the field of a dipole falls off as 1/r^3 and points along the moment on its axis
    p0, m0 = pos[:1], mom[:1]
    on_axis = p0[0] + np.outer([2.0, 4.0], m0[0] / np.linalg.norm(m0[0]))
    b = dipole_field(on_axis, p0, m0)
    np.testing.assert_allclose(b[0], 0.2 * m0[0] / 8.0, rtol=1e-9)
    assert np.linalg.norm(b[0]) / np.linalg.norm(b[1]) == pytest.approx(8.0)
    # along the walk, the strongest disturbance is near a dipole, and the magnetometer shows it
    k = int(np.argmax(np.linalg.norm(walk.disturbance_ut, axis=1)))
    near = np.min(np.linalg.norm(walk.dipole_pos[:, :2] - walk.xy[k], axis=1))
    assert near < 6.0
    # the magnetometer shows them: |B| follows the disturbance's component along the Earth field
    inc, dec = np.radians(walk.cfg.dip_deg), np.radians(walk.cfg.declination_deg)
    b_hat = np.array([np.cos(inc) * np.sin(dec), np.cos(inc) * np.cos(dec), -np.sin(inc)])
    along = walk.disturbance_ut @ b_hat
    B = np.linalg.norm(walk.recording.mag, axis=1)
    assert np.ptp(along) > 2.0
    assert np.corrcoef(B, along)[0, 1] > 0.8


def test_same_seed_same_walk_other_seed_other_route(city):
    cfg = WalkConfig(seed=3, length_m=80.0, park=False, lakeside=False)
    a, b = simulate_walk(city, cfg), simulate_walk(city, cfg)
    np.testing.assert_array_equal(a.recording.acc, b.recording.acc)
    c = simulate_walk(city, dataclasses.replace(cfg, seed=4))
    assert a.recording.n != c.recording.n or not np.array_equal(a.recording.acc, c.recording.acc)


def test_beacons_every_n_metres_and_uncovered_flag(city, walk):
    assert len(walk.beacons) >= 4
    s_at = [np.interp(b.t, walk.step_t, np.cumsum(walk.step_length)) for b in walk.beacons]
    assert np.all(np.diff(s_at) > 30.0)
    far = np.array([[1e4, 1e4]])
    w2 = simulate_walk(city, walk.cfg, db_xy=far)
    assert not any(b.covered for b in w2.beacons)


def test_bad_walk_config():
    with pytest.raises(ValueError, match="condition"):
        WalkConfig(condition="dusk")
    with pytest.raises(ValueError, match="cadence"):
        WalkConfig(cadence=(1.0, 1.2))


@pytest.mark.parametrize("over, key", [({"beacons": {"every_m": 0.0}}, "beacons.every_m"),
                                       ({"beacons": {"every_m": -40.0}}, "beacons.every_m"),
                                       ({"beacons": {"offset_m": -1.0}}, "beacons.offset_m"),
                                       ({"beacons": {"every_m": "far"}}, "beacons.every_m"),
                                       ({"checkpoint_every_m": 0.0}, "checkpoint_every_m")])
def test_zero_or_negative_spacing_is_rejected(tmp_path, over, key):
    """every_m=0 was a numpy error, checkpoint_every_m=0 a ZeroDivisionError, a negative every_m no beacons."""
    from src.localization.cli import _build
    from src.utils.errors import DataError
    from tests.conftest import compose_cfg

    with pytest.raises(ValueError, match=rf"WalkConfig\.{key} must be a number"):
        WalkConfig(**over)
    flat = [f"walk.{k}={v}" for k, v in over.items() if not isinstance(v, dict)]
    flat += [f"walk.beacons.{k}={v}" for k, v in over.get("beacons", {}).items()]
    with pytest.raises(DataError, match=rf"^walk: WalkConfig\.{key} must be a number [>=]+ 0, got") as ei:
        _build(compose_cfg("localize", flat, tmp_path), "walk")
    assert "\n" not in str(ei.value)
    WalkConfig(beacons={"offset_m": 0.0})   # a beacon at the start is fine


def test_walk_and_recorded_yaml_defaults_equal_the_dataclass_defaults():
    """One source of truth: conf/walk/default.yaml and conf/localize.yaml's ``recorded`` block restate the
    dataclass defaults (a change to one without the other fails here)."""
    import dataclasses

    from hydra.utils import instantiate
    from omegaconf import OmegaConf

    from src.localization.recorded import RecordedConfig
    from src.localization.walk import WalkConfig
    from tests.conftest import REPO

    import json

    def plain(obj):  # tuples and lists alike
        return json.loads(json.dumps(dataclasses.asdict(obj)))

    walk = instantiate(OmegaConf.load(REPO / "conf" / "walk" / "default.yaml"), _convert_="all")
    assert plain(walk) == plain(WalkConfig())
    node = OmegaConf.to_container(OmegaConf.load(REPO / "conf" / "localize.yaml").recorded, resolve=True)
    assert plain(RecordedConfig.from_cfg(node)) == plain(RecordedConfig())
    assert set(node) == {f.name for f in dataclasses.fields(RecordedConfig)}
