"""ArduCopter's flight modes as the fake vehicle flies them, without MAVLink: arming, GUIDED take-off, AUTO
along a waypoint list (re-entering AUTO resumes the current item), GUIDED velocity/position setpoints (and the
3 s setpoint timeout), LOITER/BRAKE holds, RTL and LAND, over the GUIDED response fitted to SITL
(``dynamics.VelocityLoop``)."""

from __future__ import annotations

import logging
import math

import numpy as np

from . import scenario as sc
from .dynamics import CopterState, Response, VelocityLoop, hold_velocity, stopping_point, waypoint_velocity

log = logging.getLogger(__name__)

POS_P_PER_S = 1.0  # ArduCopter's PSC_POSXY_P (and PSC_POSZ_P): metres of position error to m/s


class Copter:
    def __init__(self, v: sc.VehicleSpec, r: Response) -> None:
        self.r = r
        self.mission = [np.array([n, e, -alt]) for n, e, alt in v.mission]
        self.wp_index = 0
        state = CopterState()
        if v.airborne:
            state.pos = np.array([0.0, 0.0, -v.start_alt_rel_m])
        self.loop = VelocityLoop(r, state)
        self.mode = v.start_mode if v.airborne else "STABILIZE"
        self.armed = v.airborne
        self.landed = not v.airborne
        self.hold_at = state.pos.copy()
        self.guided_velocity: np.ndarray | None = None
        self.guided_position: np.ndarray | None = None
        self.guided_yaw: float | None = None
        if v.airborne and v.start_mode == "GUIDED" and v.guided_target is not None:
            n, e, alt = v.guided_target  # as if a ground station had sent the vehicle there
            self.guided_position = np.array([n, e, -alt], dtype=float)
        self.last_setpoint_t = -math.inf
        self.takeoff_alt_m: float | None = None

    @property
    def state(self) -> CopterState:
        return self.loop.state

    def arm(self, arm: bool, force: bool) -> bool:
        if arm:
            self.armed = True
            return True
        if not self.landed and not force:
            return False  # ArduCopter refuses to disarm in flight unless forced
        self.armed = False
        return True

    def set_mode(self, mode: str, how: str) -> bool:
        if mode not in sc.MODES_ACCEPTED:
            return False
        if mode == "AUTO" and (not self.mission or self.landed):
            return False
        if mode != self.mode:
            log.info("fake vehicle: %s -> %s (%s)", self.mode, mode, how)
        self.mode = mode
        self.hold_at = stopping_point(self.state, self.r)  # holds begin where the vehicle can stop, as ArduPilot's
        if mode == "GUIDED":
            self.guided_velocity = None
            self.guided_position = None
            self.last_setpoint_t = -math.inf
        return True

    def takeoff(self, alt_m: float) -> bool:
        if self.mode != "GUIDED" or not self.armed:
            return False
        self.takeoff_alt_m = max(alt_m, 1.0)
        self.landed = False
        self.hold_at = self.state.pos.copy()
        return True

    def setpoint(self, t: float, velocity: np.ndarray | None, position: np.ndarray | None,
                 yaw: float | None) -> None:
        """A GUIDED target (velocity, position, or a position with its velocity feed-forward); ignored outside
        GUIDED and while a take-off still climbs."""
        if self.mode != "GUIDED" or self.takeoff_alt_m is not None:
            return
        self.last_setpoint_t = t
        if velocity is not None or position is not None:
            self.guided_velocity, self.guided_position = velocity, position
        self.guided_yaw = yaw

    def demand(self, t: float) -> tuple[np.ndarray, float | None]:
        """The velocity (and yaw) the current mode asks for at ``t``."""
        s, r = self.loop.state, self.r
        if not self.armed or self.landed and self.takeoff_alt_m is None:
            return np.zeros(3), None
        if self.takeoff_alt_m is not None:
            target = self.hold_at.copy()
            target[2] = -self.takeoff_alt_m
            if -s.pos[2] >= self.takeoff_alt_m - 0.3:
                self.takeoff_alt_m = None
                self.hold_at = s.pos.copy()
            return waypoint_velocity(s.pos, target, r), None
        if self.mode == "GUIDED":
            if self.guided_velocity is not None and self.guided_position is not None:
                if t - self.last_setpoint_t > r.guided_timeout_s:  # the stream stopped: stop at the position
                    return waypoint_velocity(s.pos, self.guided_position, r), self.guided_yaw
                # AC_PosControl: the target moves on with its feed-forward from when it came; the feed-forward
                # plus the position error at its P gain, within its speed
                target = self.guided_position + (t - self.last_setpoint_t) * self.guided_velocity
                v = self.guided_velocity + POS_P_PER_S * (target - s.pos)
                n = float(np.hypot(v[0], v[1]))
                if n > r.max_speed_mps:
                    v[:2] *= r.max_speed_mps / n
                return v, self.guided_yaw
            if self.guided_velocity is not None:
                if t - self.last_setpoint_t > r.guided_timeout_s:
                    return np.zeros(3), None  # ArduCopter: no velocity setpoint for 3 s → velocity target zero
                return self.guided_velocity, self.guided_yaw
            if self.guided_position is not None:
                return waypoint_velocity(s.pos, self.guided_position, r), self.guided_yaw
            return hold_velocity(s.pos, self.hold_at, r), None
        if self.mode == "AUTO":
            if self.wp_index >= len(self.mission):
                return hold_velocity(s.pos, self.mission[-1], r), None
            target = self.mission[self.wp_index]
            if np.linalg.norm(target - s.pos) < r.wp_radius_m:
                self.wp_index += 1
                return self.demand(t)
            v = waypoint_velocity(s.pos, target, r)
            return v, math.atan2(v[1], v[0]) if np.hypot(v[0], v[1]) > 1 else None
        if self.mode in ("RTL", "SMART_RTL"):
            target = np.array([0.0, 0.0, min(s.pos[2], -15.0)])
            if np.hypot(s.pos[0], s.pos[1]) < r.wp_radius_m:
                self.mode = "LAND"
                return self.demand(t)
            return waypoint_velocity(s.pos, target if abs(s.pos[2] - target[2]) < 1 else
                                     np.array([s.pos[0], s.pos[1], target[2]]), r), None
        if self.mode == "LAND":
            v = hold_velocity(s.pos, self.hold_at, r)
            v[2] = 0.5
            return v, None
        return hold_velocity(s.pos, self.hold_at, r), None  # LOITER, BRAKE and other holds

    def integrate(self, t: float, dt: float, now: float) -> None:
        """One physics step of ``dt`` at simulated time ``t``; the modes judge their timeouts at ``now``."""
        v_cmd, yaw = self.demand(now)
        self.loop.command(t, v_cmd)
        self.loop.step(t, dt, yaw)
        s = self.loop.state
        if s.pos[2] > 0.0:  # the ground
            s.pos[2] = 0.0
            s.vel[2] = min(s.vel[2], 0.0)
            if self.mode == "LAND" and self.armed:
                self.landed, self.armed = True, False
