"""Differential-geometry collision conditions (seed 000: White, Shin, Tsourdos, IFAC 2011, eqs 10–23).

2-D, constant speeds. Vectors are (north, east); angles follow the paper's sense of rotation in a right-handed
(east, north) frame, i.e. counter-clockwise seen from above is positive. ``r_vec`` is the sightline from the UAV
to the aircraft (eq. 1), ``t_a`` the aircraft's unit tangent, γ = Vu/Va (eq. 11).
These are the geometry the DG evasion law (resolution/dg.py) is built on.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


def _ccw(v: np.ndarray) -> float:
    """Counter-clockwise angle of a (north, east) vector in the (east, north) plane."""
    return math.atan2(v[0], v[1])


def rotate(v: np.ndarray, angle: float) -> np.ndarray:
    """Rotate a (north, east) vector counter-clockwise (seen from above) by ``angle``."""
    c, s = math.cos(angle), math.sin(angle)
    n, e = v
    return np.array([e * s + n * c, e * c - n * s])


def unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v)


def angle_between(a: np.ndarray, b: np.ndarray) -> float:
    """Signed angle from a to b (counter-clockwise positive), in (−π, π]."""
    d = _ccw(b) - _ccw(a)
    return math.atan2(math.sin(d), math.cos(d))


@dataclass(frozen=True, slots=True)
class Geometry:
    r_m: float  # sightline length
    t_s: np.ndarray  # unit sightline UAV → aircraft
    t_a: np.ndarray  # aircraft unit tangent
    gamma: float  # Vu / Va (eq. 11)
    theta_as: float  # angle from t_a to t_s


def geometry(r_vec, v_aircraft, speed_uav: float) -> Geometry:
    r_vec, v_aircraft = np.asarray(r_vec, float), np.asarray(v_aircraft, float)
    va = float(np.linalg.norm(v_aircraft))
    t_s, t_a = unit(r_vec), unit(v_aircraft)
    return Geometry(float(np.linalg.norm(r_vec)), t_s, t_a, speed_uav / va, angle_between(t_a, t_s))


def straight_solvable(g: Geometry) -> bool:
    """A collision heading exists for a straight UAV iff γ > |sin θas| (eq. 15)."""
    return g.gamma > abs(math.sin(g.theta_as))


def straight_collision_ratios(g: Geometry) -> list[float]:
    """Positive roots r/sa = −cos θas ± √(γ² − sin²θas) of eq. (13)–(14)."""
    disc = g.gamma ** 2 - math.sin(g.theta_as) ** 2
    if disc < 0:
        return []
    roots = {-math.cos(g.theta_as) + math.sqrt(disc), -math.cos(g.theta_as) - math.sqrt(disc)}
    return sorted(x for x in roots if x > 1e-12)


def straight_collision_tangents(g: Geometry) -> list[np.ndarray]:
    """UAV unit tangents that lead to collision flying straight: tu = (1/γ)((r/sa)·ts + ta) (eq. 12)."""
    return [(k * g.t_s + g.t_a) / g.gamma for k in straight_collision_ratios(g)]


def leads_to_collision_straight(g: Geometry, t_u, tol_rad: float = 1e-3) -> bool:
    """Does the current straight UAV tangent lie on a collision solution?"""
    t_u = unit(np.asarray(t_u, float))
    return any(abs(angle_between(t_u, s)) < tol_rad for s in straight_collision_tangents(g))


def chord_factor(theta_cu: float) -> float:
    """β = sin(θcu/2)/(θcu/2), chord length over arc length (eq. 18)."""
    half = theta_cu / 2
    return 1.0 if abs(half) < 1e-9 else math.sin(half) / half


@dataclass(frozen=True, slots=True)
class CurvedCollision:
    theta_cu: float  # arc angle flown to the collision point (signed)
    r_over_sa: float
    t_u: np.ndarray  # the UAV tangent that collides while flying curvature κu
    iterations: int
    converged: bool


def curved_collision(g: Geometry, kappa_u: float, tol: float = 1e-10, max_iter: int = 500) -> CurvedCollision | None:
    """The CC algorithm (eqs 18–21): the collision course for a UAV on constant curvature κu (signed)."""
    theta = 0.0
    k = math.nan
    for i in range(1, max_iter + 1):
        beta = chord_factor(theta)
        disc = (beta * g.gamma) ** 2 - math.sin(g.theta_as) ** 2
        if disc < 0:
            return None
        k = -math.cos(g.theta_as) + math.sqrt(disc)  # eq. (20)
        if k <= 0:
            return None
        new = g.gamma * kappa_u * g.r_m / k  # eq. (21)
        if abs(new - theta) < tol:
            theta = new
            chord = (k * g.t_s + g.t_a) / (g.gamma * chord_factor(theta))  # eq. (19)
            return CurvedCollision(theta, k, rotate(unit(chord), -theta / 2), i, True)
        theta = new
    beta = chord_factor(theta)
    chord = (k * g.t_s + g.t_a) / (g.gamma * beta)
    return CurvedCollision(theta, k, rotate(unit(chord), -theta / 2), max_iter, False)


def terminal_approach(g: Geometry, theta_ua: float, theta_cu: float) -> tuple[float, float]:
    """Terminal triangle (eqs 22–23): b and the approach angle θat at impact."""
    b2 = 1 + 1 / g.gamma ** 2 - (2 / g.gamma) * math.cos(theta_ua + theta_cu / 2)
    b = math.sqrt(max(b2, 0.0))
    return b, math.asin(max(-1.0, min(1.0, math.sin(theta_ua) / b))) if b > 0 else 0.0


# -- avoidance on constant curvature (the AC solution) ---------------------------------------------------------
def arc_positions(t_u: np.ndarray, speed: float, kappa: float, times: np.ndarray) -> np.ndarray:
    """UAV positions (north, east) from the origin along a constant-curvature arc (κ > 0 counter-clockwise)."""
    t_u = unit(np.asarray(t_u, float))
    if abs(kappa) < 1e-12:
        return np.outer(times, t_u * speed)
    normal = rotate(t_u, math.pi / 2) / kappa  # to the centre of the turn
    return np.array([normal + rotate(-normal, kappa * speed * t) for t in times])


def curved_miss(r_vec, v_aircraft, t_u, speed: float, kappa: float, horizon_s: float = 120.0) -> float:
    """Closest approach while the UAV holds curvature κ and the aircraft flies straight."""
    r_vec, v_aircraft = np.asarray(r_vec, float), np.asarray(v_aircraft, float)
    times = np.linspace(0.0, horizon_s, 2401)
    d = np.linalg.norm(r_vec + np.outer(times, v_aircraft) - arc_positions(t_u, speed, kappa, times), axis=1)
    k = int(np.argmin(d))
    fine = np.linspace(times[max(k - 1, 0)], times[min(k + 1, len(times) - 1)], 201)
    return float(np.min(np.linalg.norm(r_vec + np.outer(fine, v_aircraft) - arc_positions(t_u, speed, kappa, fine),
                                       axis=1)))


def avoidance_curvature(r_vec, v_aircraft, t_u, speed: float, dm: float, kappa_max: float, turn: int,
                        tol_m: float = 0.05) -> float | None:
    """The constant curvature (sign ``turn``: +1 left, −1 right) whose closest approach is exactly ``dm``.

    The AC iteration of seed 000 adjusts the manoeuvre until the terminal geometry is perpendicular
    (θm = π/2, eq. 33) — the closest-approach condition — at the required distance. Here the same condition is
    met by bisection on |κ| with the exact arc, which converges for any geometry where the miss distance grows
    with the turn. None when even κmax misses by less than ``dm``.
    """
    lo, hi = 0.0, kappa_max
    if curved_miss(r_vec, v_aircraft, t_u, speed, turn * hi) < dm:
        return None
    if curved_miss(r_vec, v_aircraft, t_u, speed, 0.0) >= dm:
        return 0.0
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        if curved_miss(r_vec, v_aircraft, t_u, speed, turn * mid) < dm:
            lo = mid
        else:
            hi = mid
        if hi - lo < 1e-7 and abs(curved_miss(r_vec, v_aircraft, t_u, speed, turn * hi) - dm) < tol_m:
            break
    return turn * hi
