"""Differential-geometry evasion (seed 000: White, Shin, Tsourdos, IFAC 2011), eqs 24–54.

The straight CAD solution (eqs 24–29): the course that makes the closest approach exactly ``dm`` flying
straight — the relative displacement runs along the sightline turned by θd = asin(dm/r), so
γ·tu = (dr/sa)·td + ta with dr/sa = −cos θad ± √(γ² − sin²θad). The constant-curvature evasion (§4–5): for a
design curvature κu, the AC algorithm (detection/dg.avoidance_condition, eqs 30–33) gives the tangent t̂u from
which the arc of curvature κu grazes the miss circle; κu is chosen so the manoeuvre starts on its solution. The
guidance law steers the heading error θε = θ̂u − θu to zero with κ = (dθ̂u/dt + K·θε)/Vu, for which V = ½θε²
has dV/dt = −K·θε² (eqs 35, 53–54); dθ̂u/dt, at fixed κu, is differentiated between calls (the digest's checked
fallback to eqs 41–51). Angles are the project's (daa_service/angles.py): headings clockwise from north, κ > 0
turns right.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import brentq

from ..angles import angle_between, direction, heading_of, rotate, wrap
from ..config import ResolutionConfig
from ..detection import dg
from ..geo import G
from ..model import Setpoint
from .base import Encounter


def cad_tangents(r_vec: np.ndarray, v_aircraft: np.ndarray, speed_uav: float, dm: float) -> dict[str, np.ndarray]:
    """UAV unit tangents giving closest approach ``dm`` flying straight: {"cw": …, "acw": …} (those that exist).

    Inside ``dm`` already, or with no solution of eq. 29 for a side, that side is missing.
    """
    if float(np.hypot(*r_vec[:2])) <= dm:
        return {}
    g = dg.geometry(r_vec, v_aircraft, speed_uav)
    theta_d = math.asin(dm / g.r_m)  # eq. (26)
    out = {}
    for side, sign in (("cw", 1.0), ("acw", -1.0)):
        t_d = rotate(g.t_s, sign * theta_d)  # the relative path grazes the dm circle on this side
        theta_ad = angle_between(g.t_a, t_d)  # eq. (28)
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
        """(κ, θε) for the current heading and the desired one (radians, clockwise from north)."""
        rate = 0.0
        if self._last_desired is not None and self._last_t is not None and t_s > self._last_t:
            rate = wrap(desired - self._last_desired) / (t_s - self._last_t)
        self._last_desired, self._last_t = desired, t_s
        err = wrap(desired - heading)
        kappa = (rate + self.gain_per_s * err) / max(speed, 1e-3)  # eqs (53)–(54)
        return max(-self.kappa_max_per_m, min(self.kappa_max_per_m, kappa)), err

    def forget_rate(self) -> None:
        """The desired heading is about to jump (a new manoeuvre, a new κu): not a rate to follow."""
        self._last_desired = self._last_t = None


SIDE_TURN = {"cw": 1.0, "acw": -1.0}  # the turn (sign of κu) that goes with each side's solution


def needed_curvature(r_vec: np.ndarray, v_aircraft: np.ndarray, t_u: np.ndarray, speed_uav: float, dm: float,
                     side: str, kappa_max: float) -> float:
    """The signed κu for which the current tangent is the side's AC solution: turn just enough, and no more.

    0 when flying straight already clears ``dm`` on that side; when the current heading is beyond reach, the
    hardest turn that still has a solution (κmax when even that is not enough).
    """
    g = dg.geometry(r_vec, v_aircraft, speed_uav)
    sign = SIDE_TURN[side]

    def short_of(k: float) -> float | None:  # > 0 while the solution still lies further into the turn
        sol = dg.avoidance_condition(g, sign * k, dm, side)
        return None if sol is None or not sol.converged else sign * angle_between(t_u, sol.triangle.t_u)

    if (f0 := short_of(0.0)) is None or f0 <= 0:
        return 0.0
    lo = 0.0
    for hi in np.linspace(kappa_max / 8, kappa_max, 8):
        f_hi = short_of(float(hi))
        if f_hi is None:
            break  # the solution vanished before the heading was reached: turn as hard as still solvable
        if f_hi <= 0:
            return sign * brentq(lambda k: -1.0 if (f := short_of(k)) is None else f, lo, float(hi),
                                 xtol=1e-9 * kappa_max)
        lo = float(hi)
    return sign * lo


@dataclass(slots=True)
class AcEvasion:
    """Constant-curvature evasion (seed 000 §5): the AC solution for a design curvature κu, tracked by the law.

    κu is chosen when the manoeuvre starts, as the curvature that makes the current heading the AC solution
    (or is a given design curvature, turned towards the chosen side).
    Each tick the AC solution for that κu gives the desired tangent t̂u; the Lyapunov law steers onto it, so on
    the solution κ → κu and the UAV flies the constant-curvature arc that grazes the miss circle. κu is
    re-chosen when its solution disappears (the aircraft manoeuvred).
    """

    guidance: DgGuidance
    design_kappa_per_m: float | None = None  # a fixed |κu| instead of the just-enough one
    side: str | None = None
    kappa_u: float = 0.0
    _theta_ms: float | None = None

    def reset(self) -> None:
        self.side, self.kappa_u, self._theta_ms = None, 0.0, None
        self.guidance.forget_rate()

    def _just_enough(self, r_vec: np.ndarray, v_aircraft: np.ndarray, t_u: np.ndarray, speed: float,
                     dm: float) -> float:
        return needed_curvature(r_vec, v_aircraft, t_u, speed, dm, self.side, self.guidance.kappa_max_per_m)

    def curvature(self, t_s: float, r_vec: np.ndarray, v_aircraft: np.ndarray, heading: float, speed: float,
                  dm: float) -> tuple[float, float] | None:
        """(κ, θε), or None when neither side has a solution (inside ``dm``, or no course at this speed)."""
        t_u = direction(heading)
        if float(np.hypot(*r_vec[:2])) <= dm:
            return None  # inside the miss circle (or right above or below): no course grazes it
        if self.side is None:
            self.side = choose_side(cad_tangents(r_vec, v_aircraft, speed, dm), heading)
            if self.side is None:
                return None
            self.kappa_u = self._just_enough(r_vec, v_aircraft, t_u, speed, dm) if self.design_kappa_per_m is None \
                else SIDE_TURN[self.side] * self.design_kappa_per_m
        g = dg.geometry(r_vec, v_aircraft, speed)
        sol = dg.avoidance_condition(g, self.kappa_u, dm, self.side, start_ms=self._theta_ms)
        if sol is None or not sol.converged:
            self.kappa_u = self._just_enough(r_vec, v_aircraft, t_u, speed, dm)
            self.guidance.forget_rate()
            sol = dg.avoidance_condition(g, self.kappa_u, dm, self.side)
            if sol is None or not sol.converged:
                self._theta_ms = None
                return None
        self._theta_ms = sol.theta_ms
        t_hat = sol.triangle.t_u
        return self.guidance.curvature(t_s, heading, speed, heading_of(t_hat))


def choose_side(tangents: dict[str, np.ndarray], heading: float) -> str | None:
    """The solution needing the smaller heading change."""
    if not tangents:
        return None
    return min(tangents, key=lambda s: abs(wrap(heading_of(tangents[s]) - heading)))


class DifferentialGeometry:
    """The DG evasion as a service law: the AC constant-curvature solution, flown by the Lyapunov heading law;
    each tick's curvature becomes a velocity setpoint one second along the turned course."""

    name = "dg"
    collision_action = "MOVE_HORIZONTALLY"

    def __init__(self, cfg: ResolutionConfig) -> None:
        self._cfg = cfg
        # The straight course is the AC solution for κu = 0 (eqs 24–29), so one evasion flies both.
        self._evasion = AcEvasion(DgGuidance(cfg.dg_gain_per_s, 0.0),
                                  design_kappa_per_m=0.0 if cfg.dg_course == "straight" else None)
        from .perpendicular import MovePerpendicular

        self._fallback = MovePerpendicular(cfg)

    def reset(self) -> None:
        self._evasion.reset()

    def resolve(self, now_s: float, enc: Encounter) -> Setpoint:
        cfg = self._cfg
        v_own = enc.own_velocity_mps[:2]
        speed = max(float(np.hypot(*v_own)), cfg.avoid_speed_mps)
        heading = heading_of(v_own) if np.hypot(*v_own) > 0.5 else heading_of(-enc.rel_position_m[:2])
        self._evasion.guidance.kappa_max_per_m = G * math.tan(math.radians(cfg.max_bank_deg)) / speed ** 2
        out = self._evasion.curvature(now_s, enc.rel_position_m[:2], enc.intruder_velocity_mps[:2], heading, speed,
                                      enc.miss_m)
        if out is None:
            # Inside the miss circle, or no course at this speed (a faster intruder from behind): fly ArduPilot's
            # perpendicular escape; running straight away from a faster aircraft only waits for it.
            self._evasion.reset()
            return self._fallback.resolve(now_s, enc)
        kappa, _ = out
        new_heading = heading + kappa * speed * 1.0  # one second of the commanded curvature
        vn, ve = speed * math.cos(new_heading), speed * math.sin(new_heading)
        return Setpoint(vn, ve, 0.0, yaw_rad=math.atan2(ve, vn))
