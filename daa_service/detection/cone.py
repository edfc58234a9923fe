"""Collision cone (seed 001, eqs 1–5), vectorised over obstacles.

Headings are clockwise from north (daa_service/angles.py), in radians. ``d`` is the obstacle's position
relative to the UAV (north, east), ``v`` the UAV's and ``v_ob`` the obstacle's velocity.

Side convention (eq. 5 leaves it open): a lateral acceleration a > 0 turns the UAV clockwise (to the right),
which swings the relative velocity clockwise too, so a > 0 aims ψrel at the cone boundary μ = λ + γc and
a < 0 at μ = λ − γc.
"""

from __future__ import annotations

import numpy as np

from ..angles import headings, wrap


def relative_heading(v, v_ob):
    """ψrel: heading of Vrel = V − Vob (eqs 1, 3)."""
    return headings(np.atleast_2d(v) - np.atleast_2d(v_ob))


def line_of_sight(d):
    """λ: line-of-sight angle from the UAV to the obstacle (eq. 4)."""
    return headings(d)


def half_angle(range_m, safety_m):
    """γc = asin(Rs/r); π/2 once inside the safety distance (every direction then collides)."""
    ratio = np.asarray(safety_m, dtype=float) / np.maximum(np.asarray(range_m, dtype=float), 1e-9)
    return np.arcsin(np.clip(ratio, 0.0, 1.0))


def collision_predicted(d, v, v_ob, safety_m):
    """|λ − ψrel| < γc (eq. 2): the relative velocity points inside the collision cone."""
    d = np.atleast_2d(d)
    r = np.hypot(d[:, 0], d[:, 1])
    return np.abs(wrap(line_of_sight(d) - relative_heading(v, v_ob))) < half_angle(r, safety_m)


def avoidance_side(psi_own, psi_ob):
    """Sign of the avoidance acceleration (eq. 5): +1 when π/2 ≤ |ψ0 − ψob| < π, −1 when below π/2."""
    diff = np.abs(wrap(np.asarray(psi_own) - np.asarray(psi_ob)))
    return np.where(diff >= np.pi / 2, 1, -1)


def aim_boundary(d, safety_m, side):
    """μ = λ + γc for side +1 (clockwise), λ − γc for side −1: the cone edge the relative velocity should reach."""
    d = np.atleast_2d(d)
    r = np.hypot(d[:, 0], d[:, 1])
    return wrap(line_of_sight(d) + np.asarray(side) * half_angle(r, safety_m))
