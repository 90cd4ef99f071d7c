"""Per-pixel procedural shading of facades and the ground (vectorised numpy, channel-first).

Facade patterns are evaluated from each facade's parameter record (see ``styles.py``) at the
hit point ``(u, z)``: ``u`` metres along the wall from its start, ``z`` metres above ground.
Each pixel gets a *layer* (material, window frame, glass, sign, door ...) whose colour comes
from a per-facade palette, times a brightness factor. Fine details fade to their mean colour
when a pixel covers more than the detail size (cheap anti-aliasing by level of detail), so
distant facades do not shimmer. Colours are ``(3, n)`` float32 arrays (channel-first: fast).
"""
from __future__ import annotations

import numpy as np

from . import styles as st

_M1, _M2, _M3 = np.uint32(0x9E3779B1), np.uint32(0x85EBCA77), np.uint32(0xC2B2AE3D)

# facade palette layers
(MAT, FRAME, GLASS, CURTAIN, SHUTTER, BALCONY, SIGN, GLYPH, SHOPGLASS, DOOR, PLINTH, CORNICE,
 VSIGN, VGLYPH, MEAN, SIGNMEAN) = range(16)
N_LAYERS = 16
_EMISSIVE_LAYERS = (SIGN, GLYPH, VSIGN, VGLYPH, SIGNMEAN)


def hash_u32(a, b=0, c=0) -> np.ndarray:
    """Integer hash of up to three integer(-valued) arrays -> uint32 (deterministic)."""
    a = np.asarray(a).astype(np.int64).astype(np.uint32)
    b = np.asarray(b).astype(np.int64).astype(np.uint32)
    c = np.asarray(c).astype(np.int64).astype(np.uint32)
    h = (a * _M1) ^ (b * _M2) ^ (c * _M3)
    h ^= h >> np.uint32(15)
    h *= np.uint32(0x2C1B3C6D)
    h ^= h >> np.uint32(12)
    h *= np.uint32(0x297A2D39)
    h ^= h >> np.uint32(15)
    return h


def hash01(a, b=0, c=0) -> np.ndarray:
    """Hash -> float32 uniform in [0, 1)."""
    return (hash_u32(a, b, c) >> np.uint32(8)).astype(np.float32) * np.float32(1.0 / (1 << 24))


def _fade(foot: np.ndarray, size: float) -> np.ndarray:
    """1 where a pixel is much smaller than ``size`` metres, 0 where it is as large."""
    return np.clip(2.0 - foot * np.float32(2.0 / size), 0.0, 1.0)


def _frac(x: np.ndarray) -> np.ndarray:
    return x - np.floor(x)


def _mod(x: np.ndarray, m) -> np.ndarray:
    """Floored modulo (much faster than ``%`` on float arrays)."""
    return x - np.floor(x / m) * m


def _noise(tex: np.ndarray, u: np.ndarray, v: np.ndarray, scale: float) -> np.ndarray:
    n = tex.shape[0]
    s = np.float32(1.0 / scale)
    iu = (np.floor(u * s).astype(np.int64)) & (n - 1)
    iv = (np.floor(v * s).astype(np.int64)) & (n - 1)
    return tex[iv, iu]


