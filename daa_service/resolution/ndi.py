"""Nonlinear dynamic inversion on the collision-cone error model: the seed-001 paper's baseline.

a = (−k·e − d̂)/b with d̂ = −μ̇ computed from the current states for a non-accelerating obstacle; no observer.
Saturated at the coordinated-turn limit a_max = g·tan φmax.
"""

from __future__ import annotations

import math

import numpy as np

from ..angles import heading_of
from ..config import ResolutionConfig
from ..geo import G
from ..model import Setpoint
from .base import Encounter
from .cone_error import cone_error



# ArduCopter's velocity loop turns the velocity toward its setpoint at ≈ 2 /s (the fitted velocity_gain_per_s),
# so a setpoint 0.5 s along the turned course realises ψ̇ ≈ a/V — the error model's assumption.
SETPOINT_HORIZON_S = 0.5


def lateral_to_setpoint(v_own: np.ndarray, a: float, min_speed: float,
                        horizon_s: float = SETPOINT_HORIZON_S) -> Setpoint:
    """Lateral acceleration (positive right) → the velocity ``horizon_s`` along the turned course."""
    speed = max(float(np.hypot(v_own[0], v_own[1])), min_speed)
    psi = heading_of(v_own) if np.hypot(v_own[0], v_own[1]) > 0.5 else 0.0
    psi += a / speed * horizon_s
    vn, ve = speed * math.cos(psi), speed * math.sin(psi)
    return Setpoint(vn, ve, 0.0, yaw_rad=math.atan2(ve, vn))


class NdiCone:
    name = "ndi"
    collision_action = "MOVE_HORIZONTALLY"

    def __init__(self, cfg: ResolutionConfig) -> None:
        self._cfg = cfg
        self._side: int | None = None

    def reset(self) -> None:
        self._side = None

    def lateral_accel(self, d, v_own, v_ob, safety_m: float) -> float:
        """``safety_m``: the cone's radius (the encounter's aim)."""
        cfg = self._cfg
        ce = cone_error(d, v_own, v_ob, safety_m, self._side)
        self._side = ce.side
        a_max = G * math.tan(math.radians(cfg.max_bank_deg))
        if ce.inside_safety:
            return ce.side * a_max
        a = (-cfg.cone_gain_per_s * ce.e - ce.d_model) / ce.b
        return max(-a_max, min(a_max, a))

    def resolve(self, now_s: float, enc: Encounter) -> Setpoint:
        a = self.lateral_accel(enc.rel_position_m, enc.own_velocity_mps, enc.intruder_velocity_mps,
                               enc.miss_m)
        return lateral_to_setpoint(enc.own_velocity_mps, a, self._cfg.avoid_speed_mps)
