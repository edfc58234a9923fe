"""Angles: the one convention every law and every geometry uses.

Vectors are (north, east). A heading is measured clockwise from north seen from above (NED's sense), so a
positive angle, a positive rotation and a positive curvature all turn right. Radians, wrapped into (−π, π].
Scalars take the plain-float path (the laws run these inside their per-tick searches); arrays are vectorised.
"""

from __future__ import annotations

import math

import numpy as np

TAU = 2.0 * math.pi


def wrap(angle):
    """Into (−π, π]."""
    if isinstance(angle, (float, int)):
        return math.pi - (math.pi - angle) % TAU
    return np.pi - np.mod(np.pi - np.asarray(angle, dtype=float), TAU)


def heading_of(v) -> float:
    """Heading of one (north, east) vector."""
    return math.atan2(v[1], v[0])


def headings(rows):
    """Headings of (north, east) vectors given as rows."""
    rows = np.atleast_2d(rows)
    return np.arctan2(rows[:, 1], rows[:, 0])


def direction(angle: float) -> np.ndarray:
    """The (north, east) unit vector of a heading."""
    return np.array([math.cos(angle), math.sin(angle)])


def rotate(v, angle: float) -> np.ndarray:
    """A (north, east) vector turned clockwise (to the right) by ``angle``: its heading grows by ``angle``."""
    c, s = math.cos(angle), math.sin(angle)
    n, e = v
    return np.array([n * c - e * s, n * s + e * c])


def angle_between(a, b) -> float:
    """The signed turn from a's heading to b's (clockwise positive), in (−π, π]."""
    return wrap(math.atan2(b[1], b[0]) - math.atan2(a[1], a[0]))
