"""Renderer of the synthetic city: pinhole geometry, yaw/pitch conventions, depth, conditions."""
from __future__ import annotations

import math

import numpy as np
import pytest

from src.data.synthetic import Effects, Pose, SyntheticCity, camera_geometry, sample_pedestrians

W, H, FOV = 160, 120, 60.0
F = (W / 2) / math.tan(math.radians(FOV) / 2)
EYE = 1.6
RED = (0.9, 0.1, 0.1)


def _red_mask(img: np.ndarray) -> np.ndarray:
    i = img.astype(int)
    return (i[..., 0] - i[..., 1] > 60) & (i[..., 0] - i[..., 2] > 60)


def _rows(mask_col: np.ndarray) -> tuple[int, int]:
    r = np.flatnonzero(mask_col)
    assert len(r), "wall not visible in this column"
    assert np.all(np.diff(r) == 1), "wall rows are not contiguous"
    return int(r[0]), int(r[-1])


def _cols(mask_row: np.ndarray) -> tuple[int, int]:
    c = np.flatnonzero(mask_row)
    assert len(c), "wall not visible in this row"
    return int(c[0]), int(c[-1])


def _first_row_at_or_below(v: float) -> int:
    """First pixel row whose centre (row + 0.5) lies at or below continuous coordinate v."""
    return math.ceil(v - 0.5)


def _last_row_at_or_above(v: float) -> int:
    return math.floor(v - 0.5)


def _render(city, pose, **kw):
    return city.render(pose, "day", width=W, height=H, fov_deg=FOV, effects=Effects.clean(), **kw)


