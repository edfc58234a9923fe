"""A drone's landing at the fleet's pad and its holding pattern, as seed 002's procedure scaled to drones:
stage 0 — cleared, flying to the downwind entry abeam the pad; 1 — on the downwind leg, flown opposite to the
final course; 2 — the turn to final; 3 — lined up on final; 4 — over the pad, landing (the autopilot's LAND).
Holding: a circle around one of the pad's holding fixes. Pure geometry in the vehicle's local frame (north,
east, altitude above the autopilot's origin); :mod:`daa_service.manoeuvres` plans, flown by the commander.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .. import angles
from ..manoeuvres.plan import Leg, Plan, Point

HOLD_SLOTS = 3


@dataclass(frozen=True, slots=True)
class Pad:
    """The pad in the vehicle's local frame and its procedure's dimensions (config ``[atc]``)."""

    at_m: Point  # the pad: north, east, altitude (of the ground there) in the local frame
    final_course_rad: float  # the course flown on final, towards the pad
    final_m: float = 300.0  # the final approach fix's distance from the pad
    pattern_m: float = 250.0  # the downwind leg's offset to the right of the final course
    approach_height_m: float = 30.0  # above the pad, downwind and at the final approach fix
    flare_height_m: float = 10.0  # above the pad at the end of final, where LAND takes over
    hold_distance_m: float = 900.0  # holding fixes from the pad
    hold_radius_m: float = 120.0
    hold_height_m: float = 40.0
    hold_spacing_m: float = 10.0  # each slot's circle this much higher than the one before it
    protection_radius_m: float = 150.0  # the pad's airspace: one airborne vehicle in it at a time
    speed_mps: float = 8.0

    def _p(self, ne, height: float) -> Point:
        return (float(ne[0]), float(ne[1]), float(self.at_m[2] + height))

    @property
    def _u(self) -> np.ndarray:
        return angles.direction(self.final_course_rad)

    @property
    def _right(self) -> np.ndarray:
        return angles.direction(self.final_course_rad + math.pi / 2)

    def points(self) -> dict[str, Point]:
        """The procedure's fixes: downwind entry (abeam the pad), downwind end (abeam the final fix), the final
        approach fix, and the point over the pad where LAND takes over."""
        pad = np.array(self.at_m[:2], float)
        faf = pad - self.final_m * self._u
        return {"entry": self._p(pad + self.pattern_m * self._right, self.approach_height_m),
                "downwind_end": self._p(faf + self.pattern_m * self._right, self.approach_height_m),
                "faf": self._p(faf, self.approach_height_m),
                "over_pad": self._p(pad, self.flare_height_m)}

    def around(self, here_m: Point, to_m: Point) -> list[Point]:
        """Waypoints that keep the way from ``here_m`` to ``to_m`` out of the pad's airspace (with a 100 m
        margin): none when the straight line already is, else one or two abeam the pad on the nearer side;
        from inside the margin, straight out first."""
        clear = self.protection_radius_m + 100.0
        pad = np.array(self.at_m[:2], float)
        a, b = np.array(here_m[:2], float), np.array(to_m[:2], float)
        if math.hypot(*(a - pad)) < clear and _distance_to_segment(pad, a, b) < math.hypot(*(a - pad)) - 1.0:
            out = a - pad if math.hypot(*(a - pad)) > 1e-6 else b - pad
            w = pad + 1.2 * clear * out / math.hypot(*out)
            w0 = (float(w[0]), float(w[1]), float(max(here_m[2], to_m[2])))
            return [w0, *self.around(w0, to_m)]
        if _distance_to_segment(pad, a, b) >= clear or math.hypot(*(a - pad)) < clear:
            return []  # clear already, or moving away from the pad from inside the margin
        ab = b - a
        t = float(np.clip((pad - a) @ ab / max(float(ab @ ab), 1e-9), 0.0, 1.0))
        side = a + t * ab - pad
        if math.hypot(*side) < 1e-6:  # straight over the pad: go round on the right of the way
            side = angles.rotate(ab, math.pi / 2)
        side = side / math.hypot(*side)
        alt = max(here_m[2], to_m[2])
        for d in (1.2 * clear, 1.8 * clear, 2.7 * clear):
            w = pad + d * side
            if _distance_to_segment(pad, a, w) >= clear and _distance_to_segment(pad, w, b) >= clear:
                return [(float(w[0]), float(w[1]), float(alt))]
        w1 = pad + 2.7 * clear * angles.rotate(side, -math.pi / 4)
        w2 = pad + 2.7 * clear * angles.rotate(side, math.pi / 4)
        if math.hypot(*(w2 - a)) < math.hypot(*(w1 - a)):
            w1, w2 = w2, w1
        return [(float(w1[0]), float(w1[1]), float(alt)), (float(w2[0]), float(w2[1]), float(alt))]

    def approach(self, here_m: Point | None = None) -> Plan:
        """Stage 0 to stage 3: to the entry (round the pad's airspace from ``here_m`` if need be), down the
        downwind leg, the turn to final, final to over the pad."""
        p = self.points()
        detour = self.around(here_m, p["entry"]) if here_m is not None else []
        legs = tuple(Leg(w, self.speed_mps) for w in detour) + tuple(
            Leg(p[k], self.speed_mps) for k in ("entry", "downwind_end", "faf", "over_pad"))
        return Plan("landing_approach", legs, 0, 0.0, "downwind, base, final to the pad", then_mode="LAND")

    def approach_leg_offset(self, plan: Plan) -> int:
        """How many detour legs come before the entry in ``plan`` (an approach)."""
        return len(plan.legs) - 4

    def hold_fix(self, slot: int) -> Point:
        if not 0 <= slot < HOLD_SLOTS:
            raise ValueError(f"holding slot {slot}: 0 … {HOLD_SLOTS - 1}")
        # on the downwind side, 40°, 90° and 140° off the final course seen from the pad: the way from each to
        # the downwind entry keeps clear of the pad's airspace and of the final approach, and the circles are
        # far enough apart (≥ 500 m) for the agent's collision watch to leave them be
        bearing = self.final_course_rad + math.radians(40.0 + 50.0 * slot)
        ne = np.array(self.at_m[:2], float) + self.hold_distance_m * angles.direction(bearing)
        return self._p(ne, self.hold_height_m + slot * self.hold_spacing_m)

    def holding(self, slot: int, here_m: Point | None = None, laps: int = 30, points_per_lap: int = 12) -> Plan:
        """To the holding fix's circle (round the pad's airspace from ``here_m`` if need be), then round it
        clockwise (right turns, as a standard hold)."""
        fix = self.hold_fix(slot)
        centre = np.array(fix[:2])
        first = centre + self.hold_radius_m * angles.direction(0.0)
        legs = [Leg(w, self.speed_mps) for w in
                (self.around(here_m, (float(first[0]), float(first[1]), fix[2])) if here_m is not None else [])]
        for k in range(laps * points_per_lap + 1):
            a = 2 * math.pi * k / points_per_lap
            ne = centre + self.hold_radius_m * angles.direction(a)
            legs.append(Leg((float(ne[0]), float(ne[1]), fix[2]), self.speed_mps))
        return Plan("holding", tuple(legs), 0, 0.0, f"holding at slot {slot}, {self.hold_radius_m:.0f} m circle")

    def stage(self, plan_leg: int | None, landing: bool, landed: bool, pos_m: Point, heading_rad: float) -> str:
        """The landing stage of a vehicle flying the approach (``plan_leg``: its current leg counted from the
        entry — a detour before it is stage 0 too —, None when not on the plan), landing (the autopilot's LAND),
        or landed."""
        if landed:
            return "landed"
        if landing:
            return "4"
        if plan_leg is None:
            return ""
        if plan_leg <= 0:
            return "0"
        if plan_leg == 1:
            return "1"
        if plan_leg == 2:
            return "2"
        # on final: lined up once the heading is within 15° of the final course
        return "3" if abs(angles.wrap(heading_rad - self.final_course_rad)) <= math.radians(15.0) else "2"


def _distance_to_segment(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> float:
    ab = b - a
    t = float(np.clip((p - a) @ ab / max(float(ab @ ab), 1e-9), 0.0, 1.0))
    return math.hypot(*(a + t * ab - p))
