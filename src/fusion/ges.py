"""Gross-error suppression (GES) threshold of the PDR/VPR fusion (paper section 2.4).

Between two accepted visual updates the position uncertainty of dead reckoning grows with every
step. For step ``i`` with length ``L_i`` and attitude (yaw) variance ``sigma_psi_i^2`` (from the
gyroscope, accelerometer and magnetometer noise model, ``PDRResult.heading_var``)::

    sigma_L_i          = sigma_l_frac * L_i                 (sigma_l_frac = 0.15: 15 % of the step)
    sigma^2_{p,i+1}    = sigma_L_i^2 + sigma_psi_i^2 * L_i^2 + sigma^2_{p,i}
    T_{i+1}            = sqrt(sigma^2_{p,i+1}) + gamma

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

Only accepted updates reset; a rejected candidate list leaves the accumulation untouched.
"""
from __future__ import annotations

import math
from typing import Sequence

import numpy as np

__all__ = ["GESThreshold", "ges_thresholds", "step_variance", "gamma_from_beacons"]


def step_variance(length: float | np.ndarray, heading_var: float | np.ndarray,
                  sigma_l_frac: float = 0.15) -> float | np.ndarray:
    """Position variance added by one step: ``(sigma_l_frac L)^2 + sigma_psi^2 L^2`` (m^2).

    Parameters
    ----------
    length : step length(s) ``L`` in metres.
    heading_var : attitude (yaw) variance(s) ``sigma_psi^2`` in rad^2.
    sigma_l_frac : step-length standard deviation as a fraction of ``L`` (paper: 15 %).
    """
    length = np.asarray(length, dtype=np.float64)
    heading_var = np.asarray(heading_var, dtype=np.float64)
    out = (sigma_l_frac * length) ** 2 + heading_var * length ** 2
    return float(out) if out.ndim == 0 else out


def gamma_from_beacons(positions: np.ndarray) -> float:
    """Half the median nearest-neighbour spacing of beacon (reference image) positions (metres).

    Parameters
    ----------
    positions : (N, 2) reference positions, N >= 2. Duplicated positions are merged first.
    """
    pos = np.unique(np.asarray(positions, dtype=np.float64).reshape(-1, 2), axis=0)
    if len(pos) < 2:
        raise ValueError("gamma_from_beacons needs at least two distinct beacon positions")
    from scipy.spatial import cKDTree

    d, _ = cKDTree(pos).query(pos, k=2)
    return 0.5 * float(np.median(d[:, 1]))


class GESThreshold:
    """Stateful GES threshold: accumulate step variances, read ``value``, ``reset`` on updates.

    Parameters
    ----------
    gamma : half the spacing of adjacent beacons (metres).
    sigma_l_frac : step-length standard deviation as a fraction of the step length (0.15).
    init_var : initial accumulated position variance ``sigma^2_{p,0}`` (m^2), normally
        ``trace(P_0)`` of the filter.

    Examples
    --------
    >>> g = GESThreshold(gamma=2.5)
    >>> round(g.step(0.7, 0.01), 3)            # returns the new threshold T
    2.626
    >>> g.reset(1.0); g.value                  # after an accepted update: posterior trace
    3.5
    """

    def __init__(self, gamma: float, sigma_l_frac: float = 0.15, init_var: float = 0.0):
        if gamma < 0 or sigma_l_frac < 0 or init_var < 0:
            raise ValueError("GESThreshold: gamma, sigma_l_frac and init_var must be >= 0")
        self.gamma = float(gamma)
        self.sigma_l_frac = float(sigma_l_frac)
        self.var = float(init_var)

    def step(self, length: float, heading_var: float) -> float:
        """Add one step's variance and return the new threshold ``T``."""
        if not (math.isfinite(length) and math.isfinite(heading_var)) or length < 0 or heading_var < 0:
            raise ValueError(f"GESThreshold.step: bad step length {length!r} / heading variance {heading_var!r}")
        self.var += step_variance(length, heading_var, self.sigma_l_frac)
        return self.value

    def reset(self, var: float) -> None:
        """Restart the accumulation from ``var`` (m^2; the filter's posterior trace, see module doc)."""
        if not math.isfinite(var) or var < 0:
            raise ValueError(f"GESThreshold.reset: variance must be finite and >= 0, got {var!r}")
        self.var = float(var)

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
                   init_var: float = 0.0) -> np.ndarray:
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
    sigma_l_frac, init_var : see :class:`GESThreshold`.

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
    inc = step_variance(lengths, heading_vars, sigma_l_frac)
    inc = np.atleast_1d(inc)
    n = len(inc)
    if reset_mask is None:
        return np.sqrt(init_var + np.cumsum(inc)) + gamma
    reset_mask = np.asarray(reset_mask, dtype=bool).ravel()
    if reset_mask.shape != (n,):
        raise ValueError(f"ges_thresholds: reset_mask has shape {reset_mask.shape}, expected ({n},)")
    rv = np.broadcast_to(np.asarray(reset_vars, dtype=np.float64), (n,))
    # Segment-wise cumulative sum: the base of step i is the reset value of the last reset before i.
    csum = np.cumsum(inc)
    last = np.where(reset_mask, np.arange(n), -1)
    last = np.maximum.accumulate(np.concatenate([[-1], last[:-1]]))  # last reset strictly before i
    base = np.where(last >= 0, rv[np.maximum(last, 0)], init_var)
    prev = np.where(last >= 0, csum[np.maximum(last, 0)], 0.0)
    return np.sqrt(base + csum - prev) + gamma
