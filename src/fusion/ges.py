"""Gross-error suppression (GES) threshold of the PDR/VPR fusion (paper section 2.4).

Between two accepted visual updates the position uncertainty of dead reckoning grows with every
step. For step ``i`` with length ``L_i`` and attitude (yaw) variance ``sigma_psi_i^2`` (from the
gyroscope, accelerometer and magnetometer noise model, ``PDRResult.heading_var``)::

    sigma_L_i          = sigma_l_frac * L_i                 (sigma_l_frac = 0.15: 15 % of the step)
    sigma^2_{p,i+1}    = sigma_L_i^2 + sigma_psi_i^2 * L_i^2 + sigma^2_{p,i}
    T_{i+1}            = sqrt(sigma^2_{p,i+1}) + gamma

This is the paper's accumulation (``heading_error="white"``): heading errors are treated as
independent from step to step. ``heading_error="bias"`` (the default of the fusion, see below)
treats the heading error as a bias that persists since the last accepted update, so the
cross-track standard deviation grows *linearly* with the distance walked::

    c_{i+1}            = c_i + sigma_psi_i * L_i                  (c = 0 after a reset)
    sigma^2_{p,i+1}    = sigma_L_i^2 + (c_{i+1}^2 - c_i^2) + sigma^2_{p,i}

Why the bias model: PDR heading errors (undetected magnetic disturbances, gyro bias, the phone
not pointing exactly along the walking direction) are strongly correlated over tens of steps.
Summing them as independent variances underestimates the cross-track error after ``n`` steps by
about ``sqrt(n)``. On the IPIN 2023 walk the MDR-PDR drifted 5-9 m off within ~20 steps after the
mid-walk stop while the white-model gate stayed below 4 m, so from then on every right candidate
was rejected (lock-out): in the semi-real ablation (``python -m src.fusion``) white-model GES
hardly improved on MDR-PDR alone, while the bias model's gate (5-8 m there) keeps accepting the
right places. Both models are available; the ablation reports both.

``gamma`` is half the spacing of adjacent beacons (reference image positions: a retrieved
reference image can be up to half a spacing away from the query even when it is the right one).
A visual candidate is only accepted when it lies closer than ``T`` to the PDR prediction.

Reset rule after an accepted visual update
------------------------------------------
The accumulation restarts from the *posterior position variance of the filter*,
``sigma^2_p <- trace(P^+)`` (the sum of the east and north variances after the update), not from
zero. Justification:

* The per-step increment ``sigma_L^2 + sigma_psi^2 L^2`` is exactly the trace of the step's
  process noise ``Q`` used by the Kalman filter (``Q = R(psi) diag(sigma_L^2, sigma_psi^2 L^2)
  R(psi)^T``, see :mod:`src.fusion.kalman`), and ``trace(P + Q) = trace(P) + trace(Q)``. With
  this reset (and ``sigma^2_{p,0} = trace(P_0)``) the GES accumulator therefore equals
  ``trace(P^-)``, the filter's own predicted position variance, at every step: the gate and the
  filter describe the same uncertainty.
* Resetting to zero would claim that the position is known exactly after an update, although the
  visual fix itself carries the observation noise ``R`` (and the beacon spacing): the gate would
  collapse to ``gamma`` and reject the next correct candidate after a short drift.
* Not resetting at all would let ``T`` grow without bound, so late in a walk every gross outlier
  would be accepted.
* In the bias model the accumulated cross-track deviation ``c`` restarts at 0: the position
  error due to a heading bias grows with the distance walked *since the fix*; the fix's own
  error is carried by ``trace(P^+)``.

Only accepted updates reset; a rejected candidate list leaves the accumulation untouched.
"""
from __future__ import annotations

import math
from typing import Any, Sequence

import numpy as np

__all__ = ["GESThreshold", "ges_thresholds", "step_noise", "HEADING_ERROR_MODELS"]

HEADING_ERROR_MODELS = ("white", "bias")


