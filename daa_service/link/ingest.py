"""Ingest: decoded MAVLink → validated, SI, frozen domain types. Bad input is rejected with a counted reason.

Ingest keeps only the latest ownship state and the latest report per intruder (latest wins); it never blocks and
never raises on bad input. ``t_s`` arguments are receive times on the service clock.
"""

from __future__ import annotations

import logging
import math
from collections import Counter, deque
from dataclasses import dataclass

from ..config import AUTOPILOT_MODES, IngestConfig, MavlinkConfig
from ..geo import horizontal_distance_m
from ..model import (
    AltitudeType, Attitude, GuidedTarget, HomePosition, LocalPosition, OwnshipState, Rejection, RouteTarget,
    TrafficReport,
    TrafficSource, VehicleStatus,
)

_POSITION_IGNORED = 0b111  # POSITION_TARGET_LOCAL_NED type_mask: x, y, z ignored
from .mav import dialect, mode_name

log = logging.getLogger(__name__)
_MISSION_MODES = frozenset(m.mission for m in AUTOPILOT_MODES.values())  # AUTO, AUTO.MISSION: a waypoint to resume

_ADSB_COORDS = dialect.ADSB_FLAGS_VALID_COORDS
_ADSB_ALT = dialect.ADSB_FLAGS_VALID_ALTITUDE
_ADSB_HDG = dialect.ADSB_FLAGS_VALID_HEADING
_ADSB_VEL = dialect.ADSB_FLAGS_VALID_VELOCITY
_ADSB_CALLSIGN = dialect.ADSB_FLAGS_VALID_CALLSIGN
_ARMED = dialect.MAV_MODE_FLAG_SAFETY_ARMED
_NON_VEHICLE_TYPES = {dialect.MAV_TYPE_GCS, dialect.MAV_TYPE_ONBOARD_CONTROLLER, dialect.MAV_TYPE_ADSB}


class BootClock:
    """Maps a vehicle's ``time_boot_ms`` onto the service clock.

    The offset is the smallest (receive time − boot time) seen, i.e. the least-delayed sample, allowed to creep
    up slowly for clock drift; a jump back in boot time means the vehicle rebooted and starts the estimate over.
    """

    # s of offset creep per s: far above any crystal's drift, and what a simulator's nominal speed-up misses by
    # (PX4 SIH at PX4_SIM_SPEED_FACTOR 5 ran at 4.88× here: with 1e-3 its ownship looked 3 s stale after 140 s)
    DRIFT_ALLOWANCE = 0.05
    RATE_WINDOW_S = 10.0  # the vehicle's clock rate is measured over this much of ours
    # beyond ±20%: not drift, a simulator at another speed-up than our time_scale (its 10 s window of ours is 1 s
    # of wall time against a SITL at 10×: ArduCopter's showed 1.06× from jitter)
    RATE_TOLERANCE = 0.2
    # windows in a row beyond it before it is a mismatch: a loaded machine stalls a 10× SITL for a few hundred ms
    # of wall time (one window read 0.70× in the suite's SITL campaign); a wrong time_scale is off in every window
    MISMATCH_WINDOWS = 3

    def __init__(self) -> None:
        self._offset: float | None = None
        self._last_boot_s = -math.inf
        self._last_t = 0.0
        self.reboots = 0
        self.rate: float | None = None  # vehicle seconds per service second, over the last window
        self._rate_ref: tuple[float, float] | None = None
        self._off_windows = 0  # windows in a row whose rate was beyond the tolerance

    @property
    def rate_mismatch(self) -> bool:
        return self._off_windows >= self.MISMATCH_WINDOWS

    def _measure_rate(self, boot_s: float, t_recv_s: float, rebooted: bool) -> None:
        if rebooted or self._rate_ref is None:
            self._rate_ref = (t_recv_s, boot_s)
            return
        t0, b0 = self._rate_ref
        if t_recv_s - t0 >= self.RATE_WINDOW_S:
            self.rate = (boot_s - b0) / (t_recv_s - t0)
            self._rate_ref = (t_recv_s, boot_s)
            self._off_windows = self._off_windows + 1 if abs(self.rate - 1.0) > self.RATE_TOLERANCE else 0

    def to_service(self, boot_ms: int, t_recv_s: float) -> float:
        boot_s = boot_ms / 1000.0
        candidate = t_recv_s - boot_s
        rebooted = self._offset is None or boot_s < self._last_boot_s - 1.0
        self._measure_rate(boot_s, t_recv_s, rebooted)
        if rebooted:
            if self._offset is not None:
                self.reboots += 1
            self._offset = candidate
        else:
            crept = self._offset + self.DRIFT_ALLOWANCE * max(0.0, t_recv_s - self._last_t)
            self._offset = min(candidate, crept)
        self._last_boot_s = boot_s
        self._last_t = t_recv_s
        return min(boot_s + self._offset, t_recv_s)


