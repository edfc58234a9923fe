"""WGS-84 ↔ local NED, the only place frames are converted (pymap3d).

A local frame is a tangent plane at an anchor (lat0, lon0, alt0). Works on scalars and numpy arrays alike.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pymap3d


@dataclass(frozen=True, slots=True)
class Anchor:
    lat_deg: float
    lon_deg: float
    alt_m: float


def to_ned(anchor: Anchor, lat_deg, lon_deg, alt_m):
    """Geodetic → (north, east, down) metres in the anchor's tangent plane."""
    return pymap3d.geodetic2ned(lat_deg, lon_deg, alt_m, anchor.lat_deg, anchor.lon_deg, anchor.alt_m)


def from_ned(anchor: Anchor, n_m, e_m, d_m):
    """(north, east, down) metres in the anchor's tangent plane → geodetic (lat°, lon°, alt m)."""
    return pymap3d.ned2geodetic(n_m, e_m, d_m, anchor.lat_deg, anchor.lon_deg, anchor.alt_m)


def horizontal_distance_m(lat1_deg, lon1_deg, lat2_deg, lon2_deg) -> float:
    """Great-circle distance on the WGS-84 mean sphere; fine for plausibility gates, not for geometry."""
    r = 6_371_008.8
    p1, p2 = math.radians(lat1_deg), math.radians(lat2_deg)
    dp, dl = p2 - p1, math.radians(lon2_deg - lon1_deg)
    a = math.sin(dp / 2) ** 2 + math.cos(p1) * math.cos(p2) * math.sin(dl / 2) ** 2
    return 2 * r * math.asin(min(1.0, math.sqrt(a)))


def heading_rad(vn, ve):
    """Course over ground, clockwise from north, in [0, 2π)."""
    return np.mod(np.arctan2(ve, vn), 2 * np.pi)
