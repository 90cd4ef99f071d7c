"""PDRConfig: every threshold of the MDR-PDR pipeline, with where its default comes from."""
from __future__ import annotations

import math
import numbers
from dataclasses import asdict, dataclass, field, fields
from typing import Any

import numpy as np

__all__ = ["PDRConfig", "DEFAULT_WEINBERG_K", "MDRReference"]

#: Default Weinberg constant for L = K (a_max - a_min)^(1/4), a = smoothed vertical specific force
#: in m/s^2 (0.15 s sliding mean). Calibrated with :func:`src.pdr.step_length.calibrate_weinberg_k`
#: on the IPIN 2023 T3 training trial 01 (surveyed polyline between the first and the last POSI
#: point, 101.6 m; see benchmarks/bench_pdr.py and the tests). It is NOT fitted to the aymdi-loop walk,
#: which is used as the held-out check. Literature values for this form are 0.41-0.55. It is also
#: the choice of ``python -m src.pdr.crossval grid=steps`` on the fifteen logs of ipin2023/more/
#: (K in 0.40-0.50; mean p75 3.49 m at 0.45, 3.54 m at 0.475, 3.91 m at 0.425 -- figures of the
#: run before gyro-bias learning and the adaptive step threshold were added).
DEFAULT_WEINBERG_K = 0.45

#: Tests of the magnetic-offset heading filter, combinable in ``mdr_mode`` (e.g. ``"qsf+magdip"``).
MDR_STRATEGIES = ("qsf", "xio", "magdip", "kf")


def _is_num(v: Any) -> bool:
    """A real number of any type (Python or numpy), not a bool."""
    return isinstance(v, numbers.Real) and not isinstance(v, (bool, np.bool_))


@dataclass(frozen=True)
class MDRReference:
    """Reference field for the band-mode disturbance test.

    Attributes
    ----------
    m_ref : float
        Reference field magnitude, uT.
    i_ref : float
        Reference inclination (dip below the horizon), radians.
    t0, t1 : float
        Time interval the reference was learned from (NaN when given).
    source : str
        ``"static"``, ``"window"`` or ``"given"``.
    """

    m_ref: float
    i_ref: float
    t0: float = float("nan")
    t1: float = float("nan")
    source: str = "given"