def step_noise(length: float | np.ndarray, heading_var: float | np.ndarray, sigma_l_frac: float = 0.15,
               cross_std_before: float | np.ndarray | None = None) -> tuple[Any, Any]:
    """(along-track, cross-track) position variance one step adds (m^2): the one step-noise formula.

    Along-track ``(sigma_l_frac L)^2``; cross-track ``sigma_psi^2 L^2`` (independent heading errors,
    the paper) or, with ``cross_std_before = c`` (heading error correlated since the last fix, the
    bias model), ``(c + sigma_psi L)^2 - c^2``. Used by the GES accumulator, the paper's Kalman
    filter (its ``Q`` in the walking frame) and the extended filters. Scalars or arrays.
    """
    along = (sigma_l_frac * length) ** 2
    if cross_std_before is None:
        return along, heading_var * length ** 2
    s = (np.sqrt(heading_var) if isinstance(heading_var, np.ndarray) else math.sqrt(heading_var)) * length
    return along, (cross_std_before + s) ** 2 - cross_std_before ** 2


class GESThreshold:
    """Stateful GES threshold: accumulate step variances, read ``value``, ``reset`` on updates.

    Parameters
    ----------
    gamma : half the spacing of adjacent beacons (metres).
    sigma_l_frac : step-length standard deviation as a fraction of the step length (0.15).
    init_var : initial accumulated position variance ``sigma^2_{p,0}`` (m^2), normally
        ``trace(P_0)`` of the filter.
    heading_error : ``"white"`` (paper: independent per step) or ``"bias"`` (correlated since the
        last reset; see the module docstring).

    Examples
    --------
    >>> g = GESThreshold(gamma=2.5)
    >>> round(g.step(0.7, 0.01), 3)            # returns the new threshold T
    2.626
    >>> g.reset(1.0); g.value                  # after an accepted update: posterior trace
    3.5
    """

    def __init__(self, gamma: float, sigma_l_frac: float = 0.15, init_var: float = 0.0,
                 heading_error: str = "white"):
        if gamma < 0 or sigma_l_frac < 0 or init_var < 0:
            raise ValueError("GESThreshold: gamma, sigma_l_frac and init_var must be >= 0")
        if heading_error not in HEADING_ERROR_MODELS:
            raise ValueError(f"GESThreshold: heading_error must be one of {HEADING_ERROR_MODELS}, got {heading_error!r}")
        self.gamma = float(gamma)
        self.sigma_l_frac = float(sigma_l_frac)
        self.heading_error = heading_error
        self.var = float(init_var)
        self.cross_std = 0.0  #: accumulated cross-track std since the last reset (bias model)

    def increments(self, length: float, heading_var: float) -> tuple[float, float]:
        """(along-track, cross-track) variance the next step adds, without changing the state.

        Their sum is the increment of ``sigma_p^2``; the Kalman filter uses them as the
        diagonal of the step's process noise in the walking frame.
        """
        if not (math.isfinite(length) and math.isfinite(heading_var)) or length < 0 or heading_var < 0:
            raise ValueError(f"GESThreshold: bad step length {length!r} / heading variance {heading_var!r}")
        return step_noise(length, heading_var, self.sigma_l_frac,
                          None if self.heading_error == "white" else self.cross_std)

    def step(self, length: float, heading_var: float) -> float:
        """Add one step's variance and return the new threshold ``T``."""
        along, cross = self.increments(length, heading_var)
        self.var += along + cross
        if self.heading_error == "bias":
            self.cross_std += math.sqrt(heading_var) * length
        return self.value

    def reset(self, var: float) -> None:
        """Restart the accumulation from ``var`` (m^2; the filter's posterior trace, see module doc)."""
        if not math.isfinite(var) or var < 0:
            raise ValueError(f"GESThreshold.reset: variance must be finite and >= 0, got {var!r}")
        self.var = float(var)
        self.cross_std = 0.0

    @property
    def value(self) -> float:
        """Current threshold ``T = sqrt(sigma_p^2) + gamma`` (metres)."""
        return math.sqrt(self.var) + self.gamma

    def accepts(self, distance: float) -> bool:
        """Whether a candidate at ``distance`` metres from the prediction passes (strictly closer)."""
        return distance < self.value


