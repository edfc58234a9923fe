"""ArduCopter-like point-mass dynamics for the fake vehicle and fast-time evaluation. Pure: state in, state out.

The GUIDED velocity response is a delayed, jerk- and acceleration-limited velocity loop, the shape of
ArduCopter's position controller as recorded from SITL: a dead time, then a ramp at the acceleration limit,
then an exponential tail. The constants come from ``sitl_fixtures/guided_response.json``, fitted to the
recorded step responses by ``daa_service.sim.fit`` (see that file's provenance).
"""

from __future__ import annotations

import json
import math
from collections import deque
from dataclasses import dataclass, field
from importlib import resources

import numpy as np

from ..angles import wrap


@dataclass(frozen=True, slots=True)
class Response:
    dead_time_s: float = 0.2
    velocity_gain_per_s: float = 2.0
    max_accel_mps2: float = 2.5
    max_jerk_mps3: float = 5.0
    vertical_gain_per_s: float = 2.0
    max_vertical_accel_mps2: float = 1.0
    max_vertical_jerk_mps3: float = 5.0
    max_speed_mps: float = 10.0  # WPNAV_SPEED / GUIDED speed limit (cm/s 1000)
    max_climb_mps: float = 2.5
    max_descent_mps: float = 2.5
    yaw_rate_radps: float = math.radians(90.0)
    guided_timeout_s: float = 3.0  # ArduCopter stops after this long without a setpoint
    wp_speed_mps: float = 10.0
    wp_radius_m: float = 2.0

    @classmethod
    def recorded(cls) -> "Response":
        """The constants fitted to the real ArduCopter SITL recordings (shipped as package data)."""
        text = resources.files("daa_service.presets").joinpath("guided_response.json").read_text()
        fitted = json.loads(text)["constants"]
        return cls(**fitted)


@dataclass(slots=True)
class CopterState:
    """Local NED relative to home; yaw clockwise from north."""

    pos: np.ndarray = field(default_factory=lambda: np.zeros(3))
    vel: np.ndarray = field(default_factory=lambda: np.zeros(3))
    acc: np.ndarray = field(default_factory=lambda: np.zeros(3))
    yaw_rad: float = 0.0


def clip_horizontal(v: np.ndarray, limit: float) -> np.ndarray:
    """``v`` scaled so that its horizontal part is at most ``limit`` long; (…, 2) or (…, 3) arrays."""
    n = np.hypot(v[..., 0], v[..., 1])
    scale = np.where(n > limit, limit / np.maximum(n, 1e-12), 1.0)  # limit: a number or one per vehicle
    return v * scale[..., None]


def limit_command(v_cmd: np.ndarray, r: Response, max_speed_mps=None) -> np.ndarray:
    """A commanded NED velocity (…, 3) within the vehicle's speed (``r``'s, or per vehicle) and climb/descent
    limits."""
    v = clip_horizontal(np.array(v_cmd, dtype=float), r.max_speed_mps if max_speed_mps is None else max_speed_mps)
    v[..., 2] = np.clip(v[..., 2], -r.max_climb_mps, r.max_descent_mps)
    return v


def accelerate(pos: np.ndarray, vel: np.ndarray, acc: np.ndarray, target: np.ndarray, r: Response,
               dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One step of the velocity loop toward ``target``: acceleration from the velocity error within the
    acceleration limit, reached within the jerk limit. Works on one vehicle (3,) or many (M, 3) at once."""
    err = target - vel
    a_des = np.empty_like(err)
    a_des[..., :2] = clip_horizontal(r.velocity_gain_per_s * err[..., :2], r.max_accel_mps2)
    a_des[..., 2] = np.clip(r.vertical_gain_per_s * err[..., 2], -r.max_vertical_accel_mps2, r.max_vertical_accel_mps2)
    da = a_des - acc
    da[..., :2] = clip_horizontal(da[..., :2], r.max_jerk_mps3 * dt)
    da[..., 2] = np.clip(da[..., 2], -r.max_vertical_jerk_mps3 * dt, r.max_vertical_jerk_mps3 * dt)
    acc = acc + da
    vel = vel + acc * dt
    return pos + vel * dt, vel, acc


class VelocityLoop:
    """Delayed, jerk- and acceleration-limited tracking of a commanded NED velocity."""

    def __init__(self, response: Response, state: CopterState | None = None) -> None:
        self.r = response
        self.state = state or CopterState()
        self._queue: deque[tuple[float, np.ndarray]] = deque()
        self._active = np.zeros(3)
        self._t = 0.0

    def command(self, t_s: float, v_cmd: np.ndarray) -> None:
        self._queue.append((t_s + self.r.dead_time_s, limit_command(v_cmd, self.r)))

    def step(self, t_s: float, dt: float, yaw_target_rad: float | None = None) -> CopterState:
        r, s = self.r, self.state
        while self._queue and self._queue[0][0] <= t_s:
            self._active = self._queue.popleft()[1]
        s.pos, s.vel, s.acc = accelerate(s.pos, s.vel, s.acc, self._active, r, dt)
        if yaw_target_rad is not None:
            diff = wrap(yaw_target_rad - s.yaw_rad)
            s.yaw_rad = (s.yaw_rad + max(-r.yaw_rate_radps * dt, min(r.yaw_rate_radps * dt, diff))) % (2 * math.pi)
        self._t = t_s
        return s


def _approach(err: np.ndarray, r: Response, max_horizontal_mps: float) -> np.ndarray:
    """Velocity demand toward a point: a square-root braking profile at half the acceleration limits (as
    AC_PosControl's sqrt controller), linear near the point, so arrivals settle without overshoot."""
    out = np.zeros(3)
    d_h = float(np.hypot(err[0], err[1]))
    if d_h > 1e-6:
        speed = min(0.8 * d_h, math.sqrt(r.max_accel_mps2 * d_h), max_horizontal_mps)
        out[:2] = err[:2] / d_h * speed
    d_v = abs(float(err[2]))
    if d_v > 1e-6:
        limit = r.max_descent_mps if err[2] > 0 else r.max_climb_mps
        out[2] = math.copysign(min(0.8 * d_v, math.sqrt(r.max_vertical_accel_mps2 * d_v), limit), err[2])
    return out


def waypoint_velocity(pos: np.ndarray, target: np.ndarray, r: Response) -> np.ndarray:
    """AUTO/RTL/take-off: fly toward the target at wp speed, braking so as to stop there."""
    return _approach(target - pos, r, r.wp_speed_mps)


def hold_velocity(pos: np.ndarray, hold: np.ndarray, r: Response) -> np.ndarray:
    """LOITER/BRAKE: a position hold at ``hold``."""
    return _approach(hold - pos, r, r.max_speed_mps)


def stopping_point(s: CopterState, r: Response) -> np.ndarray:
    """Where the vehicle comes to rest braking at its acceleration limit (AC_PosControl's stopping point)."""
    v = s.vel.copy()
    v[2] = 0.0
    return s.pos + v * (float(np.linalg.norm(v)) / (2.0 * r.max_accel_mps2))
