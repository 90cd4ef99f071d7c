"""WGS84 -> local east/north metres (thin wrapper around :func:`pymap3d.geodetic2enu`)."""
from __future__ import annotations

import numpy as np
import pymap3d

__all__ = ["wgs84_to_en", "polyline_length"]


def wgs84_to_en(lat: np.ndarray, lon: np.ndarray, lat0: float, lon0: float) -> np.ndarray:
    """Convert geodetic latitude/longitude (degrees, height 0) to (n, 2) [east, north] metres.

    The origin is ``(lat0, lon0)``; the tangent plane is the local ENU frame of that point.
    """
    e, n, _ = pymap3d.geodetic2enu(np.asarray(lat, float), np.asarray(lon, float), 0.0, lat0, lon0, 0.0)
    return np.column_stack([np.atleast_1d(e), np.atleast_1d(n)]).astype(np.float64)


def polyline_length(xy: np.ndarray) -> float:
    """Sum of the segment lengths of an (n, 2) polyline."""
    xy = np.asarray(xy, float)
    if len(xy) < 2:
        return 0.0
    return float(np.sum(np.linalg.norm(np.diff(xy, axis=0), axis=1)))
