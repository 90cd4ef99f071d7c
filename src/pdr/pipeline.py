"""Batch MDR-PDR: ``run_pdr(recording, config) -> PDRResult``.

Positions are metres in a local east/north frame (x = east, y = north). Headings ``psi`` are
radians counter-clockwise from EAST (math convention): ``p_i = p_{i-1} + L_i [cos psi_i, sin psi_i]``.
A compass azimuth ``az`` (clockwise from north) converts as ``psi = pi/2 - az``; the magnetic
declination ``D`` (east positive) gives ``psi_true = psi_magnetic - D``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from src.imu.recording import Recording
from src.pdr.config import MDRReference, PDRConfig
from src.pdr.core import PDRCore, StepArrays, learn_mdr_reference
from src.pdr import kernel as K
from src.pdr.kernel import integrate_steps, offset_wrapped
from src.utils.errors import DataError

__all__ = ["PDRResult", "PDRConfig", "MDRReference", "run_pdr", "run_pdr_pair", "assemble_result", "resolve_heading_mode", "heading_offset", "start_of"]


@dataclass
class PDRResult:
    """Output of :func:`run_pdr` (consumed by the Kalman fusion).

    Per step (S steps, in time order, only steps at or after the start time):

    step_t : (S,) s
        Time of the step (its acceleration peak), same clock as ``Recording.t``.
    step_idx : (S,) int
        Sample index of the peak in the recording.
    length : (S,) m
        Weinberg step length.
    heading : (S,) rad
        Walking direction, CCW from east (math convention), wrapped to (-pi, pi] (after the
        heuristic drift elimination when ``PDRConfig.hde`` is on: :mod:`src.pdr.hde`).
    xy : (S+1, 2) m
        Positions east/north; ``xy[0]`` is the start, ``xy[i+1] = xy[i] + length[i] [cos, sin](heading[i])``.
    heading_var : (S,) rad^2
        Yaw variance at the step (grows while the magnetometer is rejected, bounded while it is
        used), plus ``heading_std_floor_deg^2``: in the ``kf`` modes (the default) the offset
        filter's ``P`` (``mdr_kf_*``); otherwise (``band``/``paper``, offset filter without ``kf``)
        the gyro/acc/mag noise model (``gyro_noise`` ... ``mag_tau_s``, ``align_heading_std_deg``).
    step_length_var : (S,) m^2
        ``(step_length_rel_std * length)^2``.

    Per sample (N = recording length; ``heading_samples`` and ``t_samples`` float64, the other
    diagnostics float32 views of one buffer, see :func:`src.pdr.core.sample_outputs`):

    alpha : (N,) float
        MDR weight of the magnetometer term actually used (1 = used, 0 = rejected).
    t_samples : (N,) s
    heading_samples : (N,) rad
        Heading of the forward axis at every sample (same frame and offset as ``heading``; without
        the per-step heuristic drift elimination of ``PDRConfig.hde``, which only ``heading``/``xy`` carry).
    disturbed : (N,) bool
        Raw verdict of the disturbance detector (also computed when ``use_mdr=False``).
    heading_var_samples : (N,) rad^2
    quaternions : (N, 4)
        Orientation (sensor -> NWU earth, [w, x, y, z]) after each sample.
    mdr_m, mdr_i : (N,)
        Windowed mean field magnitude (uT) and inclination (rad) seen by the detector; ``mdr_i``
        is NaN where the heading filter does not read the inclination (e.g. the default ``kf``
        without its dip term), which saves one ``asin`` per sample.

    Other:

    start_t : float
        Start time (first ground-truth point or first sample).
    heading_offset : float
        Rotation added to the raw magnetic heading (``-declination`` in absolute mode).
    heading_mode : str
        Mode actually used.
    weinberg_range : (S,)
        ``a_max - a_min`` of the vertical force per step (for K calibration).
    mdr_reference : MDRReference or None
    config : PDRConfig
    meta : dict
    """

    step_t: np.ndarray
    step_idx: np.ndarray
    length: np.ndarray
    heading: np.ndarray
    xy: np.ndarray
    heading_var: np.ndarray
    alpha: np.ndarray
    t_samples: np.ndarray
    heading_samples: np.ndarray
    step_length_var: np.ndarray = field(default_factory=lambda: np.zeros(0))
    disturbed: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=bool))
    heading_var_samples: np.ndarray = field(default_factory=lambda: np.zeros(0))
    quaternions: np.ndarray = field(default_factory=lambda: np.zeros((0, 4)))
    mdr_m: np.ndarray = field(default_factory=lambda: np.zeros(0))
    mdr_i: np.ndarray = field(default_factory=lambda: np.zeros(0))
    start_t: float = 0.0
    heading_offset: float = 0.0
    heading_mode: str = "absolute"
    weinberg_range: np.ndarray = field(default_factory=lambda: np.zeros(0))
    mdr_reference: MDRReference | None = None
    config: PDRConfig | None = None
    meta: dict[str, Any] = field(default_factory=dict)

    @property
    def n_steps(self) -> int:
        """Number of steps."""
        return int(self.step_t.shape[0])

    @property
    def distance(self) -> float:
        """Sum of step lengths, m."""
        return float(np.sum(self.length))

    def position_at(self, t: np.ndarray | float) -> np.ndarray:
        """Position (.., 2) at time(s) ``t``: linear interpolation between step positions.

        Before the first step the start position; after the last step the final position. The
        position ``xy[i+1]`` is reached at ``step_t[i]``; ``xy[0]`` holds at ``start_t``.
        """
        from src.utils.trajectory import interpolate_trajectory

        return interpolate_trajectory(np.concatenate([[self.start_t], self.step_t]), self.xy, t)


def run_pdr_pair(rec: Recording, cfg: PDRConfig) -> dict[str, "PDRResult"]:
    """``{"PDR": without MDR, "MDR-PDR": with MDR}`` of ``cfg`` on ``rec``: the two no-vision baselines
    every ablation scores (and fuses)."""
    return {"PDR": run_pdr(rec, replace(cfg, use_mdr=False)), "MDR-PDR": run_pdr(rec, replace(cfg, use_mdr=True))}


def resolve_heading_mode(cfg: PDRConfig, rec: Recording) -> str:
    """The heading mode to use for ``rec`` (``auto`` -> absolute with a magnetometer, else initial)."""
    mode = cfg.heading_mode
    if mode == "auto":
        mode = "absolute" if rec.mag is not None else "initial"
    if mode == "absolute" and rec.mag is None:
        raise DataError(rec.source or rec.name, "absolute heading needs a magnetometer; use heading_mode="
                                                "'initial' or 'gt_segment'")
    if mode == "gt_segment" and (rec.gt_points is None or len(rec.gt_points) < 2):
        raise DataError(rec.source or rec.name, "heading_mode='gt_segment' needs at least 2 ground-truth points")
    return mode


def start_of(cfg: PDRConfig, rec: Recording) -> tuple[float, np.ndarray]:
    """Start time and position for ``rec``."""
    use_gt = cfg.start == "gt" or (cfg.start == "auto" and rec.gt_points is not None and len(rec.gt_points))
    if use_gt:
        if rec.gt_points is None or not len(rec.gt_points):
            raise DataError(rec.source or rec.name, "start='gt' needs ground-truth points")
        return float(rec.gt_points[0, 0]), rec.gt_points[0, 1:3].astype(np.float64).copy()
    return float(rec.t[0]), np.zeros(2)


def _circmean(a: np.ndarray, w: np.ndarray | None = None) -> float:
    w = np.ones_like(a) if w is None else w
    return float(math.atan2(np.sum(w * np.sin(a)), np.sum(w * np.cos(a))))


def heading_offset(mode: str, cfg: PDRConfig, step_t: np.ndarray, psi_raw: np.ndarray, length: np.ndarray,
                   gt_points: np.ndarray | None, source: str = "") -> float:
    """Rotation added to raw (magnetic-east based) headings.

    ``absolute``: ``-declination``. ``initial``: ``initial_heading - psi_raw[0]``. ``gt_segment``:
    direction of the first ground-truth segment longer than 1 m minus the length-weighted circular
    mean of the raw headings of the steps taken between its two points.
    """
    if mode == "absolute":
        return -math.radians(cfg.declination_deg)
    if mode == "initial":
        if psi_raw.shape[0] == 0:
            return 0.0
        target = 0.0 if cfg.initial_heading is None else float(cfg.initial_heading)
        return target - float(psi_raw[0])
    assert gt_points is not None
    for i in range(len(gt_points) - 1):
        d = gt_points[i + 1, 1:3] - gt_points[i, 1:3]
        if np.hypot(*d) < 1.0:
            continue
        sel = (step_t > gt_points[i, 0]) & (step_t <= gt_points[i + 1, 0])
        if not np.any(sel):
            raise DataError(source or None, f"no steps between ground-truth points {i} and {i + 1}; "
                                            "cannot align the heading on that segment")
        seg = math.atan2(d[1], d[0])
        return seg - _circmean(psi_raw[sel], length[sel])
    raise DataError(source or None, "no ground-truth segment longer than 1 m to align the heading on")


def run_pdr(rec: Recording, cfg: PDRConfig | None = None, *, reference: MDRReference | None = None) -> PDRResult:
    """Pedestrian dead reckoning with magnetic disturbance rejection (MDR-PDR).

    Parameters
    ----------
    rec : Recording
        Uniformly sampled recording (acc required; gyr for heading; mag for absolute heading/MDR).
    cfg : PDRConfig, optional
        Parameters (defaults: :class:`PDRConfig`).
    reference : MDRReference, optional
        Band-mode reference field; default learned per ``cfg.mdr_ref``.

    Returns
    -------
    PDRResult
        Steps at or after the start time, positions from the start position, per-sample
        orientation/MDR diagnostics.
    """
    cfg = cfg or PDRConfig()
    mode = resolve_heading_mode(cfg, rec)
    if rec.gyr is None and mode != "initial":
        raise DataError(rec.source or rec.name, "heading needs a gyroscope; without one only step counts "
                                                "and lengths are meaningful (use heading_mode='initial')")
    has_mag = rec.mag is not None
    ref = reference
    if has_mag and ref is None:
        ref = learn_mdr_reference(rec.t, rec.acc, rec.gyr, rec.mag, cfg, rec.fs, rec.source or rec.name)
    core = PDRCore(cfg, rec.fs, rec.gyr is not None, has_mag, ref, rec.acc[0],
                   None if rec.mag is None else rec.mag[0], aligned=(mode != "absolute"))
    out, steps = core.process(rec.acc, rec.gyr, rec.mag)
    steps = StepArrays.concat([steps, core.flush()])
    if core.keep_offset:  # mdr_kf_smooth: offline RTS pass over the offset (src.pdr.smooth)
        from src.pdr.smooth import apply_smoothed_offset

        prm = core.prm
        steps = apply_smoothed_offset(out, steps, prm[K.P_KF_Q], prm[K.P_DT], int(prm[K.P_N]), int(prm[K.P_MAXSTRIDE]),
                                      cfg.heading_average)
    if (cfg.mdr_blend_nomdr > 0 or cfg.mdr_blend_std_deg > 0) and cfg.use_mdr:  # two-track blend (src.pdr.blend)
        from src.pdr.blend import blend_tracks

        cfg_nm = replace(cfg, mdr_mode="band", use_mdr=False, mdr_kf_smooth=False, mdr_blend_nomdr=0.0,
                         mdr_blend_std_deg=0.0)
        core_nm = PDRCore(cfg_nm, rec.fs, rec.gyr is not None, has_mag, ref, rec.acc[0],
                          None if rec.mag is None else rec.mag[0], aligned=(mode != "absolute"))
        out_nm, _ = core_nm.process(rec.acc, rec.gyr, rec.mag)
        prm = core.prm
        steps = blend_tracks(out, steps, out_nm["psi_raw"], out_nm["var"], cfg.mdr_blend_nomdr, int(prm[K.P_N]),
                             int(prm[K.P_MAXSTRIDE]), cfg.heading_average, math.radians(cfg.mdr_blend_std_deg))
    res = assemble_result(rec.t, out, steps, core, cfg, mode, rec.gt_points, start_of(cfg, rec),
                          source=rec.source or rec.name)
    res.meta["warnings"] = input_warnings(rec, cfg, res)
    return res


#: Per-axis standard deviation (uT) below which a magnetometer counts as constant (a stuck sensor): a
#: nanotesla, below any phone magnetometer's resolution. The real recordings of data/imu (aymdi-loop,
#: xio, the IPIN and ILC logs) spread by at least 1.8 uT per axis over a recording, 0.2 uT over any 10 s.
MAG_STUCK_STD_UT = 1e-3
#: RMS rotation rate (rad/s, ``sqrt(mean |w|^2)``) from which the phone counts as turning, so that its
#: field cannot stay constant: above a still phone's gyro bias and noise (phone biases reach ~0.01 rad/s;
#: xio at rest: 0.002 rad/s noise) and far below the walks of data/imu (0.25 rad/s and more). A noise-free
#: simulated phone that does not turn keeps a constant field rightly.
GYR_TURNING_RAD_S = 0.05


def input_warnings(rec: Recording, cfg: PDRConfig, res: "PDRResult") -> list[str]:
    """Problems that do not stop the run but make its figures doubtful (short recordings, a constant
    magnetometer, a negative learned magnetic dip, no steps), after the reader's own (``rec.meta["warnings"]``:
    a declared unit whose data look implausible, a sensor's start or end cut under ``allow_gaps``)."""
    w = [str(x) for x in (rec.meta or {}).get("warnings", [])]
    src = rec.source or rec.name
    # the reference window holds round(mdr_ref_window_s * fs) samples (at least 2), as learn_mdr_reference cuts it
    n_win = max(2, int(round(cfg.mdr_ref_window_s * rec.fs)))
    if rec.mag is not None and cfg.mdr_ref != "given" and rec.n < n_win:
        w.append(f"{src}: recording has {rec.n} samples ({rec.duration:.2f} s), fewer than the {n_win} of the "
                 f"{cfg.mdr_ref_window_s:g} s needed for a magnetic reference (mdr_ref_window_s); the reference is "
                 "taken from all samples")
    # (one column at a time, the first varying one ends it: a tenth of np.std(axis=0) on a long walk)
    if rec.mag is not None and rec.n > 1 and all(np.std(rec.mag[:, k]) < MAG_STUCK_STD_UT for k in range(3)):
        turning = rec.gyr is not None and math.sqrt(3.0 * float(np.mean(np.square(rec.gyr)))) >= GYR_TURNING_RAD_S
        if rec.gyr is None or turning:
            # batch keeps the field, as the streaming PDR (which cannot know it ahead) does: a warning only
            std = max(float(np.std(rec.mag[:, k])) for k in range(3))
            w.append(f"{src}: magnetometer is constant (stuck sensor?)"
                     + (" although the gyroscope shows the phone turning" if turning else "")
                     + f": per-axis std {std:.2g} uT over {rec.n} samples; the headings follow a fixed field, "
                     "not the walk: run without it")
    ref = res.mdr_reference
    if ref is not None and ref.source != "given" and ref.i_ref < 0:
        # the dip learned from acc . mag: below the horizon (> 0) in the northern hemisphere; a negative one is
        # an accelerometer reading -g up (iOS CoreMotion), which mirrors the track, or a southern-hemisphere site
        w.append(f"{src}: the magnetic dip is negative ({math.degrees(ref.i_ref):.1f} deg): the accelerometer sign "
                 "may be flipped (iOS convention), or the site is in the southern hemisphere")
    if res.n_steps == 0:
        w.append(f"{src}: no steps detected in {rec.duration:.1f} s (peak_threshold={cfg.peak_threshold:g} m/s^2)")
    return w


