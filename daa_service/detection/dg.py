"""Differential-geometry collision and avoidance conditions (seed 000: White, Shin, Tsourdos, IFAC 2011, eqs 10–33).

2-D, constant speeds. Vectors are (north, east); angles, rotations and curvatures follow the project's one
convention (daa_service/angles.py): clockwise seen from above is positive, so κ > 0 turns right. The paper draws
its figures counter-clockwise; its equations hold in either sense, since every signed angle flips together.
``r_vec`` is the sightline from the UAV to the aircraft (eq. 1), ``t_a`` the aircraft's unit tangent,
γ = Vu/Va (eq. 11).
These are the geometry the DG evasion law (resolution/dg.py) is built on.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import types

from ..angles import angle_between, rotate
from ..compiled import f8, i8, kernel


def unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v)


@dataclass(frozen=True, slots=True)
class Geometry:
    r_m: float  # sightline length
    t_s: np.ndarray  # unit sightline UAV → aircraft
    t_a: np.ndarray  # aircraft unit tangent
    gamma: float  # Vu / Va (eq. 11)
    theta_as: float  # angle from t_a to t_s


MIN_AIRCRAFT_SPEED_MPS = 0.05  # below this an aircraft is taken as creeping towards the UAV (γ large, finite)


def geometry(r_vec, v_aircraft, speed_uav: float) -> Geometry:
    r_vec, v_aircraft = np.asarray(r_vec, float), np.asarray(v_aircraft, float)
    t_s = unit(r_vec)
    va = float(np.linalg.norm(v_aircraft))
    if va < MIN_AIRCRAFT_SPEED_MPS:
        # A hovering aircraft has no tangent and γ = ∞; the geometry of one creeping straight at the UAV is the
        # same to within its speed, and keeps every equation finite.
        v_aircraft, va = -t_s * MIN_AIRCRAFT_SPEED_MPS, MIN_AIRCRAFT_SPEED_MPS
    t_a = v_aircraft / va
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


@kernel(f8(f8), inline=True)  # compiled: the AC search's triangles call it too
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


# -- avoidance on constant curvature: the AC algorithm (eqs 30–33) -------------------------------------------
@dataclass(frozen=True, slots=True)
class AvoidanceTriangle:
    """The MIU avoidance triangle for one point M on the ``dm`` circle, with its terminal triangle TAM."""

    theta_cu: float  # arc angle flown to M (signed like κu)
    dr_over_sa: float  # eq. (32)
    t_lu: np.ndarray  # chord tangent (eq. 30)
    t_u: np.ndarray  # the UAV tangent now: the chord turned back by θcu/2
    cos_theta_m: float  # eq. (33): 0 when the relative path grazes the circle at M


def avoidance_triangle(g: Geometry, kappa_u: float, dm: float, theta_ms: float, tol: float = 1e-12,
                       max_iter: int = 300) -> AvoidanceTriangle | None:
    """Steps 2–3 of the AC algorithm: solve triangle MIU for the UAV on curvature κu, then θm of triangle TAM.

    M lies on the ``dm`` circle round the aircraft, ``theta_ms`` from the sightline back to the UAV
    (clockwise positive). The arc angle comes from the CC-style fixed point θcu = κu·su = γ·κu·dr/(dr/sa)
    (eqs 18, 32). None when the triangle has no solution (no real root, or M not ahead in time).
    """
    solved, theta, k, ln, le, cos_m = _triangle(*_plain(g), float(kappa_u), float(dm), float(theta_ms), float(tol),
                                                int(max_iter))
    if not solved:
        return None
    t_lu = np.array([ln, le])
    return AvoidanceTriangle(theta, k, t_lu, rotate(t_lu, -theta / 2), cos_m)


def _plain(g: Geometry) -> tuple[float, ...]:
    """The geometry as the kernels take it: r, t̂s, t̂a, γ."""
    return (float(g.r_m), float(g.t_s[0]), float(g.t_s[1]), float(g.t_a[0]), float(g.t_a[1]), float(g.gamma))


# The AC search runs tens of triangles per decision tick, and each triangle a fixed point: compiled (numba), in
# plain floats, each operation the one the plain-float Python did — but for squares, now exact products where
# Python's ``x ** 2`` (libm's pow) was an ulp off for about one value in a thousand.
@kernel(f8(f8), inline=True)
def _wrap(angle: float) -> float:
    return math.pi - (math.pi - angle) % (2.0 * math.pi)  # angles.wrap: Python's float modulo, as numba's


@kernel(types.UniTuple(f8, 6)(f8, f8, f8, f8, f8, f8, f8, f8, f8, f8, i8), inline=True)
def _triangle(r_m: float, tsn: float, tse: float, tan: float, tae: float, gamma: float, kappa_u: float, dm: float,
              theta_ms: float, tol: float, max_iter: int) -> tuple:
    """``avoidance_triangle``: (solved 1 or 0, θcu, dr/sa, t_lu north, t_lu east, cos θm)."""
    none = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    c, s = math.cos(theta_ms), math.sin(theta_ms)
    mn, me = -tsn * c + tse * s, -tsn * s - tse * c  # m̂: the sightline back to the UAV, turned by θms
    un, ue = r_m * tsn + dm * mn, r_m * tse + dm * me  # U → M: length dr, direction td
    dr = math.sqrt(un * un + ue * ue)
    tdn, tde = un / dr, ue / dr
    theta_ad = _wrap(math.atan2(tde, tdn) - math.atan2(tae, tan))  # angle_between(ta, td)
    sin_ad = math.sin(theta_ad)
    sin2_ad = sin_ad * sin_ad  # a product: correctly rounded (Python's x ** 2 is libm's pow, an ulp off at times)
    theta, k, done = 0.0, math.nan, False
    for _ in range(max_iter):
        chord = chord_factor(theta) * gamma
        disc = chord * chord - sin2_ad
        if disc < 0:
            return none
        k = -math.cos(theta_ad) + math.sqrt(disc)  # eq. (32)
        if k <= 1e-12:
            return none
        new = gamma * kappa_u * dr / k
        if abs(new) > 2 * math.pi:
            return none  # M reached only after a full circle: not this manoeuvre's closest approach
        done = abs(new - theta) < tol
        theta = new
        if done:
            break
    if not done:
        return none  # the fixed point oscillates: past the edge of the domain where it contracts
    scale = gamma * chord_factor(theta)
    ln, le = (k * tdn + tan) / scale, (k * tde + tae) / scale  # t_lu, eq. (30)
    # Terminal triangle TAM: MT along the relative velocity at M (UAV tangent there minus ta/γ, |MT| = b of
    # eq. 22), MA the radius. Cosine rule (eq. 33), with the sides in metres so the angle is the triangle's.
    c, s = math.cos(theta / 2), math.sin(theta / 2)
    rn, re = ln * c - le * s - tan / gamma, ln * s + le * c - tae / gamma
    rel_len = math.sqrt(rn * rn + re * re)
    mt = rel_len * dm
    an, ae = dm * mn + mt * (rn / rel_len), dm * me + mt * (re / rel_len)  # A → T
    return (1.0, theta, k, ln, le, (an * an + ae * ae - dm * dm - mt * mt) / (2 * dm * mt))


@dataclass(frozen=True, slots=True)
class AvoidanceSolution:
    side: str  # "cw": the UAV turns clockwise (right), passing with the aircraft on its left; or "acw"
    theta_ms: float
    triangle: AvoidanceTriangle
    evaluations: int  # triangle solutions the search took
    converged: bool


def avoidance_condition(g: Geometry, kappa_u: float, dm: float, side: str, start_ms: float | None = None,
                        tol_rad: float = 1e-9, max_steps: int = 400) -> AvoidanceSolution | None:
    """The AC algorithm: the UAV tangent that, flying curvature κu, passes the aircraft at exactly ``dm``.

    (1) θms starts at the straight solution (the tangent point of eqs 26–29, exact for κu = 0) or at
    ``start_ms`` (the last solution, when tracking it tick to tick); (2–3) solve the triangles for that M;
    (4) stop when θm = π/2; (5) step θms up while θm > π/2, down while θm < π/2, θms measured in the side's own
    sense as in the paper's figures. Once a step crosses π/2 the bracket is closed with Brent's method rather
    than ever-smaller steps. None when no solution exists on that side (e.g. turning hard away from it), or
    none is bracketed within ``max_steps`` (the law runs in the decision tick: its time must be bounded).
    """
    if g.r_m <= dm:
        return None
    sense = -1.0 if side == "cw" else 1.0  # θms of M, in the side's own sense as in the paper's figures
    status, ms, evaluations = _condition(*_plain(g), float(kappa_u), float(dm), sense,
                                         math.nan if start_ms is None else float(start_ms), float(tol_rad),
                                         int(max_steps))
    if status < 0:  # what scipy's brentq raises, where it would have been given such a bracket
        raise (RuntimeError if status == _NOT_CONVERGED else ValueError)(_BRENT_ERRORS[int(status)])
    if not status:
        return None
    t = avoidance_triangle(g, kappa_u, dm, sense * ms)
    return AvoidanceSolution(side, sense * ms, t, int(evaluations), abs(t.cos_theta_m) < 1e-6)


_SIGN_ERROR, _NOT_CONVERGED, _NAN = -1.0, -2.0, -3.0
_BRENT_ERRORS = {-1: "f(a) and f(b) must have different signs", -2: "brentq: failed to converge after 100 iterations",
                 -3: "brentq: the function value is NaN; solver cannot continue"}


@kernel(types.UniTuple(f8, 2)(f8, f8, f8, f8, f8, f8, f8, f8, f8, f8), inline=True)
def _cos_m_at(ms: float, r_m: float, tsn: float, tse: float, tan: float, tae: float, gamma: float, kappa_u: float,
              dm: float, sense: float) -> tuple:
    """(solved, cos θm) of the triangle for M at θms = ``ms`` in the side's sense."""
    t = _triangle(r_m, tsn, tse, tan, tae, gamma, kappa_u, dm, sense * ms, 1e-12, 300)
    return t[0], t[5]


