"""Differential-geometry evasion (seed 000: White, Shin, Tsourdos, IFAC 2011), eqs 24–29 and 34–54.

The desired course is the straight intercept course that makes the closest approach exactly ``dm`` (the CAD
solution): the relative displacement must run along the sightline turned by θd = asin(dm/r) (eqs 26–28), so
γ·tu = (dr/sa)·td + ta (eq. 24) with dr/sa = −cos θad ± √(γ² − sin²θad) (eq. 29). The guidance law then steers
the heading error θε = θ̂u − θu to zero with κ = (dθ̂u/dt + K·θε)/Vu, for which V = ½θε² has dV/dt = −K·θε²
(eqs 35, 53–54); dθ̂u/dt is differentiated between calls (the digest's checked fallback to eqs 41–51).
Angles are counter-clockwise in the (east, north) plane, as in detection/dg.py; κ > 0 turns left.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..config import ResolutionConfig
from ..detection import dg
from ..model import Setpoint
from . import Encounter

G = 9.80665


def wrap(a: float) -> float:
    return math.atan2(math.sin(a), math.cos(a))


def cad_tangents(r_vec: np.ndarray, v_aircraft: np.ndarray, speed_uav: float, dm: float) -> dict[str, np.ndarray]:
    """UAV unit tangents giving closest approach ``dm`` flying straight: {"cw": …, "acw": …} (those that exist).

    Inside ``dm`` already, or with no solution of eq. 29 for a side, that side is missing.
    """
    g = dg.geometry(r_vec, v_aircraft, speed_uav)
    if g.r_m <= dm:
        return {}
    theta_d = math.asin(dm / g.r_m)  # eq. (26)
    out = {}
    for side, sign in (("cw", -1.0), ("acw", 1.0)):
        t_d = dg.rotate(g.t_s, sign * theta_d)  # the relative path grazes the dm circle on this side
        theta_ad = dg.angle_between(g.t_a, t_d)  # eq. (28)
        disc = g.gamma ** 2 - math.sin(theta_ad) ** 2
        if disc < 0:
            continue
        # a vanishing root means "fly alongside it": no approach at all, not a solution
        roots = [k for k in (-math.cos(theta_ad) + math.sqrt(disc), -math.cos(theta_ad) - math.sqrt(disc)) if k > 1e-9]
        if not roots:
            continue
        k = max(roots)  # eq. (29): the later grazing point, reached with the smaller heading change
        out[side] = dg.unit((k * t_d + g.t_a) / g.gamma)  # eq. (24)
    return out


@dataclass(slots=True)
class DgGuidance:
    """The Lyapunov heading-error law with its memory of the previous desired heading."""

    gain_per_s: float
    kappa_max_per_m: float
    side: str | None = None
    _last_desired: float | None = None
    _last_t: float | None = None

    def curvature(self, t_s: float, heading: float, speed: float, desired: float) -> tuple[float, float]:
        """(κ, θε) for the current heading and the desired one (both counter-clockwise radians)."""
        rate = 0.0
        if self._last_desired is not None and self._last_t is not None and t_s > self._last_t:
            rate = wrap(desired - self._last_desired) / (t_s - self._last_t)
        self._last_desired, self._last_t = desired, t_s
        err = wrap(desired - heading)
        kappa = (rate + self.gain_per_s * err) / max(speed, 1e-3)  # eqs (53)–(54)
        return max(-self.kappa_max_per_m, min(self.kappa_max_per_m, kappa)), err


def choose_side(tangents: dict[str, np.ndarray], heading: float) -> str | None:
    """The solution needing the smaller heading change."""
    if not tangents:
        return None
    return min(tangents, key=lambda s: abs(wrap(math.atan2(tangents[s][0], tangents[s][1]) - heading)))


class DifferentialGeometry:
    """The DG evasion as a service law: curvature → a velocity setpoint one second along the turned course."""

    name = "dg"
    collision_action = "MOVE_HORIZONTALLY"

    def __init__(self, cfg: ResolutionConfig) -> None:
        self._cfg = cfg
        self._guidance = DgGuidance(cfg.dg_gain_per_s, 0.0)
        from .perpendicular import MovePerpendicular

        self._fallback = MovePerpendicular(cfg)

    def resolve(self, now_s: float, enc: Encounter) -> Setpoint:
        cfg = self._cfg
        v_own = enc.own_velocity_mps[:2]
        speed = max(float(np.hypot(*v_own)), cfg.avoid_speed_mps)
        heading = math.atan2(v_own[0], v_own[1]) if np.hypot(*v_own) > 0.5 else \
            math.atan2(-enc.rel_position_m[0], -enc.rel_position_m[1])
        tangents = cad_tangents(enc.rel_position_m[:2], enc.intruder_velocity_mps[:2], speed, cfg.required_miss_m)
        self._guidance.kappa_max_per_m = G * math.tan(math.radians(cfg.max_bank_deg)) / speed ** 2
        side = self._guidance.side if self._guidance.side in tangents else choose_side(tangents, heading)
        self._guidance.side = side
        if side is None:
            # Inside the miss circle, or no CAD course at this speed (a faster intruder from behind): fly
            # ArduPilot's perpendicular escape; running straight away from a faster aircraft only waits for it.
            return self._fallback.resolve(now_s, enc)
        else:
            desired = math.atan2(tangents[side][0], tangents[side][1])
        kappa, _ = self._guidance.curvature(now_s, heading, speed, desired)
        new_heading = heading + kappa * speed * 1.0  # one second of the commanded curvature
        vn, ve = speed * math.sin(new_heading), speed * math.cos(new_heading)
        return Setpoint(vn, ve, 0.0, yaw_rad=math.atan2(ve, vn))
