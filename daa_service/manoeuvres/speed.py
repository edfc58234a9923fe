"""Speed reduction and hold speed (seed 002, Collision Avoidance — Evasive Manoeuvres A and B): the route's
horizontal path kept, only its speed profile changed. Speed reduction is the preferred way to absorb a delay."""

from __future__ import annotations

from .plan import Leg, Plan, Point, Route


def speed_reduction(start_m: Point, route: Route, next_item: int, fix_item: int, delay_s: float,
                    min_speed_mps: float) -> Plan:
    """Fly the route to ``fix_item`` slower, arriving ``delay_s`` later — or as late as ``min_speed_mps`` allows
    (the plan's ``delay_s`` says what was absorbed)."""
    if delay_s < 0:
        raise ValueError("a speed reduction absorbs a delay (delay_s ≥ 0)")
    if not 0 < min_speed_mps <= route.speed_mps:
        raise ValueError(f"min_speed_mps must be in (0, {route.speed_mps}], got {min_speed_mps}")
    d = route.length_m(start_m, next_item, fix_item)
    nominal = d / route.speed_mps
    speed = min(route.speed_mps, max(min_speed_mps, d / (nominal + delay_s))) if d > 0 else route.speed_mps
    legs = tuple(Leg(route.waypoints_m[i], speed) for i in range(next_item, fix_item + 1))
    absorbed = d / speed - nominal
    return Plan("speed_reduction", legs, fix_item, absorbed,
                f"{route.speed_mps:.1f} → {speed:.1f} m/s over {d:.0f} m")


def hold_speed(start_m: Point, route: Route, next_item: int, fix_item: int, slow_from_fix_m: float,
               final_speed_mps: float, hold_s: float, min_slow_m: float) -> Plan:
    """The route slows to ``final_speed_mps`` ``slow_from_fix_m`` before the fix; hold the current (route) speed
    for ``hold_s`` longer — but slow down no later than ``min_slow_m`` before the fix — to arrive earlier.
    The plan's ``delay_s`` is negative: the time gained."""
    if not 0 < final_speed_mps <= route.speed_mps:
        raise ValueError("the final speed must be positive and at most the route's speed")
    d = route.length_m(start_m, next_item, fix_item)
    slow_from = min(slow_from_fix_m, d)
    held_m = min(route.speed_mps * hold_s, max(0.0, slow_from - min_slow_m))
    slow_m = slow_from - held_m
    gained = held_m / final_speed_mps - held_m / route.speed_mps
    legs, run = [], 0.0
    prev = start_m
    for i in range(next_item, fix_item + 1):
        wp = route.waypoints_m[i]
        seg = ((wp[0] - prev[0]) ** 2 + (wp[1] - prev[1]) ** 2) ** 0.5
        # a leg flown fast while it ends farther than slow_m from the fix, slow after; split where it crosses
        to_go_after = d - run - seg
        if d - run > slow_m > to_go_after and seg > 0:
            f = (d - run - slow_m) / seg
            cut = tuple(prev[k] + f * (wp[k] - prev[k]) for k in range(3))
            legs += [Leg(cut, route.speed_mps), Leg(wp, final_speed_mps)]
        else:
            legs.append(Leg(wp, route.speed_mps if to_go_after >= slow_m else final_speed_mps))
        run += seg
        prev = wp
    return Plan("hold_speed", tuple(legs), fix_item, -gained,
                f"{route.speed_mps:.1f} m/s held {held_m:.0f} m longer, slowing {slow_m:.0f} m before the fix")