@dataclass(frozen=True, slots=True)
class CommandAck:
    t_s: float
    command: int
    result: int


def _finite(*values: float) -> bool:
    return all(math.isfinite(v) for v in values)


class Ingest:
    def __init__(self, mavlink: MavlinkConfig, cfg: IngestConfig) -> None:
        self._cfg = cfg
        self._autopilot = (mavlink.target_system, mavlink.target_component)
        self._adsb_sources = {tuple(e.split(":")) for e in cfg.adsb_sources}
        self.status: VehicleStatus | None = None
        self.ownship: OwnshipState | None = None
        self.local: LocalPosition | None = None
        self.attitude: Attitude | None = None
        self.home: HomePosition | None = None
        self.guided_target: GuidedTarget | None = None
        self.route_target: RouteTarget | None = None  # AUTO's waypoint, kept through our GUIDED spell
        self.traffic: dict[str, TrafficReport] = {}  # latest per key
        self.new_reports: deque[TrafficReport] = deque(maxlen=10_000)  # every accepted report, for the tracker
        self.acks: deque[CommandAck] = deque(maxlen=32)
        self.accepted = Counter()
        self.rejected = Counter()
        self.recent_rejections: deque[Rejection] = deque(maxlen=50)
        self.boot_clocks: dict[int, BootClock] = {}
        self.autopilot_heartbeat_t_s: float | None = None
        self._handlers = {
            "HEARTBEAT": self._heartbeat,
            "GLOBAL_POSITION_INT": self._global_position,
            "LOCAL_POSITION_NED": self._local_position,
            "ATTITUDE": self._attitude,
            "HOME_POSITION": self._home,
            "POSITION_TARGET_LOCAL_NED": self._position_target,
            "POSITION_TARGET_GLOBAL_INT": self._route_target,
            "ADSB_VEHICLE": self._adsb,
            "COMMAND_ACK": self._ack,
        }

    # -- entry points ---------------------------------------------------------------------------------------
    def handle(self, msg, t_s: float, link: str = "autopilot") -> None:
        """``link``: the name of the endpoint the frame came in on (an ADS-B receiver's own link is "adsb")."""
        handler = self._handlers.get(msg.get_type())
        if handler is None:
            return
        if handler == self._adsb and not self._adsb_source_ok(msg, link):
            return self.reject(t_s, "adsb_source", f"{msg.get_srcSystem()}:{msg.get_srcComponent()} on {link}")
        handler(msg, t_s)

    def _adsb_source_ok(self, msg, link: str) -> bool:
        sys_id, comp = str(msg.get_srcSystem()), str(msg.get_srcComponent())
        if self._adsb_sources:
            return (sys_id, comp) in self._adsb_sources or (sys_id, "*") in self._adsb_sources
        return link == "adsb" or msg.get_srcSystem() == self._autopilot[0]

    def reject(self, t_s: float, reason: str, detail: str = "") -> None:
        self.rejected[reason] += 1
        self.recent_rejections.append(Rejection(t_s, reason, detail))

    def drain_reports(self) -> list[TrafficReport]:
        out = list(self.new_reports)
        self.new_reports.clear()
        return out

    def expire_traffic(self, now_s: float) -> None:
        timeout = self._cfg.traffic_timeout_s
        for key in [k for k, r in self.traffic.items() if now_s - r.t_s > timeout]:
            del self.traffic[key]

    def ownship_age_s(self, now_s: float) -> float:
        return math.inf if self.ownship is None else now_s - self.ownship.t_s

    # -- helpers --------------------------------------------------------------------------------------------
    def _from_autopilot(self, msg) -> bool:
        return (msg.get_srcSystem(), msg.get_srcComponent()) == self._autopilot

    def _boot_time(self, msg, boot_ms: int, t_s: float) -> float:
        system = msg.get_srcSystem()
        clock = self.boot_clocks.setdefault(system, BootClock())
        was = clock.rate_mismatch
        t = clock.to_service(boot_ms, t_s)
        if clock.rate_mismatch and not was:
            log.error("system %d's clock runs at %.2f× ours: against a simulator, [service] time_scale must equal its "
                      "speed-up (tracks and closest approaches are wrong until it does)", system, clock.rate)
        elif was and not clock.rate_mismatch:
            log.warning("system %d's clock runs at our rate again (%.2f×)", system, clock.rate)
        return t

    # -- ownship --------------------------------------------------------------------------------------------
    def _heartbeat(self, msg, t_s: float) -> None:
        if not self._from_autopilot(msg) or msg.type in _NON_VEHICLE_TYPES:
            return
        self.status = VehicleStatus(
            t_s=t_s, system_id=msg.get_srcSystem(), mode=mode_name(msg.custom_mode, msg.autopilot),
            custom_mode=msg.custom_mode, armed=bool(msg.base_mode & _ARMED), autopilot=msg.autopilot,
            vehicle_type=msg.type)
        self.autopilot_heartbeat_t_s = t_s
        self.accepted["HEARTBEAT"] += 1

    def _global_position(self, msg, t_s: float) -> None:
        if msg.get_srcComponent() != self._autopilot[1]:
            return
        if msg.get_srcSystem() != self._autopilot[0]:
            self._cooperative(msg, t_s)
            return
        lat, lon = msg.lat * 1e-7, msg.lon * 1e-7
        if msg.lat == 0 and msg.lon == 0:
            self.reject(t_s, "ownship_no_fix")  # what ArduPilot sends before its EKF has a position
            return
        if not (-90 <= lat <= 90 and -180 <= lon <= 180):
            self.reject(t_s, "ownship_bad_position", f"lat={lat} lon={lon}")
            return
        hdg = None if msg.hdg == 65535 else math.radians(msg.hdg / 100.0)
        self.ownship = OwnshipState(
            t_s=self._boot_time(msg, msg.time_boot_ms, t_s), lat_deg=lat, lon_deg=lon,
            alt_msl_m=msg.alt / 1000.0, alt_rel_m=msg.relative_alt / 1000.0,
            vn_mps=msg.vx / 100.0, ve_mps=msg.vy / 100.0, vd_mps=msg.vz / 100.0, heading_rad=hdg)
        self.accepted["GLOBAL_POSITION_INT"] += 1

    def _local_position(self, msg, t_s: float) -> None:
        if not self._from_autopilot(msg):
            return
        if not _finite(msg.x, msg.y, msg.z, msg.vx, msg.vy, msg.vz):
            self.reject(t_s, "ownship_nan", "LOCAL_POSITION_NED")
            return
        self.local = LocalPosition(self._boot_time(msg, msg.time_boot_ms, t_s),
                                   msg.x, msg.y, msg.z, msg.vx, msg.vy, msg.vz)

    def _attitude(self, msg, t_s: float) -> None:
        if not self._from_autopilot(msg):
            return
        if not _finite(msg.roll, msg.pitch, msg.yaw):
            self.reject(t_s, "ownship_nan", "ATTITUDE")
            return
        self.attitude = Attitude(self._boot_time(msg, msg.time_boot_ms, t_s), msg.roll, msg.pitch, msg.yaw)

    def _home(self, msg, t_s: float) -> None:
        if self._from_autopilot(msg):
            self.home = HomePosition(t_s, msg.latitude * 1e-7, msg.longitude * 1e-7, msg.altitude / 1000.0)

    def _position_target(self, msg, t_s: float) -> None:
        if not self._from_autopilot(msg):
            return
        uses_position = not msg.type_mask & _POSITION_IGNORED
        if uses_position and not _finite(msg.x, msg.y, msg.z):
            self.reject(t_s, "target_nan", "POSITION_TARGET_LOCAL_NED")
            return
        self.guided_target = GuidedTarget(self._boot_time(msg, msg.time_boot_ms, t_s), msg.x, msg.y, msg.z,
                                          uses_position)

    def _route_target(self, msg, t_s: float) -> None:
        """AUTO's waypoint. Only while the autopilot says AUTO: in GUIDED it reports a GUIDED target (or none),
        and the mission's waypoint is what a hand-back to AUTO resumes."""
        if not self._from_autopilot(msg) or self.status is None or self.status.mode not in _MISSION_MODES:
            return
        lat, lon = msg.lat_int * 1e-7, msg.lon_int * 1e-7
        if not (_finite(msg.alt) and -90 <= lat <= 90 and -180 <= lon <= 180) or (lat == 0 and lon == 0):
            self.reject(t_s, "target_invalid", "POSITION_TARGET_GLOBAL_INT")
            return
        if msg.coordinate_frame in (dialect.MAV_FRAME_GLOBAL, dialect.MAV_FRAME_GLOBAL_INT):
            alt = float(msg.alt)
        elif msg.coordinate_frame in (dialect.MAV_FRAME_GLOBAL_RELATIVE_ALT,
                                      dialect.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT) and self.home is not None:
            alt = float(msg.alt) + self.home.alt_msl_m
        else:
            alt = math.nan  # terrain-relative or no home yet: the waypoint's direction, not its height
        self.route_target = RouteTarget(t_s, lat, lon, alt)

    def _ack(self, msg, t_s: float) -> None:
        if self._from_autopilot(msg):
            self.acks.append(CommandAck(t_s, msg.command, msg.result))

    # -- traffic --------------------------------------------------------------------------------------------
    def _accept_traffic(self, report: TrafficReport, kind: str) -> None:
        cfg = self._cfg
        t = report.t_s
        if not (-90 <= report.lat_deg <= 90 and -180 <= report.lon_deg <= 180) \
                or (report.lat_deg == 0 and report.lon_deg == 0):
            return self.reject(t, "bad_position", f"{report.key} lat={report.lat_deg} lon={report.lon_deg}")
        if not cfg.min_alt_msl_m <= report.alt_m <= cfg.max_alt_msl_m:
            return self.reject(t, "bad_altitude", f"{report.key} alt={report.alt_m} m")
        if report.has_velocity:
            hs = math.hypot(report.vn_mps, report.ve_mps)
            if hs > cfg.max_horizontal_speed_mps or abs(report.vd_mps) > cfg.max_vertical_speed_mps:
                return self.reject(t, "implausible_speed", f"{report.key} {hs:.0f} m/s, vd {report.vd_mps} m/s")
        own = self.ownship
        if own is not None:
            dist = horizontal_distance_m(own.lat_deg, own.lon_deg, report.lat_deg, report.lon_deg)
            if dist > cfg.max_traffic_range_m:
                return self.reject(t, "too_far", f"{report.key} at {dist:.0f} m")
        previous = self.traffic.get(report.key)
        if previous is not None and report.t_s < previous.t_s:
            return self.reject(t, "out_of_order", report.key)
        self.traffic[report.key] = report
        self.new_reports.append(report)
        self.accepted[kind] += 1

    def _adsb(self, msg, t_s: float) -> None:
        flags = msg.flags
        key = f"icao:{msg.ICAO_address:06X}"
        if not flags & _ADSB_COORDS:
            return self.reject(t_s, "no_valid_coords", key)
        if not flags & _ADSB_ALT:
            return self.reject(t_s, "no_valid_altitude", key)
        if self._cfg.own_icao and msg.ICAO_address == self._cfg.own_icao:
            return self.reject(t_s, "own_icao", key)
        if msg.tslc > self._cfg.max_report_age_s:
            return self.reject(t_s, "too_old", f"{key} tslc={msg.tslc} s")
        if msg.heading >= 36000:
            return self.reject(t_s, "bad_heading", f"{key} heading={msg.heading} cdeg")
        vn = ve = vd = None
        if flags & _ADSB_HDG and flags & _ADSB_VEL:
            speed, hdg = msg.hor_velocity / 100.0, math.radians(msg.heading / 100.0)
            vn, ve, vd = speed * math.cos(hdg), speed * math.sin(hdg), -msg.ver_velocity / 100.0
        callsign = msg.callsign.rstrip("\x00 ") if flags & _ADSB_CALLSIGN else ""
        alt_type = AltitudeType.GEOMETRIC if msg.altitude_type == dialect.ADSB_ALTITUDE_TYPE_GEOMETRIC \
            else AltitudeType.BARO
        report = TrafficReport(
            t_s=t_s - msg.tslc, key=key, source=TrafficSource.ADSB, icao=msg.ICAO_address, callsign=callsign,
            lat_deg=msg.lat * 1e-7, lon_deg=msg.lon * 1e-7, alt_m=msg.altitude / 1000.0, alt_type=alt_type,
            vn_mps=vn, ve_mps=ve, vd_mps=vd, emitter_type=msg.emitter_type, squawk=msg.squawk)
        self._accept_traffic(report, "ADSB_VEHICLE")

    def _cooperative(self, msg, t_s: float) -> None:
        """GLOBAL_POSITION_INT from another MAVLink system: a cooperative drone."""
        report = TrafficReport(
            t_s=self._boot_time(msg, msg.time_boot_ms, t_s), key=f"mav:{msg.get_srcSystem()}",
            source=TrafficSource.MAVLINK, icao=None, callsign=f"MAV{msg.get_srcSystem()}",
            lat_deg=msg.lat * 1e-7, lon_deg=msg.lon * 1e-7, alt_m=msg.alt / 1000.0,
            alt_type=AltitudeType.GEOMETRIC, vn_mps=msg.vx / 100.0, ve_mps=msg.vy / 100.0, vd_mps=msg.vz / 100.0,
            emitter_type=14)  # another MAVLink system is a drone: ADS-B's UAV category (tracked with the IMM)
        self._accept_traffic(report, "COOPERATIVE")
