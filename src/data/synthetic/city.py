"""The procedural city map: street grid, facades (wall segments), sprites, districts.

Coordinate conventions (used everywhere in this package)
--------------------------------------------------------
* Positions are metres in a local frame: ``x`` = east, ``y`` = north. The datasets add
  :data:`~src.data.synthetic.config.UTM_OFFSET` (easting 585000, northing 4477000) to look like
  Pittsburgh UTM coordinates (zone 17T); :meth:`SyntheticCity.to_utm` / ``from_utm`` convert.
* ``yaw`` is the camera heading in radians **counter-clockwise from east** (math convention:
  0 = looking east, pi/2 = looking north). ``pitch`` is radians, positive = looking up.
* The camera eye is ``eye_height`` (default 1.6 m) above the flat ground ``z = 0``.

Layout
------
An axis-aligned street grid. Block columns, west to east, are
``[buffer] train... [buffer] val... [buffer] test... [buffer]``; block rows, south to north,
are the sampled rows plus a buffer row (and a buffer row at the south unless the city is
``lakeside``, in which case the southmost street is a promenade along an open lake).
Database/query positions of a split come only from the streets of its own district, so the
splits are geographically disjoint (at least one buffer block, >= 45 m, apart).

Blocks are rows of buildings: each block side is split into facades (wall segments whose
outward normal faces the street) with a style from :mod:`.styles`. Some blocks are parks
(grass, a low hedge and identical trees: few distinctive features), some are *repeated*
blocks whose facades are identical copies of a template shared with other repeated blocks
(perceptual aliasing), and each district has a few unique landmark facades.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Mapping

import numpy as np

from . import styles as st
from .config import UTM_OFFSET, make_config
from .sprites import LAMP, TREE, SpriteTexture, lamp_texture, tree_texture

SPLITS = ("train", "val", "test")
BUILDING, PARK, REPEAT = 0, 1, 2


@dataclass(frozen=True)
class Pose:
    """Camera pose: ``x`` east, ``y`` north (m); ``yaw`` rad CCW from east; ``pitch`` rad, + = up."""

    x: float
    y: float
    yaw: float
    pitch: float = 0.0


@dataclass
class Region:
    """A district of the city: block column/row ranges and the street-bounded extent (m)."""

    name: str
    cols: tuple[int, int]     # block columns [c0, c1)
    rows: tuple[int, int]     # block rows [r0, r1)
    x_range: tuple[float, float]   # x of the bounding street centrelines
    y_range: tuple[float, float]


class GridIndex:
    """Uniform-grid spatial index (CSR lists of item ids per cell) for view-wedge culling."""

    def __init__(self, cell_items: list[tuple[int, int]], origin: tuple[float, float], cell: float,
                 shape: tuple[int, int]):
        self.origin = origin
        self.cell = float(cell)
        self.shape = shape  # (nx, ny)
        n_cells = shape[0] * shape[1]
        if cell_items:
            arr = np.unique(np.asarray(cell_items, dtype=np.int64), axis=0)
            order = np.lexsort((arr[:, 1], arr[:, 0]))
            arr = arr[order]
            cells, items = arr[:, 0], arr[:, 1]
        else:
            cells = items = np.zeros(0, np.int64)
        counts = np.bincount(cells, minlength=n_cells)
        self.start = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
        self.items = items.astype(np.int64)
        ix, iy = np.meshgrid(np.arange(shape[0]), np.arange(shape[1]), indexing="ij")
        self._centres = np.stack([origin[0] + (ix.ravel() + 0.5) * cell,
                                  origin[1] + (iy.ravel() + 0.5) * cell], 1)

    def cell_of(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        ix = np.clip(((x - self.origin[0]) // self.cell).astype(np.int64), 0, self.shape[0] - 1)
        iy = np.clip(((y - self.origin[1]) // self.cell).astype(np.int64), 0, self.shape[1] - 1)
        return ix * self.shape[1] + iy

    def query_wedge(self, x: float, y: float, yaw: float, half_angle: float, radius: float) -> np.ndarray:
        """Sorted unique ids of items in cells that may intersect the view wedge.

        Only the ``(2 radius / cell)^2`` cells around the camera are examined, so the cost does
        not depend on the size of the city.
        """
        c = self.cell
        i0 = int(max(0, (x - radius - self.origin[0]) // c))
        i1 = int(min(self.shape[0] - 1, (x + radius - self.origin[0]) // c))
        j0 = int(max(0, (y - radius - self.origin[1]) // c))
        j1 = int(min(self.shape[1] - 1, (y + radius - self.origin[1]) // c))
        if i1 < i0 or j1 < j0:
            return np.zeros(0, np.int64)
        ii, jj = np.meshgrid(np.arange(i0, i1 + 1), np.arange(j0, j1 + 1), indexing="ij")
        cid = (ii * self.shape[1] + jj).ravel()
        cen = self._centres[cid]
        dx, dy = cen[:, 0] - x, cen[:, 1] - y
        dist = np.hypot(dx, dy)
        rad = c * 0.7072
        ang = np.abs((np.arctan2(dy, dx) - yaw + np.pi) % (2 * np.pi) - np.pi)
        slack = np.arcsin(np.clip(rad / np.maximum(dist, 1e-9), 0, 1))
        keep = (dist <= rad * 1.01) | ((ang <= half_angle + slack) & (dist - rad <= radius))
        cid = cid[keep]
        s, e = self.start[cid], self.start[cid + 1]
        cnt = e - s
        tot = int(cnt.sum())
        if tot == 0:
            return np.zeros(0, np.int64)
        offs = np.repeat(s - np.concatenate([[0], np.cumsum(cnt)[:-1]]), cnt) + np.arange(tot)
        return np.unique(self.items[offs])


def _split_length(length: float, lo: float, hi: float, rng: np.random.Generator) -> list[float]:
    """Split ``length`` into pieces in [lo, hi] (the last piece absorbs the remainder)."""
    out: list[float] = []
    rest = length
    while rest > hi:
        w = float(rng.uniform(lo, hi))
        if rest - w < lo:
            w = rest / 2 if rest / 2 >= lo else rest
        out.append(w)
        rest -= w
    if rest > 1e-6:
        if out and rest < lo * 0.5:
            out[-1] += rest
        else:
            out.append(rest)
    return out


class SyntheticCity:
    """A procedural street-level world; render images with :meth:`render`.

    Build with :meth:`generate` (deterministic from the seed and the config). Public data:
    ``xs``/``ys`` street centreline coordinates (m), ``regions`` (train/val/test districts),
    facade segment arrays (``seg_a``, ``seg_b``, ``seg_n``, ``seg_h``, ``seg_style``) and
    sprites (``spr_xy``, ``spr_kind``).
    """

    def __init__(self, cfg: Mapping[str, Any], _build: bool = True):
        self.cfg = dict(cfg)
        self.seed = int(cfg["seed"])
        rng = np.random.default_rng(np.random.SeedSequence([self.seed, 7001]))
        self.road_half = cfg["road_width"] / 2.0
        self.half_street = self.road_half + cfg["sidewalk_width"]
        self._layout(rng)
        if _build:
            self._facades(rng)
            self._sprites(rng)
            self._finish()

    def _finish(self) -> None:
        """Spatial indexes, sprite/noise textures and the night light map (after walls/sprites)."""
        self._indexes()
        trng = np.random.default_rng(np.random.SeedSequence([self.seed, 7002]))
        self.textures: dict[int, SpriteTexture] = {TREE: tree_texture(trng), LAMP: lamp_texture()}
        self.noise = _noise_texture(np.random.default_rng(np.random.SeedSequence([self.seed, 7003])))
        self._lightmap()
        self._renderer = None

    # ------------------------------------------------------------------ construction
    @classmethod
    def custom(cls, walls: np.ndarray, heights: np.ndarray | float = 10.0, colors: np.ndarray | None = None,
               sprites: list[tuple[float, float, int]] | None = None, preset: str = "tiny", seed: int = 0,
               **overrides: Any) -> "SyntheticCity":
        """A world whose only walls are ``walls`` (plain colour, no windows): for tests and debugging.

        ``walls`` is ``(K, 4)`` ``[x0, y0, x1, y1]``; a wall is seen from the *right* side of the
        direction ``(x0, y0) -> (x1, y1)`` (its outward normal). ``heights`` in metres,
        ``colors`` ``(K, 3)`` RGB in [0, 1]; ``sprites`` ``(x, y, kind)`` with kind 0 = tree,
        1 = lamp post. Ground and sky are those of ``preset``'s street layout.
        """
        cfg = make_config(preset, seed, overrides)
        self = cls(cfg, _build=False)
        walls = np.asarray(walls, dtype=np.float64).reshape(-1, 4)
        k = len(walls)
        heights = np.broadcast_to(np.asarray(heights, dtype=np.float64), (k,))
        colors = np.full((k, 3), 0.5) if colors is None else np.asarray(colors, dtype=np.float64).reshape(k, 3)
        rng = np.random.default_rng(0)
        recs = []
        for h, c in zip(heights, colors):
            r = st.hedge(rng)
            r.update(material=st.PLAIN, base=np.asarray(c, np.float32), alt=np.asarray(c, np.float32),
                     height=float(h), win_w=0.0)
            recs.append(r)
        self.seg_a, self.seg_b = walls[:, :2].copy(), walls[:, 2:].copy()
        self.seg_style = np.full(k, st.HEDGE_STYLE, np.int32)
        self.seg_hash = np.arange(k, dtype=np.uint32)
        self.seg_two_sided = np.zeros(k, bool)
        self.seg_block = np.zeros((k, 2), np.int32)
        self.fac = st.pack(recs) if k else st.pack([st.hedge(rng)])
        e = self.seg_b - self.seg_a
        self.seg_len = np.hypot(e[:, 0], e[:, 1])
        self.seg_n = np.stack([e[:, 1], -e[:, 0]], 1) / np.maximum(self.seg_len[:, None], 1e-12)
        self.seg_h = heights.astype(np.float64).copy()
        spr = list(sprites or [])
        self.spr_xy = np.array([(x, y) for x, y, _ in spr], dtype=np.float64).reshape(-1, 2)
        self.spr_kind = np.array([kd for _, _, kd in spr], dtype=np.int32)
        self._finish()
        return self

    @classmethod
    def generate(cls, seed: int = 0, preset: str = "small", config: Mapping[str, Any] | None = None,
                 **overrides: Any) -> "SyntheticCity":
        """City for ``preset`` (+ ``overrides``) and ``seed``; or from a full ``config`` dict."""
        if config is not None:
            cfg = dict(config)
            if overrides:
                cfg = make_config(cfg.get("preset", preset), cfg.get("seed", seed),
                                  {**{k: v for k, v in cfg.items() if k not in ("preset", "seed")}, **overrides})
        else:
            cfg = make_config(preset, seed, overrides)
        return cls(cfg)

    def _layout(self, rng: np.random.Generator) -> None:
        c = self.cfg
        kinds = ["buffer"]
        for s in SPLITS:
            kinds += [s] * int(c[f"{s}_cols"]) + ["buffer"]
        self.col_kind = kinds
        rows = ["sample"] * int(c["grid_rows"]) + ["buffer"]
        if not c["lakeside"]:
            rows = ["buffer"] + rows
        self.row_kind = rows
        street = 2 * self.half_street
        bw = rng.uniform(c["block_min"], c["block_max"], len(kinds))
        bh = rng.uniform(c["block_min"], c["block_max"], len(rows))
        self.xs = np.concatenate([[0.0], np.cumsum(bw + street)])
        self.ys = np.concatenate([[0.0], np.cumsum(bh + street)])
        self.lake_y = self.ys[0] - self.half_street if c["lakeside"] else -np.inf
        r0 = rows.index("sample")
        r1 = r0 + int(c["grid_rows"])
        self.regions: dict[str, Region] = {}
        for s in SPLITS:
            idx = [i for i, k in enumerate(kinds) if k == s]
            c0, c1 = idx[0], idx[-1] + 1
            self.regions[s] = Region(s, (c0, c1), (r0, r1), (float(self.xs[c0]), float(self.xs[c1])),
                                     (float(self.ys[r0]), float(self.ys[r1])))
        # block types
        nbx, nby = len(kinds), len(rows)
        self.block_type = np.zeros((nbx, nby), np.int8)
        for s in SPLITS:
            reg = self.regions[s]
            cells = [(i, j) for i in range(*reg.cols) for j in range(*reg.rows)]
            order = rng.permutation(len(cells))
            n_park = int(round(c["park_frac"] * len(cells)))
            if c["park_frac"] > 0 and n_park == 0 and len(cells) >= 2:
                n_park = 1
            n_rep = int(round(c["repeat_frac"] * len(cells)))
            for k in order[:n_park]:
                self.block_type[cells[k]] = PARK
            for k in order[n_park:n_park + n_rep]:
                self.block_type[cells[k]] = REPEAT
        self.bbox = (self.xs[0] - self.half_street, self.ys[0] - self.half_street,
                     self.xs[-1] + self.half_street, self.ys[-1] + self.half_street)

    def block_rect(self, i: int, j: int) -> tuple[float, float, float, float]:
        """Building-line rectangle (x0, y0, x1, y1) of block column ``i``, row ``j``."""
        h = self.half_street
        return self.xs[i] + h, self.ys[j] + h, self.xs[i + 1] - h, self.ys[j + 1] - h

    def _facades(self, rng: np.random.Generator) -> None:
        c = self.cfg
        n_styles = int(c["n_styles"])
        a_list, b_list, recs, style, hashes, two_sided, block_ids = [], [], [], [], [], [], []
        n_rep_blocks = int((self.block_type == REPEAT).sum())
        n_templates = max(1, n_rep_blocks // 2)
        templates = []
        for _ in range(n_templates):
            s = int(rng.integers(n_styles))
            templates.append((s, st.sample_facade(s, rng), int(rng.integers(2 ** 31)), float(rng.uniform(8, 14))))
        nbx, nby = self.block_type.shape
        for i in range(nbx):
            for j in range(nby):
                x0, y0, x1, y1 = self.block_rect(i, j)
                corners = [(x0, y0), (x1, y0), (x1, y1), (x0, y1)]
                btype = int(self.block_type[i, j])
                if btype == REPEAT:
                    tpl = templates[int(rng.integers(n_templates))]
                for side in range(4):
                    pa = np.array(corners[side])
                    pb = np.array(corners[(side + 1) % 4])
                    length = float(np.hypot(*(pb - pa)))
                    d = (pb - pa) / length
                    if btype == PARK:
                        gap = 4.0
                        rec = st.hedge(rng)
                        half = (length - gap) / 2
                        for s0, s1 in ((0.0, half), (half + gap, length)):
                            a_list.append(pa + d * s0)
                            b_list.append(pa + d * s1)
                            recs.append(rec)
                            style.append(st.HEDGE_STYLE)
                            hashes.append(int(rng.integers(2 ** 31)))
                            two_sided.append(True)
                            block_ids.append((i, j))
                        continue
                    if btype == REPEAT:
                        n = max(1, int(round(length / tpl[3])))
                        widths = [length / n] * n
                    else:
                        widths = _split_length(length, c["facade_min"], c["facade_max"], rng)
                        dominant = int(rng.integers(n_styles))
                    s0 = 0.0
                    for w in widths:
                        if btype == REPEAT:
                            sid, rec, hsh = tpl[0], tpl[1], tpl[2]
                        else:
                            sid = dominant if rng.random() < c["street_style_prob"] else int(rng.integers(n_styles))
                            rec, hsh = st.sample_facade(sid, rng), int(rng.integers(2 ** 31))
                        a_list.append(pa + d * s0)
                        b_list.append(pa + d * (s0 + w))
                        recs.append(rec)
                        style.append(sid)
                        hashes.append(hsh)
                        two_sided.append(False)
                        block_ids.append((i, j))
                        s0 += w
        self.seg_a = np.array(a_list, dtype=np.float64)
        self.seg_b = np.array(b_list, dtype=np.float64)
        self.seg_style = np.array(style, dtype=np.int32)
        self.seg_hash = np.array(hashes, dtype=np.uint32)
        self.seg_two_sided = np.array(two_sided, dtype=bool)
        self.seg_block = np.array(block_ids, dtype=np.int32).reshape(-1, 2)
        # landmarks: unique facades in each district (not in repeated blocks)
        for s in SPLITS:
            reg = self.regions[s]
            bi, bj = self.seg_block[:, 0], self.seg_block[:, 1]
            cand = np.flatnonzero((bi >= reg.cols[0]) & (bi < reg.cols[1]) & (bj >= reg.rows[0]) &
                                  (bj < reg.rows[1]) & (self.seg_style < len(st.STYLES)) &
                                  (self.block_type[bi, bj] == BUILDING) &
                                  (np.hypot(*(self.seg_b - self.seg_a).T) >= 10.0))
            k = min(int(c["n_landmarks"]), len(cand))
            for idx in rng.choice(cand, size=k, replace=False) if k else []:
                recs[idx] = st.sample_landmark(rng)
                self.seg_style[idx] = st.LANDMARK_STYLE
        self.fac = st.pack(recs)
        e = self.seg_b - self.seg_a
        self.seg_len = np.hypot(e[:, 0], e[:, 1])
        self.seg_n = np.stack([e[:, 1], -e[:, 0]], 1) / self.seg_len[:, None]
        self.seg_h = self.fac["height"].astype(np.float64)

    def _sprites(self, rng: np.random.Generator) -> None:
        c = self.cfg
        pts, kinds = [], []
        lat_tree = self.road_half + min(1.0, c["sidewalk_width"] * 0.4)
        lat_lamp = self.road_half + min(0.4, c["sidewalk_width"] * 0.15)
        for seg in self.street_segments():
            (x0, y0, x1, y1) = seg
            p0, p1 = np.array([x0, y0]), np.array([x1, y1])
            length = float(np.hypot(*(p1 - p0)))
            d = (p1 - p0) / length
            nrm = np.array([d[1], -d[0]])
            lakeside = abs(y0 - self.ys[0]) < 1e-6 and abs(y1 - self.ys[0]) < 1e-6 and c["lakeside"]
            trees = rng.random() < c["tree_street_frac"]
            margin = self.half_street + 3.0
            if length > 2 * margin:
                if trees or lakeside:
                    s = np.arange(margin, length - margin + 1e-6, c["tree_spacing"])
                    for side in (-1, 1):
                        if not trees and side == -1:
                            continue  # lake side only (nrm points south for a west->east street)
                        for si in s:
                            pts.append(p0 + d * si + side * nrm * lat_tree)
                            kinds.append(TREE)
                s = np.arange(margin, length - margin + 1e-6, c["lamp_spacing"])
                for k, si in enumerate(s):
                    side = 1 if k % 2 == 0 else -1
                    pts.append(p0 + d * si + side * nrm * lat_lamp)
                    kinds.append(LAMP)
        nbx, nby = self.block_type.shape
        for i in range(nbx):
            for j in range(nby):
                if self.block_type[i, j] != PARK:
                    continue
                x0, y0, x1, y1 = self.block_rect(i, j)
                gx = np.arange(x0 + 5.0, x1 - 4.0, 10.0)
                gy = np.arange(y0 + 5.0, y1 - 4.0, 10.0)
                for xx in gx:
                    for yy in gy:
                        pts.append(np.array([xx, yy]))
                        kinds.append(TREE)
        self.spr_xy = np.array(pts, dtype=np.float64).reshape(-1, 2)
        self.spr_kind = np.array(kinds, dtype=np.int32)

    def _indexes(self) -> None:
        cell = 24.0
        margin = self.cfg["view_distance"] + cell
        ox, oy = self.bbox[0] - margin, self.bbox[1] - margin
        nx = int(np.ceil((self.bbox[2] + margin - ox) / cell))
        ny = int(np.ceil((self.bbox[3] + margin - oy) / cell))
        pairs: list[tuple[int, int]] = []
        for k, (a, b) in enumerate(zip(self.seg_a, self.seg_b)):
            n = int(np.ceil(np.hypot(*(b - a)) / (cell / 4))) + 1
            t = np.linspace(0, 1, n + 1)
            p = a[None] + t[:, None] * (b - a)[None]
            ix = ((p[:, 0] - ox) // cell).astype(int)
            iy = ((p[:, 1] - oy) // cell).astype(int)
            for cid in set((ix * ny + iy).tolist()):
                pairs.append((cid, k))
        self.seg_grid = GridIndex(pairs, (ox, oy), cell, (nx, ny))
        ix = ((self.spr_xy[:, 0] - ox) // cell).astype(int)
        iy = ((self.spr_xy[:, 1] - oy) // cell).astype(int)
        self.spr_grid = GridIndex(list(zip((ix * ny + iy).tolist(), range(len(self.spr_xy)))), (ox, oy), cell, (nx, ny))

    def _lightmap(self) -> None:
        """Night street-lamp illumination on the ground (1 m raster, Gaussian pools)."""
        import cv2

        res = 1.0
        margin = self.cfg["view_distance"]
        ox, oy = self.bbox[0] - margin, self.bbox[1] - margin
        nx = int(np.ceil((self.bbox[2] + margin - ox) / res))
        ny = int(np.ceil((self.bbox[3] + margin - oy) / res))
        lm = np.zeros((ny, nx), np.float32)
        lamps = self.spr_xy[self.spr_kind == LAMP]
        ix = np.clip(((lamps[:, 0] - ox) / res).astype(int), 0, nx - 1)
        iy = np.clip(((lamps[:, 1] - oy) / res).astype(int), 0, ny - 1)
        np.add.at(lm, (iy, ix), 1.0)
        sigma = 5.0 / res
        lm = cv2.GaussianBlur(lm, (0, 0), sigma) * (2 * np.pi * sigma * sigma)
        self.lightmap = np.clip(lm, 0, 1.5)
        self.lightmap_origin = (ox, oy, res)

    # ------------------------------------------------------------------ queries
    def street_segments(self, region: str | None = None) -> np.ndarray:
        """Street centreline pieces between neighbouring intersections, ``(K, 4)`` [x0, y0, x1, y1].

        ``region`` (train/val/test) restricts to the streets of that district; ``None`` = all.
        """
        if region is None:
            ci, rj = (0, len(self.xs) - 1), (0, len(self.ys) - 1)
        else:
            reg = self.regions[region]
            ci, rj = reg.cols, reg.rows
        out = []
        for k in range(rj[0], rj[1] + 1):
            for i in range(ci[0], ci[1]):
                out.append((self.xs[i], self.ys[k], self.xs[i + 1], self.ys[k]))
        for i in range(ci[0], ci[1] + 1):
            for k in range(rj[0], rj[1]):
                out.append((self.xs[i], self.ys[k], self.xs[i], self.ys[k + 1]))
        return np.array(out, dtype=np.float64).reshape(-1, 4)

    def intersections(self, region: str | None = None) -> np.ndarray:
        """Street intersection centres ``(K, 2)`` (of one district or all)."""
        if region is None:
            xs, ys = self.xs, self.ys
        else:
            reg = self.regions[region]
            xs = self.xs[reg.cols[0]:reg.cols[1] + 1]
            ys = self.ys[reg.rows[0]:reg.rows[1] + 1]
        gx, gy = np.meshgrid(xs, ys, indexing="ij")
        return np.stack([gx.ravel(), gy.ravel()], 1)

    def street_graph(self, region: str | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Street network for route planning: ``(nodes (K, 2) intersections, edges (E, 2) node ids)``.

        Edges join neighbouring intersections along a street centreline (straight, walkable).
        """
        if region is None:
            ci, rj = (0, len(self.xs) - 1), (0, len(self.ys) - 1)
        else:
            reg = self.regions[region]
            ci, rj = reg.cols, reg.rows
        nx, ny = ci[1] - ci[0] + 1, rj[1] - rj[0] + 1
        gx, gy = np.meshgrid(self.xs[ci[0]:ci[1] + 1], self.ys[rj[0]:rj[1] + 1], indexing="ij")
        nodes = np.stack([gx.ravel(), gy.ravel()], 1)
        nid = np.arange(nx * ny).reshape(nx, ny)
        edges = np.concatenate([np.stack([nid[:-1].ravel(), nid[1:].ravel()], 1),
                                np.stack([nid[:, :-1].ravel(), nid[:, 1:].ravel()], 1)])
        return nodes, edges

    def street_points(self, spacing: float, region: str | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Points every ``spacing`` m along street centrelines, and the street heading there.

        Returns ``(xy (N, 2), heading (N,))``; heading is 0 (east) or pi/2 (north), math
        convention. Points closer than ``spacing / 2`` to an earlier point (at intersections)
        are dropped. Deterministic order.
        """
        if spacing <= 0:
            raise ValueError("spacing must be > 0")
        if region is None:
            x0, x1 = self.xs[0], self.xs[-1]
            y0, y1 = self.ys[0], self.ys[-1]
            xs, ys = self.xs, self.ys
        else:
            reg = self.regions[region]
            (x0, x1), (y0, y1) = reg.x_range, reg.y_range
            xs = self.xs[reg.cols[0]:reg.cols[1] + 1]
            ys = self.ys[reg.rows[0]:reg.rows[1] + 1]
        pts, head = [], []
        sx = np.arange(x0, x1 + 1e-6, spacing)
        for y in ys:
            pts += [(x, y) for x in sx]
            head += [0.0] * len(sx)
        sy = np.arange(y0, y1 + 1e-6, spacing)
        for x in xs:
            pts += [(x, y) for y in sy]
            head += [np.pi / 2] * len(sy)
        pts_a = np.array(pts, dtype=np.float64)
        keep: list[int] = []
        from scipy.spatial import cKDTree

        tree = cKDTree(pts_a)
        dropped = np.zeros(len(pts_a), bool)
        for i in range(len(pts_a)):
            if dropped[i]:
                continue
            keep.append(i)
            for j in tree.query_ball_point(pts_a[i], spacing / 2 - 1e-6):
                if j > i:
                    dropped[j] = True
        keep_a = np.array(keep, dtype=np.int64)
        return pts_a[keep_a], np.array(head, dtype=np.float64)[keep_a]

    def region_of(self, xy: np.ndarray) -> np.ndarray:
        """District name per point (``''`` outside every district's street extent)."""
        xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
        out = np.full(len(xy), "", dtype=object)
        for s, reg in self.regions.items():
            m = ((xy[:, 0] >= reg.x_range[0] - 1e-6) & (xy[:, 0] <= reg.x_range[1] + 1e-6) &
                 (xy[:, 1] >= reg.y_range[0] - 1e-6) & (xy[:, 1] <= reg.y_range[1] + 1e-6))
            out[m] = s
        return out

    def distance_to_street(self, xy: np.ndarray) -> np.ndarray:
        """Distance (m) from each point to the nearest street centreline (inside the grid)."""
        xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
        dx = np.min(np.abs(xy[:, :1] - self.xs[None]), 1)
        dy = np.min(np.abs(xy[:, 1:] - self.ys[None]), 1)
        return np.minimum(dx, dy)

    @staticmethod
    def to_utm(xy: np.ndarray) -> np.ndarray:
        """Local (east, north) metres -> UTM-like (easting, northing) = xy + UTM_OFFSET."""
        return np.asarray(xy, dtype=np.float64) + np.asarray(UTM_OFFSET)

    @staticmethod
    def from_utm(en: np.ndarray) -> np.ndarray:
        return np.asarray(en, dtype=np.float64) - np.asarray(UTM_OFFSET)

    # ------------------------------------------------------------------ rendering
    def render(self, pose: Pose, condition: str = "day", width: int | None = None, height: int | None = None,
               fov_deg: float | None = None, *, eye_height: float | None = None, effects=None,
               extra_sprites=None, seed: int = 0) -> np.ndarray:
        """Render the view from ``pose`` as an ``(height, width, 3)`` uint8 RGB image.

        Parameters
        ----------
        pose : Pose
            ``x`` east / ``y`` north (m), ``yaw`` rad CCW from east, ``pitch`` rad (+ = up).
        condition : {'day', 'sunset', 'night'}
        width, height, fov_deg, eye_height
            Defaults from the city config (``image_width`` ... ``eye_height`` = 1.6 m).
            ``fov_deg`` is the horizontal field of view; pixels are square.
        effects : Effects, optional
            Photometric jitter (exposure, white balance, blur, sensor noise); ``None`` applies
            only the condition's default sensor noise.
        extra_sprites : list[Sprite], optional
            Per-image billboards such as pedestrians (see ``effects.sample_pedestrians``).
        seed : int
            Seed of the sensor noise (images are deterministic given all arguments).
        """
        c = self.cfg
        return self.renderer().render(
            pose, condition,
            int(width or c["image_width"]), int(height or c["image_height"]),
            float(fov_deg or c["fov_deg"]), float(c["eye_height"] if eye_height is None else eye_height),
            effects=effects, extra_sprites=extra_sprites, seed=seed)

    def renderer(self):
        """The (lazily built, cached) :class:`~src.data.synthetic.render.Renderer` of this city."""
        if self._renderer is None:
            from .render import Renderer

            self._renderer = Renderer(self)
        return self._renderer

    def __getstate__(self):
        d = self.__dict__.copy()
        d["_renderer"] = None
        return d


def _noise_texture(rng: np.random.Generator, size: int = 256) -> np.ndarray:
    """Tileable smooth value noise in [0, 1], (size, size) float32."""
    import cv2

    out = np.zeros((size, size), np.float32)
    for octave, amp in ((4, 0.5), (2, 0.3), (1, 0.2)):
        n = rng.random((size // octave, size // octave)).astype(np.float32)
        up = cv2.resize(np.tile(n, (3, 3)), (size * 3, size * 3), interpolation=cv2.INTER_CUBIC)
        out += amp * up[size:2 * size, size:2 * size]
    out -= out.min()
    out /= max(out.max(), 1e-6)
    return out
