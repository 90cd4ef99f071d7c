"""A pedestrian walking through the embedded city: route, phone IMU at 100 Hz, truth, beacons.

The walk is a measuring instrument with known truth (see ``conf/walk/*.yaml`` for where every
noise and disturbance level comes from; they are fixed from the real recordings, never tuned to
make a method win).

Route
    Along the street centrelines of the city's **test** district (never seen in training),
    offset ``lateral_m`` to the walker's right, as a chain of shortest paths between random
    intersections (no U-turns). Optional excursions: straight through a **park** block (in by
    the hedge gap of one side, out by the opposite one) and a loop along the **lakeside**
    promenade into the block east of the district -- places the test database does not cover.
    Corners are rounded (radius ``turn_radius_m``), so the yaw rate is ``v / r`` (about 50 deg/s).
    The walker stops at some intersections (``stop_prob``, ``stop_s``).
Gait
    Step frequency per step in ``step_freq`` (AR(1) around the walker's own cadence), step length
    ``step_length`` around the cadence-dependent mean; vertical acceleration
    ``a_v = A(t) cos(2 pi phi(t))`` with the phase ``phi`` integer at each step's peak and the
    amplitude chosen so that the Weinberg relation ``L = K (a_max - a_min)^(1/4)`` holds for
    the range of the 0.15-s smoothed vertical force with the walker's ``weinberg_k`` (the
    definition under which K was calibrated on the IPIN walk). Forward surge at the step
    frequency, lateral sway, body yaw/roll sway at the stride frequency, pitch bob.
Phone
    Held in front, camera looking ahead: the device is tilted ``phone_tilt_deg`` from flat
    (90 = upright), the back camera (device ``-z``) points along the walking direction, so the
    PDR's forward axis is ``-z`` (:meth:`Walk.pdr_overrides`). Frames: device x = right,
    y = up (screen top), z = towards the user.
Sensors
    accelerometer = R^T (a + g) + white noise; gyroscope = body rate + turn-on bias + bias random
    walk + white noise; magnetometer = soft iron (R^T (B_earth + sum of dipoles)) + hard iron +
    noise. The dipoles are **fixed in the city** (lamp posts, parked cars, steel facades, seeded by
    the city seed only), so the same place disturbs the same way on every walk.

Everything is in the local east/north frame (x = east, y = north, metres; headings radians CCW
from east). The result's ``recording`` is a :class:`src.imu.recording.Recording` whose
``gt_points`` are the checkpoints, so ``src.pdr.run_pdr`` runs on it unchanged.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Mapping, Sequence

import numpy as np

from src.imu.recording import Recording

__all__ = ["WalkConfig", "Walk", "simulate_walk", "walk_pdr_overrides", "plan_route", "city_dipoles", "dipole_field",
           "Beacon"]

G = 9.80665
SMOOTH_S = 0.15  #: window of the sliding mean under which the walker's Weinberg constant is defined


@dataclass
class WalkConfig:
    """Parameters of a simulated walk (see ``conf/walk/default.yaml`` for the sources)."""

    seed: int = 0
    length_m: float = 1500.0
    region: str = "test"
    park: bool = True
    lakeside: bool = True
    lateral_m: float = 1.5
    turn_radius_m: float = 1.5
    stand_s: float = 4.0
    stop_prob: float = 0.3
    stop_s: tuple[float, float] = (3.0, 8.0)
    # gait
    cadence: tuple[float, float] = (1.7, 2.0)
    step_freq: tuple[float, float] = (1.6, 2.1)
    step_freq_std: float = 0.06
    step_length: float = 0.72
    step_length_per_hz: float = 0.25
    step_length_std: float = 0.03
    weinberg_k: float = 0.45
    surge: float = 0.8
    sway_acc: float = 0.4
    sway_yaw_deg: float = 2.0
    sway_roll_deg: float = 2.0
    bob_pitch_deg: float = 1.0
    phone_tilt_deg: float = 87.0
    phone_height_m: float = 1.4
    # sensors
    fs: float = 100.0
    acc_noise: float = 0.10
    gyr_noise: float = 0.028
    gyr_bias_std: float = 0.004
    gyr_bias_rw: float = 3e-4
    mag_noise: float = 0.35
    hard_iron: tuple[float, float, float] = (-0.5, 0.5, -0.6)
    soft_iron_std: float = 0.02
    field_ut: float = 51.5
    dip_deg: float = 66.5
    declination_deg: float = -8.6
    # dipoles fixed in the city: moment ranges (A m^2) and heights (m)
    dipoles: dict[str, Any] = field(default_factory=dict)
    # checkpoints and beacons
    checkpoint_every_m: float = 20.0
    beacons: dict[str, Any] = field(default_factory=dict)
    condition: str = "day"
    camera_yaw_jitter_deg: float = 3.0
    camera_pitch_jitter_deg: float = 2.0
    eye_height_jitter_m: float = 0.05

    def __post_init__(self) -> None:
        self.stop_s = tuple(float(v) for v in self.stop_s)  # type: ignore[assignment]
        self.cadence = tuple(float(v) for v in self.cadence)  # type: ignore[assignment]
        self.step_freq = tuple(float(v) for v in self.step_freq)  # type: ignore[assignment]
        self.hard_iron = tuple(float(v) for v in self.hard_iron)  # type: ignore[assignment]
        self.dipoles = {**DEFAULT_DIPOLES, **dict(self.dipoles or {})}
        self.beacons = {**DEFAULT_BEACONS, **dict(self.beacons or {})}
        if self.length_m <= 0 or self.fs <= 0:
            raise ValueError(f"WalkConfig: length_m and fs must be > 0 (got {self.length_m}, {self.fs})")
        if not self.step_freq[0] <= self.cadence[0] <= self.cadence[1] <= self.step_freq[1]:
            raise ValueError(f"WalkConfig: cadence {self.cadence} must lie inside step_freq {self.step_freq}")
        if self.condition not in ("day", "sunset", "night", "mixed"):
            raise ValueError(f"WalkConfig.condition must be day|sunset|night|mixed, got {self.condition!r}")
        if self.beacons["mode"] not in ("every", "landmarks", "list", "none"):
            raise ValueError(f"WalkConfig.beacons.mode must be every|landmarks|list|none, got {self.beacons['mode']!r}")
        for key, value, ok, need in (("checkpoint_every_m", self.checkpoint_every_m, lambda v: v > 0, "> 0"),
                                     ("beacons.every_m", self.beacons["every_m"], lambda v: v > 0, "> 0"),
                                     ("beacons.offset_m", self.beacons["offset_m"], lambda v: v >= 0, ">= 0")):
            try:
                good = math.isfinite(float(value)) and ok(float(value))
            except (TypeError, ValueError):
                good = False
            if not good:
                raise ValueError(f"WalkConfig.{key} must be a number {need}, got {value!r}")


DEFAULT_DIPOLES: dict[str, Any] = {
    "lamp_moment": [900.0, 2400.0], "lamp_height": 3.0,
    "car_spacing_m": 18.0, "car_moment": [600.0, 1800.0], "car_height": 0.6, "car_lateral_m": 4.0,
    "steel_styles": ["glass_office", "parking_garage", "corrugated_metal", "warehouse"],
    "steel_moment": [9000.0, 24000.0], "steel_height": 3.0, "steel_depth_m": 1.0,
    "radius_m": 30.0,
}
DEFAULT_BEACONS: dict[str, Any] = {"mode": "every", "every_m": 40.0, "offset_m": 20.0, "times": [],
                                   "landmark_range_m": 30.0, "landmark_half_fov_deg": 25.0}


@dataclass
class Beacon:
    """A camera frame taken at time ``t`` at the true pose (``xy``, ``yaw``, ``pitch``, ``eye``)."""

    t: float
    xy: np.ndarray
    yaw: float
    pitch: float
    eye: float
    condition: str
    seed: int
    covered: bool = True      #: a database image lies within 25 m
    kind: str = "street"      #: street | park | lakeside


@dataclass
class Walk:
    """A simulated walk with its truth.

    Attributes
    ----------
    recording : the phone IMU (``gt_points`` = checkpoints ``[t, x, y]``).
    t, xy, heading : per-sample truth (heading = walking direction, rad CCW from east).
    step_t, step_xy, step_length, step_heading : per-step truth (time of each step's peak, position
        reached there, length walked since the previous step, mean walking direction over it).
    route : (K, 2) route polyline (after the lateral offset, before rounding the corners).
    kind : per-sample ``street`` / ``park`` / ``lakeside``.
    beacons : the camera frames.
    dipoles : (D, 3) positions and (D, 3) moments of the disturbances near the route.
    """

    recording: Recording
    t: np.ndarray
    xy: np.ndarray
    heading: np.ndarray
    step_t: np.ndarray
    step_xy: np.ndarray
    step_length: np.ndarray
    step_heading: np.ndarray
    route: np.ndarray
    kind: np.ndarray
    beacons: list[Beacon]
    dipole_pos: np.ndarray
    dipole_moment: np.ndarray
    disturbance_ut: np.ndarray
    cfg: WalkConfig
    meta: dict[str, Any] = field(default_factory=dict)

    @property
    def distance(self) -> float:
        return float(np.sum(self.step_length))

    def pdr_overrides(self) -> dict[str, Any]:
        """PDRConfig fields the phone posture and the city's field imply (forward axis, declination)."""
        return walk_pdr_overrides(self.cfg)

    def position_at(self, t: np.ndarray | float) -> np.ndarray:
        from src.utils.trajectory import interpolate_trajectory

        return interpolate_trajectory(self.t, self.xy, t)


