"""Glue between :class:`PDRConfig` and the numba kernel, shared by batch and streaming PDR.

:class:`PDRCore` owns the parameter vector and the kernel state; :func:`learn_mdr_reference`
finds the band-mode reference field. Both batch (:func:`src.pdr.pipeline.run_pdr`) and streaming
(:class:`src.pdr.online.StreamingPDR`) go through these, which is what makes them agree exactly.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from src.pdr import kernel as K
from src.pdr.config import MDRReference, PDRConfig
from src.pdr.madgwick import ecompass_quaternion
from src.utils.errors import DataError

__all__ = ["PDRCore", "StepArrays", "sample_outputs", "learn_mdr_reference", "reference_ready", "reference_waits_for_t0",
           "odd_window", "G_STD"]

G_STD = 9.80665


def odd_window(seconds: float, fs: float) -> int:
    """Number of samples nearest to ``seconds * fs``, forced odd and >= 1."""
    n = max(1, int(round(seconds * fs)))
    return n if n % 2 == 1 else n + 1


@dataclass
class StepArrays:
    """Steps confirmed by the kernel (raw heading, before alignment)."""

    idx: np.ndarray
    weinberg_range: np.ndarray
    length: np.ndarray
    psi_raw: np.ndarray
    var: np.ndarray

    @staticmethod
    def empty() -> "StepArrays":
        z = np.zeros(0)
        return StepArrays(np.zeros(0, dtype=np.int64), z, z.copy(), z.copy(), z.copy())

    @staticmethod
    def concat(parts: list["StepArrays"]) -> "StepArrays":
        if not parts:
            return StepArrays.empty()
        return StepArrays(*(np.concatenate([getattr(p, f) for p in parts])
                            for f in ("idx", "weinberg_range", "length", "psi_raw", "var")))

    def __len__(self) -> int:
        return int(self.idx.shape[0])


def _dip(acc: np.ndarray, mag: np.ndarray) -> np.ndarray:
    """Per-sample inclination (dip below the horizon, rad) from raw accelerometer and field."""
    an = np.linalg.norm(acc, axis=1)
    mn = np.linalg.norm(mag, axis=1)
    s = -np.einsum("ij,ij->i", acc, mag) / np.maximum(an * mn, 1e-12)
    return np.arcsin(np.clip(s, -1.0, 1.0))


def _ref_samples(cfg: PDRConfig, fs: float) -> tuple[int, int]:
    """Samples of the MDR reference window (at least 2) and of its static search span."""
    return max(2, int(round(cfg.mdr_ref_window_s * fs))), int(round(cfg.mdr_ref_search_s * fs))


def reference_ready(t: np.ndarray, gyr: np.ndarray | None, cfg: PDRConfig, fs: float) -> bool:
    """Whether the samples so far (a prefix of the recording) determine the MDR reference."""
    if cfg.mdr_ref == "given":
        return True
    n_win, n_search = _ref_samples(cfg, fs)
    if cfg.mdr_ref == "window" or gyr is None:
        t0 = t[0] if cfg.mdr_ref_t0 is None else cfg.mdr_ref_t0
        i0 = int(np.searchsorted(t, t0, side="left"))
        return t.shape[0] >= i0 + n_win
    if _first_static(gyr, n_win, cfg.mdr_static_gyr, n_search) is not None:
        return True
    if t.shape[0] < n_search + n_win:  # a still stretch may yet start within mdr_ref_search_s
        return False
    # none: the fallback window (at mdr_ref_t0) must be covered too
    i0 = 0 if cfg.mdr_ref_t0 is None else int(np.searchsorted(t, cfg.mdr_ref_t0, side="left"))
    return t.shape[0] >= i0 + n_win


def reference_waits_for_t0(t: np.ndarray, gyr: np.ndarray | None, cfg: PDRConfig, fs: float) -> bool:
    """Whether a reference that is not :func:`reference_ready` yet can now only come from the window at
    ``mdr_ref_t0`` (set): ``mdr_ref="window"``, no gyroscope, or the static search over without a still stretch."""
    if cfg.mdr_ref == "given" or cfg.mdr_ref_t0 is None:
        return False
    if cfg.mdr_ref == "window" or gyr is None:
        return True
    n_win, n_search = _ref_samples(cfg, fs)
    return t.shape[0] >= n_search + n_win  # as reference_ready


def _first_static(gyr: np.ndarray, n_win: int, thr: float, n_search: int) -> int | None:
    """Start index of the first run of ``n_win`` samples with |gyr| < thr starting before ``n_search``."""
    g = np.linalg.norm(gyr[: n_search + n_win], axis=1) < thr
    if g.shape[0] < n_win:
        return None
    c = np.concatenate([[0], np.cumsum(g.astype(np.int64))])
    full = (c[n_win:] - c[:-n_win]) == n_win  # window starting at i is all-static
    hits = np.flatnonzero(full[: n_search + 1])
    return int(hits[0]) if hits.size else None


def learn_mdr_reference(t: np.ndarray, acc: np.ndarray, gyr: np.ndarray | None, mag: np.ndarray,
                        cfg: PDRConfig, fs: float, path: str | None = None) -> MDRReference:
    """Reference field magnitude (uT) and inclination (rad) for the band-mode MDR test.

    ``static``: medians of |m| and of the accelerometer/field dip over the first window of
    ``mdr_ref_window_s`` where the gyroscope norm stays below ``mdr_static_gyr`` (starting within
    ``mdr_ref_search_s``) -- i.e. the field where the user stood still before walking; when none
    is found (or there is no gyroscope) it falls back to ``window``: the window starting at
    ``mdr_ref_t0`` (default: the first sample). ``given``: the configured values.
    Only a prefix of the data is read, so streaming can call this as soon as
    :func:`reference_ready` is true and get the same result as batch. A fallback window at
    ``mdr_ref_t0`` with fewer than 2 samples (``mdr_ref_t0`` outside the recording) is a
    :class:`DataError` naming ``path`` (the recording).
    """
    if cfg.mdr_ref == "given":
        return MDRReference(float(cfg.mdr_m_ref), math.radians(float(cfg.mdr_i_ref_deg)), source="given")
    n_win, n_search = _ref_samples(cfg, fs)
    i0 = None
    source = "window"
    if cfg.mdr_ref == "static" and gyr is not None:
        i0 = _first_static(gyr, n_win, cfg.mdr_static_gyr, n_search)
        if i0 is not None:
            source = "static"
    if i0 is None:
        t0 = t[0] if cfg.mdr_ref_t0 is None else cfg.mdr_ref_t0
        i0 = int(np.searchsorted(t, t0, side="left"))
        if cfg.mdr_ref_t0 is not None and (i0 + 2 > t.shape[0] or t0 + cfg.mdr_ref_window_s < t[0]):
            # fixed point: on an epoch clock :g printed every time as 1.7e+09
            raise DataError(path, f"mdr_ref_t0={cfg.mdr_ref_t0:.3f} s is outside the recording "
                                  f"({t[0]:.3f} .. {t[-1]:.3f} s): no magnetic reference window there")
    i1 = min(i0 + n_win, t.shape[0])
    if i1 - i0 < 2:
        i0, i1 = 0, min(n_win, t.shape[0])
    m = mag[i0:i1]
    return MDRReference(m_ref=float(np.median(np.linalg.norm(m, axis=1))),
                        i_ref=float(np.median(_dip(acc[i0:i1], m))),
                        t0=float(t[i0]), t1=float(t[i1 - 1]), source=source)


def sample_outputs(n: int) -> dict[str, np.ndarray]:
    """The kernel's per-sample outputs for ``n`` samples, as views of ONE buffer (49 bytes a sample).

    ``heading`` is not written by the kernel: :func:`src.pdr.pipeline.assemble_result` puts the
    aligned per-sample heading there. Headings stay float64; the diagnostics (quaternions, MDR weight, variance, field magnitude and
    inclination) are float32 (7 significant digits) and ``disturbed`` is bool: half the memory of
    all-float64 outputs. One allocation instead of seven: a 30-minute walk's outputs (7 MB) are
    then reused by the allocator from one call to the next instead of being faulted in again
    (``benchmarks/bench_pdr.py``: ~2 ms of a ~18 ms run). A view keeps the whole buffer alive.
    """
    buf = np.empty(49 * n, dtype=np.uint8)
    d = buf[: 16 * n].view(np.float64)
    f = buf[16 * n: 48 * n].view(np.float32)
    return {"psi_raw": d[:n], "heading": d[n:], "q": f[: 4 * n].reshape(n, 4), "alpha": f[4 * n: 5 * n],
            "var": f[5 * n: 6 * n], "mdr_m": f[6 * n: 7 * n], "mdr_i": f[7 * n:], "disturbed": buf[48 * n:].view(np.bool_)}


class PDRCore:
    """Kernel parameters + state; ``process`` chunks, ``flush`` at the end.

    Parameters
    ----------
    cfg : PDRConfig
    fs : float
        Sampling rate of the (uniform) input, Hz.
    has_gyr, has_mag : bool
        Which sensors are present (fixed for the whole stream).
    ref : MDRReference or None
        Band-mode reference (needed when ``has_mag``).
    acc0, mag0 : ndarray (3,)
        First sample, for the e-compass initial orientation.
    aligned : bool
        True for the aligned heading modes (initial yaw variance = align_heading_std_deg^2).
    """

    def __init__(self, cfg: PDRConfig, fs: float, has_gyr: bool, has_mag: bool, ref: MDRReference | None,
                 acc0: np.ndarray, mag0: np.ndarray | None, aligned: bool) -> None:
        self.cfg = cfg
        self.fs = float(fs)
        self.has_gyr = bool(has_gyr)
        self.has_mag = bool(has_mag)
        self.ref = ref
        dt = 1.0 / self.fs
        prm = np.zeros(K.N_PARAMS)
        prm[K.P_DT] = dt
        prm[K.P_BETA] = cfg.beta
        prm[K.P_BETA_INIT] = cfg.beta_init
        prm[K.P_NINIT] = round(cfg.init_s * self.fs)
        prm[K.P_N] = odd_window(cfg.step_window_s, self.fs)
        prm[K.P_TPEAK] = cfg.peak_threshold
        prm[K.P_TTIME] = max(1, int(round(cfg.min_step_interval_s * self.fs)))
        prm[K.P_MAXSTRIDE] = max(2, int(round(cfg.max_stride_s * self.fs)))
        prm[K.P_K] = cfg.weinberg_k
        prm[K.P_USEMDR] = 1.0 if cfg.use_mdr else 0.0
        prm[K.P_MODE] = 1.0 if cfg.mdr_mode == "paper" else 0.0
        prm[K.P_W] = max(1, int(round(cfg.mdr_window_s * self.fs)))
        if ref is not None:
            prm[K.P_MREF] = ref.m_ref
            prm[K.P_IREF] = ref.i_ref
        if cfg.mdr_mode == "paper":
            # one-sided bounds: given, or the upper edges of the band around the reference
            if cfg.mdr_paper_t_m is not None:
                prm[K.P_TM] = cfg.mdr_paper_t_m
            else:
                prm[K.P_TM] = (ref.m_ref if ref is not None else 0.0) + cfg.mdr_t_m
            if cfg.mdr_paper_t_i_deg is not None:
                prm[K.P_TI] = math.radians(cfg.mdr_paper_t_i_deg)
            else:
                prm[K.P_TI] = (ref.i_ref if ref is not None else 0.0) + math.radians(cfg.mdr_t_i_deg)
        else:
            prm[K.P_TM] = cfg.mdr_t_m
            prm[K.P_TI] = math.radians(cfg.mdr_t_i_deg)
        f = np.asarray(cfg.forward_axis, dtype=np.float64)
        f = f / np.linalg.norm(f)
        prm[K.P_FX], prm[K.P_FY], prm[K.P_FZ] = f
        prm[K.P_HASGYR] = 1.0 if self.has_gyr else 0.0
        prm[K.P_HASMAG] = 1.0 if self.has_mag else 0.0
        vert = cfg.vertical if cfg.vertical != "auto" else ("attitude" if self.has_gyr else "magnitude")
        prm[K.P_VERT] = 1.0 if vert == "magnitude" else 0.0
        prm[K.P_HAVG] = 1.0 if cfg.heading_average else 0.0
        prm[K.P_QG] = cfg.gyro_noise ** 2
        prm[K.P_QB] = cfg.gyro_bias_rw ** 2
        prm[K.P_KMAG] = min(1.0, dt / cfg.mag_tau_s)
        prm[K.P_RMAG] = self.mag_heading_variance()
        prm[K.P_NOHEAD_VAR] = math.pi ** 2
        prm[K.P_HOLD] = int(round(cfg.mdr_hold_s * self.fs))
        tokens = cfg.mdr_strategies()
        if tokens:
            prm[K.P_ARCH] = 1.0
            prm[K.P_QSF] = math.radians(cfg.mdr_qsf_deg) if "qsf" in tokens else 0.0
            prm[K.P_XIO] = math.radians(cfg.mdr_xio_deg) if "xio" in tokens else 0.0
            prm[K.P_MAGDIP] = 1.0 if "magdip" in tokens else 0.0
            prm[K.P_RECOVER] = round(cfg.mdr_recover_s * self.fs) if cfg.mdr_recover_s else 0.0
            prm[K.P_KREF] = min(1.0, dt / cfg.mdr_ref_tau_s) if cfg.mdr_ref_tau_s else 0.0
            prm[K.P_KOFF] = min(1.0, dt / cfg.mdr_offset_tau_s)
            # second-order loop: the offset's drift rate (gyro yaw bias) with time constant mdr_rate_tau_s
            prm[K.P_KRATE] = (dt / cfg.mdr_rate_tau_s ** 2) if cfg.mdr_rate_tau_s else 0.0
            prm[K.P_MAXRATE] = math.radians(cfg.mdr_max_rate_dps)
            if "kf" in tokens:
                prm[K.P_KF] = 1.0
                prm[K.P_KF_Q] = math.radians(cfg.mdr_kf_drift_dps) ** 2      # rad^2/s
                prm[K.P_KF_R0] = math.radians(cfg.mdr_kf_mag_std_deg) ** 2
                prm[K.P_KF_CM] = math.radians(cfg.mdr_kf_deg_per_ut) ** 2
                prm[K.P_KF_CI] = (cfg.mdr_kf_deg_per_dip_deg) ** 2
                prm[K.P_KF_GATE] = cfg.mdr_kf_gate ** 2 if cfg.mdr_kf_gate else 1e300
                prm[K.P_KF_CQ] = cfg.mdr_kf_qsf_gain ** 2
                prm[K.P_KF_QR] = math.radians(cfg.mdr_kf_rate_rw_dps) ** 2   # (rad/s)^2 per s
                prm[K.P_KF_KA] = min(1.0, dt / cfg.mdr_kf_adapt_tau_s) if cfg.mdr_kf_adapt_tau_s else 0.0
            prm[K.P_TM] = cfg.mdr_t_m
            prm[K.P_TI] = math.radians(cfg.mdr_t_i_deg)
        prm[K.P_KBIAS] = min(1.0, dt / cfg.gyro_bias_tau_s) if cfg.gyro_bias_tau_s else 0.0
        prm[K.P_GSTATIC] = cfg.gyro_static_rad_s
        prm[K.P_W_QSF] = max(1, int(round(cfg.mdr_qsf_window_s * self.fs)))
        prm[K.P_TREL] = cfg.step_rel_threshold
        prm[K.P_KPK] = 1.0 / cfg.step_peak_avg_steps
        # the inclination (one asin per sample) only where the heading filter reads it
        prm[K.P_NEEDDIP] = 1.0 if (not tokens or "magdip" in tokens or prm[K.P_KF_CI] > 0.0 or prm[K.P_KREF] > 0.0) else 0.0
        self.prm = prm
        self.vertical = vert
        q0 = ecompass_quaternion(np.asarray(acc0, float), None if (mag0 is None or not self.has_mag) else mag0)
        if aligned or not self.has_mag:
            p_ee0 = math.radians(cfg.align_heading_std_deg) ** 2
        else:
            p_ee0 = prm[K.P_RMAG]
        self.state = K.new_state(prm, q0, (p_ee0, 0.0, cfg.gyro_bias_std ** 2),
                                 (0.0, 0.0) if ref is None else (ref.m_ref, ref.i_ref))
        #: write the per-sample magnetic offset (out["doff"]) for the offline smoother
        self.keep_offset = bool(prm[K.P_KF] > 0.0 and cfg.mdr_kf_smooth)
        self.t_time = int(prm[K.P_TTIME])
        self.latency = int((prm[K.P_N] - 1) // 2) + self.t_time  # samples from peak to emission
        self._empty3 = np.zeros((0, 3))

    def mag_heading_variance(self) -> float:
        """R_mag (rad^2): variance of the magnetometer heading from field/tilt noise plus a floor."""
        cfg = self.cfg
        floor = math.radians(cfg.mag_heading_floor_deg) ** 2
        if self.ref is None:
            return floor
        i_ref = min(abs(self.ref.i_ref), math.radians(85.0))
        b_h = max(self.ref.m_ref * math.cos(i_ref), 1.0)
        return (cfg.mag_noise / b_h) ** 2 + (math.tan(i_ref) * cfg.acc_noise / G_STD) ** 2 + floor

    def process(self, acc: np.ndarray, gyr: np.ndarray | None, mag: np.ndarray | None
                ) -> tuple[dict[str, np.ndarray], StepArrays]:
        """Run the kernel on a chunk; returns per-sample outputs and the steps confirmed."""
        acc = np.ascontiguousarray(acc, dtype=np.float64)
        n = acc.shape[0]
        g = np.ascontiguousarray(gyr, dtype=np.float64) if self.has_gyr else self._empty3
        m = np.ascontiguousarray(mag, dtype=np.float64) if self.has_mag else self._empty3
        out = sample_outputs(n)
        out["doff"] = np.empty(n if self.keep_offset else 0)
        cap = n // max(1, self.t_time) + 3
        s = [np.empty(cap, dtype=np.int64)] + [np.empty(cap) for _ in range(4)]
        S = self.state
        ns = K.pdr_process(acc, g, m, self.prm, S["st"], S["si"], S["ring_a"], S["ring_v"], S["ring_m"],
                           S["ring_i"], S["ring_z"], S["hist_f"], S["hist_v"], S["hist_c"], S["hist_s"], S["hist_p"], out["q"],
                           out["alpha"], out["disturbed"], out["psi_raw"], out["var"], out["mdr_m"], out["mdr_i"],
                           out["doff"],
                           *s)
        return out, StepArrays(*(a[:ns].copy() for a in s))

    def flush(self) -> StepArrays:
        """Confirm the pending step candidate (end of data)."""
        s = [np.empty(2, dtype=np.int64)] + [np.empty(2) for _ in range(4)]
        S = self.state
        ns = K.pdr_flush(self.prm, S["st"], S["si"], S["hist_f"], S["hist_v"], S["hist_c"], S["hist_s"], S["hist_p"], *s)
        return StepArrays(*(a[:ns].copy() for a in s))
