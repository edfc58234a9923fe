"""Domain commands → MAVLink messages (built with a codec's generated encoders)."""

from __future__ import annotations

import math

from ..model import Setpoint, Threat
from .mav import dialect, set_mode_params

# SET_POSITION_TARGET_LOCAL_NED type_mask: use velocity (+ yaw), ignore position, acceleration, yaw rate.
_IGNORE_POS = 0b0000_0000_0111
_IGNORE_ACC = 0b0000_0001_1100_0000
_IGNORE_YAW = 0b0000_0100_0000_0000
_IGNORE_YAW_RATE = 0b0000_1000_0000_0000
VELOCITY_YAW_MASK = _IGNORE_POS | _IGNORE_ACC | _IGNORE_YAW_RATE  # 2503
VELOCITY_MASK = VELOCITY_YAW_MASK | _IGNORE_YAW  # 3527
POSITION_VELOCITY_MASK = _IGNORE_ACC | _IGNORE_YAW | _IGNORE_YAW_RATE  # 3520: a position and its feed-forward


def heartbeat(mav):
    return mav.heartbeat_encode(dialect.MAV_TYPE_ONBOARD_CONTROLLER, dialect.MAV_AUTOPILOT_INVALID, 0, 0,
                                dialect.MAV_STATE_ACTIVE)


def set_mode(mav, target_system: int, target_component: int, mode: str, kind: str = "ardupilot"):
    """MAV_CMD_DO_SET_MODE with the autopilot's custom mode."""
    return mav.command_long_encode(target_system, target_component, dialect.MAV_CMD_DO_SET_MODE, 0,
                                   *set_mode_params(mode, kind), 0, 0, 0, 0)


def velocity_setpoint(mav, target_system: int, target_component: int, sp: Setpoint, time_boot_ms: int):
    mask = VELOCITY_MASK if sp.yaw_rad is None else VELOCITY_YAW_MASK
    pos = (0.0, 0.0, 0.0)
    if sp.pos_ned_m is not None:  # position target with velocity feed-forward (a planned manoeuvre's path)
        mask, pos = (POSITION_VELOCITY_MASK if sp.yaw_rad is None else POSITION_VELOCITY_MASK & ~_IGNORE_YAW), \
            sp.pos_ned_m
    return mav.set_position_target_local_ned_encode(
        time_boot_ms & 0xFFFFFFFF, target_system, target_component, dialect.MAV_FRAME_LOCAL_NED, mask,
        *pos, sp.vn_mps, sp.ve_mps, sp.vd_mps, 0, 0, 0, sp.yaw_rad or 0.0, 0)


POSITION_MASK = 0b0000_1101_1111_1000  # position only: velocity, acceleration, yaw and yaw rate ignored


def position_target(mav, target_system: int, target_component: int, n_m: float, e_m: float, d_m: float,
                    time_boot_ms: int):
    """A GUIDED position target in the autopilot's local NED frame (no timeout, unlike velocity setpoints)."""
    return mav.set_position_target_local_ned_encode(
        time_boot_ms & 0xFFFFFFFF, target_system, target_component, dialect.MAV_FRAME_LOCAL_NED, POSITION_MASK,
        n_m, e_m, d_m, 0, 0, 0, 0, 0, 0, 0, 0)


def collision(mav, threat: Threat, action: str):
    src = dialect.MAV_COLLISION_SRC_ADSB if threat.icao is not None else \
        dialect.MAV_COLLISION_SRC_MAVLINK_GPS_GLOBAL_INT
    ident = threat.icao if threat.icao is not None else int(threat.key.split(":")[1])
    return mav.collision_encode(
        src, ident, getattr(dialect, f"MAV_COLLISION_ACTION_{action}"), int(threat.level),
        _finite(threat.time_to_cpa_s), _finite(threat.vertical_miss_m), _finite(threat.horizontal_miss_m))


def message_interval(mav, target_system: int, target_component: int, message_id: int, rate_hz: float):
    interval_us = -1 if rate_hz <= 0 else 1e6 / rate_hz
    return mav.command_long_encode(target_system, target_component, dialect.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                                   message_id, interval_us, 0, 0, 0, 0, 0)


def _finite(x: float) -> float:
    return x if math.isfinite(x) else 0.0
