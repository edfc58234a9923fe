"""Domain types: frozen, slotted, SI units. MAVLink's integer scalings are undone at the link boundary."""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass


@dataclass(frozen=True, slots=True)
class VehicleStatus:
    """From HEARTBEAT. ``mode`` is the autopilot's mode name (ArduCopter's, or PX4's ``MAIN.SUB``; ``MODE_<n>``
    for unknown custom modes)."""

    t_s: float
    system_id: int
    mode: str
    custom_mode: int
    armed: bool
    autopilot: int
    vehicle_type: int


@dataclass(frozen=True, slots=True)
class GuidedTarget:
    """What the autopilot says it is flying to (POSITION_TARGET_LOCAL_NED), in its local NED frame."""

    t_s: float
    n_m: float
    e_m: float
    d_m: float
    uses_position: bool  # False for velocity targets (ours while we avoid, or anyone's)


@dataclass(frozen=True, slots=True)
class RouteTarget:
    """Where the autopilot's mission is flying to (POSITION_TARGET_GLOBAL_INT in AUTO): the waypoint AUTO flies
    straight toward when it resumes the current item after a hand-back."""

    t_s: float
    lat_deg: float
    lon_deg: float
    alt_msl_m: float


@dataclass(frozen=True, slots=True)
class OwnshipState:
    """Position and velocity from GLOBAL_POSITION_INT, timestamped on the service clock."""

    t_s: float
    lat_deg: float
    lon_deg: float
    alt_msl_m: float
    alt_rel_m: float
    vn_mps: float
    ve_mps: float
    vd_mps: float
    heading_rad: float | None

    @property
    def ground_speed_mps(self) -> float:
        return math.hypot(self.vn_mps, self.ve_mps)


@dataclass(frozen=True, slots=True)
class LocalPosition:
    """LOCAL_POSITION_NED: position relative to the EKF origin."""

    t_s: float
    x_m: float
    y_m: float
    z_m: float
    vx_mps: float
    vy_mps: float
    vz_mps: float


@dataclass(frozen=True, slots=True)
class Attitude:
    t_s: float
    roll_rad: float
    pitch_rad: float
    yaw_rad: float


@dataclass(frozen=True, slots=True)
class HomePosition:
    t_s: float
    lat_deg: float
    lon_deg: float
    alt_msl_m: float


class AltitudeType(enum.Enum):
    BARO = "baro"  # pressure altitude (QNH)
    GEOMETRIC = "geometric"  # GNSS, WGS-84


class TrafficSource(enum.Enum):
    ADSB = "adsb"
    MAVLINK = "mavlink"  # a cooperative drone's own GLOBAL_POSITION_INT


@dataclass(frozen=True, slots=True)
class TrafficReport:
    """One validated observation of an intruder.

    ``t_s`` is when the sample was true (ADS-B ``tslc`` already subtracted), on the service clock.
    Velocity fields are ``None`` when the report does not carry a usable velocity.
    """

    t_s: float
    key: str  # track key: "icao:ABC123" for ADS-B, "mav:<sysid>" for cooperative MAVLink drones
    source: TrafficSource
    icao: int | None
    callsign: str
    lat_deg: float
    lon_deg: float
    alt_m: float
    alt_type: AltitudeType
    vn_mps: float | None
    ve_mps: float | None
    vd_mps: float | None
    emitter_type: int = 0
    squawk: int = 0

    @property
    def has_velocity(self) -> bool:
        return self.vn_mps is not None


@dataclass(frozen=True, slots=True)
class Rejection:
    """An input we refused, and why. Counted per reason; never raised."""

    t_s: float
    reason: str
    detail: str = ""


class ThreatLevel(enum.IntEnum):
    """MAV_COLLISION_THREAT_LEVEL."""

    NONE = 0
    LOW = 1
    HIGH = 2


@dataclass(frozen=True, slots=True)
class Threat:
    """One intruder's straight-line closest approach, relative to the ownship."""

    key: str
    icao: int | None
    level: ThreatLevel
    range_m: float
    time_to_cpa_s: float
    horizontal_miss_m: float
    vertical_miss_m: float
    alert_level: int = 0  # the detector's level (0 none); ``level`` is its MAVLink COLLISION rendering
    time_to_volume_s: float = math.inf  # time to the volume that makes us avoid
    volume: str = ""  # which volume, e.g. "sUAS level 2 (MID, 30 s)"

    @property
    def reason(self) -> str:
        """Why this alert, in words a dashboard can show."""
        if self.alert_level == 0:
            return f"no alert; closest approach {self.horizontal_miss_m:.0f} m in {self.time_to_cpa_s:.0f} s"
        when = "now" if self.time_to_volume_s <= 0 else (
            f"in {self.time_to_volume_s:.1f} s" if math.isfinite(self.time_to_volume_s) else "beyond the lookahead")
        return f"alert level {self.alert_level}; enters the {self.volume} {when}; closest approach " \
               f"{self.horizontal_miss_m:.0f} m / {self.vertical_miss_m:.0f} m in {self.time_to_cpa_s:.1f} s"


@dataclass(frozen=True, slots=True)
class Setpoint:
    """Velocity in local NED, optional yaw (rad, clockwise from north); with ``pos_ned_m`` (the autopilot's local
    NED frame) a position target the velocity feeds forward to (a planned manoeuvre's point on its path)."""

    vn_mps: float
    ve_mps: float
    vd_mps: float
    yaw_rad: float | None = None
    pos_ned_m: tuple[float, float, float] | None = None


@dataclass(frozen=True, slots=True)
class Advisory:
    """What resolution asks the commander to fly, and why."""

    law: str
    setpoint: Setpoint
    threat: Threat | None  # None for a planned manoeuvre (manoeuvres/), flown with no intruder to resolve
    reason: str
    trigger: str = ""  # what started the avoidance (decision.TRIGGERS); "" for a planned manoeuvre