def walk_pdr_overrides(cfg: WalkConfig) -> dict[str, Any]:
    """PDRConfig fields the simulated phone of ``cfg`` defines: forward axis ``-z`` (camera ahead), the
    city field's declination, absolute headings (see :meth:`Walk.pdr_overrides`)."""
    return {"forward_axis": [0.0, 0.0, -1.0], "declination_deg": float(cfg.declination_deg),
            "heading_mode": "absolute"}


# ---------------------------------------------------------------------------------- route
def _street_graph(city: Any, region: str, park: bool, lakeside: bool):
    import networkx as nx

    from src.data.synthetic.city import PARK

    reg = city.regions[region]
    (c0, c1), (r0, r1) = reg.cols, reg.rows
    g = nx.Graph()

    def node(i, j):
        g.add_node((i, j), xy=(float(city.xs[i]), float(city.ys[j])))
        return (i, j)

    for j in range(r0, r1 + 1):
        for i in range(c0, c1):
            g.add_edge(node(i, j), node(i + 1, j), kind="street")
    for i in range(c0, c1 + 1):
        for j in range(r0, r1):
            g.add_edge(node(i, j), node(i, j + 1), kind="street")
    extras: dict[str, list] = {}
    if park:
        parks = [(i, j) for i in range(c0, c1) for j in range(r0, r1) if city.block_type[i, j] == PARK]
        if parks:
            i, j = parks[0]
            xm = float(0.5 * (city.xs[i] + city.xs[i + 1]))
            s, n = ("ps", i, j), ("pn", i, j)
            for key, jj in ((s, j), (n, j + 1)):
                g.remove_edge((i, jj), (i + 1, jj))
                g.add_node(key, xy=(xm, float(city.ys[jj])))
                g.add_edge((i, jj), key, kind="street")
                g.add_edge(key, (i + 1, jj), kind="street")
            g.add_edge(s, n, kind="park")
            extras["park"] = [s, n]
    if lakeside and city.cfg.get("lakeside") and r0 == 0 and c1 + 1 < len(city.xs) and r1 > r0:
        a, b, c, d = (c1, r0), (c1 + 1, r0), (c1 + 1, r0 + 1), (c1, r0 + 1)
        node(*b), node(*c)
        g.add_edge(a, b, kind="lakeside")
        g.add_edge(b, c, kind="outside")
        g.add_edge(c, d, kind="outside")
        extras["lakeside"] = [a, b, c, d]
    for u, v, e in g.edges(data=True):
        e["length"] = float(np.hypot(*np.subtract(g.nodes[u]["xy"], g.nodes[v]["xy"])))
        e["w"] = e["length"] * (1.0 if e["kind"] == "street" else 50.0)  # excursions only when asked
    return g, extras


