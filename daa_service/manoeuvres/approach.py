"""Manoeuvres on the way to a landing pad's final approach (seed 002, manoeuvres G and H).

Fanning: a new heading that intercepts the final approach further upstream — no auxiliary waypoint, an
intercept angle of at most 60°. Compound: fanning as far as it goes, then a symmetric path stretch on the leg to
the intercept for the rest of the delay.
"""

from __future__ import annotations

import math

from .. import angles
from . import path_stretch
from .plan import Leg, Plan, Point, distance, horizontal

MAX_INTERCEPT_RAD = math.radians(60.0)


def _intercept(pad_m: Point, final_course_rad: float, upstream_m: float, alt_m: float) -> Point:
    p = horizontal(pad_m) - upstream_m * angles.direction(final_course_rad)
    return (float(p[0]), float(p[1]), float(alt_m))


def intercept_angle_rad(start_m: Point, at_m: Point, final_course_rad: float) -> float:
    return abs(angles.angle_between(horizontal(at_m) - horizontal(start_m), angles.direction(final_course_rad)))


def fanning(start_m: Point, pad_m: Point, pad_item: int, final_course_rad: float, nominal_upstream_m: float,
            speed_mps: float, delay_s: float, max_extension_m: float = 5000.0) -> Plan:
    """Intercept the final approach ``e`` further upstream than the nominal intercept, ``e`` the smallest that
    absorbs ``delay_s`` with an intercept angle of at most 60° (or the largest the angle allows: the plan's
    ``delay_s`` says what was absorbed)."""
    alt = start_m[2]

    def path(e: float) -> float:
        f = _intercept(pad_m, final_course_rad, nominal_upstream_m + e, alt)
        return distance(start_m, f) + nominal_upstream_m + e

    def angle_ok(e: float) -> bool:
        return intercept_angle_rad(start_m, _intercept(pad_m, final_course_rad, nominal_upstream_m + e, alt),
                                   final_course_rad) <= MAX_INTERCEPT_RAD

    base = path(0.0)
    want = delay_s * speed_mps
    lo, hi = 0.0, max_extension_m
    if path(hi) - base < want:
        e = hi
    else:
        for _ in range(50):  # the extra path grows with e (|AF| changes by at most the e it adds)
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if path(mid) - base < want else (lo, mid)
        e = hi
    if not angle_ok(e):
        if not angle_ok(0.0):
            raise ValueError("the nominal intercept is already steeper than 60°")
        lo, hi = 0.0, e
        for _ in range(50):
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if angle_ok(mid) else (lo, mid)
        e = lo
    f = _intercept(pad_m, final_course_rad, nominal_upstream_m + e, alt)
    legs = (Leg(f, speed_mps), Leg(pad_m, speed_mps))
    angle = math.degrees(intercept_angle_rad(start_m, f, final_course_rad))
    return Plan("fanning", legs, pad_item, (path(e) - base) / speed_mps,
                f"intercept {e:.0f} m further out at {angle:.0f}°")


def compound(start_m: Point, pad_m: Point, pad_item: int, final_course_rad: float, nominal_upstream_m: float,
             speed_mps: float, delay_s: float, side: str = "right") -> Plan:
    """Fanning first; what it cannot absorb, a symmetric path stretch on the leg to its intercept."""
    fan = fanning(start_m, pad_m, pad_item, final_course_rad, nominal_upstream_m, speed_mps, delay_s)
    rest = delay_s - fan.delay_s
    if rest <= 1e-6:
        return fan
    intercept = fan.legs[0].to_m
    stretch = path_stretch.symmetric_for_delay(start_m, intercept, pad_item, speed_mps, rest, side)
    legs = (stretch.legs[0], Leg(intercept, speed_mps), fan.legs[1])
    return Plan("compound", legs, pad_item, fan.delay_s + stretch.delay_s, f"{fan.note}; {stretch.note}")