def ges_thresholds(lengths: Sequence[float] | np.ndarray, heading_vars: Sequence[float] | np.ndarray,
                   gamma: float, reset_mask: Sequence[bool] | np.ndarray | None = None,
                   reset_vars: float | Sequence[float] | np.ndarray = 0.0, sigma_l_frac: float = 0.15,
                   init_var: float = 0.0, heading_error: str = "white") -> np.ndarray:
    """Vectorised GES thresholds ``T_i`` for a whole walk (same numbers as :class:`GESThreshold`).

    ``T[i]`` is the threshold used at step ``i`` (after adding step ``i``'s variance). Where
    ``reset_mask[i]`` is true an update was accepted at step ``i``: the accumulation restarts from
    ``reset_vars[i]`` *after* ``T[i]`` was used, so the reset affects steps ``i+1, ...``.

    Parameters
    ----------
    lengths, heading_vars : (S,) step lengths (m) and yaw variances (rad^2).
    gamma : half the beacon spacing (m).
    reset_mask : (S,) bool, accepted updates; None = never reset.
    reset_vars : scalar or (S,) variance to restart from at the reset steps (m^2).
    sigma_l_frac, init_var, heading_error : see :class:`GESThreshold`.

    Returns
    -------
    (S,) float64 thresholds in metres.
    """
    lengths = np.asarray(lengths, dtype=np.float64).ravel()
    heading_vars = np.asarray(heading_vars, dtype=np.float64).ravel()
    if lengths.shape != heading_vars.shape:
        raise ValueError(f"ges_thresholds: lengths {lengths.shape} and heading_vars {heading_vars.shape} differ")
    if np.any(~np.isfinite(lengths)) or np.any(lengths < 0) or np.any(~np.isfinite(heading_vars)) \
            or np.any(heading_vars < 0):
        raise ValueError("ges_thresholds: step lengths and heading variances must be finite and >= 0")
    if heading_error not in HEADING_ERROR_MODELS:
        raise ValueError(f"ges_thresholds: heading_error must be one of {HEADING_ERROR_MODELS}, got {heading_error!r}")
    n = len(lengths)
    if reset_mask is None:
        reset_mask = np.zeros(n, dtype=bool)
    reset_mask = np.asarray(reset_mask, dtype=bool).ravel()
    if reset_mask.shape != (n,):
        raise ValueError(f"ges_thresholds: reset_mask has shape {reset_mask.shape}, expected ({n},)")
    rv = np.broadcast_to(np.asarray(reset_vars, dtype=np.float64), (n,))
    along, cross = step_noise(lengths, heading_vars, sigma_l_frac)
    if heading_error == "white":
        inc_a, inc_c = along + cross, np.zeros(n)
    else:  # cross-track std adds up linearly: sigma_p^2 gains (sum sigma_psi L)^2 = (sum sqrt(cross))^2
        inc_a, inc_c = along, np.sqrt(cross)
    # Segment-wise sums: the base of step i is the reset value of the last reset before i.
    last = np.where(reset_mask, np.arange(n), -1)
    last = np.maximum.accumulate(np.concatenate([[-1], last[:-1]])) if n else last  # last reset before i
    safe = np.maximum(last, 0)
    base = np.where(last >= 0, rv[safe], init_var)
    ca, cc = np.cumsum(inc_a), np.cumsum(inc_c)
    seg_a = ca - np.where(last >= 0, ca[safe], 0.0)
    seg_c = cc - np.where(last >= 0, cc[safe], 0.0)   # bias model: sigma_p^2 gains (sum sigma_psi L)^2
    return np.sqrt(base + seg_a + seg_c ** 2) + gamma