def plan_route(city: Any, cfg: WalkConfig, rng: np.random.Generator) -> tuple[np.ndarray, list[str]]:
    """Node positions (K, 2) of the route and the kind of each of its K-1 legs."""
    import networkx as nx

    g, extras = _street_graph(city, cfg.region, cfg.park, cfg.lakeside)
    grid = [n for n in g.nodes if len(n) == 2 and city.region_of(np.array([g.nodes[n]["xy"]]))[0] == cfg.region]
    path = [grid[int(rng.integers(len(grid)))]]
    total = 0.0
    todo = [k for k in ("park", "lakeside") if k in extras]
    insert_at = sorted(rng.uniform(0.2, 0.8, len(todo)) * cfg.length_m)

    def extend(seq):
        nonlocal total
        for a, b in zip([path[-1]] + seq[:-1], seq):
            total += g.edges[a, b]["length"]
        path.extend(seq)

    guard = 0
    while total < cfg.length_m and guard < 10000:
        guard += 1
        if todo and total >= insert_at[0]:
            key = todo.pop(0)
            insert_at.pop(0)
            seq = extras[key]
            leg = nx.shortest_path(g, path[-1], seq[0], weight="w")[1:]
            extend(leg)
            extend(list(seq[1:]))
            continue
        for _ in range(20):
            tgt = grid[int(rng.integers(len(grid)))]
            if tgt == path[-1]:
                continue
            leg = nx.shortest_path(g, path[-1], tgt, weight="w")
            if len(path) < 2 or leg[1] != path[-2]:
                break
        extend(leg[1:])
    xy = np.array([g.nodes[n]["xy"] for n in path], dtype=np.float64)
    kinds = [g.edges[a, b]["kind"] for a, b in zip(path[:-1], path[1:])]
    return xy, kinds


