"""Guidance: a law's velocity request made flyable within the vehicle's limits. Pure.

Limits: horizontal speed in [max(avoid speed, cruise), max(max speed, cruise)]; heading change per step bounded
by the coordinated-turn rate ψ̇ = g·tan φmax / V over the setpoint horizon; acceleration toward the request
bounded; climb and descent rates; the altitude floor and ceiling (no climb or descent faster than the vehicle can
stop from before them). Returning to the route is the commander's hand-back to AUTO, which resumes the mission at
its current item.
"""

from __future__ import annotations

import math

import numpy as np

from .angles import heading_of, wrap
from .geo import G
from .config import ResolutionConfig
from .model import Setpoint

HORIZON_S = 0.5  # the setpoint looks this far ahead (matches the velocity loop's response)


def limit(request: Setpoint, own_velocity: np.ndarray, own_alt_rel_m: float, cfg: ResolutionConfig,
          cruise_mps: float = 0.0, min_speed_mps: float | None = None) -> Setpoint:
    """``cruise_mps``: the speed the mission flew at take-over. The escape keeps at least that speed (slowing
    down only waits for the threat), and a vehicle that cruised faster than ``max_speed_mps`` has shown it can.
    ``min_speed_mps``: another floor (a cooperative speed manoeuvre slows down on purpose)."""
    v_now = np.asarray(own_velocity, dtype=float)
    speed_now = float(np.hypot(v_now[0], v_now[1]))
    req_h = np.array([request.vn_mps, request.ve_mps])
    speed = float(np.hypot(*req_h))
    top = max(cfg.max_speed_mps, cruise_mps)
    floor = max(cfg.avoid_speed_mps, cruise_mps) if min_speed_mps is None else min_speed_mps
    speed = min(max(speed, floor), top)
    want = heading_of(req_h) if np.hypot(*req_h) > 1e-6 else heading_of(v_now)
    if speed_now > 1.0:
        have = heading_of(v_now)
        max_turn = G * math.tan(math.radians(cfg.max_bank_deg)) / max(speed_now, 1.0) * HORIZON_S
        diff = wrap(want - have)
        want = have + max(-max_turn, min(max_turn, diff))
    vn, ve = speed * math.cos(want), speed * math.sin(want)
    up, down = vertical_room(own_alt_rel_m, cfg)
    vd = min(max(request.vd_mps, -up), down)
    return Setpoint(vn, ve, vd, yaw_rad=math.atan2(ve, vn))


def vertical_room(own_alt_rel_m: float, cfg: ResolutionConfig) -> tuple[float, float]:
    """The fastest climb and descent (m/s, both ≥ 0) from which the vehicle still stops before the altitude
    ceiling and floor, within the climb and descent limits: it goes on for its response time τ, then
    decelerates at its vertical acceleration a — v·τ + v²/(2a) ≤ d."""
    # in the decision tick of every vertical law: plain arithmetic and conditionals, no helper calls
    a, tau = cfg.vertical_accel_mps2, cfg.response_time_s
    a, tau = (a if a > 1e-3 else 1e-3), (tau if tau > 0.0 else 0.0)
    above, below = cfg.max_alt_rel_m - own_alt_rel_m, own_alt_rel_m - cfg.min_alt_rel_m
    at = a * tau
    up = -at + math.sqrt(at * at + 2 * a * above) if above > 0.0 else 0.0
    down = -at + math.sqrt(at * at + 2 * a * below) if below > 0.0 else 0.0
    up, down = (up if up > 0.0 else 0.0), (down if down > 0.0 else 0.0)
    climb, descent = cfg.climb_speed_mps, cfg.descent_speed_mps
    return (up if up < climb else climb), (down if down < descent else descent)


def vertical_escape(request: Setpoint, rel_position_m: np.ndarray, own_alt_rel_m: float,
                    cfg: ResolutionConfig) -> Setpoint | None:
    """The same horizontal request plus a climb away from an intruder below (a descent from one above), if the
    floor/ceiling allow it."""
    intruder_below = rel_position_m[2] > 0.0  # NED: down is positive
    up, down = vertical_room(own_alt_rel_m, cfg)
    if intruder_below and up > 0.1:
        return Setpoint(request.vn_mps, request.ve_mps, -up, request.yaw_rad)
    if not intruder_below and down > 0.1:
        return Setpoint(request.vn_mps, request.ve_mps, down, request.yaw_rad)
    return None


LIMIT_HYSTERESIS_M = 2.0  # back within the limits by this much before it counts (a cruise at the ceiling flickers)


class AltitudeLimitsWatch:
    """Whether the vehicle flies outside the configured altitude limits — above the ceiling no climb is possible,
    below the floor no descent — told once per change: ``step`` answers the new state ("above", "below" or "")
    when it changes, None otherwise. Plain data: the service logs what it answers."""

    def __init__(self, cfg: ResolutionConfig) -> None:
        self._floor, self._ceiling = cfg.min_alt_rel_m, cfg.max_alt_rel_m
        self.state = ""

    def step(self, own_alt_rel_m: float) -> str | None:
        h, m = own_alt_rel_m, LIMIT_HYSTERESIS_M
        if h > self._ceiling:
            new = "above"
        elif h < self._floor:
            new = "below"
        elif self.state == "above" and h > self._ceiling - m or self.state == "below" and h < self._floor + m:
            new = self.state  # not back within them yet
        else:
            new = ""
        if new == self.state:
            return None
        self.state = new
        return new
