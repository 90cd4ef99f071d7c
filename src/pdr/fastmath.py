"""Scalar ``atan2`` and ``sin``/``cos`` for the numba PDR kernel, cheaper than the libm calls.

The kernel's per-sample cost was dominated by transcendental functions (two ``atan2``, one
``sin``/``cos`` pair, one ``asin``; libm ``atan2`` ~20 ns on the project's CPU). :func:`atan2` is
the Cephes ``atan`` (S. L. Moshier, Cephes Math Library: range reduction to ``|t| <= 0.66`` and a
4/5 rational approximation, relative error ~1e-16) with the octant reduction done on ``|y|``
and ``|x|`` so that only one division precedes the rational function (~12 ns).
:func:`sincos_half_turn` evaluates the Taylor series of sin and cos to degree 21 / 24 on
``|x| <= pi/2`` (truncation < 1e-19), the range of the kernel's half-angle ``d / 2`` of a wrapped
offset ``d``; outside it, it calls libm. Both agree with numpy to a few ulp
(tests/pdr/test_pdr_fastmath.py), far below any sensor noise. Finite inputs (the kernel's);
signed zeros as libm (``atan2(0, -0) = pi``), NaN propagates; infinities are not supported, nor
magnitudes beyond ~1e307 (``a + b`` overflows) or subnormal ones (``0.66 * b`` rounds), where
:func:`atan2` is off by up to 0.2 rad: the kernel's inputs are rotated sensor vectors of order 1-100.
The cosine's bound is absolute (``cos(pi / 2)`` gives 0.0, not 6.1e-17).
"""
from __future__ import annotations

import math

import numba as nb

__all__ = ["atan2", "sincos_half_turn"]

_P0, _P1, _P2, _P3, _P4 = (-8.750608600031904122785e-1, -1.615753718733365076637e1, -7.500855792314704667340e1,
                           -1.228866684490136173410e2, -6.485021904942025371773e1)
_Q0, _Q1, _Q2, _Q3, _Q4 = (2.485846490142306297962e1, 1.650270098316988542046e2, 4.328810604912902668951e2,
                           4.853903996359136964868e2, 1.945506571482613964425e2)
_MOREBITS = 6.123233995736765886130e-17  # pi/2 - float(pi/2)
_PIO2 = 1.5707963267948966
_PIO4 = 0.7853981633974483
_PI = 3.141592653589793


@nb.njit(cache=True, inline="always", error_model="numpy")
def atan2(y, x):  # pragma: no cover - numba
    """``math.atan2(y, x)`` in (-pi, pi], within a few ulp."""
    ay = abs(y)
    ax = abs(x)
    swap = ay > ax
    a = ax if swap else ay          # a <= b
    b = ay if swap else ax
    if b == 0.0:
        r = 0.0
    else:
        if a > 0.66 * b:             # t = a/b in (0.66, 1]: atan(t) = pi/4 + atan((t-1)/(t+1))
            t = (a - b) / (a + b)
            base = _PIO4
            extra = 0.5 * _MOREBITS
        else:
            t = a / b
            base = 0.0
            extra = 0.0
        z = t * t
        p = (((_P0 * z + _P1) * z + _P2) * z + _P3) * z + _P4
        q = ((((z + _Q0) * z + _Q1) * z + _Q2) * z + _Q3) * z + _Q4
        r = base + ((t * (z * p / q) + extra) + t)
        if swap:
            r = (_PIO2 - r) + _MOREBITS
    if math.copysign(1.0, x) < 0.0:
        r = (_PI - r) + 2.0 * _MOREBITS
    if math.copysign(1.0, y) < 0.0:
        r = -r
    if y != y or x != x:
        r = y + x
    return r


_S = tuple(((-1.0) ** i) / math.factorial(2 * i + 1) for i in range(11))   # x, x^3, ..., x^21
_C = tuple(((-1.0) ** i) / math.factorial(2 * i) for i in range(13))       # 1, x^2, ..., x^24
_S0, _S1, _S2, _S3, _S4, _S5, _S6, _S7, _S8, _S9, _S10 = _S
_C0, _C1, _C2, _C3, _C4, _C5, _C6, _C7, _C8, _C9, _C10, _C11, _C12 = _C


@nb.njit(cache=True, inline="always", error_model="numpy")
def sincos_half_turn(x):  # pragma: no cover - numba
    """``(sin x, cos x)``, polynomial on ``|x| <= pi/2`` (libm beyond)."""
    if not abs(x) <= _PIO2:
        return math.sin(x), math.cos(x)
    z = x * x
    sp = (((((((((_S10 * z + _S9) * z + _S8) * z + _S7) * z + _S6) * z + _S5) * z + _S4) * z + _S3) * z + _S2) * z
          + _S1)
    cp = (((((((((((_C12 * z + _C11) * z + _C10) * z + _C9) * z + _C8) * z + _C7) * z + _C6) * z + _C5) * z + _C4) * z
            + _C3) * z + _C2) * z + _C1)
    return x + x * z * sp, 1.0 + z * cp