def _offset(xy: np.ndarray, lateral: float) -> np.ndarray:
    """Shift a polyline ``lateral`` metres to the right of its direction (mitred corners)."""
    if lateral == 0 or len(xy) < 2:
        return xy.copy()
    d = np.diff(xy, axis=0)
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    nrm = np.stack([d[:, 1], -d[:, 0]], 1)  # right-hand normal
    out = np.empty_like(xy)
    out[0] = xy[0] + lateral * nrm[0]
    out[-1] = xy[-1] + lateral * nrm[-1]
    for k in range(1, len(xy) - 1):
        n1, n2 = nrm[k - 1], nrm[k]
        c = 1.0 + float(n1 @ n2)
        out[k] = xy[k] + lateral * (n1 + n2) / max(c, 1e-6) if c > 0.3 else xy[k] + lateral * n1
    return out


def _densify(xy: np.ndarray, kinds: list[str], radius: float, ds: float = 0.05
             ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Dense path with rounded corners: (s (M,), xy (M, 2), heading (M,) unwrapped, leg kind id (M,))."""
    pts, kid = [xy[0]], [0]
    names = ["street", "park", "lakeside", "outside"]
    for k in range(len(xy) - 1):
        a, b = xy[k], xy[k + 1]
        seg = b - a
        L = float(np.linalg.norm(seg))
        if L < 1e-9:
            continue
        u = seg / L
        # cut-back at the start (from the previous corner) and at the end (next corner)
        def cut(k0: int) -> tuple[float, np.ndarray | None]:
            if k0 <= 0 or k0 >= len(xy) - 1:
                return 0.0, None
            u0 = xy[k0] - xy[k0 - 1]
            u1 = xy[k0 + 1] - xy[k0]
            if np.linalg.norm(u0) < 1e-9 or np.linalg.norm(u1) < 1e-9:
                return 0.0, None
            u0, u1 = u0 / np.linalg.norm(u0), u1 / np.linalg.norm(u1)
            ang = math.acos(float(np.clip(u0 @ u1, -1, 1)))
            if ang < 1e-3:
                return 0.0, None
            return radius * math.tan(min(ang, 2.6) / 2), u0
        c_end, _ = cut(k + 1)
        c_end = min(c_end, 0.45 * L)
        start = pts[-1]
        stop = b - u * c_end
        n = max(1, int(np.ceil(np.linalg.norm(stop - start) / ds)))
        for f in np.linspace(0, 1, n + 1)[1:]:
            pts.append(start + f * (stop - start))
            kid.append(names.index(kinds[k]) if kinds[k] in names else 0)
        if c_end > 0 and k + 2 < len(xy):
            nxt = xy[k + 2] - b
            Ln = float(np.linalg.norm(nxt))
            u1 = nxt / Ln
            c = min(c_end, 0.45 * Ln)
            p0, p2 = stop, b + u1 * c
            n = max(2, int(np.ceil(2 * c / ds)))
            for f in np.linspace(0, 1, n + 1)[1:]:  # quadratic Bezier: tangent-continuous corner
                pts.append((1 - f) ** 2 * p0 + 2 * (1 - f) * f * b + f ** 2 * p2)
                kid.append(names.index(kinds[k]) if kinds[k] in names else 0)
    p = np.array(pts)
    d = np.diff(p, axis=0)
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(d, axis=1))])
    h = np.arctan2(d[:, 1], d[:, 0])
    h = np.unwrap(np.concatenate([h[:1], h]))
    # heading at a point = direction of the chord around it (smooth)
    hs = np.convolve(np.pad(h, 10, mode="edge"), np.ones(21) / 21, mode="valid")
    return s, p, hs, np.array(kid)


# ---------------------------------------------------------------------------------- dipoles
def city_dipoles(city: Any, cfg: WalkConfig) -> tuple[np.ndarray, np.ndarray]:
    """Magnetic dipoles fixed in the city: positions (D, 3) m and moments (D, 3) A m^2 (ENU).

    Seeded by the city seed only (``SeedSequence([city.seed, 9101])``): the same for every walk.
    Lamp posts at the city's lamp sprites and steel facades carry a moment induced along the
    Earth field; parked cars along the curbs of every street have a random horizontal-ish moment.
    """
    from src.data.synthetic import styles as st
    from src.data.synthetic.sprites import LAMP

    c = cfg.dipoles
    rng = np.random.default_rng(np.random.SeedSequence([int(city.seed), 9101]))
    inc = math.radians(cfg.dip_deg)
    dec = math.radians(cfg.declination_deg)
    # Earth field direction in ENU: magnetic north is rotated by the declination (east positive)
    b_dir = np.array([math.cos(inc) * math.sin(dec), math.cos(inc) * math.cos(dec), -math.sin(inc)])
    pos, mom = [], []
    lamps = city.spr_xy[city.spr_kind == LAMP]
    if len(lamps):
        m = rng.uniform(*c["lamp_moment"], len(lamps))
        pos.append(np.c_[lamps, np.full(len(lamps), c["lamp_height"])])
        mom.append(m[:, None] * b_dir[None])
    steel_ids = [st.STYLE_NAMES.index(n) for n in c["steel_styles"] if n in st.STYLE_NAMES]
    sel = np.flatnonzero(np.isin(city.seg_style, steel_ids))
    if len(sel):
        mid = 0.5 * (city.seg_a[sel] + city.seg_b[sel]) - c["steel_depth_m"] * city.seg_n[sel]
        m = rng.uniform(*c["steel_moment"], len(sel))
        rnd = rng.normal(0, 0.3, (len(sel), 3))
        d = b_dir[None] + rnd
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        pos.append(np.c_[mid, np.full(len(sel), c["steel_height"])])
        mom.append(m[:, None] * d)
    cars = []
    lat = float(c["car_lateral_m"])
    for x0, y0, x1, y1 in city.street_segments():
        L = float(np.hypot(x1 - x0, y1 - y0))
        u = np.array([x1 - x0, y1 - y0]) / L
        nrm = np.array([u[1], -u[0]])
        for side in (-1.0, 1.0):
            s = rng.uniform(0, c["car_spacing_m"])
            while s < L - city.half_street:
                if s > city.half_street:
                    cars.append(np.array([x0, y0]) + s * u + side * lat * nrm)
                s += rng.exponential(c["car_spacing_m"])
    if cars:
        cars_a = np.array(cars)
        m = rng.uniform(*c["car_moment"], len(cars_a))
        ang = rng.uniform(0, 2 * np.pi, len(cars_a))
        d = np.c_[np.cos(ang), np.sin(ang), rng.normal(0, 0.3, len(cars_a))]
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        pos.append(np.c_[cars_a, np.full(len(cars_a), c["car_height"])])
        mom.append(m[:, None] * d)
    if not pos:
        return np.zeros((0, 3)), np.zeros((0, 3))
    return np.concatenate(pos), np.concatenate(mom)


def dipole_field(points: np.ndarray, pos: np.ndarray, mom: np.ndarray, radius: float = 30.0) -> np.ndarray:
    """Field (N, 3) in microtesla of the dipoles at ``points`` (N, 3) (dipoles beyond ``radius`` ignored).

    ``B = mu0 / (4 pi) (3 (m . r^) r^ - m) / |r|^3``, ``mu0 / (4 pi) = 1e-7 T m / A = 0.1 uT m^3 / (A m^2)``.
    """
    from scipy.spatial import cKDTree

    pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    out = np.zeros_like(pts)
    if len(pos) == 0 or len(pts) == 0:
        return out
    tree = cKDTree(pts[:, :2])
    for d, lst in enumerate(tree.query_ball_point(pos[:, :2], r=radius)):
        if not lst:
            continue
        idx = np.asarray(lst)
        r = pts[idx] - pos[d]
        rn = np.maximum(np.linalg.norm(r, axis=1, keepdims=True), 0.3)
        rh = r / rn
        out[idx] += 0.1 * (3 * (rh @ mom[d])[:, None] * rh - mom[d][None]) / rn ** 3
    return out


# ---------------------------------------------------------------------------------- gait
def _gait(cfg: WalkConfig, total: float, stops_s: np.ndarray, rng: np.random.Generator):
    """Steps along the arc length: peak times, cumulative distance, amplitude, stop knots."""
    f0 = rng.uniform(*cfg.cadence)
    f = f0
    t = cfg.stand_s
    S = 0.0
    step_t, step_S, step_f, amp = [], [], [], []
    phase_knots = [(0.0, -0.75), (t, -0.75)]
    s_knots = [(0.0, 0.0), (t, 0.0)]
    a_knots = [(0.0, 0.0), (t, 0.0)]
    stop_idx = 0
    first_after_stop = True
    k = 0
    while S < total - 1e-6:
        f = float(np.clip(f0 + 0.7 * (f - f0) + rng.normal(0, cfg.step_freq_std), *cfg.step_freq))
        L = cfg.step_length + cfg.step_length_per_hz * (f - 1.85) + rng.normal(0, cfg.step_length_std)
        L = float(np.clip(L, 0.4, 1.0))
        if total - S - L < 0.3:          # last step: land on the end of the route
            L = total - S
        dur = (0.75 if first_after_stop else 1.0) / f
        t += dur
        S += L
        A = (max(L, 0.05) / cfg.weinberg_k) ** 4 / (2.0 * _smooth_gain(f))
        step_t.append(t)
        step_S.append(S)
        step_f.append(f)
        amp.append(A)
        phase_knots.append((t, float(k)))
        s_knots.append((t, S))
        a_knots.append((t, A))
        first_after_stop = False
        k += 1
        if stop_idx < len(stops_s) and S >= stops_s[stop_idx][0] - 1e-6 and S < total - 1e-6:
            dwell = stops_s[stop_idx][1]
            stop_idx += 1
            t_end = t + 0.25 / f
            phase_knots += [(t_end, k - 0.75), (t_end + dwell, k - 0.75)]
            a_knots += [(t_end, 0.0), (t_end + dwell, 0.0)]
            s_knots.append((t_end + dwell, S))
            t = t_end + dwell
            first_after_stop = True
        while stop_idx < len(stops_s) and stops_s[stop_idx][0] <= S:
            stop_idx += 1
    t_end = t + 0.25 / f
    phase_knots += [(t_end, k - 0.75), (t_end + cfg.stand_s, k - 0.75)]
    a_knots += [(t_end, 0.0), (t_end + cfg.stand_s, 0.0)]
    s_knots.append((t_end + cfg.stand_s, S))
    return (np.array(step_t), np.array(step_S), np.array(step_f), np.array(amp),
            np.array(phase_knots), np.array(s_knots), np.array(a_knots), t_end + cfg.stand_s)


def _smooth_gain(f: float) -> float:
    """Amplitude gain of a ``SMOOTH_S`` sliding mean at frequency ``f`` (sinc)."""
    x = math.pi * f * SMOOTH_S
    return math.sin(x) / x


def _device_axes(yaw: np.ndarray, pitch: np.ndarray, roll: np.ndarray) -> np.ndarray:
    """Rotation matrices (N, 3, 3) device -> ENU; camera (-z) along (yaw, pitch), rolled about it."""
    cp, sp = np.cos(pitch), np.sin(pitch)
    cy, sy = np.cos(yaw), np.sin(yaw)
    fwd = np.stack([cp * cy, cp * sy, sp], 1)
    right0 = np.stack([sy, -cy, np.zeros_like(sy)], 1)
    up0 = np.cross(right0, fwd)
    cr, sr = np.cos(roll)[:, None], np.sin(roll)[:, None]
    right = cr * right0 + sr * up0
    up = -sr * right0 + cr * up0
    return np.stack([right, up, -fwd], axis=2)


# ---------------------------------------------------------------------------------- walk
def simulate_walk(city: Any, cfg: WalkConfig | Mapping[str, Any] | None = None, db_xy: np.ndarray | None = None
                  ) -> Walk:
    """Simulate a walk through ``city`` (a :class:`src.data.synthetic.SyntheticCity`).

    ``db_xy`` (N, 2): database image positions (local metres) used to flag beacons without
    coverage (none within 25 m); default: every beacon on a ``street`` leg is covered.
    """
    from scipy.interpolate import PchipInterpolator
    from scipy.spatial.transform import Rotation

    if cfg is None:
        cfg = WalkConfig()
    elif not isinstance(cfg, WalkConfig):
        cfg = WalkConfig(**{k: v for k, v in dict(cfg).items() if k != "_target_"})
    regions = getattr(city, "regions", None)
    if regions is not None and cfg.region not in regions:
        from src.utils.errors import DataError

        raise DataError(None, f"walk.region={cfg.region!r} is not a district of the city "
                              f"(valid: {', '.join(sorted(map(str, regions)))})")
    rng = np.random.default_rng(np.random.SeedSequence([int(cfg.seed), 4242]))
    nodes, kinds = plan_route(city, cfg, rng)
    route = _offset(nodes, cfg.lateral_m)
    s_d, p_d, h_d, k_d = _densify(route, kinds, cfg.turn_radius_m)
    total = float(s_d[-1])
    # stops at intersections (route vertices on grid nodes), never at the very start / end
    seg_len = np.linalg.norm(np.diff(route, axis=0), axis=1)
    vert_s = np.cumsum(seg_len)[:-1]
    stops = [(float(s), float(rng.uniform(*cfg.stop_s))) for s in vert_s
             if rng.random() < cfg.stop_prob and 5.0 < s < total - 5.0]
    (step_t, step_S, step_f, amp, phase_k, s_k, a_k, t_stop) = _gait(cfg, total, np.array(stops).reshape(-1, 2),
                                                                    rng)
    fs = cfg.fs
    n = int(np.floor(t_stop * fs)) + 1
    t = np.arange(n) / fs
    s_of_t = PchipInterpolator(s_k[:, 0], s_k[:, 1])
    s = np.clip(s_of_t(t), 0, total)
    v = s_of_t.derivative(1)(t)
    acc_s = s_of_t.derivative(2)(t)
    phi = np.interp(t, phase_k[:, 0], phase_k[:, 1])
    A = np.interp(t, a_k[:, 0], a_k[:, 1])
    x = np.interp(s, s_d, p_d[:, 0])
    y = np.interp(s, s_d, p_d[:, 1])
    psi = np.interp(s, s_d, h_d)
    kind_id = k_d[np.clip(np.searchsorted(s_d, s), 0, len(s_d) - 1)]
    dpsi = np.gradient(psi, t)
    # earth-frame linear acceleration (ENU)
    hx, hy = np.cos(psi), np.sin(psi)
    lx, ly = -hy, hx
    moving = np.clip(A / max(np.max(A), 1e-9) * 4, 0, 1)   # gait-driven terms fade in/out with the gait
    surge = cfg.surge * moving * np.sin(2 * np.pi * phi)
    sway = cfg.sway_acc * moving * np.sin(np.pi * phi)
    a_av = A * np.cos(2 * np.pi * phi)
    along = acc_s + surge
    lat = v * dpsi + sway
    a_lin = np.stack([along * hx + lat * lx, along * hy + lat * ly, a_av], 1)
    # device orientation
    yaw_dev = psi + math.radians(cfg.sway_yaw_deg) * moving * np.sin(np.pi * phi)
    pitch = math.radians(cfg.phone_tilt_deg - 90.0) + math.radians(cfg.bob_pitch_deg) * moving * np.cos(2 * np.pi * phi)
    roll = math.radians(cfg.sway_roll_deg) * moving * np.sin(np.pi * phi)
    R = _device_axes(yaw_dev, pitch, roll)
    Rt = np.swapaxes(R, 1, 2)
    f_e = a_lin + np.array([0.0, 0.0, G])
    acc = np.einsum("nij,nj->ni", Rt, f_e)
    rel = Rotation.from_matrix(Rt[:-1] @ R[1:])
    gyr = np.empty((n, 3))
    gyr[:-1] = rel.as_rotvec() * fs
    gyr[-1] = gyr[-2]
    # magnetic field
    inc, dec = math.radians(cfg.dip_deg), math.radians(cfg.declination_deg)
    b_earth = cfg.field_ut * np.array([math.cos(inc) * math.sin(dec), math.cos(inc) * math.cos(dec), -math.sin(inc)])
    dpos, dmom = city_dipoles(city, cfg)
    rad = float(cfg.dipoles["radius_m"])
    if len(dpos):
        lo, hi = np.array([x.min(), y.min()]) - rad, np.array([x.max(), y.max()]) + rad
        near = np.all((dpos[:, :2] >= lo) & (dpos[:, :2] <= hi), axis=1)
        dpos, dmom = dpos[near], dmom[near]
    phone = np.c_[x, y, np.full(n, cfg.phone_height_m) + 0.0]
    dist_field = dipole_field(phone, dpos, dmom, rad)
    b_e = b_earth[None] + dist_field
    # sensor errors
    nrng = np.random.default_rng(np.random.SeedSequence([int(cfg.seed), 4343]))
    bias = nrng.normal(0, cfg.gyr_bias_std, 3) + np.cumsum(nrng.normal(0, cfg.gyr_bias_rw / math.sqrt(fs), (n, 3)), 0)
    gyr = gyr + bias + nrng.normal(0, cfg.gyr_noise, (n, 3))
    acc = acc + nrng.normal(0, cfg.acc_noise, (n, 3))
    soft = np.eye(3) + nrng.normal(0, cfg.soft_iron_std, (3, 3))
    soft = 0.5 * (soft + soft.T)
    mag = np.einsum("ij,nj->ni", soft, np.einsum("nij,nj->ni", Rt, b_e)) + np.asarray(cfg.hard_iron)
    mag = mag + nrng.normal(0, cfg.mag_noise, (n, 3))
    # per-step truth
    st_x = np.interp(step_t, t, x)
    st_y = np.interp(step_t, t, y)
    prev_t = np.concatenate([[0.0], step_t[:-1]])
    step_len = np.diff(np.concatenate([[0.0], step_S]))
    # mean walking direction over each step, weighted by speed (cumulative sums over the samples)
    w = np.where(v > 1e-3, v, 0.0)
    cs = np.concatenate([[0.0], np.cumsum(w * np.sin(psi))])
    cc = np.concatenate([[0.0], np.cumsum(w * np.cos(psi))])
    i0 = np.searchsorted(t, prev_t, side="right")
    i1 = np.searchsorted(t, step_t, side="right")
    step_head = np.arctan2(cs[i1] - cs[i0], cc[i1] - cc[i0])
    # checkpoints every checkpoint_every_m of arc length (and the start)
    cps = np.arange(0.0, total + 1e-6, cfg.checkpoint_every_m)
    cp_t = np.array([t[min(np.searchsorted(s, c - 1e-9), n - 1)] for c in cps])
    cp_t[0] = 0.0
    gt_points = np.c_[cp_t, np.interp(cp_t, t, x), np.interp(cp_t, t, y)]
    names = np.array(["street", "park", "lakeside", "outside"], dtype=object)
    kinds_s = names[kind_id]
    rec = Recording(t=t, fs=fs, acc=acc, gyr=gyr, mag=mag, name=f"city walk seed {cfg.seed}",
                    source=f"simulated:city{city.seed}/walk{cfg.seed}", gt_points=gt_points,
                    gt_steps=int(len(step_t)), gt_distance=float(total),
                    meta={"simulated": True, "reader": "src.localization.walk"})
    walk = Walk(recording=rec, t=t, xy=np.c_[x, y], heading=psi, step_t=step_t, step_xy=np.c_[st_x, st_y],
                step_length=step_len, step_heading=step_head, route=route, kind=kinds_s, beacons=[],
                dipole_pos=dpos, dipole_moment=dmom, disturbance_ut=dist_field, cfg=cfg,
                meta={"cadence_hz": float(np.mean(step_f)), "stops": len(stops), "duration_s": float(t[-1]),
                      "camera_yaw": yaw_dev, "camera_pitch": pitch})
    walk.beacons = _beacons(walk, city, cfg, s, db_xy)
    return walk


def _beacons(walk: Walk, city: Any, cfg: WalkConfig, s: np.ndarray, db_xy: np.ndarray | None) -> list[Beacon]:
    b = cfg.beacons
    mode = b["mode"]
    t = walk.t
    moving = np.flatnonzero(np.diff(s) > 0)
    if mode == "none" or len(moving) == 0:
        return []
    if mode == "list":
        times = _listed_times(b["times"], float(t[-1]))
    elif mode == "every":
        marks = np.arange(float(b["offset_m"]), s[-1], float(b["every_m"]))
        times = [float(t[min(np.searchsorted(s, m), len(t) - 1)]) for m in marks]
    else:  # landmarks in view
        from src.data.synthetic import styles as st

        lm = np.flatnonzero(city.seg_style == st.LANDMARK_STYLE)
        centres = 0.5 * (city.seg_a[lm] + city.seg_b[lm])
        times, last = [], -1e9
        for k in range(0, len(t), int(cfg.fs)):
            if s[k] - last < 15.0 or len(centres) == 0:
                continue
            d = centres - walk.xy[k]
            r = np.hypot(d[:, 0], d[:, 1])
            ang = np.abs((np.arctan2(d[:, 1], d[:, 0]) - walk.meta["camera_yaw"][k] + np.pi) % (2 * np.pi) - np.pi)
            if np.any((r < b["landmark_range_m"]) & (ang < math.radians(b["landmark_half_fov_deg"]))):
                times.append(float(t[k]))
                last = s[k]
    rng = np.random.default_rng(np.random.SeedSequence([int(cfg.seed), 4444]))
    tree = None
    if db_xy is not None and len(db_xy):
        from scipy.spatial import cKDTree

        tree = cKDTree(np.asarray(db_xy, dtype=np.float64).reshape(-1, 2))
    conds = ("day", "sunset", "night")
    out = []
    for tb in times:
        k = int(np.clip(np.searchsorted(t, tb), 0, len(t) - 1))
        xy = walk.xy[k].copy()
        kind = str(walk.kind[k])
        covered = (tree.query(xy)[0] <= 25.0) if tree is not None else kind == "street"
        cond = cfg.condition if cfg.condition != "mixed" else conds[int(rng.integers(3))]
        out.append(Beacon(
            t=float(t[k]), xy=xy,
            yaw=float(walk.meta["camera_yaw"][k] + math.radians(rng.normal(0, cfg.camera_yaw_jitter_deg))),
            pitch=float(walk.meta["camera_pitch"][k] + math.radians(rng.normal(0, cfg.camera_pitch_jitter_deg))),
            eye=float(city.cfg["eye_height"] + rng.normal(0, cfg.eye_height_jitter_m)), condition=cond,
            seed=int(rng.integers(2 ** 31)), covered=bool(covered), kind=kind))
    return out


def _listed_times(values: Any, duration: float) -> list[float]:
    """``walk.beacons.times`` checked: numbers (s) within the walk, ``[0, duration]``."""
    from src.utils.errors import DataError

    if isinstance(values, (str, bytes)) or not isinstance(values, Sequence):
        raise DataError(None, f"walk.beacons.times must be a list of times in seconds, got {values!r}")
    out = []
    for v in values:
        ok = isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, (bool, np.bool_))
        if not ok or not math.isfinite(float(v)):
            raise DataError(None, f"walk.beacons.times: {v!r} is not a time in seconds")
        if not 0.0 <= float(v) <= duration:
            raise DataError(None, f"walk.beacons.times: {float(v):g} s lies outside the walk "
                                  f"(0..{duration:.1f} s)")
        out.append(float(v))
    return out


def render_beacons(city: Any, beacons: Sequence[Beacon], width: int | None = None, height: int | None = None
                   ) -> list[np.ndarray]:
    """Camera frames (H, W, 3) uint8 of the beacons, under each beacon's condition."""
    from src.data.synthetic import Pose, sample_effects

    out = []
    for b in beacons:
        rng = np.random.default_rng(b.seed)
        eff = sample_effects(rng, city.cfg, int(width or city.cfg["image_width"]))
        out.append(city.render(Pose(float(b.xy[0]), float(b.xy[1]), b.yaw, b.pitch), b.condition, width, height,
                               eye_height=b.eye, effects=eff, seed=b.seed))
    return out