def assemble_result(t: np.ndarray, out: dict[str, np.ndarray], steps: StepArrays, core: PDRCore, cfg: PDRConfig,
                    mode: str, gt_points: np.ndarray | None, start: tuple[float, np.ndarray],
                    source: str = "") -> PDRResult:
    """Select steps after the start, align headings, integrate positions (shared with streaming)."""
    t0, xy0 = start
    step_t_all = t[steps.idx] if len(steps) else np.zeros(0)
    keep = step_t_all >= t0
    idx = steps.idx[keep]
    step_t = step_t_all[keep]
    length = steps.length[keep]
    psi_raw = steps.psi_raw[keep]
    offset = heading_offset(mode, cfg, step_t, psi_raw, length, gt_points, source)
    psi = np.empty_like(psi_raw)
    xy = np.empty((length.shape[0] + 1, 2))
    integrate_steps(length, psi_raw, offset, float(xy0[0]), float(xy0[1]), psi, xy)
    hs = out.get("heading")  # the slot of core.sample_outputs (a concatenated streaming output has none)
    if hs is None or hs.shape != out["psi_raw"].shape:
        hs = np.empty_like(out["psi_raw"])
    offset_wrapped(out["psi_raw"], float(offset), hs)
    res = PDRResult(
        step_t=step_t, step_idx=idx, length=length, heading=psi, xy=xy, heading_var=np.minimum(steps.var[keep] + math.radians(cfg.heading_std_floor_deg) ** 2, math.pi ** 2),
        alpha=out["alpha"], t_samples=np.asarray(t, dtype=np.float64), heading_samples=hs,
        step_length_var=(cfg.step_length_rel_std * length) ** 2, disturbed=np.asarray(out["disturbed"], dtype=bool),
        heading_var_samples=out["var"], quaternions=out["q"], mdr_m=out["mdr_m"], mdr_i=out["mdr_i"],
        start_t=float(t0), heading_offset=float(offset), heading_mode=mode, weinberg_range=steps.weinberg_range[keep],
        mdr_reference=core.ref, config=cfg,
        meta={"n_steps_before_start": int(np.sum(~keep)), "vertical": core.vertical, "latency_samples": core.latency},
    )
    if cfg.hde:  # heuristic drift elimination (src.pdr.hde): corrected headings, positions again
        from src.pdr.hde import drift_eliminated

        res = drift_eliminated(res, cfg)
    return res