@dataclass
class PDRConfig:
    """Parameters of :func:`src.pdr.pipeline.run_pdr` (and :class:`src.pdr.online.StreamingPDR`).

    Step detection (paper: sliding mean of window N, peaks above T_peak, at least T_time apart)
        step_window_s : sliding-mean length; N = nearest odd number of samples (0.15 s -> 15 @ 100 Hz).
        peak_threshold : T_peak on the smoothed |a|, m/s^2 (gravity + 0.6). Chosen on the oxford
            traces (published counts) and the regularity of the IPIN step intervals (10.4 leaves the
            fewest >0.9 s gaps without adding <0.45 s intervals); aymdi counts 168-170 for anything in
            10.3-10.8.
        min_step_interval_s : T_time; 0.35 s ~ 2.9 steps/s max (running cadence). At 0.30 s the
            front-pocket trace double-counts (heel strike + push-off).
        step_rel_threshold, step_peak_avg_steps : adaptive peak threshold (0 = off): a peak must
            also exceed ``g + rho (hbar - g)``, ``hbar`` = running mean of the last
            ~``step_peak_avg_steps`` confirmed peak heights (forgotten after a pause of two
            strides), so the secondary peaks of one step (heel strike / push-off) are not counted
            when the walker's peaks are high; no per-position tuning.
        max_stride_s : longest step interval whose samples are used for the Weinberg range and
            the mean heading (the first step after a stop uses only this much history).
    Step length (Weinberg)
        weinberg_k : K (see :data:`DEFAULT_WEINBERG_K`); per user, calibrate with
            :func:`src.pdr.step_length.calibrate_weinberg_k`. K depends on step_window_s and
            vertical (re-calibrate when changing them).
        vertical : ``"attitude"`` = vertical component of the specific force from the
            orientation filter (needs a gyroscope); ``"magnitude"`` = |a| (fallback when there is no
            gyroscope). ``"auto"`` picks ``attitude`` when a gyroscope is present.
        step_length_rel_std : sigma_L / L for ``PDRResult.step_length_var`` (0.15).
    Orientation (Madgwick MARG)
        beta : gain after start-up, rad/s. 0.05 = Madgwick's rule beta = sqrt(3/4) w_err with a
            gyro error of ~3.3 deg/s (phone gyros); also the choice of ``python -m src.pdr.crossval
            grid=steps`` on ipin2023/more/ among 0.02 / 0.05 / 0.1 (mean p75 5.25 / 3.49 / 3.67 m,
            before gyro-bias learning).
        beta_init, init_s : gain 1.0 for the first 1 s (fast convergence from the e-compass start).
        forward_axis : device axis that points in the walking direction (Android y = top edge,
            phone held in front); its horizontal projection defines the heading.
    MDR (magnetic disturbance rejection)
        The defaults of this group are the choice of the nested procedure of ``python -m
        src.pdr.crossval nested=true`` (:func:`src.pdr.crossval.choose_nested_on_all`: the heading
        filter by leave-one-route-out, then its parameters, lowest mean p75 at the POSI points, fixed
        grid ``GRIDS["nested_mdr"]``) run on all fifteen IPIN 2023 logs of ``ipin2023/more/``
        (absolute heading, declination +4.0 deg): ``kf`` with drift 0.3 deg/sqrt(s), 5 deg base,
        10 deg/uT, 1 deg per deg of QSF change over 0.5 s, gyro bias learned (20 s), no adaptive
        variance. The figures reported for those logs are the nested cross-validated ones (mean p75
        4.42 m against 3.84 m (session 23) for ``pdr=madgwick_no_mdr`` chosen the same way: on unseen routes the
        MDR does not pay); aymdi-loop, oxford, xio, ILC and IPIN trial 01
        repetition 01 (same route as a dev log: not independent) never took part in the choice.
        use_mdr : False = ablation (alpha always 1; in ``kf`` mode the magnetometer variance stays
            at its base value and nothing is gated).
        mdr_mode : one of two architectures.
            *Madgwick MARG with a weight* -- ``"band"``: the field is trusted iff |mean|m| - m_ref| < mdr_t_m and
            |mean I - I_ref| < mdr_t_i; ``"paper"`` -- the paper's one-sided form, trusted iff
            mean|m| < T_m and mean I < T_I with T_m = mdr_paper_t_m, T_I = mdr_paper_t_i_deg, or, when
            those are None, the upper edges of the band (m_ref + mdr_t_m, I_ref + mdr_t_i). The band (the
            previous default, ``pdr=band``) is preferred over ``paper`` because a disturbance can lower the field as well as raise it (steel
            structures shield; the IPIN museum reads 20-45 uT against ~49 uT from the IGRF); the
            one-sided test accepts any weakened field.
            ``I`` is the inclination (dip below the horizon) between the field and the filter's
            horizontal plane, i.e. 90 deg minus the angle between the field and "up".
            *Magnetic offset filter* (default) -- orientation from gyro + accelerometer only
            (Madgwick IMU), heading = gyro heading + an offset ``d`` that the magnetometer
            corrects: ``z = -(direction of the horizontal field in the gyro frame)``. ``mdr_mode``
            is a ``+``-joined set of tests: ``"kf"`` -- Kalman filter on ``d``: ``P`` grows by
            ``mdr_kf_drift_dps^2`` per second (gyro drift; this is the growing heading variance
            while coasting, reported as ``heading_var``), each sample's variance is
            ``mdr_kf_mag_std_deg^2 + (mdr_kf_deg_per_ut * (|m| - m_ref))^2 +
            (mdr_kf_deg_per_dip_deg * (I - I_ref))^2 + (mdr_kf_qsf_gain * dz)^2`` where ``dz`` is the
            change of ``z`` over ``mdr_qsf_window_s`` (0 for a quasi-static field, Afzal et al. 2011),
            optional innovation gate ``mdr_kf_gate`` (sigmas, 0 = off), optional second state
            (the offset's drift rate = gyro yaw bias, random walk ``mdr_kf_rate_rw_dps`` deg/s per
            sqrt(s), bounded by ``mdr_max_rate_dps``; 0 = off: it did not help on the dev logs),
            optional per-walk adaptive base variance ``mdr_kf_adapt_tau_s`` (s, 0 = off: the base
            variance becomes the running mean, with this time constant, of the squared innovation
            ``(z - d)^2`` less ``P``, never below ``mdr_kf_mag_std_deg^2``: a walk whose compass
            keeps disagreeing with the gyro-propagated offset trusts it less), optional offline
            Rauch-Tung-Striebel smoothing ``mdr_kf_smooth`` (:mod:`src.pdr.smooth`: a backward pass
            over the filtered offsets, so a stretch where the walker coasts on the gyro is bridged
            by the trusted field on BOTH sides instead of extrapolated from the last one; not causal,
            so :func:`src.pdr.pipeline.run_pdr` only, never the streaming PDR; needs
            ``mdr_kf_rate_rw_dps = 0``; off by default, see ``GRIDS["nested_mdr_smooth"]``),
            optional offline two-track blend ``mdr_blend_nomdr`` (any ``mdr_mode``, with MDR on: each
            heading is the weighted circular mean of this filter's and the no-MDR Madgwick MARG
            filter's, weight ``w`` on the latter, 0 = off; or, with ``mdr_blend_std_deg`` = s > 0, the
            per-sample weight ``P / (P + s^2)`` from this filter's posterior variance ``P``;
            :mod:`src.pdr.blend`; batch only); ``"qsf"`` -- hard
            quasi-static-field test ``|dz| < mdr_qsf_deg``; ``"xio"`` -- x-io Fusion's rejection
            ``|z - d| < mdr_xio_deg`` with its recovery trigger ``mdr_recover_s`` (rejected that long:
            ``d`` is reset to the magnetometer); ``"magdip"`` -- band on magnitude/dip against a
            reference that adapts with time constant ``mdr_ref_tau_s`` while the field is trusted
            (0 = fixed). Without ``kf`` the offset follows trusted samples with time constant
            ``mdr_offset_tau_s`` and, when ``mdr_rate_tau_s`` > 0, also learns its drift rate
            (bounded by ``mdr_max_rate_dps``) so gyro-only coasting continues the drift; coasting
            is bounded by ``mdr_recover_s``.
        gyro_bias_tau_s, gyro_static_rad_s : gyro bias learned while |w - b| < gyro_static_rad_s
            with this time constant (0 = off). The test is on the gyro alone, so it learns whenever
            the phone turns slower than 0.1 rad/s: standing, but also walking straight (92 % of the
            updates on the aymdi loop fall between steps) -- a high-pass on slow rotation, not a
            standstill estimate. A turn held below that rate is absorbed with this time constant
            (120 s at 0.06 rad/s: 1.2 of 7.2 rad kept); pedestrian turns are faster. On
            by default (20 s): the IPIN phones' yaw rate is biased by up to ~0.5 deg/s (route 27:
            gyro-only heading drifts ~60 deg in 2 min against the magnetometer), and the offset
            filter can only absorb a bias through its random walk. Chosen by ``python -m
            src.pdr.crossval nested=true`` (0 or 20 s in its grid; 5 s and 20 s were
            both better than off for all three static thresholds 0.05/0.1/0.2 rad/s on all logs).
        mdr_window_s : trailing averaging window of |m| and I (1 s).
        mdr_t_m : band half-width, uT (5 uT ~ 10 % of the Earth field).
        mdr_t_i_deg : band half-width, degrees (10).
        mdr_hold_s : alpha returns to 1 only after the field has stayed in the band this long (0; 2 s
            in ``pdr=band``/``pdr=paper``): a field passing *through* the band while the walker crosses a disturbance is
            not trusted. 0 = the paper's instantaneous switch. (T_m, T_I, hold and beta were chosen on
            a small grid where MDR was not worse than no MDR on IPIN (both heading modes) and aymdi
            (loop closure) -- see the report / bench --sweep; the choice is sensitive.)
        mdr_ref : how the band centre is obtained: ``"static"`` -- median over the first
            stationary stretch of mdr_ref_window_s (gyro norm < mdr_static_gyr, starting within the
            first mdr_ref_search_s; falls back to ``"window"``), ``"window"`` -- median over
            [mdr_ref_t0, mdr_ref_t0 + mdr_ref_window_s] (default: the first seconds; recording time,
            s; a window outside the recording is a DataError), ``"given"`` -- mdr_m_ref (uT) / mdr_i_ref_deg.
    Heading
        heading_mode : ``"absolute"`` (magnetometer + declination), ``"initial"`` (rotate so the
            first step's heading is ``initial_heading``), ``"gt_segment"`` (rotate so the mean
            heading of the steps between the first two ground-truth points matches that segment),
            ``"auto"`` = absolute if a magnetometer is present, else initial.
        declination_deg : magnetic declination, east positive (true azimuth = magnetic + D).
        initial_heading : psi of the first step for ``"initial"`` (rad, CCW from east; default 0).
        heading_average : heading of a step = circular mean over its samples (else the value at
            the peak).
    Yaw-variance model (PDRResult.heading_var) -- only without the ``kf`` test, i.e. for
    ``mdr_mode`` ``band``/``paper`` (and ``qsf``/``xio``/``magdip`` not joined with ``kf``). In the
    default ``kf`` mode these eight options have no effect: ``heading_var`` is the offset filter's
    variance ``P`` (``mdr_kf_drift_dps``, ``mdr_kf_mag_std_deg``... above).
        gyro_noise : white-noise density, rad/s/sqrt(Hz).
        gyro_bias_std : initial yaw-rate bias std, rad/s; gyro_bias_rw : bias random walk,
            rad/s/sqrt(s).
        mag_noise : magnetometer noise, uT; acc_noise : accelerometer noise incl. unmodelled
            linear acceleration seen by the tilt estimate, m/s^2; mag_heading_floor_deg : residual
            (undetected) disturbance of the magnetometer heading. Together:
            R_mag = (mag_noise / B_h)^2 + (tan(I) acc_noise / g)^2 + floor^2.
        mag_tau_s : time constant with which the filter pulls yaw to the magnetometer.
        align_heading_std_deg : initial yaw std in the aligned heading modes.
        heading_std_floor_deg : added in quadrature to every step's reported yaw std
            (``heading_var = min(var + radians(floor)^2, pi^2)``): the error the filter model does not see (gait
            sway in the step heading, residual field disturbances); 0 = off. conf/pdr/default.yaml
            sets it from the heading error measured on data not used for reporting.
    Heuristic drift elimination (:mod:`src.pdr.hde`; after the heading filter, causal, batch = streaming)
        hde : on / off (off by default: it assumes the walk mostly follows the axes of a
            rectangular building or street grid).
        hde_axis_deg : the building's axis, degrees CCW from east in the output heading frame
            (any of its four directions); null = estimated from the walk's straight steps once
            ``hde_min_length_m`` of them are in.
        hde_gain : fraction of the gap to the nearest axis closed per straight step.
        hde_straight_deg, hde_window : a step is straight when the previous ``hde_window`` step
            headings lie within ``hde_straight_deg`` of its own.
        hde_snap_deg : only gaps smaller than this are closed (turns and diagonal corridors are left
            alone).
    Start
        start : ``"auto"`` -- at the first ground-truth point (time and position) when the
            recording has ``gt_points``, else at the first sample at (0, 0); ``"recording"``;
            ``"gt"``.
    """

    # step detection
    step_window_s: float = 0.15
    peak_threshold: float = 10.4
    min_step_interval_s: float = 0.35
    max_stride_s: float = 1.5
    step_rel_threshold: float = 0.4
    step_peak_avg_steps: float = 4.0
    # step length
    weinberg_k: float = DEFAULT_WEINBERG_K
    vertical: str = "auto"
    step_length_rel_std: float = 0.15
    # orientation
    beta: float = 0.05
    beta_init: float = 1.0
    init_s: float = 1.0
    forward_axis: tuple[float, float, float] = (0.0, 1.0, 0.0)
    # MDR
    use_mdr: bool = True
    mdr_mode: str = "kf"
    mdr_window_s: float = 1.0
    mdr_t_m: float = 5.0
    mdr_t_i_deg: float = 10.0
    mdr_hold_s: float = 0.0
    mdr_paper_t_m: float | None = None
    mdr_paper_t_i_deg: float | None = None
    mdr_ref: str = "static"
    mdr_m_ref: float | None = None
    mdr_i_ref_deg: float | None = None
    mdr_ref_window_s: float = 2.0
    mdr_ref_t0: float | None = None
    mdr_ref_search_s: float = 60.0
    mdr_static_gyr: float = 0.25
    mdr_qsf_deg: float = 5.0
    mdr_qsf_window_s: float = 0.5
    mdr_xio_deg: float = 10.0
    mdr_recover_s: float = 0.0
    mdr_ref_tau_s: float = 0.0
    mdr_offset_tau_s: float = 2.0
    mdr_rate_tau_s: float = 0.0
    mdr_max_rate_dps: float = 1.0
    mdr_kf_drift_dps: float = 0.3
    mdr_kf_mag_std_deg: float = 5.0
    mdr_kf_deg_per_ut: float = 10.0
    mdr_kf_deg_per_dip_deg: float = 0.0
    mdr_kf_gate: float = 0.0
    mdr_kf_qsf_gain: float = 1.0
    mdr_kf_rate_rw_dps: float = 0.0
    mdr_kf_adapt_tau_s: float = 0.0
    mdr_kf_smooth: bool = False
    mdr_blend_nomdr: float = 0.0
    mdr_blend_std_deg: float = 0.0
    # gyro bias while (nearly) static
    gyro_bias_tau_s: float = 20.0
    gyro_static_rad_s: float = 0.1
    # heading
    heading_mode: str = "auto"
    declination_deg: float = 0.0
    initial_heading: float | None = None
    heading_average: bool = True
    # yaw-variance model
    gyro_noise: float = 0.003
    gyro_bias_std: float = 0.005
    gyro_bias_rw: float = 1e-4
    mag_noise: float = 0.5
    acc_noise: float = 0.3
    mag_heading_floor_deg: float = 5.0
    mag_tau_s: float = 1.0
    align_heading_std_deg: float = 3.0
    heading_std_floor_deg: float = 5.0  # conf/pdr/default.yaml: calibrated on simulated walk seeds 10-12
    # heuristic drift elimination (src/pdr/hde.py): off by default
    hde: bool = False
    hde_axis_deg: float | None = None
    hde_gain: float = 0.2
    hde_straight_deg: float = 10.0
    hde_window: int = 3
    hde_snap_deg: float = 15.0
    hde_min_length_m: float = 30.0
    # start
    start: str = "auto"

    def __post_init__(self) -> None:
        self.forward_axis = tuple(float(v) for v in self.forward_axis)  # type: ignore[assignment]
        for f in fields(self):  # numpy scalars (np.float32(0.43), np.int64(11), np.bool_) as Python numbers
            v = getattr(self, f.name)
            if isinstance(v, np.generic):
                setattr(self, f.name, v.item())
        self.validate()

    def validate(self) -> None:
        """Raise ``ValueError`` for out-of-range, non-finite or unknown options (one line naming the field)."""
        for f in fields(self):  # the type first: a string or a bool is no number (any real number type is)
            v = getattr(self, f.name)
            if f.type in ("float", "float | None") and not (_is_num(v) or (v is None and f.type == "float | None")):
                raise ValueError(f"PDRConfig.{f.name} must be a finite number"
                                 f"{' or null' if f.type == 'float | None' else ''}, got {v!r}")

        def pos(name: str) -> None:
            v = getattr(self, name)
            if not (_is_num(v) and np.isfinite(v) and v > 0):
                raise ValueError(f"PDRConfig.{name} must be > 0, got {v!r}")
        for name in ("step_window_s", "peak_threshold", "step_peak_avg_steps", "min_step_interval_s", "max_stride_s", "weinberg_k",
                     "beta", "mdr_window_s", "mdr_t_m", "mdr_t_i_deg", "mdr_ref_window_s", "mag_tau_s"):
            pos(name)
        self.mdr_strategies()
        for name in ("mdr_qsf_deg", "mdr_qsf_window_s", "mdr_xio_deg", "mdr_offset_tau_s", "mdr_kf_mag_std_deg"):
            pos(name)
        for name in ("mdr_recover_s", "mdr_ref_tau_s", "mdr_rate_tau_s", "mdr_max_rate_dps", "gyro_bias_tau_s",
                     "gyro_static_rad_s", "mdr_kf_drift_dps", "mdr_kf_deg_per_ut",
                     "mdr_kf_deg_per_dip_deg", "mdr_kf_gate", "mdr_kf_qsf_gain", "mdr_kf_rate_rw_dps", "mdr_kf_adapt_tau_s",
                     "step_rel_threshold", "heading_std_floor_deg"):
            v = getattr(self, name)
            if not (_is_num(v) and np.isfinite(v) and v >= 0):
                raise ValueError(f"PDRConfig.{name} must be >= 0 (0 = off), got {v!r}")
        choices = {"vertical": ("auto", "attitude", "magnitude"),
                   "mdr_ref": ("static", "window", "given"),
                   "heading_mode": ("auto", "absolute", "initial", "gt_segment"),
                   "start": ("auto", "recording", "gt")}
        for name, ok in choices.items():
            if getattr(self, name) not in ok:
                raise ValueError(f"PDRConfig.{name} must be one of {ok}, got {getattr(self, name)!r}")
        if not isinstance(self.mdr_kf_smooth, (bool, np.bool_)):
            raise ValueError(f"PDRConfig.mdr_kf_smooth must be true or false, got {self.mdr_kf_smooth!r}")
        if self.mdr_kf_smooth and ("kf" not in self.mdr_strategies() or self.mdr_kf_rate_rw_dps > 0):
            raise ValueError("PDRConfig.mdr_kf_smooth needs the Kalman offset filter (mdr_mode with 'kf') "
                             f"without the drift-rate state (mdr_kf_rate_rw_dps=0); got mdr_mode={self.mdr_mode!r}, "
                             f"mdr_kf_rate_rw_dps={self.mdr_kf_rate_rw_dps!r}")
        v = self.mdr_blend_nomdr
        if isinstance(v, bool) or not (_is_num(v) and np.isfinite(v) and 0.0 <= v <= 1.0):
            raise ValueError(f"PDRConfig.mdr_blend_nomdr must be a weight in [0, 1] (0 = off), got {v!r}")
        v = self.mdr_blend_std_deg
        if isinstance(v, bool) or not (_is_num(v) and np.isfinite(v) and v >= 0):
            raise ValueError(f"PDRConfig.mdr_blend_std_deg must be >= 0 degrees (0 = off), got {v!r}")
        if v > 0 and self.mdr_blend_nomdr > 0:
            raise ValueError("PDRConfig.mdr_blend_std_deg (variance-weighted blend) and mdr_blend_nomdr (fixed "
                             "weight) exclude each other; set one of them to 0")
        if not isinstance(self.hde, (bool, np.bool_)):
            raise ValueError(f"PDRConfig.hde must be true or false, got {self.hde!r}")
        for name in ("hde_gain", "hde_straight_deg", "hde_snap_deg"):
            pos(name)
        if not self.hde_gain <= 1.0:
            raise ValueError(f"PDRConfig.hde_gain must be in (0, 1], got {self.hde_gain!r}")
        if isinstance(self.hde_window, bool) or not isinstance(self.hde_window, (int, np.integer)) or self.hde_window < 1:
            raise ValueError(f"PDRConfig.hde_window must be a whole number of steps >= 1, got {self.hde_window!r}")
        v = self.hde_min_length_m
        if isinstance(v, bool) or not (_is_num(v) and np.isfinite(v) and v >= 0):
            raise ValueError(f"PDRConfig.hde_min_length_m must be >= 0 m, got {v!r}")
        v = self.hde_axis_deg
        if v is not None and (isinstance(v, bool) or not (_is_num(v) and np.isfinite(v))):
            raise ValueError(f"PDRConfig.hde_axis_deg must be degrees CCW from east or null (estimated from the walk), got {v!r}")
        if self.mdr_ref == "given" and (self.mdr_m_ref is None or self.mdr_i_ref_deg is None):
            raise ValueError("PDRConfig.mdr_ref='given' needs mdr_m_ref and mdr_i_ref_deg")
        if (len(self.forward_axis) != 3 or not np.all(np.isfinite(self.forward_axis))
                or not np.linalg.norm(self.forward_axis) > 0):
            raise ValueError(f"PDRConfig.forward_axis must be a finite non-zero 3-vector, got {self.forward_axis}")
        # every float option (``float`` or ``float | None`` fields): a finite number (None where optional).
        # NaN went through silently as NaN positions, +-inf hung the angle wrapping
        for f in fields(self):
            if f.type not in ("float", "float | None"):
                continue
            v = getattr(self, f.name)
            if v is None and f.type == "float | None":
                continue
            if isinstance(v, (bool, np.bool_)) or not isinstance(v, numbers.Real) or not math.isfinite(v):
                what = "a finite number or null" if f.type == "float | None" else "a finite number"
                raise ValueError(f"PDRConfig.{f.name} must be {what}, got {v!r}")
        for name in ("step_length_rel_std", "beta_init", "init_s", "mdr_hold_s", "mdr_ref_search_s", "mdr_static_gyr",
                     "gyro_noise", "gyro_bias_std", "gyro_bias_rw", "mag_noise", "acc_noise", "mag_heading_floor_deg",
                     "align_heading_std_deg"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"PDRConfig.{name} must be >= 0, got {getattr(self, name)!r}")
        for name in ("mdr_paper_t_m", "mdr_m_ref"):
            v = getattr(self, name)
            if v is not None and not v > 0:
                raise ValueError(f"PDRConfig.{name} must be > 0 uT or null, got {v!r}")
        if self.mdr_i_ref_deg is not None and not -90.0 <= self.mdr_i_ref_deg <= 90.0:
            raise ValueError(f"PDRConfig.mdr_i_ref_deg must be an inclination in [-90, 90] degrees or null, "
                             f"got {self.mdr_i_ref_deg!r}")
        for name in ("use_mdr", "heading_average"):
            if not isinstance(getattr(self, name), (bool, np.bool_)):
                raise ValueError(f"PDRConfig.{name} must be true or false, got {getattr(self, name)!r}")

    def mdr_strategies(self) -> tuple[str, ...]:
        """The offset-filter tests named by ``mdr_mode`` (empty for ``band``/``paper``)."""
        if self.mdr_mode in ("band", "paper"):
            return ()
        toks = tuple(t.strip() for t in str(self.mdr_mode).split("+"))
        bad = [t for t in toks if t not in MDR_STRATEGIES]
        if bad or not toks:
            raise ValueError(f"PDRConfig.mdr_mode must be 'band', 'paper' or a '+'-joined set of "
                             f"{MDR_STRATEGIES}, got {self.mdr_mode!r}")
        return toks

    def to_dict(self) -> dict[str, Any]:
        """Plain dict (for JSON output)."""
        d = asdict(self)
        d["forward_axis"] = list(self.forward_axis)
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "PDRConfig":
        """Build from a mapping, ignoring ``_target_`` and rejecting unknown keys."""
        names = {f.name for f in fields(cls)}
        d = {k: v for k, v in dict(d).items() if k != "_target_"}
        unknown = set(d) - names
        if unknown:
            raise ValueError(f"unknown PDRConfig fields: {sorted(unknown)}")
        if "forward_axis" in d and d["forward_axis"] is not None:
            d["forward_axis"] = tuple(d["forward_axis"])
        return cls(**d)

    @classmethod
    def preset(cls, name: str, **overrides: Any) -> "PDRConfig":
        """The configuration of ``conf/pdr/<name>.yaml`` as ``pdr=<name>`` composes it (its
        ``defaults`` chain within the group first, then its own keys), then ``overrides``: for
        scripts outside Hydra (benchmarks)."""
        from pathlib import Path

        from omegaconf import OmegaConf

        group = Path(__file__).resolve().parents[2] / "conf" / "pdr"

        def load(n: str, seen: tuple[str, ...]) -> dict[str, Any]:
            f = group / f"{n}.yaml"
            if not f.is_file():
                raise ValueError(f"pdr preset {n!r}: no {f} (presets: {sorted(p.stem for p in group.glob('*.yaml'))})")
            if n in seen:
                raise ValueError(f"pdr preset {n!r}: its defaults chain loops ({' -> '.join(seen + (n,))})")
            own = OmegaConf.to_container(OmegaConf.load(f), resolve=True)
            out: dict[str, Any] = {}
            for d in own.pop("defaults", None) or []:
                if d != "_self_":
                    out.update(load(str(d), seen + (n,)))
            out.update(own)
            return out

        return cls.from_dict({**load(name, ()), **overrides})
