"""WGS-84 ↔ local NED, the only place frames are converted (pymap3d).

A local frame is a tangent plane at an anchor (lat0, lon0, alt0). Works on scalars and numpy arrays alike.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

G = 9.80665  # standard gravity, m/s² (coordinated turns, the laws' accelerations)


# pymap3d is imported on first use: the file commands (alerting, bands) never need it, and it is a tenth of
# their start-up.
@functools.cache
def _pymap3d():
    import pymap3d

    return pymap3d


@functools.cache
def _wgs84():
    return _pymap3d().Ellipsoid.from_name("wgs84")  # built once: pymap3d would build it again on every call


@dataclass(frozen=True, slots=True)
class Anchor:
    lat_deg: float
    lon_deg: float
    alt_m: float


def to_ned(anchor: Anchor, lat_deg, lon_deg, alt_m):
    """Geodetic → (north, east, down) metres in the anchor's tangent plane."""
    return _pymap3d().geodetic2ned(lat_deg, lon_deg, alt_m, anchor.lat_deg, anchor.lon_deg, anchor.alt_m,
                                   ell=_wgs84())


def from_ned(anchor: Anchor, n_m, e_m, d_m):
    """(north, east, down) metres in the anchor's tangent plane → geodetic (lat°, lon°, alt m)."""
    return _pymap3d().ned2geodetic(n_m, e_m, d_m, anchor.lat_deg, anchor.lon_deg, anchor.alt_m, ell=_wgs84())


def frame_rotation(old: Anchor, new: Anchor) -> np.ndarray:
    """3×3 rotation taking NED vectors of ``old``'s tangent plane into ``new``'s (for re-anchoring tracks)."""
    lat, lon, alt = old.lat_deg, old.lon_deg, old.alt_m
    origin = np.array(to_ned(new, lat, lon, alt), dtype=float)
    cols = []
    for axis in np.eye(3) * 100.0:  # a 100 m step along each old axis, mapped through geodetic coordinates
        la, lo, al = from_ned(old, *axis)
        cols.append((np.array(to_ned(new, la, lo, al), dtype=float) - origin) / 100.0)
    m = np.column_stack(cols)
    u, _, vt = np.linalg.svd(m)  # the nearest proper rotation
    return u @ vt


def horizontal_distance_m(lat1_deg, lon1_deg, lat2_deg, lon2_deg) -> float:
    """Great-circle distance on the WGS-84 mean sphere; fine for plausibility gates, not for geometry."""
    r = 6_371_008.8
    p1, p2 = math.radians(lat1_deg), math.radians(lat2_deg)
    dp, dl = p2 - p1, math.radians(lon2_deg - lon1_deg)
    a = math.sin(dp / 2) ** 2 + math.cos(p1) * math.cos(p2) * math.sin(dl / 2) ** 2
    return 2 * r * math.asin(min(1.0, math.sqrt(a)))


# --- DAIDALUS-compatible projection -------------------------------------------------------------------------
# DAIDALUS (larcfm ENUProjection) projects a sphere of radius 1 nmi per arc-minute orthographically onto the
# tangent plane at the ownship (altitude kept as z), and projects a velocity by flying it along the great circle
# for 10 s and differencing. Alerting results on lat/lon files depend on this choice, so it lives here too.
DAIDALUS_EARTH_RADIUS_M = 1852.0 * 60.0 * 180.0 / math.pi  # larcfm GreatCircle.spherical_earth_radius
_VELOCITY_STEP_S = 10.0


def sphere_tangent_en(lat0_deg, lon0_deg, lat_deg, lon_deg):
    """(east, north) metres of points on the DAIDALUS sphere, orthographically projected at (lat0, lon0).

    The closed form of pymap3d.geodetic2enu on that sphere at zero height (tested equal), a few times faster
    for the tens of thousands of rows of an encounter file.
    """
    phi0, phi = np.radians(lat0_deg), np.radians(lat_deg)
    dlam = np.radians(np.asarray(lon_deg) - np.asarray(lon0_deg))
    cos_phi = np.cos(phi)
    e = DAIDALUS_EARTH_RADIUS_M * cos_phi * np.sin(dlam)
    n = DAIDALUS_EARTH_RADIUS_M * (np.cos(phi0) * np.sin(phi) - np.sin(phi0) * cos_phi * np.cos(dlam))
    return e, n