@kernel(types.UniTuple(f8, 2)(f8, f8, f8, f8, f8, f8, f8, f8, f8, f8, f8), inline=True)
def _brent(xa: float, xb: float, r_m: float, tsn: float, tse: float, tan: float, tae: float, gamma: float,
           kappa_u: float, dm: float, sense: float) -> tuple:
    """scipy.optimize.brentq(cos θm, xa, xb, xtol=1e-13) step for step (scipy/optimize/Zeros/brentq.c, Charles
    Harris; its default rtol and 100 iterations): (1 and the root, 0 off the triangles' domain, or an error)."""
    xtol, rtol = 1e-13, 4 * 2.220446049250313e-16
    xpre, xcur = xa, xb
    xblk = fblk = spre = scur = 0.0
    ok, fpre = _cos_m_at(xpre, r_m, tsn, tse, tan, tae, gamma, kappa_u, dm, sense)
    if not ok or fpre != fpre:
        return (0.0 if not ok else _NAN), xpre
    ok, fcur = _cos_m_at(xcur, r_m, tsn, tse, tan, tae, gamma, kappa_u, dm, sense)
    if not ok or fcur != fcur:
        return (0.0 if not ok else _NAN), xcur
    if fpre == 0:
        return 1.0, xpre
    if fcur == 0:
        return 1.0, xcur
    if (math.copysign(1.0, fpre) < 0) == (math.copysign(1.0, fcur) < 0):
        return _SIGN_ERROR, 0.0
    for _ in range(100):
        if fpre != 0 and fcur != 0 and (math.copysign(1.0, fpre) < 0) != (math.copysign(1.0, fcur) < 0):
            xblk, fblk = xpre, fpre
            spre = scur = xcur - xpre
        if abs(fblk) < abs(fcur):
            xpre, xcur, xblk = xcur, xblk, xcur
            fpre, fcur, fblk = fcur, fblk, fcur
        delta = (xtol + rtol * abs(xcur)) / 2
        sbis = (xblk - xcur) / 2
        if fcur == 0 or abs(sbis) < delta:
            return 1.0, xcur
        if abs(spre) > delta and abs(fcur) < abs(fpre):
            if xpre == xblk:
                stry = -fcur * (xcur - xpre) / (fcur - fpre)  # interpolate
            else:  # extrapolate
                dpre = (fpre - fcur) / (xpre - xcur)
                dblk = (fblk - fcur) / (xblk - xcur)
                stry = -fcur * (fblk * dblk - fpre * dpre) / (dblk * dpre * (fblk - fpre))
            a, b = abs(spre), 3 * abs(sbis) - delta
            if 2 * abs(stry) < (a if a < b else b):
                spre, scur = scur, stry  # a good short step
            else:
                spre = scur = sbis  # bisect
        else:
            spre = scur = sbis  # bisect
        xpre, fpre = xcur, fcur
        xcur += scur if abs(scur) > delta else (delta if sbis > 0 else -delta)
        ok, fcur = _cos_m_at(xcur, r_m, tsn, tse, tan, tae, gamma, kappa_u, dm, sense)
        if not ok or fcur != fcur:
            return (0.0 if not ok else _NAN), xcur
    return _NOT_CONVERGED, xcur


