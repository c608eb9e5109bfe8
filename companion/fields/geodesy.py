"""WGS-84 <-> mission ENU for field boundaries, through pymap3d (not hand-written formulas).

The mission ENU frame is the tangent plane at ``field.geodetic_origin`` (x East, y North,
z Up).  A field vertex on the ground (at the origin's altitude) becomes (e, n) in that plane;
its up-coordinate (the ellipsoid falling away below the plane, d^2 / 2R: 0.8 mm at 100 m)
is dropped, so the field is flat in the mission frame.  :func:`conversion_error` says how
much that costs: planar distances against WGS-84 geodesics (Vincenty, pymap3d), the
ENU -> WGS-84 -> ENU round trip, and the difference to the hand-written tangent plane of
``companion.frames`` that the flight path (state estimate, sim_bridge telemetry) uses.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pymap3d
from pymap3d import vincenty

from companion import frames

__all__ = ["ConversionError", "wgs84_to_enu", "enu_to_wgs84", "conversion_error",
           "distance_from_origin_m"]


def wgs84_to_enu(lat_deg, lon_deg, origin) -> np.ndarray:
    """(K, 2) [m; mission ENU] of points on the ground at ``origin.alt_amsl_m``.

    ``origin``: anything with ``lat_deg``, ``lon_deg``, ``alt_amsl_m`` (GeodeticOrigin).
    """
    lat = np.asarray(lat_deg, dtype=float)
    lon = np.asarray(lon_deg, dtype=float)
    e, n, _u = pymap3d.geodetic2enu(lat, lon, np.full(lat.shape, origin.alt_amsl_m),
                                    origin.lat_deg, origin.lon_deg, origin.alt_amsl_m)
    return np.column_stack((np.ravel(e), np.ravel(n)))


def enu_to_wgs84(xy_enu_m, origin, up_m: float = 0.0) -> np.ndarray:
    """(K, 2) (lat_deg, lon_deg) of mission-ENU points ``up_m`` above the tangent plane."""
    xy = np.asarray(xy_enu_m, dtype=float).reshape(-1, 2)
    lat, lon, _h = pymap3d.enu2geodetic(xy[:, 0], xy[:, 1], np.full(len(xy), up_m),
                                        origin.lat_deg, origin.lon_deg, origin.alt_amsl_m)
    return np.column_stack((np.ravel(lat), np.ravel(lon)))


def distance_from_origin_m(lat_deg: float, lon_deg: float, origin) -> float:
    """WGS-84 geodesic distance of a point from the origin [m]."""
    d, _az = vincenty.vdist(origin.lat_deg, origin.lon_deg, lat_deg, lon_deg)
    return float(d)


def _mean_radius_m(lat_deg: float) -> float:
    """Gaussian mean radius of curvature of WGS-84 at ``lat_deg`` [m]."""
    ell = pymap3d.Ellipsoid.from_name("wgs84")
    a, b = ell.semimajor_axis, ell.semiminor_axis
    e2 = 1.0 - (b / a) ** 2
    s2 = math.sin(math.radians(lat_deg)) ** 2
    n = a / math.sqrt(1.0 - e2 * s2)
    m = a * (1.0 - e2) / (1.0 - e2 * s2) ** 1.5
    return math.sqrt(m * n)


@dataclass(frozen=True, slots=True)
class ConversionError:
    """How far the flat mission-ENU field can be from the WGS-84 one [m].

    ``horizontal_m`` bounds the distance error of the planar field: the largest of the edge
    length and origin distance errors against WGS-84 geodesics and the round-trip error.
    ``vertical_m`` is the largest drop of the ground below the tangent plane (altitude, not
    position).  ``flight_frame_m`` is the largest horizontal difference between pymap3d's
    ENU and ``companion.frames.geodetic_to_enu`` (what the vehicles' positions are computed
    with), i.e. how far apart QGroundControl draws the field and a vehicle standing on it.
    """

    horizontal_m: float
    vertical_m: float
    flight_frame_m: float
    roundtrip_m: float

    @property
    def bound_m(self) -> float:
        """One number: horizontal error plus the flight-frame difference [m]."""
        return self.horizontal_m + self.flight_frame_m


def conversion_error(lat_deg, lon_deg, xy_enu_m, origin) -> ConversionError:
    """Error bound of converting the vertices ``(lat, lon)`` to ``xy_enu_m`` (rings joined)."""
    lat = np.asarray(lat_deg, dtype=float)
    lon = np.asarray(lon_deg, dtype=float)
    xy = np.asarray(xy_enu_m, dtype=float)
    o = origin
    e, n, up = pymap3d.geodetic2enu(lat, lon, np.full(lat.shape, o.alt_amsl_m),
                                    o.lat_deg, o.lon_deg, o.alt_amsl_m)
    vertical = float(np.max(np.abs(up))) if up.size else 0.0
    # round trip: the ENU point (with its up-coordinate) back to WGS-84
    lat2, lon2, _h = pymap3d.enu2geodetic(e, n, up, o.lat_deg, o.lon_deg, o.alt_amsl_m)
    roundtrip = max((float(vincenty.vdist(a, b, c, d)[0]) for a, b, c, d in
                     zip(lat, lon, np.ravel(lat2), np.ravel(lon2))), default=0.0)
    # geodesics run on the ellipsoid; the field lies alt_amsl_m above it, where distances
    # are longer by (R + h) / R (the geoid-ellipsoid separation, < 100 m, is ignored here)
    scale = 1.0 + o.alt_amsl_m / _mean_radius_m(o.lat_deg)
    worst = 0.0
    for k in range(len(lat)):
        d_geo = distance_from_origin_m(lat[k], lon[k], o) * scale
        worst = max(worst, abs(math.hypot(xy[k, 0], xy[k, 1]) - d_geo))
        j = (k + 1) % len(lat)
        d_edge, _ = vincenty.vdist(lat[k], lon[k], lat[j], lon[j])
        worst = max(worst, abs(math.hypot(*(xy[j] - xy[k])) - float(d_edge) * scale))
    flight = 0.0
    for k in range(len(lat)):
        p = frames.geodetic_to_enu(float(lat[k]), float(lon[k]), o.alt_amsl_m,
                                   o.lat_deg, o.lon_deg, o.alt_amsl_m)
        flight = max(flight, math.hypot(p[0] - xy[k, 0], p[1] - xy[k, 1]))
    return ConversionError(horizontal_m=max(worst, roundtrip), vertical_m=vertical,
                           flight_frame_m=flight, roundtrip_m=roundtrip)