class FacadeTables:
    """Per-facade parameter arrays (float32) and the flattened colour palette ``(3, n*L)``."""

    def __init__(self, city):
        F = city.fac
        self.s = {k: np.ascontiguousarray(F[k], dtype=np.float32) for k in st.SCALAR_KEYS}
        self.s["material"] = F["material"].astype(np.int64)
        self.s["gf_mode"] = F["gf_mode"].astype(np.int64)
        self.length = city.seg_len.astype(np.float32)
        self.hash = city.seg_hash.astype(np.uint32)
        self.base = np.ascontiguousarray(F["base"].T)
        self.alt = np.ascontiguousarray(F["alt"].T)
        n = len(self.length)
        pal = np.zeros((n, N_LAYERS, 3), np.float32)
        cov = np.clip(F["win_w"] * F["win_h"], 0, 1)[:, None]
        pal[:, FRAME] = F["frame"]
        pal[:, GLASS] = F["glass"]
        pal[:, CURTAIN] = F["glass"] * 0.5 + 0.4 * F["base"] + 0.1
        pal[:, SHUTTER] = F["shutter_col"]
        pal[:, BALCONY] = F["balcony_col"]
        pal[:, SIGN] = F["sign_col"]
        pal[:, GLYPH] = F["glyph_col"]
        pal[:, SHOPGLASS] = F["glass"] * 0.8 + 0.08
        pal[:, DOOR] = F["door_col"]
        pal[:, PLINTH] = F["base"] * 0.8
        pal[:, CORNICE] = F["cornice_col"]
        pal[:, VSIGN] = F["vsign_col"]
        pal[:, VGLYPH] = 0.97
        pal[:, MEAN] = F["base"] * (1 - cov) + (F["glass"] * 0.8 + 0.1) * cov
        pal[:, SIGNMEAN] = F["sign_col"] * 0.7 + F["glyph_col"] * 0.3
        self.palette = np.ascontiguousarray(np.clip(pal, 0, 1).reshape(n * N_LAYERS, 3).T)
        emissive = np.zeros(N_LAYERS, np.float32)
        emissive[list(_EMISSIVE_LAYERS)] = 0.9
        self.layer_emission = emissive


