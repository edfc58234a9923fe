"""Flying a plan: each tick, the velocity towards the current leg's end at the leg's speed, climbing or
descending towards its altitude within the vehicle's limits; the next leg once this one's end is reached or
passed. Pure: plain data and the position in, a velocity out; the commander sends it as a GUIDED setpoint."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .plan import Plan, Point

_ALT_GAIN_PER_S = 0.5  # vertical speed per metre of altitude error (the fitted GUIDED model settles in ~2 s)


@dataclass(slots=True)
class PlanFollower:
    plan: Plan
    start_m: Point
    accept_m: float = 10.0
    leg: int = 0

    @property
    def done(self) -> bool:
        return self.leg >= len(self.plan.legs)

    def _leg_start(self) -> np.ndarray:
        return np.array(self.start_m if self.leg == 0 else self.plan.legs[self.leg - 1].to_m, float)

    def step(self, pos_m: Point, climb_mps: float, descent_mps: float) -> tuple[float, float, float] | None:
        """(north, east, up) velocity to fly now, or None when the last leg's end is reached."""
        pos = np.asarray(pos_m, float)
        while not self.done:
            to = np.asarray(self.plan.legs[self.leg].to_m, float)
            along = to[:2] - self._leg_start()[:2]
            past = float(along @ (pos[:2] - to[:2])) > 0  # beyond the end, seen along the leg
            if math.hypot(*(to[:2] - pos[:2])) > self.accept_m and not past:
                break
            self.leg += 1
        if self.done:
            return None
        leg = self.plan.legs[self.leg]
        to = np.asarray(leg.to_m, float)
        d = to[:2] - pos[:2]
        v = d / math.hypot(*d) * leg.speed_mps
        up = min(climb_mps, max(-descent_mps, _ALT_GAIN_PER_S * (to[2] - pos[2])))
        return float(v[0]), float(v[1]), float(up)