@pytest.mark.parametrize("d,h", [(20.0, 9.0), (12.3, 4.0), (35.0, 21.0)])
def test_wall_rows_follow_pinhole_model(d, h):
    # wall facing the camera (seen from the west), camera at the origin looking east
    city = SyntheticCity.custom([[d, 60.0, d, -60.0]], heights=h, colors=[RED])
    img = _render(city, Pose(0.0, 0.0, 0.0))
    top, bot = _rows(_red_mask(img)[:, W // 2])
    v_top = H / 2 - F * (h - EYE) / d
    v_bot = H / 2 + F * EYE / d
    assert top == max(0, _first_row_at_or_below(v_top))
    assert bot == min(H - 1, _last_row_at_or_above(v_bot))


def test_wall_columns_and_yaw_left_moves_content_right():
    d, y_left, y_right = 20.0, 3.0, -5.0        # north edge (left), south edge (right)
    city = SyntheticCity.custom([[d, y_left, d, y_right]], heights=10.0, colors=[RED])
    row = H // 2 + 5

    def predicted(yaw):   # pinhole: u = W/2 - f tan(azimuth - yaw)
        return [W / 2 - F * math.tan(math.atan2(y, d) - yaw) for y in (y_left, y_right)]

    for yaw in (0.0, math.radians(5.0), math.radians(-7.0)):
        c0, c1 = _cols(_red_mask(_render(city, Pose(0.0, 0.0, yaw)))[row])
        u_l, u_r = predicted(yaw)
        assert c0 == _first_row_at_or_below(u_l)
        assert c1 == _last_row_at_or_above(u_r)
    # a small left turn (yaw +) shifts the wall to the right by about f tan(delta)
    a = _cols(_red_mask(_render(city, Pose(0.0, 0.0, 0.0)))[row])
    b = _cols(_red_mask(_render(city, Pose(0.0, 0.0, math.radians(4.0))))[row])
    shift = F * math.tan(math.radians(4.0))
    assert b[0] > a[0] and b[1] > a[1]
    assert abs((b[0] - a[0]) - shift) <= 1.0


def test_pitch_up_moves_horizon_down():
    # a wall exactly eye-high has its top edge on the horizon at any distance
    d = 25.0
    city = SyntheticCity.custom([[d, 80.0, d, -80.0]], heights=EYE, colors=[RED])
    tops = {}
    for deg in (0.0, 4.0, -3.0):
        p = math.radians(deg)
        img = _render(city, Pose(0.0, 0.0, 0.0, pitch=p))
        top, bot = _rows(_red_mask(img)[:, W // 2])
        horizon = H / 2 + F * math.tan(p)
        assert top == _first_row_at_or_below(horizon)
        v_bot = H / 2 + F * math.tan(p + math.atan(EYE / d))
        assert bot == min(H - 1, _last_row_at_or_above(v_bot))
        tops[deg] = top
    assert tops[4.0] > tops[0.0] > tops[-3.0]
    assert abs((tops[4.0] - tops[0.0]) - F * math.tan(math.radians(4.0))) <= 1.0


def test_camera_geometry_conventions():
    g = camera_geometry(W, H, FOV, 0.0)
    rel = np.arctan2(g.sin_r, g.cos_r).reshape(H, W)
    assert rel[0, 0] > 0 > rel[0, -1]                 # left of the image = CCW (positive) azimuth
    assert np.isclose(rel[0, 0], math.atan((W / 2 - 0.5) / F), atol=1e-6)   # column 0 centre
    te = g.tan_e.reshape(H, W)
    assert te[0, W // 2] > 0 > te[-1, W // 2]         # top row looks up


def test_back_faces_are_culled():
    # the same wall seen from behind (normal facing away) is invisible
    city = SyntheticCity.custom([[20.0, -60.0, 20.0, 60.0]], heights=9.0, colors=[RED])
    assert not _red_mask(_render(city, Pose(0.0, 0.0, 0.0))).any()


def test_sprites_are_depth_tested_against_walls():
    wall = [[20.0, 60.0, 20.0, -60.0]]
    plain = _render(SyntheticCity.custom(wall, heights=9.0, colors=[RED]), Pose(0.0, 0.0, 0.0))
    behind = _render(SyntheticCity.custom(wall, heights=9.0, colors=[RED], sprites=[(26.0, 0.0, 0)]),
                     Pose(0.0, 0.0, 0.0))
    front = _render(SyntheticCity.custom(wall, heights=9.0, colors=[RED], sprites=[(12.0, 0.0, 0)]),
                    Pose(0.0, 0.0, 0.0))
    assert np.array_equal(plain, behind)
    changed = np.any(front != plain, axis=2)
    assert changed.sum() > 200
    cols = np.flatnonzero(changed.any(axis=0))
    assert abs(cols.mean() - W / 2) < 4             # the tree is centred straight ahead
    # pedestrians (per-image sprites) occlude too
    peds = sample_pedestrians(np.random.default_rng(0), 0.0, 0.0, 0.0, FOV, 2)
    city = SyntheticCity.custom(wall, heights=9.0, colors=[RED])
    occl = _render(city, Pose(0.0, 0.0, 0.0), extra_sprites=peds)
    assert np.any(occl != plain, axis=2).sum() > 100


@pytest.fixture(scope="module")
def tiny_city():
    return SyntheticCity.generate(seed=0, preset="tiny")


def test_render_shape_dtype_and_defaults(tiny_city):
    xy, head = tiny_city.street_points(20.0, "train")
    img = tiny_city.render(Pose(xy[0, 0], xy[0, 1], head[0]))
    assert img.dtype == np.uint8 and img.shape == (48, 64, 3)
    img = tiny_city.render(Pose(xy[0, 0], xy[0, 1], head[0]), "sunset", width=96, height=72, fov_deg=70)
    assert img.shape == (72, 96, 3)
    with pytest.raises(ValueError, match="condition"):
        tiny_city.render(Pose(0, 0, 0), "dusk")


def test_city_is_deterministic_from_seed(tiny_city):
    again = SyntheticCity.generate(seed=0, preset="tiny")
    other = SyntheticCity.generate(seed=1, preset="tiny")
    assert np.array_equal(again.seg_a, tiny_city.seg_a) and np.array_equal(again.spr_xy, tiny_city.spr_xy)
    xy, head = tiny_city.street_points(20.0, "val")
    for k in (0, len(xy) // 2):
        pose = Pose(xy[k, 0], xy[k, 1], head[k] + 0.7)
        for cond in ("day", "night"):
            a = tiny_city.render(pose, cond, width=96, height=72, seed=3)
            assert np.array_equal(a, again.render(pose, cond, width=96, height=72, seed=3))
    pose = Pose(xy[1, 0], xy[1, 1], head[1])
    assert not np.array_equal(tiny_city.render(pose, width=96, height=72), other.render(pose, width=96, height=72))
    assert not np.array_equal(tiny_city.seg_a.shape, other.seg_a.shape) or \
        not np.allclose(tiny_city.seg_a, other.seg_a)


def test_conditions_differ(tiny_city):
    xy, head = tiny_city.street_points(20.0, "train")
    means = {c: [] for c in ("day", "sunset", "night")}
    for k in range(0, len(xy), 3):
        pose = Pose(xy[k, 0], xy[k, 1], head[k] + 0.4 * k)
        for c in means:
            img = tiny_city.render(pose, c, width=96, height=72, effects=Effects.clean()).astype(float)
            means[c].append(img.reshape(-1, 3).mean(0))
    day, sunset, night = (np.mean(means[c], 0) for c in ("day", "sunset", "night"))
    assert night.mean() < 0.4 * day.mean()
    # sunset is warmer (more red relative to blue) than day
    assert sunset[0] / sunset[2] > 1.2 * day[0] / day[2]


def test_effects_noise_exposure_blur(tiny_city):
    xy, head = tiny_city.street_points(20.0, "train")
    pose = Pose(xy[2, 0], xy[2, 1], head[2])
    clean = tiny_city.render(pose, "day", effects=Effects.clean()).astype(float)
    noisy = tiny_city.render(pose, "day", effects=Effects(noise_sigma=8.0), seed=1).astype(float)
    assert 5.0 < np.std(noisy - clean) < 11.0
    assert np.array_equal(noisy, tiny_city.render(pose, "day", effects=Effects(noise_sigma=8.0), seed=1))
    dark = tiny_city.render(pose, "day", effects=Effects(exposure=0.5, noise_sigma=0.0)).astype(float)
    assert dark.mean() < 0.6 * clean.mean()
    blur = tiny_city.render(pose, "day", effects=Effects(blur_sigma=1.5, noise_sigma=0.0)).astype(float)
    grad = lambda im: np.abs(np.diff(im, axis=1)).mean()  # noqa: E731
    assert grad(blur) < 0.8 * grad(clean)


def test_street_points_lie_on_streets_of_their_district(tiny_city):
    for split in ("train", "val", "test"):
        xy, head = tiny_city.street_points(20.0, split)
        assert len(xy) >= 5
        assert np.allclose(tiny_city.distance_to_street(xy), 0.0)
        assert set(tiny_city.region_of(xy)) == {split}
        assert set(np.round(head, 6)) <= {0.0, round(math.pi / 2, 6)}
        # no two points closer than half the spacing
        dd = np.hypot(*(xy[:, None] - xy[None]).transpose(2, 0, 1))
        np.fill_diagonal(dd, np.inf)
        assert dd.min() >= 10.0 - 1e-6


def test_street_graph_edges_follow_streets(tiny_city):
    nodes, edges = tiny_city.street_graph("train")
    assert np.allclose(nodes, tiny_city.intersections("train"))
    reg = tiny_city.regions["train"]
    n_cols, n_rows = reg.cols[1] - reg.cols[0], reg.rows[1] - reg.rows[0]
    assert len(edges) == (n_cols * (n_rows + 1)) + (n_rows * (n_cols + 1)) == len(tiny_city.street_segments("train"))
    a, b = nodes[edges[:, 0]], nodes[edges[:, 1]]
    assert np.all((np.isclose(a[:, 0], b[:, 0])) ^ (np.isclose(a[:, 1], b[:, 1])))   # axis-aligned
    mid = (a + b) / 2
    assert np.allclose(tiny_city.distance_to_street(mid), 0.0)
