"""ArduPilot's MAV_COLLISION_ACTION_MOVE_PERPENDICULAR, the baseline law.

As AP_Avoidance::perpendicular_xyz and AP_Avoidance_Copter::handle_avoidance_perpendicular: fly away from the
intruder's line of flight — along the part of (ownship − intruder) perpendicular to the intruder's velocity — at
a fixed speed, climbing when above the intruder and descending when below (optional here, within the altitude
floor and ceiling). Where that vector vanishes (we sit on its line, e.g. exactly head-on) we turn right, as the
rules of the air ask of converging aircraft.
"""

from __future__ import annotations

import math

import numpy as np

from ..config import ResolutionConfig
from ..model import Setpoint
from .base import Encounter

_MIN_LEVER_M = 1.0


class MovePerpendicular:
    name = "perpendicular"
    collision_action = "MOVE_PERPENDICULAR"  # as reported in MAVLink COLLISION messages

    def __init__(self, cfg: ResolutionConfig) -> None:
        self._cfg = cfg

    def reset(self) -> None:
        """Stateless: each tick's escape depends only on that tick's geometry."""

    def resolve(self, now_s: float, enc: Encounter) -> Setpoint:
        away = -enc.rel_position_m[:2]  # intruder → ownship, horizontal
        v_int = enc.intruder_velocity_mps[:2]
        vv = float(v_int @ v_int)
        perp = away - v_int * (float(away @ v_int) / vv) if vv > 1e-6 else away
        if float(np.hypot(*perp)) < _MIN_LEVER_M:
            own = enc.own_velocity_mps[:2]
            ref = own if float(np.hypot(*own)) > 0.5 else -enc.rel_position_m[:2]
            perp = np.array([-ref[1], ref[0]])  # 90° clockwise from the reference heading: a right turn
        perp = perp / max(float(np.hypot(*perp)), 1e-9)
        vn, ve = (perp * self._cfg.avoid_speed_mps).tolist()
        return Setpoint(vn, ve, self._vertical(enc), yaw_rad=math.atan2(ve, vn))

    def _vertical(self, enc: Encounter) -> float:
        cfg = self._cfg
        if cfg.vertical != "escape":  # "mdp": the decider sets the vertical
            return 0.0
        intruder_below = enc.rel_position_m[2] > 0.0  # NED: positive down
        if intruder_below and enc.own_alt_rel_m < cfg.max_alt_rel_m:
            return -cfg.climb_speed_mps
        if not intruder_below and enc.own_alt_rel_m > cfg.min_alt_rel_m:
            return cfg.descent_speed_mps
        return 0.0