def sphere_tangent_en_pymap3d(lat0_deg, lon0_deg, lat_deg, lon_deg):
    """The same projection through pymap3d (the reference the closed form is tested against)."""
    pm = _pymap3d()
    sphere = pm.Ellipsoid(DAIDALUS_EARTH_RADIUS_M, DAIDALUS_EARTH_RADIUS_M, "daidalus-sphere")
    e, n, _ = pm.geodetic2enu(lat_deg, lon_deg, 0.0, lat0_deg, lon0_deg, 0.0, ell=sphere)
    return e, n


def sphere_destination(lat_deg, lon_deg, course_rad, distance_m):
    """Great-circle destination on the DAIDALUS sphere (vectorised)."""
    phi, lam = np.radians(lat_deg), np.radians(lon_deg)
    delta = np.asarray(distance_m) / DAIDALUS_EARTH_RADIUS_M
    sin_phi2 = np.sin(phi) * np.cos(delta) + np.cos(phi) * np.sin(delta) * np.cos(course_rad)
    phi2 = np.arcsin(np.clip(sin_phi2, -1.0, 1.0))
    lam2 = lam + np.arctan2(np.sin(course_rad) * np.sin(delta) * np.cos(phi),
                            np.cos(delta) - np.sin(phi) * sin_phi2)
    return np.degrees(phi2), np.degrees(lam2)


def great_circle_m(lat1_deg, lon1_deg, lat2_deg, lon2_deg) -> np.ndarray:
    """Distance along DAIDALUS's sphere (haversine, as larcfm GreatCircle.distance)."""
    p1, p2 = np.radians(lat1_deg), np.radians(lat2_deg)
    dl = np.radians(np.asarray(lon2_deg) - np.asarray(lon1_deg))
    h = np.sin((p2 - p1) / 2) ** 2 + np.cos(p1) * np.cos(p2) * np.sin(dl / 2) ** 2
    return 2 * DAIDALUS_EARTH_RADIUS_M * np.arcsin(np.sqrt(np.clip(h, 0.0, 1.0)))


def sphere_tangent_state(lat0_deg, lon0_deg, lat_deg, lon_deg, alt_m, v_east, v_north, v_up):
    """Position (e, n, alt) and velocity of aircraft in the tangent plane at (lat0, lon0), as DAIDALUS does."""
    e, n = sphere_tangent_en(lat0_deg, lon0_deg, lat_deg, lon_deg)
    gs = np.hypot(v_east, v_north)
    course = np.arctan2(v_east, v_north)
    lat2, lon2 = sphere_destination(lat_deg, lon_deg, course, gs * _VELOCITY_STEP_S)
    e2, n2 = sphere_tangent_en(lat0_deg, lon0_deg, lat2, lon2)
    pos = np.stack([e, n, np.asarray(alt_m, dtype=float)], axis=-1)
    vel = np.stack([(e2 - e) / _VELOCITY_STEP_S, (n2 - n) / _VELOCITY_STEP_S, np.asarray(v_up, dtype=float)], axis=-1)
    return pos, vel


def ned_to_daidalus_relative(rel_position_ned, rel_velocity_ned):
    """Intruder-relative NED (intruder − ownship) → DAIDALUS's convention: ownship − intruder, (east, north, up).

    Works on (N, 3) arrays. Well-clear tests only use distances and dot products, so the axis order is free;
    the sign flip and z-up matter.
    """
    d = np.atleast_2d(rel_position_ned)
    w = np.atleast_2d(rel_velocity_ned)
    s = np.column_stack([-d[:, 1], -d[:, 0], d[:, 2]])
    v = np.column_stack([-w[:, 1], -w[:, 0], w[:, 2]])
    return s, v
