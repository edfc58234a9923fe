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
    carrot: Point | None = None  # where on the current leg the vehicle should be now (north, east, altitude)

    @property
    def done(self) -> bool:
        return self.leg >= len(self.plan.legs)

    def _leg_start(self) -> np.ndarray:
        return np.array(self.start_m if self.leg == 0 else self.plan.legs[self.leg - 1].to_m, float)

    def step(self, pos_m: Point, climb_mps: float, descent_mps: float,
             lead_s: float = 0.0) -> tuple[float, float, float] | None:
        """(north, east, up) velocity to fly now, or None when the last leg's end is reached (``carrot`` then
        says where on the leg the vehicle should be: the position the velocity feeds forward to; ``lead_s`` the
        age of ``pos_m``, which the carrot leads by: the vehicle has flown on since it was measured)."""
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
        # the point on the leg abreast of the vehicle (not past the leg's end), at the altitude it climbs to in the
        # next tick: the velocity feeds it forward, the autopilot's position controller takes out the cross-track
        # error the velocity alone would leave
        a = self._leg_start()
        seg = to[:2] - a[:2]
        length = math.hypot(*seg)
        s = 0.0 if length == 0 else min(max(float((pos[:2] - a[:2]) @ seg) / length, 0.0) + leg.speed_mps * lead_s,
                                        length)
        ne = to[:2] if length == 0 else a[:2] + seg / length * s
        self.carrot = (float(ne[0]), float(ne[1]), float(pos[2] + up * lead_s))
        return float(v[0]), float(v[1]), float(up)
