"""Streaming (online) localisation: IMU samples and visual candidates in, fused positions out.

The filter is the one ``fusion_cfg.filter`` selects (:func:`src.fusion.kalman.make_filter`); the
online result is always causal (``smoother=rts`` applies to the batch :func:`fuse` only).

:class:`StreamingLocalizer` wraps :class:`src.pdr.online.StreamingPDR` (steps from raw IMU
samples) and the same :class:`src.fusion.kalman.FusionFilter` that the batch :func:`fuse` uses.
Candidate lists pushed with time ``t`` wait until the first step whose time is ``>= t`` (the
next step) and are applied there — the same rule as the batch API, so feeding a recording
sample by sample, with the candidate lists pushed in time order between the samples and the localizer
started at ``start_t=pdr.start_t`` (the batch PDR's start, which ``fuse`` takes as ``t[0]``), reproduces
``fuse(pdr := run_pdr(rec, cfg), observations, fusion_cfg)`` exactly (``t`` included).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np

from src.fusion.kalman import RANK_NONE, FusionConfig, FusionResult, make_filter
from src.utils.validate import finite_number

__all__ = ["StreamingLocalizer", "LocalizedStep"]


@dataclass
class LocalizedStep:
    """One fused step as returned by :meth:`StreamingLocalizer.push_imu` / :meth:`push_step`."""

    idx: int                 #: step number (0-based)
    t: float                 #: step time (s)
    xy: np.ndarray           #: (2,) fused position
    cov: np.ndarray          #: (2, 2) covariance
    threshold: float         #: GES threshold at this step
    accepted: bool           #: a visual update was applied
    ranks: list[int]         #: used rank of each candidate list applied here
    step: Any = None         #: the PDR step object this came from


def _number(step: Any, name: str, idx: int, what: str) -> float:
    """``float(step.<name>)``, or one ValueError line naming the step and the field (missing, None, text)."""
    try:
        return float(getattr(step, name))
    except AttributeError as e:
        raise ValueError(f"StreamingLocalizer.push_step: {what} {idx} lacks a field ({e})") from None
    except (TypeError, ValueError):
        raise ValueError(f"StreamingLocalizer.push_step: {what} {idx} {name} must be a number, "
                         f"got {getattr(step, name)!r}") from None


class StreamingLocalizer:
    """Online PDR + VPR fusion.

    Parameters
    ----------
    pdr_cfg : :class:`src.pdr.pipeline.PDRConfig` for the internal StreamingPDR, or None to
        feed precomputed steps through :meth:`push_step` only.
    fusion_cfg : fusion parameters.
    fs : IMU sampling rate (Hz).
    start_xy : (2,) start position (m).
    start_cov : (2, 2) start covariance (default ``fusion_cfg.init_std^2 I``).
    start_t : time of the start position (s); the internal StreamingPDR drops steps before it
        (batch ``run_pdr`` starts at the first ground-truth point), and :meth:`result` uses it as ``t[0]``
        (default: the internal StreamingPDR's start, its first sample; without pdr_cfg the first step's time).
    observer : optional ``observer(beacons, images) -> candidate lists`` used by :meth:`push_image`.
    **pdr_kwargs : further keyword arguments of :class:`src.pdr.online.StreamingPDR`
        (``has_gyr``, ``has_mag``, ``reference``, ``heading_offset``, ...).
    """

    def __init__(self, pdr_cfg: Any, fusion_cfg: FusionConfig, fs: float, start_xy: Sequence[float],
                 start_cov: np.ndarray | None = None, start_t: float | None = None, observer: Any = None,
                 **pdr_kwargs: Any):
        self.fusion_cfg = fusion_cfg
        self.fs = finite_number("StreamingLocalizer", "fs", fs)
        if self.fs <= 0:
            raise ValueError(f"StreamingLocalizer: fs must be a positive sampling rate (Hz), got {fs!r}")
        if start_t is not None:
            start_t = finite_number("StreamingLocalizer", "start_t", start_t)
        self._filter = make_filter(fusion_cfg, start_xy, start_cov)  # causal: no RTS smoothing online
        self._pdr = None
        self._pdr_alt = None
        if pdr_cfg is not None:
            from src.pdr.online import StreamingPDR

            xy0 = np.asarray(start_xy, dtype=np.float64).reshape(2)
            self._pdr = StreamingPDR(pdr_cfg, fs, start_t=start_t, start_xy=(float(xy0[0]), float(xy0[1])),
                                     **pdr_kwargs)
            if fusion_cfg.filter == "imm":  # the two-track bank: the other PDR (MDR switched) in lockstep
                from dataclasses import replace

                self._pdr_alt = StreamingPDR(replace(pdr_cfg, use_mdr=not pdr_cfg.use_mdr), fs, start_t=start_t,
                                             start_xy=(float(xy0[0]), float(xy0[1])), **pdr_kwargs)
        self._pending: list[tuple[int, float, np.ndarray]] = []  # (push number, t, candidates)
        self._num_obs = 0
        self._used_rank: list[int] = []
        self._obs_step: list[int] = []
        self._start_t = start_t
        self._observer = observer  # images -> candidate lists (src.localization.observer), for push_image
        self._t: list[float] = []
        self._xy: list[np.ndarray] = [self._filter.position]
        self._cov: list[np.ndarray] = [self._filter.covariance]
        self._accepted: list[bool] = []
        self._thr: list[float] = []
        self._state: list[np.ndarray] | None = [self._filter.state] if hasattr(self._filter, "state") else None

    # -- input -----------------------------------------------------------------------------
    def push_candidates(self, t: float, positions: np.ndarray) -> None:
        """Queue ranked (K, 2) candidate positions observed at time ``t``; applied at the next step."""
        from src.fusion.kalman import _check_candidates

        # checked now (shape, finite), so that a bad list never reaches a half-advanced step
        pos = _check_candidates(positions, "StreamingLocalizer.push_candidates")
        t = finite_number("StreamingLocalizer", "push_candidates time t", t)
        self._pending.append((self._num_obs, t, pos.copy()))
        self._used_rank.append(RANK_NONE)
        self._obs_step.append(-1)
        self._num_obs += 1

    def push_image(self, t: float, image: np.ndarray) -> np.ndarray:
        """Describe and retrieve a camera frame taken at ``t`` with the ``observer`` given at construction
        (e.g. :class:`src.localization.observer.ModelVPR`) and queue its ranked candidates as
        :meth:`push_candidates` does; returns them (K, 2)."""
        if self._observer is None:
            raise RuntimeError("StreamingLocalizer.push_image needs an observer (images -> candidates) at construction")
        cands = np.asarray(self._observer([None], [image])[0], dtype=np.float64)
        self.push_candidates(t, cands)
        return cands

    def push_imu(self, t: float, acc: np.ndarray, gyr: np.ndarray | None = None,
                 mag: np.ndarray | None = None) -> list[LocalizedStep]:
        """Feed one IMU sample; returns the fused steps it completed (often none)."""
        if self._pdr is None:
            raise RuntimeError("StreamingLocalizer was built without pdr_cfg; use push_step()")
        steps = self._pdr.push(t, acc, gyr, mag)
        if self._pdr_alt is None:
            return [self.push_step(s) for s in steps]
        return [self.push_step(s, a) for s, a in self._zip_alt(steps, self._pdr_alt.push(t, acc, gyr, mag))]

    @staticmethod
    def _zip_alt(steps: list, alt: list) -> list:
        if len(steps) != len(alt):
            raise RuntimeError(f"StreamingLocalizer: the two PDR tracks detected {len(steps)} and {len(alt)} steps "
                               "on one sample (they share the step detector)")
        return list(zip(steps, alt))

    def finish(self) -> list[LocalizedStep]:
        """End of the IMU data: flush the PDR's pending step (as batch ``run_pdr`` does) and fuse it."""
        if self._pdr is None:
            return []
        if self._pdr_alt is None:
            return [self.push_step(s) for s in self._pdr.finish()]
        return [self.push_step(s, a) for s, a in self._zip_alt(self._pdr.finish(), self._pdr_alt.finish())]

    def push_step(self, step: Any, alt_step: Any = None) -> LocalizedStep:
        """Fuse one PDR step (an object with ``t, length, heading, heading_var``); ``fusion.filter=imm`` also
        needs ``alt_step``, the same step of the other PDR track (its ``length, heading, heading_var``).
        A refused step (bad time, length, heading, ...) consumes nothing: the queued candidate lists
        stay queued."""
        idx = self._filter.num_steps
        try:  # as batch fuse: finite, in time order
            t = float(step.t)
        except AttributeError as e:
            raise ValueError(f"StreamingLocalizer.push_step: step {idx} lacks a field ({e})") from None
        except (TypeError, ValueError):
            raise ValueError(f"StreamingLocalizer.push_step: step {idx} time must be a number, got {step.t!r}") from None
        if not math.isfinite(t):
            raise ValueError(f"StreamingLocalizer.push_step: step {idx} time is {t} (step times must be finite)")
        if self._t and t < self._t[-1]:
            raise ValueError(f"StreamingLocalizer.push_step: step {idx} time {t!r} is before the previous "
                             f"step's ({self._t[-1]!r}); steps must come in time order")
        alt = ()
        if self.fusion_cfg.filter == "imm":
            if alt_step is None:
                raise ValueError("StreamingLocalizer.push_step: fusion.filter=imm needs alt_step (the same step of "
                                 "the other PDR track)")
            alt = [tuple(_number(alt_step, f, idx, "alt_step") for f in ("length", "heading", "heading_var"))]
        due = [p for p in self._pending if p[1] <= t]
        args = (*(_number(step, f, idx, "step") for f in ("length", "heading", "heading_var")), [p[2] for p in due])
        res = self._filter.step(*args, alt=alt) if alt else self._filter.step(*args)
        if due:  # dequeued only once the filter took the step (a refused step consumes nothing)
            self._pending = [p for p in self._pending if p[1] > t]
        for (j, _, _), r in zip(due, res.ranks):
            self._used_rank[j] = r
            self._obs_step[j] = idx
        self._t.append(t)
        # copies: the caller owns the returned arrays (an in-place ``out.xy -= origin`` rewrote the stored track)
        self._xy.append(np.array(res.xy, dtype=np.float64))
        self._cov.append(np.array(res.cov, dtype=np.float64))
        self._accepted.append(res.accepted)
        self._thr.append(res.threshold)
        if self._state is not None:
            self._state.append(self._filter.state)
        return LocalizedStep(idx, t, res.xy, res.cov, res.threshold, res.accepted, res.ranks, step)

    # -- output ----------------------------------------------------------------------------
    def position(self) -> np.ndarray:
        """(2,) current fused position (m)."""
        return self._filter.position

    def covariance(self) -> np.ndarray:
        """(2, 2) current position covariance (m^2)."""
        return self._filter.covariance

    @property
    def num_steps(self) -> int:
        return self._filter.num_steps

    def result(self) -> FusionResult:
        """Everything fused so far, in the layout of the batch :class:`FusionResult`."""
        st = np.asarray(self._t, dtype=np.float64)
        t0 = self._start_t
        if t0 is None and self._pdr is not None:
            t0 = self._pdr.start_t  # the time xy[0] holds at (the first sample), as batch fuse takes pdr.start_t
        if t0 is None:
            t0 = float(st[0]) if len(st) else 0.0
        return FusionResult(
            xy=np.asarray(self._xy), cov=np.asarray(self._cov), t=np.concatenate([[t0], st]),
            accepted=np.asarray(self._accepted, dtype=bool), thresholds=np.asarray(self._thr, dtype=np.float64),
            used_rank=np.asarray(self._used_rank, dtype=np.int64), obs_step=np.asarray(self._obs_step, dtype=np.int64),
            mode=self.fusion_cfg.mode, state=None if self._state is None else np.asarray(self._state))
