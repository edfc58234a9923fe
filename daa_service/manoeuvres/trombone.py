"""Trombone and delayed turn back (seed 002, manoeuvres C and F): a route's turn moved further along its leg.

Trombone: the downwind leg extended before the turn to base, in whole steps (the seed's ½ nm, scaled to
drones: ``STEP_M``), the base and final legs' turn points moved with it, at the speed given (the seed pairs it
with a speed reduction first). Delayed turn back, for a route whose next turn is larger than 90°: fly on past
the turn point, turn 90° towards the next fix at an auxiliary waypoint, then resume to it.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from .. import angles
from .plan import Leg, Plan, Point, Route, horizontal, point

STEP_M = 100.0  # ½ nm for an airliner at 250 kt is ~13 s of flight; for a drone at 15 m/s the same is ~100 m
MAX_STEPS = 20


def trombone(start_m: Point, route: Route, downwind_end_item: int, delay_s: float, speed_mps: float | None = None,
             step_m: float = STEP_M, max_steps: int = MAX_STEPS) -> Plan:
    """The vehicle flies the downwind leg to ``downwind_end_item`` (the turn to base): extend it and move the
    base leg's end with it, in whole ``step_m`` steps, until it arrives at the item after the base leg at least
    ``delay_s`` late (or ``max_steps`` are used: the plan's ``delay_s`` says what was absorbed)."""
    wps = route.waypoints_m
    if not 0 <= downwind_end_item < len(wps) - 2:
        raise ValueError("a trombone needs a downwind end, a base leg and a final after it")
    v = speed_mps or route.speed_mps
    before = start_m if downwind_end_item == 0 else wps[downwind_end_item - 1]
    u = horizontal(wps[downwind_end_item]) - horizontal(before)
    if not u.any():
        raise ValueError("the downwind leg has no length")
    u /= np.hypot(*u)
    rejoin = downwind_end_item + 2
    nominal = route.length_m(start_m, downwind_end_item, rejoin) / route.speed_mps
    for k in range(1, max_steps + 1):
        shift = k * step_m * u
        turn_base = _moved(wps[downwind_end_item], shift)
        end_base = _moved(wps[downwind_end_item + 1], shift)
        legs = (Leg(turn_base, v), Leg(end_base, v), Leg(wps[rejoin], v))
        plan = Plan("trombone", legs, rejoin, 0.0)
        late = plan.duration_s(start_m) - nominal
        if late >= delay_s - 1e-9 or k == max_steps:
            return Plan("trombone", legs, rejoin, late, f"downwind {k * step_m:.0f} m longer at {v:.1f} m/s")
    raise AssertionError("unreachable")


def delayed_turn_back(start_m: Point, route: Route, turn_item: int, extension_m: float,
                      turn_back_m: float | None = None) -> Plan:
    """Fly ``extension_m`` past waypoint ``turn_item`` on the same course, turn 90° towards the fix after it,
    fly ``turn_back_m`` (default: the same distance), then resume to that fix."""
    wps = route.waypoints_m
    if not 0 <= turn_item < len(wps) - 1:
        raise ValueError("a delayed turn back needs a fix after the turn")
    before = start_m if turn_item == 0 else wps[turn_item - 1]
    course = horizontal(wps[turn_item]) - horizontal(before)
    if not course.any():
        raise ValueError("no course into the turn")
    u = course / np.hypot(*course)
    turn = angles.angle_between(u, horizontal(wps[turn_item + 1]) - horizontal(wps[turn_item]))
    if abs(turn) <= math.pi / 2:
        raise ValueError(f"the route turns {math.degrees(turn):.0f}° there: a delayed turn back is for turns over 90°")
    aux1 = horizontal(wps[turn_item]) + extension_m * u
    aux2 = aux1 + (turn_back_m if turn_back_m is not None else extension_m) * angles.rotate(
        u, math.copysign(math.pi / 2, turn))
    alt = wps[turn_item][2]
    v = route.speed_mps
    legs = (Leg(point(aux1, alt), v), Leg(point(aux2, alt), v), Leg(wps[turn_item + 1], v))
    plan = Plan("delayed_turn_back", legs, turn_item + 1, 0.0,
                f"{extension_m:.0f} m past the turn, then 90° {'right' if turn > 0 else 'left'}")
    nominal = route.length_m(start_m, turn_item, turn_item + 1) / v
    return dataclasses.replace(plan, delay_s=plan.duration_s(start_m) - nominal)


def _moved(p: Point, shift) -> Point:
    return (float(p[0] + shift[0]), float(p[1] + shift[1]), float(p[2]))

