"""Incremental MDR-PDR: :class:`StreamingPDR` emits steps as samples arrive.

It drives the same numba kernel as :func:`src.pdr.pipeline.run_pdr` with persistent state, so
fed with the same uniformly resampled samples it reproduces the batch steps *exactly* (same
floats): indices, times, lengths, headings, heading variances and positions.

Latency: a step is emitted ``h + T_time`` samples after its peak (``h`` = half the
sliding-mean window; 7 + 35 samples = 0.42 s with the defaults at 100 Hz). At the very start, when the MDR
reference is learned from the data (``mdr_ref="static"``/``"window"``), samples are buffered
until the reference is determined (the first stationary 2 s, at most ``mdr_ref_search_s``; or the
window at ``mdr_ref_t0``, at most :attr:`StreamingPDR.REF_WAIT_S` past the first sample), then
processed at once; pass ``reference=`` to avoid that. Call :meth:`StreamingPDR.finish` at the end
of the data to flush the last pending step (batch does the same).

Heading modes: ``absolute`` (offset = -declination) and ``initial`` (offset fixed at the first
emitted step) work online; ``gt_segment`` needs the future, so give the rotation explicitly with
``heading_offset=`` (e.g. the batch result's ``heading_offset``).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from src.imu.recording import grid_tolerance
from src.imu.streams import _CANONICAL, _SENSOR_LABEL, ACC_UNITS, GYR_UNITS, MAG_UNITS, check_units
from src.pdr.config import MDRReference, PDRConfig
from src.pdr.core import (PDRCore, StepArrays, learn_mdr_reference, reference_ready, reference_waits_for_t0,
                          sample_outputs)
from src.pdr.kernel import integrate_steps, offset_wrapped
from src.utils.errors import DataError
from src.utils.validate import finite_number

__all__ = ["Step", "StreamingPDR"]

_UNITS = {"acc": ACC_UNITS, "gyr": GYR_UNITS, "mag": MAG_UNITS}


def _push_hint(sensor: str, unit: str | None) -> str:
    """What a :class:`StreamingPDR` user does about samples that look like ``unit`` (it takes no unit options)."""
    label, canon, table = _SENSOR_LABEL[sensor], _CANONICAL[sensor], _UNITS[sensor]
    if unit is None:
        return f"push {label} samples in {canon}"
    return f"multiply the {label} samples by {table[unit]:.6g} to convert {unit} to {canon} before pushing them"


@dataclass(frozen=True)
class Step:
    """One detected step (heading CCW from east, radians; position after the step, metres)."""

    t: float
    idx: int
    length: float
    heading: float
    heading_var: float
    x: float
    y: float
    step_length_var: float = 0.0


class StreamingPDR:
    """Online PDR over uniformly sampled data.

    Parameters
    ----------
    cfg : PDRConfig
        Same meaning as for :func:`run_pdr`.
    fs : float
        Sampling rate of the pushed samples, Hz (samples must be uniform at this rate).
    has_gyr, has_mag : bool
        Sensors that will be pushed (fixed for the stream).
    reference : MDRReference, optional
        Band-mode reference; default learned from the first samples like batch.
    start_t : float, optional
        Steps before this time are dropped (batch: first ground-truth point or first sample).
    start_xy : (2,) metres
        Start position.
    heading_offset : float, optional
        Rotation added to the raw magnetic heading; default from ``cfg.heading_mode``
        (absolute: -declination; initial: set at the first step).
    keep_samples : bool
        Keep per-sample outputs (alpha, heading, ...) of every processed sample, read through
        :attr:`samples`. ``heading`` is the aligned heading (batch ``heading_samples``: raw heading + offset,
        wrapped); NaN until the offset is known (``initial`` mode: the first emitted step, which fills the
        samples kept before it).
    """

    def __init__(self, cfg: PDRConfig | None, fs: float, *, has_gyr: bool = True, has_mag: bool = True,
                 reference: MDRReference | None = None, start_t: float | None = None,
                 start_xy: tuple[float, float] = (0.0, 0.0), heading_offset: float | None = None,
                 keep_samples: bool = False) -> None:
        self.cfg = cfg or PDRConfig()
        if self.cfg.mdr_kf_smooth:
            raise ValueError("PDRConfig.mdr_kf_smooth is an offline (backward) pass: batch run_pdr only, not streaming")
        if (self.cfg.mdr_blend_nomdr > 0 or self.cfg.mdr_blend_std_deg > 0) and self.cfg.use_mdr:
            raise ValueError("PDRConfig.mdr_blend_nomdr is an offline two-track blend: batch run_pdr only, not streaming")
        self.fs = finite_number("StreamingPDR", "fs", fs)
        if self.fs <= 0:
            raise ValueError(f"StreamingPDR: fs must be a positive sampling rate (Hz), got {fs!r}")
        if start_t is not None:
            start_t = finite_number("StreamingPDR", "start_t", start_t)
        if heading_offset is not None:
            heading_offset = finite_number("StreamingPDR", "heading_offset", heading_offset)
        try:
            x0, y0 = (float(v) for v in start_xy)
        except (TypeError, ValueError):
            raise ValueError(f"StreamingPDR: start_xy must be two finite numbers, got {start_xy!r}") from None
        if not (math.isfinite(x0) and math.isfinite(y0)):
            raise ValueError(f"StreamingPDR: start_xy must be two finite numbers, got {start_xy!r}")
        self.has_gyr = bool(has_gyr)
        self.has_mag = bool(has_mag)
        mode = self.cfg.heading_mode
        if mode == "auto":
            mode = "absolute" if has_mag else "initial"
        if mode == "gt_segment" and heading_offset is None:
            raise ValueError("heading_mode='gt_segment' needs heading_offset= in streaming")
        if mode == "absolute" and not has_mag and heading_offset is None:
            raise ValueError("absolute heading needs a magnetometer")
        if not has_gyr and mode != "initial":  # as run_pdr
            raise ValueError("heading needs a gyroscope; without one only step counts and lengths are meaningful "
                             "(use heading_mode='initial')")
        self.mode = mode
        self._offset = heading_offset
        if heading_offset is None and mode == "absolute":
            self._offset = -math.radians(self.cfg.declination_deg)
        self.reference = reference
        self.start_t = start_t
        self._xy = (x0, y0)
        self.core: PDRCore | None = None
        self._buf: list[tuple[np.ndarray, np.ndarray, np.ndarray | None, np.ndarray | None]] = []
        self._t_hist: np.ndarray | None = None
        self._n = 0
        self._checked = 0
        self._t_last: float | None = None      # last pushed time stamp (grid check across chunks)
        self._pushed = 0
        self._units_buf: list[tuple[np.ndarray | None, ...]] | None = []   # None once checked
        self._units_error = ""
        self._ref_error = ""                   # the MDR reference window cannot be had: the stream is refused
        self.keep_samples = keep_samples
        # kept per-sample outputs: one sample_outputs() store grown by doubling, its first _n_kept samples used
        # (a dict of views per piece cost ~1.5 KB a sample when pushed one sample at a time, 25x the outputs)
        self._kept: dict[str, np.ndarray] | None = None
        self._n_kept = 0
        self._hde = None
        if self.cfg.hde:
            from src.pdr.hde import DriftEliminator

            self._hde = DriftEliminator(self.cfg)

    # ------------------------------------------------------------------ api
    def push(self, t: np.ndarray | float, acc: np.ndarray, gyr: np.ndarray | None = None,
             mag: np.ndarray | None = None) -> list[Step]:
        """Add one sample (``acc`` shape (3,)) or a chunk (``acc`` (n, 3), ``t`` (n,)); return new steps."""
        t = np.atleast_1d(np.asarray(t, dtype=np.float64))
        acc = np.atleast_2d(np.asarray(acc, dtype=np.float64))
        gyr = None if gyr is None else np.atleast_2d(np.asarray(gyr, dtype=np.float64))
        mag = None if mag is None else np.atleast_2d(np.asarray(mag, dtype=np.float64))
        if t.ndim != 1:
            raise ValueError(f"StreamingPDR.push: t must be one time stamp or a 1-D array of them, got shape {t.shape}")
        if acc.shape != (t.shape[0], 3):
            raise ValueError(f"acc shape {acc.shape} does not match {t.shape[0]} time stamps")
        if self.has_gyr and (gyr is None or gyr.shape != acc.shape):
            raise ValueError("gyroscope samples required (has_gyr=True)")
        if self.has_mag and (mag is None or mag.shape != acc.shape):
            raise ValueError("magnetometer samples required (has_mag=True)")
        if self._units_error:
            raise ValueError(self._units_error)
        if self._ref_error:
            raise DataError(None, self._ref_error)
        self._check_chunk(t, acc, gyr if self.has_gyr else None, mag if self.has_mag else None)
        if t.shape[0] == 0:  # no new samples (e.g. an empty sensor callback): nothing to do
            return []
        if self._units_buf is not None:
            self._units_buf.append((acc, gyr if self.has_gyr else None, mag if self.has_mag else None))
            if sum(b[0].shape[0] for b in self._units_buf) >= max(1, int(round(self.UNITS_CHECK_S * self.fs))):
                self._check_units()
        if self.core is None:
            self._buf.append((t, acc, gyr, mag))
            return self._try_start()
        return self._run(t, acc, gyr, mag)

    def finish(self) -> list[Step]:
        """End of data: start if still buffering, then flush the pending step."""
        out: list[Step] = []
        if self._units_error:
            raise ValueError(self._units_error)
        if self._ref_error:
            raise DataError(None, self._ref_error)
        if self._units_buf:
            self._check_units()
        if self.core is None:
            if not self._buf:
                return out
            out += self._start_now()
        assert self.core is not None
        out += self._emit(self.core.flush())
        return out

    @property
    def samples(self) -> list[dict[str, np.ndarray]]:
        """The kept per-sample outputs (``keep_samples=True``): a list of one dict of arrays over every sample
        processed so far (keys as :func:`src.pdr.core.sample_outputs`, plus an empty ``doff``); ``[]`` before
        any. The arrays are views of the store, valid until the next :meth:`push` (copy them to keep them)."""
        if self._kept is None or not self._n_kept:
            return []
        n = self._n_kept
        d = {k: v[:n] for k, v in self._kept.items()}
        d["doff"] = np.empty(0)   # the offline smoother's per-sample offset: never written in streaming
        return [d]

    def _keep(self, out: dict[str, np.ndarray]) -> slice:
        """Append one piece's per-sample outputs to the store (amortised doubling); its slice there."""
        n0, m = self._n_kept, out["psi_raw"].shape[0]
        cap = 0 if self._kept is None else self._kept["psi_raw"].shape[0]
        if n0 + m > cap:
            new = sample_outputs(max(2 * cap, n0 + m, 1024))
            if self._kept is not None:
                for k, v in new.items():
                    v[:n0] = self._kept[k][:n0]
            self._kept = new
        for k, v in self._kept.items():
            v[n0:n0 + m] = out[k]
        self._n_kept = n0 + m
        return slice(n0, n0 + m)

    @property
    def heading_offset(self) -> float | None:
        """Rotation in use (None until known in ``initial`` mode)."""
        return self._offset

    @property
    def position(self) -> tuple[float, float]:
        """Current position (after the last emitted step)."""
        return self._xy

    # ------------------------------------------------------------ internals
    #: seconds of samples whose units are checked, as the batch readers check a whole recording
    #: (acceleration in g pushed as m/s^2 gave 0 steps without a word); processing does not wait for it
    UNITS_CHECK_S = 1.0
    #: seconds past the first sample that a stream waits, buffering every sample, for the MDR reference window
    #: at ``mdr_ref_t0``; a later one is refused (batch takes any t0 inside the recording; a stream has no end
    #: to check it against, and one on another clock buffered forever without a word)
    REF_WAIT_S = 600.0
    #: largest median field (uT) of the checked first second (batch: 150 over a whole recording; a phone may
    #: start next to a disturbance)
    UNITS_MAG_MAX_UT = 500.0

    def _check_units(self) -> None:
        """:func:`src.imu.streams.check_units` on the first :attr:`UNITS_CHECK_S` of samples; a failure makes
        this stream unusable (every later ``push`` / ``finish`` raises the same one-line error)."""
        buf, self._units_buf = self._units_buf or [], None
        for j, sensor in enumerate(("acc", "gyr", "mag")):
            if buf and buf[0][j] is not None:
                x = np.concatenate([b[j] for b in buf])
                try:
                    check_units(x, sensor, hint=_push_hint, mag_max_ut=self.UNITS_MAG_MAX_UT)
                except DataError as e:
                    self._units_error = f"StreamingPDR.push: the first {len(x)} samples: {e}; start a new StreamingPDR"
                    raise ValueError(self._units_error) from None

    def _check_chunk(self, t: np.ndarray, acc: np.ndarray, gyr: np.ndarray | None, mag: np.ndarray | None) -> None:
        """As :meth:`Recording.validate` does for batch: finite samples on the uniform grid at ``fs``,
        continuing the previous chunk (a NaN froze the heading or lost steps; a gap was integrated as
        one sample interval). Nothing is consumed when a chunk is refused."""
        n = t.shape[0]
        if n == 0:
            return
        for name, x in (("acc", acc), ("gyr", gyr), ("mag", mag)):
            if x is not None and not np.all(np.isfinite(x)):
                k = int(np.flatnonzero(~np.all(np.isfinite(x), axis=1))[0])
                raise ValueError(f"StreamingPDR.push: {name} sample {self._pushed + k} is NaN or infinite "
                                 f"(fill or drop it before pushing, as batch resampling does)")
        tt = t if self._t_last is None else np.concatenate([[self._t_last], t])
        if not np.all(np.isfinite(tt)):
            raise ValueError(f"StreamingPDR.push: time stamp near sample {self._pushed} is not finite")
        if tt.shape[0] > 1:
            dt = np.diff(tt)
            tol = grid_tolerance(self.fs, tt)
            bad = np.flatnonzero(np.abs(dt - 1.0 / self.fs) > tol)
            if bad.size:
                k = self._pushed + int(bad[0]) - (0 if self._t_last is None else 1)
                raise ValueError(f"StreamingPDR.push: time stamps are not on the uniform {self.fs:g} Hz grid at "
                                 f"sample {k + 1} (step {dt[bad[0]]:.6g} s; resample the stream first)")
        self._t_last = float(t[-1])
        self._pushed += n

    def _concat_buf(self):
        t = np.concatenate([b[0] for b in self._buf])
        acc = np.concatenate([b[1] for b in self._buf])
        gyr = np.concatenate([b[2] for b in self._buf]) if self.has_gyr else None
        mag = np.concatenate([b[3] for b in self._buf]) if self.has_mag else None
        return t, acc, gyr, mag

    def _try_start(self) -> list[Step]:
        if self.has_mag and self.reference is None:
            # The reference depends only on a prefix of the data, so starting a little later than
            # the earliest possible moment changes nothing; check every ~0.25 s of data (keeps
            # sample-by-sample pushing linear in time).
            nbuf = sum(b[0].shape[0] for b in self._buf)
            if nbuf - self._checked < max(1, int(self.fs // 4)):
                return []
            self._checked = nbuf
            t, acc, gyr, mag = self._concat_buf()
            self._buf = [(t, acc, gyr, mag)]
            if not reference_ready(t, gyr, self.cfg, self.fs):
                t0 = self.cfg.mdr_ref_t0
                if reference_waits_for_t0(t, gyr, self.cfg, self.fs) and t0 - t[0] > self.REF_WAIT_S:
                    self._buf = []
                    self._ref_error = (f"StreamingPDR.push: pdr.mdr_ref_t0={t0:.3f} s is outside the recording's "
                                       f"first {self.REF_WAIT_S:g} s ({t[0]:.3f} .. {t[0] + self.REF_WAIT_S:.3f} s): a "
                                       f"stream waits at most StreamingPDR.REF_WAIT_S for its magnetic reference "
                                       f"window, buffering every sample (is mdr_ref_t0 on the stream's clock? or "
                                       f"pass reference=)")
                    raise DataError(None, self._ref_error)
                return []
        return self._start_now()

    def _start_now(self) -> list[Step]:
        t, acc, gyr, mag = self._concat_buf()
        self._buf = []
        if self.has_mag and self.reference is None:
            try:
                self.reference = learn_mdr_reference(t, acc, gyr, mag, self.cfg, self.fs)
            except DataError as e:  # mdr_ref_t0 outside the samples: refused for good, as batch refuses it
                self._ref_error = f"StreamingPDR: pdr.{e}"
                raise DataError(None, self._ref_error) from None
        self.core = PDRCore(self.cfg, self.fs, self.has_gyr, self.has_mag, self.reference if self.has_mag else None,
                            acc[0], None if mag is None else mag[0], aligned=(self.mode != "absolute"))
        if self.start_t is None:
            self.start_t = float(t[0])
        self._t_hist = np.zeros(self.core.state["hist_f"].shape[0])
        return self._run(t, acc, gyr, mag)

    def _run(self, t, acc, gyr, mag) -> list[Step]:
        assert self.core is not None and self._t_hist is not None
        H = self._t_hist.shape[0]
        out_all: list[Step] = []
        # process in pieces no longer than the history ring so step times stay available
        step = max(1, H - self.core.latency - 8)
        for a in range(0, t.shape[0], step):
            b = min(t.shape[0], a + step)
            k0 = self._n
            self._t_hist[(k0 + np.arange(b - a)) % H] = t[a:b]
            out, steps = self.core.process(acc[a:b], None if gyr is None else gyr[a:b],
                                           None if mag is None else mag[a:b])
            self._n += b - a
            if self.keep_samples:  # the kernel leaves "heading" unwritten: NaN until the offset is known
                out["heading"].fill(np.nan)
                piece = self._keep(out)
            out_all += self._emit(steps)
            if self.keep_samples and self._offset is not None:
                assert self._kept is not None
                offset_wrapped(self._kept["psi_raw"][piece], float(self._offset), self._kept["heading"][piece])
        return out_all

    def _emit(self, s: StepArrays) -> list[Step]:
        if len(s) == 0:
            return []
        assert self._t_hist is not None and self.start_t is not None
        H = self._t_hist.shape[0]
        st = self._t_hist[s.idx % H]
        keep = st >= self.start_t
        if not np.any(keep):
            return []
        idx, st = s.idx[keep], st[keep]
        length, psi_raw = s.length[keep], s.psi_raw[keep]
        var = np.minimum(s.var[keep] + math.radians(self.cfg.heading_std_floor_deg) ** 2, math.pi ** 2)  # as run_pdr
        if self._offset is None:  # initial mode: fix the rotation at the first step
            target = 0.0 if self.cfg.initial_heading is None else float(self.cfg.initial_heading)
            self._offset = target - float(psi_raw[0])
            if self._kept is not None:  # the samples kept before the offset was known
                n = self._n_kept
                offset_wrapped(self._kept["psi_raw"][:n], float(self._offset), self._kept["heading"][:n])
        psi = np.empty_like(psi_raw)
        xy = np.empty((length.shape[0] + 1, 2))
        integrate_steps(length, psi_raw, float(self._offset), self._xy[0], self._xy[1], psi, xy)
        if self._hde is not None:  # heuristic drift elimination, causal (as run_pdr)
            psi = self._hde(psi, length)
            integrate_steps(length, psi, 0.0, self._xy[0], self._xy[1], psi, xy)
        self._xy = (float(xy[-1, 0]), float(xy[-1, 1]))
        rel = self.cfg.step_length_rel_std
        new = [Step(t=float(st[i]), idx=int(idx[i]), length=float(length[i]), heading=float(psi[i]),
                    heading_var=float(var[i]), x=float(xy[i + 1, 0]), y=float(xy[i + 1, 1]),
                    step_length_var=float((rel * length[i]) ** 2)) for i in range(length.shape[0])]
        return new