def shade_facades(city, T: FacadeTables, fid: np.ndarray, u: np.ndarray, z: np.ndarray, foot: np.ndarray,
                  lit_frac: float) -> tuple[np.ndarray, np.ndarray | None]:
    """Albedo ``(3, n)`` and emitted light ``(3, n)`` (or ``None``) of facade pixels.

    ``fid`` facade ids, ``u``/``z`` hit coordinates on the wall (m), ``foot`` pixel size at the
    hit (m). ``lit_frac`` is the fraction of windows lit (night / dusk; 0 = none emit).
    """
    S = T.s
    n = len(fid)
    g = lambda k: S[k].take(fid)  # noqa: E731
    L = T.length.take(fid)
    Hh = g("height")
    fh = g("floor_h")
    mat = S["material"].take(fid)
    hid = T.hash.take(fid)
    nz = _noise(city.noise, u + (hid & np.uint32(255)).astype(np.float32), z, 0.09)
    k = 0.93 + 0.14 * nz
    cb = k.copy()                       # colour = base * cb + alt * ca + c0
    ca = np.zeros(n, np.float32)
    c0 = None

    # ---- material patterns (only the materials present) ---------------------------------
    present = np.unique(mat)
    for m in present:
        if m == st.PLAIN:
            continue
        sel = None if len(present) == 1 else np.flatnonzero(mat == m)
        pick = (lambda a: a) if sel is None else (lambda a: a[sel])  # noqa: E731
        uu, zz, kk, ff = pick(u), pick(z), pick(k), pick(foot)
        if m in (st.PANEL, st.RIBBING, st.TIMBER, st.STRIPES, st.CHECKER, st.BANDS, st.MURAL):
            ss = pick(g("mat_scale"))
        if m == st.BRICK:
            course = np.floor(zz * np.float32(1 / 0.3))
            bx = uu * np.float32(1 / 0.6) + 0.5 * _mod(course, 2)
            mortar = ((_frac(zz * np.float32(1 / 0.3)) < 0.14) | (_frac(bx) < 0.07)).astype(np.float32)
            jit = 0.88 + 0.24 * hash01(np.floor(bx), course, pick(hid))
            w = _fade(ff, 0.12)
            vb = w * (1 - mortar) * kk * jit + (1 - w) * 0.85 * kk
            va = w * mortar + (1 - w) * 0.15
        elif m == st.PANEL:
            fhs = pick(fh)
            joint = ((_mod(uu, ss) < 0.06) | (_mod(zz, fhs) < 0.06)).astype(np.float32)
            jit = 0.95 + 0.1 * hash01(np.floor(uu / ss), np.floor(zz / fhs), pick(hid))
            w = _fade(ff, 0.15)
            vb = w * (1 - joint) * kk * jit + (1 - w) * kk
            va = w * joint
        elif m == st.RIBBING:
            w = _fade(ff, 0.5 * ss)
            vb = kk * (w * (0.82 + 0.18 * np.cos(uu * np.float32(2 * np.pi) / ss)) + (1 - w) * 0.82)
            va = np.zeros_like(vb)
        elif m == st.TIMBER:
            fhs = pick(fh)
            fz = _mod(zz, fhs)
            beam = ((_mod(uu, ss) < 0.2) | (fz < 0.22) | (np.abs(_frac(uu / ss) - fz / fhs) < 0.07)).astype(np.float32)
            w = _fade(ff, 0.25)
            vb = w * (1 - beam) * kk + (1 - w) * 0.7 * kk
            va = w * beam + (1 - w) * 0.3
        elif m == st.STRIPES:
            stripe = (_mod(np.floor(uu / ss), 2) == 1).astype(np.float32)
            vb, va = (1 - stripe) * kk, stripe
        elif m == st.CHECKER:
            chk = (_mod(np.floor(uu / ss) + np.floor(zz / ss), 2) == 1).astype(np.float32)
            w = _fade(ff, ss)
            vb = w * (1 - chk) * kk + (1 - w) * 0.5 * kk
            va = w * chk + (1 - w) * 0.5
        elif m == st.BANDS:
            band = (_mod(zz, pick(fh)) < ss).astype(np.float32)
            vb, va = (1 - band) * kk, band
        elif m == st.MURAL:
            r = hash01(np.floor(uu / ss), np.floor(zz / ss), pick(hid))
            q = np.minimum((r * 4).astype(np.int64), 3)
            vb = np.array([1.0, 0.0, 0.45, 0.0], np.float32)[q]
            va = np.array([0.0, 1.0, 0.0, 0.5], np.float32)[q]
            if c0 is None:
                c0 = np.zeros(n, np.float32)
            if sel is None:
                c0 = np.array([0.0, 0.0, 0.5, 0.0], np.float32)[q]
            else:
                c0[sel] = np.array([0.0, 0.0, 0.5, 0.0], np.float32)[q]
        elif m == st.HEDGE:
            leaf = _noise(city.noise, uu * 3.0, zz * 3.0, 0.09)
            vb = 0.6 + 0.8 * leaf
            va = np.zeros_like(vb)
        else:  # pragma: no cover - unknown material ids are not generated
            continue
        if sel is None:
            cb, ca = vb.astype(np.float32), va.astype(np.float32)
        else:
            cb[sel] = vb
            ca[sel] = va

    col = np.empty((3, n), np.float32)
    for c in range(3):
        col[c] = T.base[c].take(fid) * cb + T.alt[c].take(fid) * ca
        if c0 is not None:
            col[c] += c0

    win_w = g("win_w")
    if not np.any(win_w > 0):
        return col, None

    layer = np.zeros(n, np.int64)
    kf = np.ones(n, np.float32)
    fw = np.ones(n, np.float32)         # weight of the detail vs the far (mean) layer
    far = np.full(n, MEAN, np.int64)

    # ---- window grid -------------------------------------------------------------------
    gfm = S["gf_mode"].take(fid)
    gfh = g("gf_h")
    zu = z - gfh
    fidx = np.floor(zu / fh)
    fz = zu / fh - fidx
    ws = g("ws")
    margin = g("margin")
    ncol = np.floor(np.maximum(L - 2 * margin, 0) / ws)
    off = (L - ncol * ws) * 0.5
    ux = (u - off) / ws
    ci = np.floor(ux)
    dx = np.abs(ux - ci - 0.5)
    cornice = Hh - g("cornice_h")
    upper = (zu >= 0) & (z < cornice - 0.2) & (ci >= 0) & (ci < ncol) & (win_w > 0)
    ww = win_w * 0.5
    sill = g("sill")
    wh = g("win_h")
    in_z = (fz > sill) & (fz < sill + wh)
    win = upper & (dx < ww) & in_z
    ft = g("frame_t")
    ftx, ftz = ft / ws, ft / fh
    frame = upper & ~win & (dx < ww + ftx) & (fz > sill - ftz) & (fz < sill + wh + ftz)
    r_win = hash01(ci, fidx, hid)
    curtain = r_win > 0.72
    layer[frame] = FRAME
    layer[win] = np.where(curtain[win], CURTAIN, GLASS)
    kf[win] = np.where(curtain[win], 1.0, 0.7 + 0.6 * r_win[win])
    shut = upper & (g("shutter") > 0) & in_z & (dx >= ww + ftx) & (dx < ww + ftx + 0.45 / ws)
    if np.any(shut):
        layer[shut] = SHUTTER
        kf[shut] = 0.85 + 0.15 * (_frac(z[shut] * np.float32(1 / 0.12)) < 0.5)
    balc = upper & (g("balcony") > 0) & (fidx >= 1) & (fz < sill + 0.3 * wh) & (dx < ww + 0.12)
    if np.any(balc):
        bars = (_frac(u[balc] * np.float32(1 / 0.14)) < 0.35) | (fz[balc] > sill[balc] + 0.25 * wh[balc])
        layer[balc] = BALCONY
        kf[balc] = np.where(bars, 1.0, 0.6)
    wfade = _fade(foot, 0.5)
    fw = np.where(upper, wfade, fw)

    # ---- ground floor: shops with glyph signs, or doors ----------------------------------
    shop = (gfm == st.GF_SHOP) & (z < gfh)
    if np.any(shop):
        sel = np.flatnonzero(shop)
        us, zs, gh_, Ls = u[sel], z[sel], gfh[sel], L[sel]
        sign_lo, sign_hi = gh_ - 1.0, gh_ - 0.25
        in_sign = (zs >= sign_lo) & (zs < sign_hi) & (us > 0.3) & (us < Ls - 0.3)
        gx = (us - 0.55) * np.float32(1 / 0.45)
        gi = np.floor(gx)
        gfx = gx - gi
        gz = (zs - sign_lo) * np.float32(1 / 0.75)
        cx = np.floor((gfx - 0.15) * np.float32(3 / 0.7))
        cz = np.floor((gz - 0.15) * np.float32(5 / 0.7))
        gh = hash_u32(gi, hid[sel], 31)
        bit = (gh >> np.clip(cz * 3 + cx, 0, 14).astype(np.uint32)) & np.uint32(1)
        glyph = in_sign & (cx >= 0) & (cx < 3) & (cz >= 0) & (cz < 5) & (bit == 1) & \
            ((gh % np.uint32(6)) != 0) & (gi >= 0) & (us < Ls - 0.6)
        bfx = _frac(us * np.float32(1 / 3.5))
        shopwin = (zs > 0.35) & (zs < sign_lo - 0.15) & (bfx > 0.1) & (bfx < 0.9) & (us > 0.4) & (us < Ls - 0.4)
        door = shopwin & (zs < 2.3) & (np.abs(bfx - 0.5) < 0.17) & (_mod(np.floor(us * np.float32(1 / 3.5)), 3) == 1)
        lay = np.full(len(sel), PLINTH, np.int64)
        lay[in_sign] = SIGN
        lay[glyph] = GLYPH
        lay[shopwin] = SHOPGLASS
        lay[door] = DOOR
        layer[sel] = lay
        fw[sel] = np.where(in_sign, _fade(foot[sel], 0.25), 1.0)
        far[sel] = SIGNMEAN
    doors = (gfm == st.GF_DOORS) & (z < 2.3)
    if np.any(doors):
        sel = np.flatnonzero(doors)
        dsp = S["door_sp"].take(fid[sel])
        dcen = np.abs(_mod(u[sel] - 0.5 * dsp, dsp) - 0.5 * dsp)
        ok = (u[sel] > 1.0) & (u[sel] < L[sel] - 1.0)
        door = ok & (dcen < 0.6)
        dframe = ok & ~door & (dcen < 0.72)
        lay = layer[sel]
        kfs = kf[sel]
        lay[dframe] = FRAME
        kfs[dframe] = 1.0
        lay[door] = DOOR
        kfs[door] = 0.9 + 0.1 * (_frac(z[sel][door] * 2.0) < 0.9)
        layer[sel] = lay
        kf[sel] = kfs

    # ---- vertical signs (arcade streets) -------------------------------------------------
    vs = (g("vsign") > 0) & (z > gfh + 0.4) & (z < np.minimum(Hh - 1.0, gfh + 9.0))
    if np.any(vs):
        sel = np.flatnonzero(vs)
        wss = ws[sel]
        per = 2 * wss
        rel = u[sel] - off[sel]
        pu = _mod(rel, per)
        board = (np.abs(pu - wss) < 0.45) & (u[sel] > 0.5) & (u[sel] < L[sel] - 0.5)
        hz = z[sel] - gfh[sel]
        row = np.floor(hz * np.float32(1 / 0.8))
        gcx = np.floor((pu - wss + 0.45) * np.float32(3 / 0.9))
        gcz = np.floor(_frac(hz * np.float32(1 / 0.8)) * 4)
        gh = hash_u32(row, np.floor(rel / per), hid[sel])
        bit = (gh >> np.clip(gcz * 3 + gcx, 0, 11).astype(np.uint32)) & np.uint32(1)
        sel2 = sel[board]
        layer[sel2] = np.where(bit[board] == 1, VGLYPH, VSIGN)
        kf[sel2] = 1.0
        fw[sel2] = _fade(foot[sel2], 0.3)
        far[sel2] = VSIGN

    # ---- cornice / parapet -----------------------------------------------------------------
    top = (z >= cornice) & (win_w > 0)
    layer[top] = CORNICE
    kf[top] = 1.0
    fw[top] = 1.0

    # ---- compose: palette colours, then fade details to their mean at distance -------------
    nm = np.flatnonzero(layer != MAT)
    base_idx = fid * N_LAYERS
    if len(nm):
        ids = base_idx[nm] + layer[nm]
        kn = kf[nm]
        for c in range(3):
            col[c, nm] = T.palette[c].take(ids) * kn
    fd = np.flatnonzero(fw < 0.999)
    if len(fd):
        ids = base_idx[fd] + far[fd]
        w = fw[fd]
        for c in range(3):
            col[c, fd] = col[c, fd] * w + T.palette[c].take(ids) * (1 - w)

    if lit_frac <= 0:
        return col, None
    # ---- night: lit windows, signs and shop fronts emit light -------------------------------
    emit = np.zeros((3, n), np.float32)
    el = T.layer_emission[layer]
    em = np.flatnonzero(el > 0)
    for c in range(3):
        emit[c, em] = col[c, em] * el[em]
    lit_p = lit_frac * g("lit")
    r_lit = hash01(ci + 1000, fidx, hid ^ np.uint32(0x5BD1E995))
    lit = np.flatnonzero(win & (r_lit < lit_p))
    if len(lit):
        warm = hash01(ci[lit], fidx[lit] + 77, hid[lit])
        amp = (0.55 + 0.4 * r_win[lit]) * np.where(curtain[lit], 1.0, 0.6)
        wl = wfade[lit]
        mean_amp = np.clip(win_w[lit] * wh[lit], 0, 1) * lit_p[lit] * 0.5
        a = amp * wl + mean_amp * (1 - wl)
        emit[0, lit] = a
        emit[1, lit] = (0.72 + 0.2 * warm) * a
        emit[2, lit] = (0.38 + 0.45 * warm) * a
    far_win = np.flatnonzero(upper & ~win & (wfade < 1))
    if len(far_win):
        a = np.clip(win_w[far_win] * wh[far_win], 0, 1) * lit_p[far_win] * 0.5 * (1 - wfade[far_win])
        emit[0, far_win] += a
        emit[1, far_win] += 0.82 * a
        emit[2, far_win] += 0.6 * a
    shopg = np.flatnonzero(layer == SHOPGLASS)
    if len(shopg):
        amp = min(1.0, lit_frac * 3)
        emit[0, shopg] = 0.75 * amp
        emit[1, shopg] = 0.68 * amp
        emit[2, shopg] = 0.5 * amp
    return col, emit


