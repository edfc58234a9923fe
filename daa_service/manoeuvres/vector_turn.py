"""The horizontal vector turn (seed 002, manoeuvre E): the smallest heading change at constant speed after which
the intruder passes at least the required separation, then an auxiliary waypoint about 30 s past the point of
minimum separation, then the return waypoint.

Explicit, as the seed asks: the relative velocity must leave the collision cone of half-angle asin(D/|p|)
around the line of sight; its two edges, met with the circle of ownship velocities of the current speed, give
the boundary headings in closed form. The turn is not instantaneous: the turn-rate limit moves both aircraft
while the vehicle turns, so the solution is iterated from the state at the end of the turn, then checked by
flying the turn (and widened a little if the check finds it short). The auxiliary waypoint is moved on beyond
30 s if the leg back to the return waypoint would bring the intruder inside the separation again (the seed
leaves that to a trial plan).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from .. import angles
from .plan import Leg, Plan, Point

AUX_LEAD_S = 30.0  # the seed's ~30 s of flight past the minimum-separation point
_STEP_RAD = math.radians(0.5)
_NARROW_RAD = math.radians(3.0)
_CHECK_DT_S = 0.1


def boundary_headings(p, v_intruder, speed_mps: float, sep_m: float) -> list[float]:
    """Ownship headings at ``speed_mps`` whose straight-line miss with the intruder (relative position ``p``,
    velocity ``v_intruder``, both (north, east)) is exactly ``sep_m``; empty if none, or if already inside."""
    p, vi = np.asarray(p, float), np.asarray(v_intruder, float)
    dist = math.hypot(*p)
    if dist <= sep_m:
        return []
    alpha = math.asin(sep_m / dist)
    base = angles.heading_of(-p)  # the relative velocity's direction straight at us
    out = []
    for sgn in (1.0, -1.0):
        r = angles.direction(base + sgn * alpha)
        b = float(vi @ r)
        disc = b * b - float(vi @ vi) + speed_mps * speed_mps
        if disc < 0:
            continue
        for k in (b - math.sqrt(disc), b + math.sqrt(disc)):
            if k > 0:
                out.append(angles.heading_of(vi - k * r))
    return out


def miss_m(p, v_intruder, speed_mps: float, heading_rad: float) -> float:
    """The straight-line miss distance for an ownship heading (the current distance when not closing)."""
    p = np.asarray(p, float)
    vr = np.asarray(v_intruder, float) - speed_mps * angles.direction(heading_rad)
    if float(p @ vr) >= 0 or not vr.any():
        return math.hypot(*p)
    return abs(float(p[0] * vr[1] - p[1] * vr[0])) / math.hypot(*vr)


def _after_turn(p, vi, speed_mps: float, heading_rad: float, turn_rad: float, rate_rad_s: float):
    """Relative position, own position and time at the end of a turn of ``turn_rad`` at ``rate_rad_s``."""
    t = abs(turn_rad) / rate_rad_s
    if turn_rad == 0:
        own = np.zeros(2)
    else:  # the arc's chord: length 2R·sin(Δ/2), along the mean heading
        radius = speed_mps / rate_rad_s
        own = 2 * radius * math.sin(abs(turn_rad) / 2) * angles.direction(heading_rad + turn_rad / 2)
    return np.asarray(p, float) + t * np.asarray(vi, float) - own, own, t


def flown_min_separation_m(p, vi, speed_mps: float, heading_rad: float, turn_rad: float, rate_rad_s: float,
                           horizon_s: float = 600.0) -> float:
    """The closest approach over the turn (sampled) and the straight line after it (exact)."""
    p, vi = np.asarray(p, float), np.asarray(vi, float)
    t_turn = abs(turn_rad) / rate_rad_s
    best = math.hypot(*p)
    for t in np.arange(0.0, t_turn, _CHECK_DT_S):
        rel, _, _ = _after_turn(p, vi, speed_mps, heading_rad, math.copysign(t * rate_rad_s, turn_rad), rate_rad_s)
        best = min(best, math.hypot(*rel))
    rel, _, _ = _after_turn(p, vi, speed_mps, heading_rad, turn_rad, rate_rad_s)
    vr = vi - speed_mps * angles.direction(heading_rad + turn_rad)
    t_cpa = 0.0 if not vr.any() else min(max(0.0, -float(rel @ vr) / float(vr @ vr)), horizon_s)
    return min(best, math.hypot(*(rel + t_cpa * vr)))


def minimum_turn(p, vi, speed_mps: float, heading_rad: float, sep_m: float, rate_rad_s: float,
                 side: str = "either") -> float:
    """The smallest signed turn (right positive) after which the miss is at least ``sep_m``; ``side`` "right",
    "left" or "either". Raises ValueError when no turn of up to 180° on that side achieves it."""
    sides = {"right": (1.0,), "left": (-1.0,), "either": (1.0, -1.0)}[side]
    found = []
    for sgn in sides:
        turn = 0.0
        for _ in range(12):  # the boundary seen from the end of the turn, until it stops moving
            rel, _, _ = _after_turn(p, vi, speed_mps, heading_rad, turn, rate_rad_s)
            if miss_m(rel, vi, speed_mps, heading_rad + turn) >= sep_m:
                break
            exits = [angles.wrap(h - heading_rad) for h in boundary_headings(rel, vi, speed_mps, sep_m)]
            exits = [e % angles.TAU if sgn > 0 else -((-e) % angles.TAU) for e in exits]
            ahead = [e for e in exits if abs(e) + 1e-9 >= abs(turn)]
            if not ahead:
                turn = math.copysign(math.pi, sgn)
                break
            nxt = min(ahead, key=abs)
            if abs(nxt - turn) < 1e-4:
                turn = nxt
                break
            turn = nxt
        # widen until flying it (turn rate and all) keeps the separation
        while abs(turn) <= math.pi and flown_min_separation_m(p, vi, speed_mps, heading_rad, turn,
                                                              rate_rad_s) < sep_m:
            turn += sgn * _STEP_RAD
        if abs(turn) <= math.pi:
            found.append(_narrowed(p, vi, speed_mps, heading_rad, sep_m, rate_rad_s, turn, sgn))
    if not found:
        raise ValueError(f"no turn to the {side} keeps {sep_m:.0f} m from this intruder")
    return min(found, key=abs)


def _narrowed(p, vi, speed_mps, heading_rad, sep_m, rate_rad_s, turn, sgn) -> float:
    """The iteration lands a little past the smallest turn (it sees the cone from where the turn ends), at times
    by more than a step back: step back while the flown separation still holds (down to no turn, which does not
    keep it: the conflict), then bisect the last step."""
    lo = turn
    while True:
        lo -= sgn * _NARROW_RAD
        if sgn * lo <= 0.0:
            lo = 0.0
            break
        if flown_min_separation_m(p, vi, speed_mps, heading_rad, lo, rate_rad_s) < sep_m:
            break
        turn = lo
    hi = turn
    for _ in range(12):
        mid = 0.5 * (lo + hi)
        if flown_min_separation_m(p, vi, speed_mps, heading_rad, mid, rate_rad_s) >= sep_m:
            hi = mid
        else:
            lo = mid
    return hi


def vector_turn(start_m: Point, heading_rad: float, speed_mps: float, intruder_m: Point, intruder_v_mps,
                sep_m: float, rate_rad_s: float, return_m: Point, return_item: int, side: str = "either",
                lead_s: float = AUX_LEAD_S, max_lead_s: float = 180.0) -> Plan:
    """The vector turn's plan: the turn (implicit: the first leg's target lies on the new heading), the
    auxiliary waypoint ``lead_s`` past the minimum-separation point, then the return waypoint."""
    own = np.array(start_m[:2], float)
    p = np.array(intruder_m[:2], float) - own
    vi = np.asarray(intruder_v_mps, float)[:2]
    turn = minimum_turn(p, vi, speed_mps, heading_rad, sep_m, rate_rad_s, side)
    rel, turned, t_turn = _after_turn(p, vi, speed_mps, heading_rad, turn, rate_rad_s)
    u = angles.direction(heading_rad + turn)
    vr = vi - speed_mps * u
    t_cpa = max(0.0, -float(rel @ vr) / float(vr @ vr)) if vr.any() else 0.0
    lead = lead_s
    while True:
        aux = own + turned + (t_cpa + lead) * speed_mps * u
        back = _leg_separation_m(aux, np.array(return_m[:2], float), speed_mps,
                                 np.array(intruder_m[:2], float) + (t_turn + t_cpa + lead) * vi, vi)
        if back >= sep_m or lead >= max_lead_s:
            break
        lead += 10.0
    legs = (Leg((float(aux[0]), float(aux[1]), float(start_m[2])), speed_mps), Leg(return_m, speed_mps))
    nominal = math.hypot(*(np.array(return_m[:2], float) - own)) / speed_mps
    plan = Plan("vector_turn", legs, return_item, 0.0,
                f"{math.degrees(turn):+.0f}° for {sep_m:.0f} m, auxiliary waypoint {t_cpa + lead:.0f} s out")
    return dataclasses.replace(plan, delay_s=plan.duration_s(start_m) - nominal)


def _leg_separation_m(a, b, speed_mps: float, intruder, vi) -> float:
    """Closest approach while flying straight from ``a`` to ``b`` (the intruder at ``intruder`` at its start)."""
    length = math.hypot(*(b - a))
    if length == 0:
        return math.hypot(*(intruder - a))
    v = (b - a) / length * speed_mps
    rel, vr = intruder - a, vi - v
    t = min(max(0.0, -float(rel @ vr) / float(vr @ vr)), length / speed_mps) if vr.any() else 0.0
    return math.hypot(*(rel + t * vr))
