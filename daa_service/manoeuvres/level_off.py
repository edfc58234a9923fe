"""Temporary level-off during a climb (seed 002, manoeuvre I): hold a lower altitude until the conflict has
passed, then climb on."""

from __future__ import annotations

import math

from .plan import Leg, Plan, Point, distance, horizontal


def temporary_level_off(start_m: Point, next_m: Point, next_item: int, speed_mps: float, target_alt_m: float,
                        conflict_alt_m: float, resume_after_s: float, min_above_m: float = 15.0,
                        min_below_m: float = 76.2, level_step_m: float = 5.0) -> Plan:
    """Seed 002's manoeuvre I for a climbing drone: level off at a temporary altitude at least ``min_above_m``
    above the current one and ``min_below_m`` below the altitude of the first loss of separation (the seed's
    1500 ft and 1000 ft are airliner figures; 76.2 m is the small-UAS well clear's 250 ft), the highest such
    level on a ``level_step_m`` grid; hold it for ``resume_after_s``, then climb on to ``target_alt_m``."""
    alt = start_m[2]
    top = min(conflict_alt_m - min_below_m, target_alt_m)
    if top >= target_alt_m:
        raise ValueError(f"the climb to {target_alt_m:.0f} m ends {min_below_m:.0f} m or more below the conflict: "
                         "nothing to level off for")
    level = math.floor(top / level_step_m) * level_step_m
    if level < alt + min_above_m:
        raise ValueError(f"no level between {alt + min_above_m:.0f} m and {top:.0f} m: climb cannot be held")
    a, b = horizontal(start_m), horizontal(next_m)
    run = min(speed_mps * resume_after_s, distance(a, b))
    u = (b - a) / max(distance(a, b), 1e-9)
    resume = a + run * u
    legs = (Leg((float(resume[0]), float(resume[1]), float(level)), speed_mps),
            Leg((float(next_m[0]), float(next_m[1]), float(target_alt_m)), speed_mps))
    return Plan("temporary_level_off", legs, next_item, 0.0,
                f"level at {level:.0f} m for {resume_after_s:.0f} s, then on to {target_alt_m:.0f} m")