_GROUND_PAL = np.array([[0.22, 0.40, 0.16],    # 0 grass
                        [0.55, 0.53, 0.50],    # 1 pavement (block interiors)
                        [0.60, 0.58, 0.55],    # 2 sidewalk
                        [0.27, 0.27, 0.29],    # 3 asphalt
                        [0.08, 0.15, 0.22]],   # 4 water
                       np.float32).T.copy()
_PAINT = (0.82, 0.82, 0.78)


def shade_ground(city, gx: np.ndarray, gy: np.ndarray, foot: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Albedo ``(3, n)`` of ground points and a water mask (water also reflects the sky)."""
    X, Y = city.xs, city.ys
    rh, hs = np.float32(city.road_half), np.float32(city.half_street)

    def nearest(vals: np.ndarray, q: np.ndarray) -> np.ndarray:
        j = np.clip(np.searchsorted(vals, q), 1, len(vals) - 1)
        lo, hi = vals[j - 1], vals[j]
        return np.where(q - lo < hi - q, q - lo, q - hi).astype(np.float32)

    dx = nearest(X, gx)
    dy = nearest(Y, gy)
    ax, ay = np.abs(dx), np.abs(dy)
    inside = (gx >= X[0] - hs) & (gx <= X[-1] + hs) & (gy >= Y[0] - hs) & (gy <= Y[-1] + hs)
    road_v, road_h = ax <= rh, ay <= rh
    road = inside & (road_v | road_h)
    side = inside & ~road & ((ax <= hs) | (ay <= hs))
    water = gy < city.lake_y
    nz = _noise(city.noise, gx, gy, 0.15)
    ci = np.clip(np.searchsorted(X, gx) - 1, 0, city.block_type.shape[0] - 1)
    cj = np.clip(np.searchsorted(Y, gy) - 1, 0, city.block_type.shape[1] - 1)
    pave = inside & (city.block_type[ci, cj] != 1)
    cls = pave.astype(np.int64)
    cls[side] = 2
    cls[road] = 3
    cls[water] = 4
    k = 0.7 + 0.6 * nz
    k = np.where(road, 0.85 + 0.3 * nz, k)
    k = np.where(water, 0.8 + 0.4 * nz, k)
    if np.any(side):
        w = _fade(foot, 0.1)
        joint = (_frac(gx * np.float32(1 / 1.5)) < 0.04) | (_frac(gy * np.float32(1 / 1.5)) < 0.04)
        m = np.minimum(ax, ay)
        kerb = (m > rh) & (m < rh + 0.25)
        ks = (0.9 + 0.2 * nz) * np.where(joint, 1 - 0.15 * w, 1 - 0.012 * (1 - w)) * np.where(kerb, 1.18, 1.0)
        k = np.where(side, ks, k)
    col = np.empty((3, len(gx)), np.float32)
    for c in range(3):
        col[c] = _GROUND_PAL[c].take(cls) * k
    if np.any(road):
        r = np.flatnonzero(road)
        axr, ayr, gxr, gyr = ax[r], ay[r], gx[r], gy[r]
        rv, rhz = road_v[r], road_h[r]
        sv, sh = axr <= hs, ayr <= hs
        dash = (rhz & ~sv & (ayr < 0.09) & (_frac(gxr * np.float32(1 / 6)) < 0.5)) | \
               (rv & ~sh & (axr < 0.09) & (_frac(gyr * np.float32(1 / 6)) < 0.5))
        cross = (rv & sh & ~rhz & (_frac(gxr * np.float32(1 / 0.9)) < 0.5)) | \
                (rhz & sv & ~rv & (_frac(gyr * np.float32(1 / 0.9)) < 0.5))
        fr = foot[r]
        mark = np.where(dash, _fade(fr, 0.2), 0.0) + np.where(cross, _fade(fr, 0.5), 0.0)
        mk = np.flatnonzero(mark > 0)
        if len(mk):
            rm, wm = r[mk], mark[mk]
            for c in range(3):
                col[c, rm] = col[c, rm] * (1 - wm) + _PAINT[c] * wm
    return col, water
