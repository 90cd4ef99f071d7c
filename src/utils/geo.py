"""WGS84 -> local east/north metres (thin wrapper around :func:`pymap3d.geodetic2enu`), and the
great-circle distance between latitude/longitude points."""
from __future__ import annotations

import numpy as np
import pymap3d

__all__ = ["wgs84_to_en", "great_circle_m", "polyline_length"]

#: mean Earth radius (m) of :func:`great_circle_m`
EARTH_RADIUS_M = 6_371_008.8


def wgs84_to_en(lat: np.ndarray, lon: np.ndarray, lat0: float, lon0: float) -> np.ndarray:
    """Convert geodetic latitude/longitude (degrees, height 0) to (n, 2) [east, north] metres.

    The origin is ``(lat0, lon0)``; the tangent plane is the local ENU frame of that point.
    """
    e, n, _ = pymap3d.geodetic2enu(np.asarray(lat, float), np.asarray(lon, float), 0.0, lat0, lon0, 0.0)
    return np.column_stack([np.atleast_1d(e), np.atleast_1d(n)]).astype(np.float64)


def great_circle_m(lat1, lon1, lat2, lon2) -> np.ndarray:
    """Great-circle (haversine) distance in metres between WGS84 points in degrees, on a sphere of
    radius :data:`EARTH_RADIUS_M` (within 0.5 % of the ellipsoid's: for sanity bounds, not for positions);
    the arguments broadcast."""
    p1, p2 = np.radians(np.asarray(lat1, float)), np.radians(np.asarray(lat2, float))
    dlat = p2 - p1
    dlon = np.radians(np.asarray(lon2, float) - np.asarray(lon1, float))
    h = np.sin(dlat / 2) ** 2 + np.cos(p1) * np.cos(p2) * np.sin(dlon / 2) ** 2
    return 2 * EARTH_RADIUS_M * np.arcsin(np.sqrt(np.clip(h, 0.0, 1.0)))


def polyline_length(xy: np.ndarray) -> float:
    """Sum of the segment lengths of an (n, 2) polyline."""
    xy = np.asarray(xy, float)
    if len(xy) < 2:
        return 0.0
    return float(np.sum(np.linalg.norm(np.diff(xy, axis=0), axis=1)))
