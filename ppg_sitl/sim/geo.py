"""Local NED offsets <-> WGS-84 geodetic coordinates.

The simulator flies in a flat-earth NED frame at home.  Offsets are mapped to
latitude/longitude with the WGS-84 radii of curvature at the home latitude
(NIMA TR8350.2; e.g. Groves, *Principles of GNSS, Inertial and Multisensor
Integrated Navigation*, eq. 2.105-2.106):

* meridian radius  R_N = a (1 - e^2) / (1 - e^2 sin^2 lat0)^1.5
* prime vertical   R_E = a / sqrt(1 - e^2 sin^2 lat0)

    lat = lat0 + north / (R_N + h0),  lon = lon0 + east / ((R_E + h0) cos lat0),
    alt = alt0 - down.

This is the equirectangular chart ArduPilot itself uses for location offsets,
and the mapping is exactly invertible.  Compared with the true geodesic, the
only approximation is the constant radius: the change of R_N with latitude
gives about 1.6e-5 relative error at 10 km north (0.16 m), and the
convergence of the meridians about d^2 tan(lat)/(2 R) across track
(0.08 m at 1 km, 7.8 m at 10 km east at 45 deg).  Heights are along the home
vertical (earth curvature, d^2/(2R) = 7.8 m at 10 km, is ignored, consistent
with the flat-earth dynamics).  Fine for tens of km; not near the poles.
"""

from __future__ import annotations

import math

import numpy as np

WGS84_A_M = 6378137.0  #: semi-major axis, m
WGS84_F = 1.0 / 298.257223563  #: flattening
WGS84_E2 = WGS84_F * (2.0 - WGS84_F)  #: first eccentricity squared


def radii_of_curvature(lat_deg: float) -> tuple[float, float]:
    """(meridian R_N, prime-vertical R_E) radii of curvature in m at a latitude."""
    s = math.sin(math.radians(lat_deg))
    d = 1.0 - WGS84_E2 * s * s
    return WGS84_A_M * (1.0 - WGS84_E2) / d**1.5, WGS84_A_M / math.sqrt(d)


def ned_to_geodetic(lat0_deg: float, lon0_deg: float, alt0_m: float, ned) -> tuple[float, float, float]:
    """Geodetic position of an NED offset from home.

    :param lat0_deg, lon0_deg: home latitude and longitude, deg
    :param alt0_m: home altitude, m (above MSL; the same datum is returned)
    :param ned: offset [north, east, down], m
    :returns: (lat deg, lon deg, alt m); longitude wrapped to [-180, 180)
    """
    n, e, d = float(ned[0]), float(ned[1]), float(ned[2])
    rn, re = radii_of_curvature(lat0_deg)
    lat = lat0_deg + math.degrees(n / (rn + alt0_m))
    lon = lon0_deg + math.degrees(e / ((re + alt0_m) * math.cos(math.radians(lat0_deg))))
    lon = (lon + 180.0) % 360.0 - 180.0
    return lat, lon, alt0_m - d


def geodetic_to_ned(lat0_deg: float, lon0_deg: float, alt0_m: float, lat_deg: float, lon_deg: float, alt_m: float) -> np.ndarray:
    """NED offset (m) of a geodetic position from home; inverse of :func:`ned_to_geodetic`."""
    rn, re = radii_of_curvature(lat0_deg)
    dlon = (lon_deg - lon0_deg + 180.0) % 360.0 - 180.0
    n = math.radians(lat_deg - lat0_deg) * (rn + alt0_m)
    e = math.radians(dlon) * (re + alt0_m) * math.cos(math.radians(lat0_deg))
    return np.array([n, e, alt0_m - alt_m])


def bearing_distance(lat1_deg: float, lon1_deg: float, lat2_deg: float, lon2_deg: float) -> tuple[float, float]:
    """Bearing (deg from true north, 0..360) and horizontal distance (m) from point 1 to 2.

    Uses the same local chart at point 1, so it agrees with
    :func:`geodetic_to_ned`; valid for the tens of km the simulator covers.
    """
    n, e, _ = geodetic_to_ned(lat1_deg, lon1_deg, 0.0, lat2_deg, lon2_deg, 0.0)
    return math.degrees(math.atan2(e, n)) % 360.0, math.hypot(n, e)


def offset(lat_deg: float, lon_deg: float, bearing_deg: float, distance_m: float) -> tuple[float, float]:
    """(lat, lon) reached from a point by going ``distance_m`` along ``bearing_deg``."""
    b = math.radians(bearing_deg)
    lat, lon, _ = ned_to_geodetic(lat_deg, lon_deg, 0.0, [distance_m * math.cos(b), distance_m * math.sin(b), 0.0])
    return lat, lon
