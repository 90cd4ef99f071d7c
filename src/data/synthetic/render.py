"""Vectorised ray-casting renderer of the synthetic city (numpy only).

Camera model (exact pinhole, square pixels, no roll)
----------------------------------------------------
``f = (W / 2) / tan(fov / 2)``; pixel ``(row v, column u)`` has its centre at continuous image
coordinates ``(u + 0.5, v + 0.5)`` and the principal point is ``(W / 2, H / 2)``. The camera
looks along ``forward = (cos p cos y, cos p sin y, sin p)`` (yaw ``y`` CCW from east, pitch
``p`` up); image right is ``(sin y, -cos y, 0)``. Hence a point at horizontal distance ``d``
straight ahead and height ``z`` appears at row ``H/2 - f (z - eye) / d`` for ``p = 0``, and
the horizon is the row ``H/2 + f tan p`` (looking up moves the horizon down). Increasing the
yaw (turning left) moves scene content to the right in the image.

Algorithm
---------
Walls are vertical segments on flat ground, so a pixel ray is described by its azimuth and
the tangent of its elevation. Rays are cast in 2-D for one azimuth per image column (or, with
pitch, a table of 2 W azimuths; each pixel then intersects its own exact ray with the segment
found for the nearest table azimuth). The two nearest front-facing walls per azimuth are kept:
a pixel shows the first wall if its ray height at that wall is within the wall height, the
second wall if it passes above the first, else sky; rays reaching the ground earlier show the
ground. Candidate walls come from a uniform grid restricted to the view wedge and
``view_distance``, so the cost does not grow with the size of the city. Trees, lamp posts and
pedestrians are camera-facing billboards, depth-tested against the walls and ground.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .effects import LIGHTING, Effects, finish
from .shading import FacadeTables, shade_facades, shade_ground
from .sprites import Sprite


@dataclass
class _Geometry:
    W: int
    H: int
    f: float
    exact: bool          # pitch == 0: one table azimuth per column, exact
    rel_tab: np.ndarray  # (S,) azimuth of table rays relative to yaw (rad, CCW)
    idx: np.ndarray      # (N,) table index of each pixel (row-major)
    tan_e: np.ndarray    # (N,) tangent of the elevation of each pixel ray
    cos_r: np.ndarray    # (N,) cos/sin of each pixel's azimuth relative to yaw
    sin_r: np.ndarray
    half_angle: float    # max |relative azimuth| (for culling)
    sky_t: np.ndarray    # (N,) 0 at the horizon .. 1 high up
    cos_p: float
    sin_p: float


def camera_geometry(W: int, H: int, fov_deg: float, pitch: float) -> _Geometry:
    """Per-pixel ray directions of the pinhole camera (see module docstring)."""
    f = (W / 2.0) / np.tan(np.deg2rad(fov_deg) / 2.0)
    a = (np.arange(W) + 0.5 - W / 2.0) / f          # right
    b = (np.arange(H) + 0.5 - H / 2.0) / f          # down
    cp, sp = np.cos(pitch), np.sin(pitch)
    c = cp + b * sp                                  # horizontal forward component (per row)
    A = np.broadcast_to(a[None, :], (H, W))
    C = np.broadcast_to(c[:, None], (H, W))
    hn = np.hypot(A, C)
    rel = np.arctan2(-A, C)
    dz = (sp - b * cp)[:, None]
    tan_e = dz / hn
    tan_e = np.where(np.abs(tan_e) < 1e-9, np.where(tan_e < 0, -1e-9, 1e-9), tan_e)
    exact = abs(pitch) < 1e-12
    if exact:
        rel_tab = rel[0].copy()
        idx = np.broadcast_to(np.arange(W)[None, :], (H, W)).ravel().copy()
    else:
        S = 2 * W
        lo, hi = float(rel.min()), float(rel.max())
        rel_tab = np.linspace(lo, hi, S)
        step = (hi - lo) / (S - 1) if S > 1 else 1.0
        idx = np.clip(np.rint((rel - lo) / step), 0, S - 1).astype(np.int64).ravel()
    elev = np.arctan(tan_e)
    sky_t = np.clip(elev / (np.pi / 3), 0, 1) ** 0.7
    return _Geometry(W, H, float(f), exact, rel_tab, idx, tan_e.ravel().astype(np.float32),
                     (C / hn).ravel().astype(np.float32), (-A / hn).ravel().astype(np.float32),
                     float(np.abs(rel).max()), sky_t.ravel().astype(np.float32), float(cp), float(sp))


class Renderer:
    """Renders views of a :class:`~src.data.synthetic.city.SyntheticCity`."""

    def __init__(self, city):
        self.city = city
        self._geo: dict[tuple, _Geometry] = {}
        e = city.seg_b - city.seg_a
        self.seg_e = e
        n = len(city.seg_a)
        self.h_ext = np.append(city.seg_h, -1.0).astype(np.float32)  # sentinel n: no wall
        self.sentinel = n
        self.tables = FacadeTables(city)
        self._noise_bank: np.ndarray | None = None

    def geometry(self, W: int, H: int, fov_deg: float, pitch: float) -> _Geometry:
        key = (W, H, round(fov_deg, 9), round(pitch, 12))
        g = self._geo.get(key)
        if g is None:
            if len(self._geo) > 64:
                self._geo.clear()
            g = self._geo[key] = camera_geometry(W, H, fov_deg, pitch)
        return g

    # ------------------------------------------------------------------ ray casting
    def _cast(self, x: float, y: float, dxt: np.ndarray, dyt: np.ndarray, half_angle: float, yaw: float):
        """Two nearest front-facing walls along each table ray: (seg, t, u) x 2 of shape (S,)."""
        city = self.city
        R = float(city.cfg["view_distance"])
        S = len(dxt)
        cand = city.seg_grid.query_wedge(x, y, yaw, half_angle + 0.02, R)
        if len(cand):
            a = city.seg_a[cand]
            nrm = city.seg_n[cand]
            front = ((x - a[:, 0]) * nrm[:, 0] + (y - a[:, 1]) * nrm[:, 1] > 1e-9) | city.seg_two_sided[cand]
            cand = cand[front]
        out_seg = np.full((2, S), self.sentinel, np.int64)
        out_t = np.full((2, S), np.inf)
        out_u = np.zeros((2, S))
        if len(cand) == 0:
            return out_seg, out_t, out_u
        a = city.seg_a[cand]
        e = self.seg_e[cand]
        wx, wy = a[:, 0] - x, a[:, 1] - y
        ex, ey = e[:, 0], e[:, 1]
        with np.errstate(divide="ignore", invalid="ignore"):
            den = dxt[:, None] * ey[None, :] - dyt[:, None] * ex[None, :]
            inv = 1.0 / den
            t = (wx * ey - wy * ex)[None, :] * inv
            u = (wx[None, :] * dyt[:, None] - wy[None, :] * dxt[:, None]) * inv
            valid = (t > 1e-3) & (t < R) & (u >= 0.0) & (u <= 1.0)
        t = np.where(valid, t, np.inf)
        rows = np.arange(S)
        for layer in range(2):
            k = np.argmin(t, axis=1)
            tk = t[rows, k]
            hit = np.isfinite(tk)
            out_seg[layer] = np.where(hit, cand[k], self.sentinel)
            out_t[layer] = tk
            out_u[layer] = np.where(hit, u[rows, k], 0.0)
            if layer == 0:
                t[rows, k] = np.inf
        return out_seg, out_t, out_u

    def _exact(self, seg: np.ndarray, t_tab: np.ndarray, u_tab: np.ndarray, x: float, y: float,
               dxp: np.ndarray, dyp: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Exact hit distance/parameter of each pixel's own ray with the wall ``seg``."""
        city = self.city
        t_out, u_out = t_tab.copy(), u_tab.copy()
        ok = np.flatnonzero(seg != self.sentinel)
        if len(ok) == 0:
            return t_out, u_out
        s = seg[ok]
        a = city.seg_a[s]
        e = self.seg_e[s]
        wx, wy = a[:, 0] - x, a[:, 1] - y
        dx, dy = dxp[ok], dyp[ok]
        with np.errstate(divide="ignore", invalid="ignore"):
            den = dx * e[:, 1] - dy * e[:, 0]
            t = (wx * e[:, 1] - wy * e[:, 0]) / den
            u = (wx * dy - wy * dx) / den
        good = np.isfinite(t) & (t > 1e-3)
        t_out[ok] = np.where(good, t, t_out[ok])
        u_out[ok] = np.where(good, np.clip(u, 0.0, 1.0), u_out[ok])
        return t_out, u_out

    # ------------------------------------------------------------------ main
    def render(self, pose, condition: str, W: int, H: int, fov_deg: float, eye: float,
               effects: Effects | None = None, extra_sprites: list[Sprite] | None = None,
               seed: int = 0) -> np.ndarray:
        if condition not in LIGHTING:
            raise ValueError(f"unknown condition {condition!r} (choose from {sorted(LIGHTING)})")
        img = self.render_linear(pose, condition, W, H, fov_deg, eye, extra_sprites)
        if LIGHTING[condition].gain != 1.0:
            img *= np.float32(LIGHTING[condition].gain)
        noise = float(self.city.cfg["noise"][condition])
        return finish(img, effects, noise, seed, self.noise_bank())

    def noise_bank(self) -> np.ndarray:
        if self._noise_bank is None:
            rng = np.random.default_rng(np.random.SeedSequence([12345, 99]))
            self._noise_bank = rng.standard_normal(1 << 21, dtype=np.float32)
        return self._noise_bank

    def render_linear(self, pose, condition: str, W: int, H: int, fov_deg: float, eye: float,
                      extra_sprites: list[Sprite] | None = None) -> np.ndarray:
        """Noise-free float image, channel-first ``(3, H, W)`` in [0, ~1]."""
        city = self.city
        cfg = city.cfg
        light = LIGHTING[condition]
        G = self.geometry(W, H, fov_deg, float(pose.pitch))
        x, y, yaw = float(pose.x), float(pose.y), float(pose.yaw)
        R = float(cfg["view_distance"])
        cy_, sy_ = np.cos(yaw), np.sin(yaw)
        ct, st_ = np.cos(G.rel_tab), np.sin(G.rel_tab)
        dxt, dyt = cy_ * ct - sy_ * st_, sy_ * ct + cy_ * st_
        seg, t_tab, u_tab = self._cast(x, y, dxt, dyt, G.half_angle, yaw)
        t_tab = t_tab.astype(np.float32)
        u_tab = u_tab.astype(np.float32)

        N = W * H
        idx, tan_e = G.idx, G.tan_e
        out = np.empty((3, N), np.float32)
        depth = np.full(N, np.inf, np.float32)
        if not G.exact:
            dxp_all = (cy_ * G.cos_r - sy_ * G.sin_r).astype(np.float32)
            dyp_all = (sy_ * G.cos_r + cy_ * G.sin_r).astype(np.float32)

        # layer 1: nearest wall along each pixel's azimuth
        s1 = seg[0].take(idx)
        if G.exact:
            t1 = t_tab[0].take(idx)
            u1 = u_tab[0].take(idx)
        else:
            t1, u1 = self._exact(s1, t_tab[0].take(idx), u_tab[0].take(idx), x, y, dxp_all, dyp_all)
        z1 = eye + t1 * tan_e
        ground = z1 < 0
        wall1 = ~ground & (z1 <= self.h_ext.take(s1))
        rest = np.flatnonzero(~(ground | wall1))
        # layer 2: rays passing above the first wall
        ir = idx[rest]
        s2 = seg[1].take(ir)
        if G.exact:
            t2 = t_tab[1].take(ir)
            u2 = u_tab[1].take(ir)
        else:
            t2, u2 = self._exact(s2, t_tab[1].take(ir), u_tab[1].take(ir), x, y, dxp_all[rest], dyp_all[rest])
        z2 = eye + t2 * tan_e[rest]
        g2 = z2 < 0          # passed above a low wall (hedge) and reached the ground
        w2 = ~g2 & (z2 <= self.h_ext.take(s2))
        iw1 = np.flatnonzero(wall1)
        iw = np.concatenate([iw1, rest[w2]])
        isky = rest[~(w2 | g2)]

        # ---- walls
        if len(iw):
            fid = np.concatenate([s1[iw1], s2[w2]])
            tw = np.concatenate([t1[iw1], t2[w2]])
            uw = np.concatenate([u1[iw1], u2[w2]])
            zw = np.concatenate([z1[iw1], z2[w2]])
            foot = tw * np.float32(1.0 / G.f)
            um = uw * self.tables.length.take(fid)
            lit = cfg["night_lit_windows"] * light.lit_windows
            alb, emit = shade_facades(city, self.tables, fid, um, zw, foot, lit)
            nx, ny = city.seg_n[:, 0].take(fid), city.seg_n[:, 1].take(fid)
            ce = max(np.cos(light.sun_elevation), 0.0)
            lam = np.clip(nx * np.cos(light.sun_azimuth) + ny * np.sin(light.sun_azimuth), 0, None).astype(np.float32)
            lam *= np.float32(ce)
            lamp_on = any(light.lamp)
            if lamp_on:
                px = city.seg_a[:, 0].take(fid) + uw * self.seg_e[:, 0].take(fid) + nx * 1.5
                py = city.seg_a[:, 1].take(fid) + uw * self.seg_e[:, 1].take(fid) + ny * 1.5
                lm = self._lightmap(px, py) * np.exp(zw * np.float32(-1 / 7.0))
            for c in range(3):
                lg = light.ambient[c] + lam * np.float32(light.sun[c])
                if lamp_on:
                    lg = lg + lm * np.float32(light.lamp[c])
                v = alb[c] * lg
                if emit is not None:
                    v += emit[c]
                out[c, iw] = v
            depth[iw] = tw

        # ---- ground
        ig = np.concatenate([np.flatnonzero(ground), rest[g2]])
        if len(ig):
            tg = -eye / tan_e[ig]
            tgc = np.minimum(tg, np.float32(R))
            if G.exact:
                cr, sr = G.cos_r[ig], G.sin_r[ig]
                dxg = cy_ * cr - sy_ * sr
                dyg = sy_ * cr + cy_ * sr
            else:
                dxg, dyg = dxp_all[ig], dyp_all[ig]
            gx = x + tgc * dxg
            gy = y + tgc * dyg
            alb, water = shade_ground(city, gx, gy, tgc * np.float32(1.0 / G.f))
            lamp_on = any(light.lamp)
            if lamp_on:
                lm = self._lightmap(gx, gy)
            se = max(np.sin(light.sun_elevation), 0.0)
            wsel = np.flatnonzero(water) if np.any(water) else None
            for c in range(3):
                lg = light.ambient[c] + light.sun[c] * se
                v = alb[c] * np.float32(lg)
                if lamp_on:
                    v += alb[c] * lm * np.float32(light.lamp[c])
                if wsel is not None:
                    v[wsel] = v[wsel] * 0.6 + np.float32(light.sky_horizon[c] * 0.55)
                out[c, ig] = v
            depth[ig] = tg

        # ---- sky
        if len(isky):
            s = G.sky_t[isky]
            glow = None
            if any(light.glow):
                cr, sr = G.cos_r[isky], G.sin_r[isky]
                az = np.arctan2(sy_ * cr + cy_ * sr, cy_ * cr - sy_ * sr)
                da = np.abs((az - light.sun_azimuth + np.pi) % (2 * np.pi) - np.pi).astype(np.float32)
                glow = np.exp(-(da * np.float32(1 / 0.35)) ** 2) * np.exp(-s * 4)
            for c in range(3):
                v = np.float32(light.sky_horizon[c]) + np.float32(light.sky_top[c] - light.sky_horizon[c]) * s
                if glow is not None:
                    v += glow * np.float32(light.glow[c])
                out[c, isky] = v

        img = out.reshape(3, H, W)
        dep = depth.reshape(H, W)
        self._sprites(img, dep, G, x, y, yaw, eye, light, extra_sprites or [])

        # ---- fog (distance haze), reaching the fog colour at view_distance
        d = depth
        with np.errstate(invalid="ignore"):
            ff = 1.0 - np.exp(d * np.float32(-1.0 / light.fog_distance))
            ff = np.maximum(ff, np.clip((d - 0.7 * R) * np.float32(1 / (0.3 * R)), 0, 1))
        ff[~np.isfinite(d)] = 0.0
        for c in range(3):
            out[c] += (np.float32(light.fog[c]) - out[c]) * ff
        return img

    def _lightmap(self, px: np.ndarray, py: np.ndarray) -> np.ndarray:
        city = self.city
        ox, oy, res = city.lightmap_origin
        lm = city.lightmap
        ix = np.clip(((px - ox) * (1.0 / res)).astype(np.int64), 0, lm.shape[1] - 1)
        iy = np.clip(((py - oy) * (1.0 / res)).astype(np.int64), 0, lm.shape[0] - 1)
        return lm[iy, ix]

    def _sprites(self, img, dep, G: _Geometry, x, y, yaw, eye, light, extra: list[Sprite]) -> None:
        """Depth-tested billboards, far to near; ``img`` is ``(3, H, W)``, ``dep`` ``(H, W)``."""
        city = self.city
        W, H, f = G.W, G.H, G.f
        R = min(float(city.cfg["view_distance"]), 120.0)
        ids = city.spr_grid.query_wedge(x, y, yaw, G.half_angle + 0.1, R)
        sx = np.concatenate([city.spr_xy[ids, 0], [s.x for s in extra]])
        sy = np.concatenate([city.spr_xy[ids, 1], [s.y for s in extra]])
        texs = [city.textures[int(k)] for k in city.spr_kind[ids]] + [s.texture for s in extra]
        if not texs:
            return
        hw = np.array([t.width / 2 for t in texs])
        ht = np.array([t.height for t in texs])
        vx, vy = sx - x, sy - y
        dist = np.hypot(vx, vy)
        ang = np.abs((np.arctan2(vy, vx) - yaw + np.pi) % (2 * np.pi) - np.pi)
        keep = (dist > 0.4) & (dist <= R) & (ang <= G.half_angle + np.arctan2(hw, np.maximum(dist, 1e-6)) + 0.02)
        if not np.any(keep):
            return
        # project the billboard corners (vectorised over sprites)
        cy_, sy_ = np.cos(yaw), np.sin(yaw)
        cp, sp = G.cos_p, G.sin_p
        nx, ny = vx / np.maximum(dist, 1e-9), vy / np.maximum(dist, 1e-9)
        mx, my = ny, -nx
        sgn = np.array([-1.0, 1.0, -1.0, 1.0])
        czs = np.array([0.0, 0.0, 1.0, 1.0])
        cx = vx[:, None] + sgn[None] * (mx * hw)[:, None]
        cyy = vy[:, None] + sgn[None] * (my * hw)[:, None]
        cz = czs[None] * ht[:, None] - eye
        zc = cx * (cp * cy_) + cyy * (cp * sy_) + cz * sp
        xc = cx * sy_ - cyy * cy_
        yc = cx * (sp * cy_) + cyy * (sp * sy_) - cz * cp
        front = np.all(zc > 0.05, axis=1)
        with np.errstate(divide="ignore", invalid="ignore"):
            uu = W / 2 + f * xc / zc
            vv = H / 2 + f * yc / zc
        c0 = np.where(front, np.floor(uu.min(1)), 0).clip(0, W).astype(int)
        c1 = np.where(front, np.ceil(uu.max(1)) + 1, W).clip(0, W).astype(int)
        r0 = np.where(front, np.floor(vv.min(1)), 0).clip(0, H).astype(int)
        r1 = np.where(front, np.ceil(vv.max(1)) + 1, H).clip(0, H).astype(int)
        big = ~front | (uu.max(1) - uu.min(1) >= 0.7) | (vv.max(1) - vv.min(1) >= 2.0)
        keep &= np.any(zc > 0.05, axis=1) & big & (c1 > c0) & (r1 > r0)
        order = [k for k in np.argsort(-dist, kind="stable") if keep[k]]
        if not order:
            return
        cos_r = G.cos_r.reshape(H, W)
        sin_r = G.sin_r.reshape(H, W)
        tan_e = G.tan_e.reshape(H, W)
        lamp_on = any(light.lamp)
        base_l = np.asarray(light.ambient, np.float32) + np.asarray(light.sun, np.float32) * np.float32(0.5)
        lamp = np.asarray(light.lamp, np.float32)
        if lamp_on:
            lms = self._lightmap(sx, sy)
        for k in order:
            a0, a1, b0, b1 = c0[k], c1[k], r0[k], r1[k]
            sub_d = dep[b0:b1, a0:a1]
            dk = dist[k]
            if sub_d.max() <= dk * 0.98:
                continue  # entirely behind walls
            tex = texs[k]
            cr, sr, te = cos_r[b0:b1, a0:a1], sin_r[b0:b1, a0:a1], tan_e[b0:b1, a0:a1]
            # pixel ray . (n, m) in the camera-relative frame
            ca, sa = np.cos(np.arctan2(ny[k], nx[k]) - yaw), np.sin(np.arctan2(ny[k], nx[k]) - yaw)
            dn = cr * ca + sr * sa
            dm = cr * sa - sr * ca
            th_px, tw_px = tex.alpha.shape
            with np.errstate(divide="ignore", invalid="ignore"):
                th = np.float32(dk) / dn
                fu = (th * dm * np.float32(1.0 / tex.width) + 0.5) * tw_px
                fv = (1.0 - (eye + th * te) * np.float32(1.0 / tex.height)) * th_px
            inside = (dn > 0.05) & (fu >= 0) & (fu < tw_px) & (fv >= 0) & (fv < th_px) & (th < sub_d)
            if not np.any(inside):
                continue
            rr, cc = np.nonzero(inside)
            tu = fu[rr, cc].astype(np.int64)
            tv = fv[rr, cc].astype(np.int64)
            a = tex.alpha[tv, tu]
            if not np.any(a):
                continue
            rr, cc, tu, tv = rr[a], cc[a], tu[a], tv[a]
            lg = base_l + (lamp * np.float32(lms[k] * 0.8) if lamp_on else 0)
            rgb = tex.rgb[tv, tu]
            if lamp_on and tex.emissive.any():
                em = tex.emissive[tv, tu]
            else:
                em = None
            for c in range(3):
                v = rgb[:, c] * lg[c]
                if em is not None:
                    v[em] = lamp[c] * 1.2 + 0.1
                img[c, b0 + rr, a0 + cc] = v
            sub_d[rr, cc] = th[rr, cc]