@kernel(types.UniTuple(f8, 3)(f8, f8, f8, f8, f8, f8, f8, f8, f8, f8, f8, i8))
def _condition(r_m: float, tsn: float, tse: float, tan: float, tae: float, gamma: float, kappa_u: float, dm: float,
               sense: float, start_ms: float, tol_rad: float, max_steps: int) -> tuple:
    """``avoidance_condition``'s search: (1 solved, 0 none, or a Brent error code; θms; triangles solved)."""
    ms = math.pi / 2 - math.asin(dm / r_m) if start_ms != start_ms else sense * start_ms
    solved, cos_m = _cos_m_at(ms, r_m, tsn, tse, tan, tae, gamma, kappa_u, dm, sense)
    evaluations = 1.0
    while not solved:  # outside the triangles' domain: walk from the tangent point towards the sightline
        ms -= 0.05
        if ms < -math.pi / 2:
            return 0.0, ms, evaluations
        solved, cos_m = _cos_m_at(ms, r_m, tsn, tse, tan, tae, gamma, kappa_u, dm, sense)
        evaluations += 1.0
    step = 0.05
    while abs(cos_m) >= tol_rad:
        if evaluations > max_steps:
            return 0.0, ms, evaluations
        direction = 1.0 if cos_m < 0 else -1.0  # θm > π/2 ⇔ cos θm < 0 → increase θms
        nxt = ms + direction * step
        if abs(nxt) >= math.pi:
            return 0.0, ms, evaluations
        solved_next, cos_next = _cos_m_at(nxt, r_m, tsn, tse, tan, tae, gamma, kappa_u, dm, sense)
        evaluations += 1.0
        if not solved_next:
            step /= 2  # stepped off the domain: a shorter step; a root beyond its edge is no solution
            if step < 1e-9:
                return 0.0, ms, evaluations
            continue
        if (cos_next < 0) != (cos_m < 0):
            status, ms = _brent(min(ms, nxt), max(ms, nxt), r_m, tsn, tse, tan, tae, gamma, kappa_u, dm, sense)
            if status != 1.0:
                return status, ms, evaluations  # 0: the domain has a hole between two solved ends, no solution
            solved, cos_m = _cos_m_at(ms, r_m, tsn, tse, tan, tae, gamma, kappa_u, dm, sense)
            evaluations += 1.0
            if not solved:
                return 0.0, ms, evaluations
            break
        ms, cos_m = nxt, cos_next
    return 1.0, ms, evaluations


# -- avoidance on constant curvature, by the exact arc ---------------------------------------------------------
def arc_positions(t_u: np.ndarray, speed: float, kappa: float, times: np.ndarray) -> np.ndarray:
    """UAV positions (north, east) from the origin along a constant-curvature arc (κ > 0 turns right)."""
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
    """The constant curvature (sign ``turn``: +1 right, −1 left) whose closest approach is exactly ``dm``.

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
