"""A MAVLink endpoint that looks like ArduCopter — or, with ``autopilot="px4"``, PX4 — to a companion computer.

This module is the MAVLink side: heartbeats with ArduCopter custom modes (PX4's: ``Px4Personality``),
COMMAND_LONG / SET_MODE / SET_POSITION_TARGET_LOCAL_NED handling and their COMMAND_ACKs, SET_MESSAGE_INTERVAL-driven
streams (optionally quiet until asked, like ArduPilot's companion ports) and ADSB_VEHICLE. What it reports and obeys is
``copter.Copter`` (the flight modes over the GUIDED response fitted to SITL) and ``traffic.ScriptedTraffic`` (the
scenario's intruders).

*Recorded-MAVLink* mode replays a real log's autopilot frames as the ownship stream until the first command,
then continues from the last recorded state under its own dynamics. Any session can be recorded to a .tlog.
"""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
import logging
import math
import time
from dataclasses import dataclass, field

import numpy as np

from .. import geo
from ..angles import wrap
from ..clock import Clock, Ticker
from ..link import outbound, tlog
from ..link.codec import MavCodec
from ..link.mav import dialect, mode_name, mode_number, px4_custom_mode
from ..link.transport import Endpoint
from . import scenario as sc
from .copter import Copter
from .dynamics import Response
from .traffic import ScriptedTraffic

log = logging.getLogger(__name__)

PHYSICS_HZ = 50.0
_VEL_IGNORED = 0b111000
_POS_IGNORED = 0b000111
_YAW_IGNORED = 1 << 10
_DEFAULT_STREAMS_HZ = {
    "GLOBAL_POSITION_INT": 10.0, "LOCAL_POSITION_NED": 10.0, "ATTITUDE": 10.0, "VFR_HUD": 4.0,
    "SYS_STATUS": 1.0, "HOME_POSITION": 0.5, "EXTENDED_SYS_STATE": 1.0, "ADSB_VEHICLE": 2.0,
}
class Px4Personality:
    """PX4 as a companion sees it (docs/PX4.md), over the same flight model: PX4 heartbeats (autopilot 12, main
    and sub mode packed into custom_mode), DO_SET_MODE by main/sub mode, and the offboard rules — the offboard
    signal is a setpoint within the last ``COM_OF_LOSS_T`` (PX4's offboardCheck.cpp); OFFBOARD is refused while
    armed without it, and once it is lost PX4's failsafe holds (AUTO.LOITER; ``COM_OBL_RC_ACT`` can choose
    others) after ``FAILSAFE_DELAY_S`` more (1.6 s from the last setpoint measured on PX4 SITL). Streams flow
    without being asked, as on PX4's onboard link."""

    COM_OF_LOSS_T_S = 1.0  # PX4's default
    FAILSAFE_DELAY_S = 0.5  # from signal lost to the failsafe's mode change (measured: 1.6 s in all)
    # PX4 mode ↔ the flight model's (ArduCopter-named) behaviour
    TO_COPTER = {"AUTO.MISSION": "AUTO", "OFFBOARD": "GUIDED", "AUTO.LOITER": "LOITER", "POSCTL": "POSHOLD",
                 "ALTCTL": "ALT_HOLD", "STABILIZED": "STABILIZE", "MANUAL": "STABILIZE", "AUTO.RTL": "RTL",
                 "AUTO.LAND": "LAND"}
    FROM_COPTER = {"AUTO": "AUTO.MISSION", "GUIDED": "OFFBOARD", "LOITER": "AUTO.LOITER", "BRAKE": "AUTO.LOITER",
                   "POSHOLD": "POSCTL", "ALT_HOLD": "ALTCTL", "STABILIZE": "STABILIZED", "RTL": "AUTO.RTL",
                   "SMART_RTL": "AUTO.RTL", "LAND": "AUTO.LAND"}

    def name(self, copter_mode: str) -> str:
        return self.FROM_COPTER.get(copter_mode, "AUTO.LOITER")

    def custom_mode(self, copter_mode: str) -> int:
        return px4_custom_mode(self.name(copter_mode))

    def requested(self, param2: float, param3: float) -> str | None:
        """The flight model's mode a DO_SET_MODE names (None: not one PX4 has)."""
        packed = (int(param2) << 16) | (int(param3) << 24)
        return self.TO_COPTER.get(mode_name(packed, dialect.MAV_AUTOPILOT_PX4))


@dataclass(slots=True)
class TraceRow:
    t_s: float
    pos: np.ndarray
    vel: np.ndarray
    mode: str
    intruders: list[np.ndarray] = field(default_factory=list)


class FakeVehicle:
    def __init__(self, scenario: sc.Scenario, connection: str, clock: Clock | None = None,
                 response: Response | None = None, replay: str | None = None, record: str | None = None,
                 system_id: int = 1, signing_key: bytes | None = None, autopilot: str = "ardupilot") -> None:
        self.scenario = scenario
        self.px4 = Px4Personality() if autopilot == "px4" else None
        self._setpoint_rx_t = -math.inf  # the last SET_POSITION_TARGET_LOCAL_NED, in any mode (PX4's rules)
        self._setpoint_rx: tuple | None = None
        self._offboard_since = -math.inf
        self.clock = clock or Clock()
        self.r = response or Response.recorded()
        v = scenario.vehicle
        if v.wp_speed_mps:
            self.r = dataclasses.replace(self.r, wp_speed_mps=v.wp_speed_mps)
        self.codec = MavCodec(system_id, 1, signing_key=signing_key)  # signing: as ArduPilot after SETUP_SIGNING
        self.endpoint = Endpoint("fake-vehicle", connection, self.codec, self._received, self.clock.now)
        self.home = geo.Anchor(v.home_lat_deg, v.home_lon_deg, v.home_alt_msl_m)
        self.copter = Copter(v, self.r)
        self.traffic = ScriptedTraffic(scenario, v.seed)
        quiet = v.quiet_until_asked and self.px4 is None
        self.stream_hz: dict[str, float] = {} if quiet else dict(_DEFAULT_STREAMS_HZ)
        self._next_stream: dict[str, float] = {}
        self.t0 = self.clock.now()
        self.boot_ms0 = 0
        self.trace: list[TraceRow] = []
        self.commands_seen: list[tuple[float, str]] = []
        self.setpoints_received = 0
        self._announced_mode: str | None = None
        self.collisions_received: list = []
        self._replay_frames = list(self._load_replay(replay)) if replay else []
        self.replaying = bool(self._replay_frames)
        self._replay_index = 0
        self._recorder = tlog.Writer(record) if record else None
        self._wall0 = time.time()
        self._drop_ownship_until = -math.inf
        self.peers: list[tuple[FakeVehicle, int]] = []  # other fake vehicles this one's ADS-B receiver hears
        self._next_peer_report: dict[int, float] = {}

    def add_peer(self, other: FakeVehicle, icao: int) -> None:
        """Hear ``other`` (another fake vehicle, flown in the same loop) as ADS-B traffic ``icao`` at 1 Hz; its
        position is in this vehicle's trace after the scripted intruders'."""
        self.peers.append((other, icao))

    def peer_positions(self) -> list[np.ndarray]:
        """The peers' positions in this vehicle's local frame (NED from its home)."""
        out = []
        for other, _ in self.peers:
            lat, lon, alt = geo.from_ned(other.home, *other.loop.state.pos)
            out.append(np.array([float(x) for x in geo.to_ned(self.home, lat, lon, alt)]))
        return out

    # The flight state, as tests and the encounter runner read it.
    mode = property(lambda self: self.copter.mode)  # the flight model's (ArduCopter's) name

    @property
    def autopilot_mode(self) -> str:
        """The mode as this autopilot names it (PX4's for the PX4 personality)."""
        return self.px4.name(self.mode) if self.px4 is not None else self.mode
    armed = property(lambda self: self.copter.armed)
    landed = property(lambda self: self.copter.landed)
    wp_index = property(lambda self: self.copter.wp_index)
    loop = property(lambda self: self.copter.loop)
    guided_velocity = property(lambda self: self.copter.guided_velocity)

    # -- time -----------------------------------------------------------------------------------------------
    @property
    def t(self) -> float:
        """Seconds since this vehicle's (simulated) boot."""
        return self.clock.now() - self.t0

    def _boot_ms(self) -> int:
        return (self.boot_ms0 + int(self.t * 1000)) & 0xFFFFFFFF

    # -- I/O ------------------------------------------------------------------------------------------------
    def _send(self, msg) -> None:
        data = self.codec.encode(msg)
        self._send_bytes(data)

    def _send_bytes(self, data: bytes) -> None:
        if self._recorder is not None:
            self._recorder.write(self._wall0 + self.t, data)
        self.endpoint.send_bytes(data)

    def _ack(self, command: int, result: int, sysid: int, compid: int) -> None:
        self._send(self.codec.mav.command_ack_encode(command, result, 0, 0, sysid, compid))

    def silence_ownship(self, seconds: float) -> None:
        """Stop position/attitude streams for a while (tests: stale ownship)."""
        self._drop_ownship_until = self.t + seconds

    # -- receiving ------------------------------------------------------------------------------------------
    def _received(self, endpoint: Endpoint, msg, t_s: float) -> None:
        if self._recorder is not None:
            self._recorder.write(self._wall0 + self.t, bytes(msg.get_msgbuf()))
        kind = msg.get_type()
        if kind == "COMMAND_LONG":
            if msg.target_system in (0, self.codec.mav.srcSystem):
                self._command(msg)
        elif kind == "SET_MODE":
            self._leave_replay()
            if self.px4 is None:
                self.copter.set_mode(mode_name(msg.custom_mode), "SET_MODE")
        elif kind == "SET_POSITION_TARGET_LOCAL_NED":
            self._setpoint(msg)
        elif kind == "COLLISION":
            self.collisions_received.append((self.t, msg))  # ArduPilot routes these on to its GCS
        self._announce_mode()

    def _command(self, msg) -> None:
        c, src, comp = msg.command, msg.get_srcSystem(), msg.get_srcComponent()
        D = dialect
        result = D.MAV_RESULT_ACCEPTED
        if c == D.MAV_CMD_SET_MESSAGE_INTERVAL:
            name = D.mavlink_map[int(msg.param1)].msgname if int(msg.param1) in D.mavlink_map else None
            if name is None:
                result = D.MAV_RESULT_DENIED
            elif msg.param2 < 0:
                self.stream_hz.pop(name, None)
            else:
                self.stream_hz[name] = _DEFAULT_STREAMS_HZ.get(name, 1.0) if msg.param2 == 0 else 1e6 / msg.param2
                self._next_stream.pop(name, None)
        elif c == D.MAV_CMD_REQUEST_MESSAGE:
            if not self._send_one(int(msg.param1)):
                result = D.MAV_RESULT_UNSUPPORTED
        elif c == D.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            self._send_one(D.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
        elif c == D.MAV_CMD_DO_SET_MODE and self.px4 is not None:
            wanted = self.px4.requested(msg.param2, msg.param3)
            self.commands_seen.append((self.t, f"DO_SET_MODE {self.px4.name(wanted) if wanted else None} "
                                               f"from {src}/{comp}"))
            if wanted is None:
                result = D.MAV_RESULT_DENIED
            elif not self._px4_set_mode(wanted):
                result = D.MAV_RESULT_TEMPORARILY_REJECTED  # PX4 SITL: "Switching to Offboard is currently not available"
            else:
                self._announced_mode = None
        elif c == D.MAV_CMD_DO_SET_MODE:
            self._leave_replay()
            self.commands_seen.append((self.t, f"DO_SET_MODE {mode_name(int(msg.param2))} from {src}/{comp}"))
            if not self.copter.set_mode(mode_name(int(msg.param2)), "DO_SET_MODE"):
                result = D.MAV_RESULT_DENIED
            else:
                self._announced_mode = None  # ArduCopter's HEARTBEAT follows the ACK, even for the same mode
        elif c == D.MAV_CMD_COMPONENT_ARM_DISARM:
            self._leave_replay()
            if not self.copter.arm(msg.param1 >= 0.5, force=msg.param2 == 21196):
                result = D.MAV_RESULT_DENIED
        elif c == D.MAV_CMD_NAV_TAKEOFF:
            self._leave_replay()
            if not self.copter.takeoff(msg.param7):
                result = D.MAV_RESULT_DENIED
        else:
            result = D.MAV_RESULT_UNSUPPORTED
        self._ack(c, result, src, comp)

    def _setpoint(self, msg) -> None:
        if msg.target_system not in (0, self.codec.mav.srcSystem):
            return
        self._leave_replay()
        self.setpoints_received += 1
        mask = msg.type_mask
        velocity = np.array([msg.vx, msg.vy, msg.vz]) if not mask & _VEL_IGNORED else None
        position = np.array([msg.x, msg.y, msg.z]) if not mask & _POS_IGNORED else None  # both: a feed-forward
        self._setpoint_rx_t, self._setpoint_rx = self.t, (velocity, position, None if mask & _YAW_IGNORED else msg.yaw)
        self.copter.setpoint(self.t, *self._setpoint_rx)

    def _px4_set_mode(self, wanted: str) -> bool:
        """PX4 enters OFFBOARD only with setpoints already streaming (disarmed, it accepts the switch anyway),
        and flies the one streamed."""
        offboard = wanted == "GUIDED"
        streaming = self.t - self._setpoint_rx_t <= Px4Personality.COM_OF_LOSS_T_S
        if offboard and self.armed and not streaming:
            log.info("fake vehicle (PX4): OFFBOARD refused, no setpoint in the last %.1f s",
                     Px4Personality.COM_OF_LOSS_T_S)
            return False
        if offboard and self.mode == "GUIDED":
            return True
        if not self.copter.set_mode(wanted, "DO_SET_MODE"):
            return False
        if offboard:
            self._offboard_since = self.t
        if offboard and streaming:
            self.copter.setpoint(self.t, *self._setpoint_rx)
        return True

    def _px4_offboard_loss(self) -> None:
        """Setpoints stopped in OFFBOARD: PX4's failsafe after the signal timeout and COM_OF_LOSS_T."""
        p = Px4Personality
        if self.px4 is not None and self.mode == "GUIDED" and self.armed and \
                self.t - max(self._setpoint_rx_t, self._offboard_since) > p.COM_OF_LOSS_T_S + p.FAILSAFE_DELAY_S:
            log.info("fake vehicle (PX4): offboard signal lost, failsafe to AUTO.LOITER")
            self.copter.set_mode("LOITER", "offboard loss")

    # -- replay ---------------------------------------------------------------------------------------------
    @staticmethod
    def _load_replay(path: str):
        frames = [(t, m) for t, m in tlog.read(path) if m.get_srcComponent() == 1]
        if not frames:
            raise ValueError(f"{path}: no autopilot frames to replay")
        t0 = frames[0][0]
        return [(t - t0, m) for t, m in frames]

    def _leave_replay(self) -> None:
        """First command: continue from the last recorded state under our own dynamics."""
        if not self.replaying:
            return
        self.replaying = False
        last = {}
        for _, m in self._replay_frames[: self._replay_index]:
            last[m.get_type()] = m
        hb, lp, gp, home = (last.get(k) for k in ("HEARTBEAT", "LOCAL_POSITION_NED", "GLOBAL_POSITION_INT",
                                                    "HOME_POSITION"))
        if home is not None:
            self.home = geo.Anchor(home.latitude * 1e-7, home.longitude * 1e-7, home.altitude / 1e3)
        s = self.loop.state
        if gp is not None:
            n, e, d = geo.to_ned(self.home, gp.lat * 1e-7, gp.lon * 1e-7, gp.alt / 1e3)
            s.pos = np.array([float(n), float(e), float(d)])
            s.vel = np.array([gp.vx, gp.vy, gp.vz]) / 100.0
            self.boot_ms0 = gp.time_boot_ms - int(self.t * 1000)
        elif lp is not None:
            s.pos = np.array([lp.x, lp.y, lp.z])
            s.vel = np.array([lp.vx, lp.vy, lp.vz])
        c = self.copter
        if hb is not None:
            c.mode = mode_name(hb.custom_mode)
            c.armed = bool(hb.base_mode & dialect.MAV_MODE_FLAG_SAFETY_ARMED)
        c.landed = -s.pos[2] < 0.3
        c.hold_at = s.pos.copy()
        c.loop.command(self.t, s.vel)
        log.info("fake vehicle: replay ends at t=%.1f s, continuing in %s at %s", self.t, self.mode, s.pos.round(1))

    async def _replay(self) -> None:
        self._replay_index = 0
        start = self.t
        for i, (t_rel, msg) in enumerate(self._replay_frames):
            await self.clock.sleep(start + t_rel - self.t)
            if not self.replaying:
                return
            self._replay_index = i + 1
            self._send_bytes(bytes(msg.get_msgbuf()))
        self._leave_replay()

    # -- simulation ---------------------------------------------------------------------------------------
    async def _physics(self) -> None:
        ticker = Ticker(self.clock, PHYSICS_HZ)
        step = 1.0 / PHYSICS_HZ
        simulated = self.t
        while True:
            t = self.t
            # Integrate all the (simulated) time that passed, in fixed steps: a loaded machine that wakes this
            # task late must not slow the aircraft down, least of all in fast time.
            while simulated + step <= t + 1e-9:
                simulated += step
                self._integrate(simulated, step)
            self._px4_offboard_loss()
            self._announce_mode()  # a mode the vehicle changed itself (GUIDED take-off done, mission end…)
            if self.trace == [] or t - self.trace[-1].t_s >= 0.1 - 1e-9:
                self.trace.append(TraceRow(t, self.loop.state.pos.copy(), self.loop.state.vel.copy(), self.mode,
                                           self.traffic.positions() + self.peer_positions()))
            await ticker.wait()

    def _integrate(self, t: float, dt: float) -> None:
        if not self.replaying:
            self.copter.integrate(t, dt, self.t)
        self.traffic.step(t, dt)

    # -- telemetry ------------------------------------------------------------------------------------------
    def _heartbeat_msg(self):
        D = dialect
        base = D.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (D.MAV_MODE_FLAG_SAFETY_ARMED if self.armed else 0)
        if self.mode in ("GUIDED", "AUTO", "RTL", "LAND"):
            base |= D.MAV_MODE_FLAG_GUIDED_ENABLED | D.MAV_MODE_FLAG_STABILIZE_ENABLED
        state = D.MAV_STATE_ACTIVE if self.armed else D.MAV_STATE_STANDBY
        if self.px4 is not None:
            return self.codec.mav.heartbeat_encode(D.MAV_TYPE_QUADROTOR, D.MAV_AUTOPILOT_PX4, base,
                                                   self.px4.custom_mode(self.mode), state)
        return self.codec.mav.heartbeat_encode(D.MAV_TYPE_QUADROTOR, D.MAV_AUTOPILOT_ARDUPILOTMEGA, base,
                                               mode_number(self.mode), state)

    def _build(self, name: str):
        mav, s, D = self.codec.mav, self.loop.state, dialect
        if name == "GLOBAL_POSITION_INT":
            lat, lon, alt = geo.from_ned(self.home, *s.pos)
            hdg = int(math.degrees(s.yaw_rad) * 100) % 36000
            return mav.global_position_int_encode(self._boot_ms(), int(lat * 1e7), int(lon * 1e7), int(alt * 1000),
                                                  int(-s.pos[2] * 1000), int(s.vel[0] * 100), int(s.vel[1] * 100),
                                                  int(s.vel[2] * 100), hdg)
        if name == "LOCAL_POSITION_NED":
            return mav.local_position_ned_encode(self._boot_ms(), *s.pos.tolist(), *s.vel.tolist())
        if name == "ATTITUDE":
            # Tilt that produces the current acceleration (small-angle, yaw-rotated).
            c, sn = math.cos(s.yaw_rad), math.sin(s.yaw_rad)
            fwd, right = s.acc[0] * c + s.acc[1] * sn, -s.acc[0] * sn + s.acc[1] * c
            return mav.attitude_encode(self._boot_ms(), math.atan2(right, geo.G), -math.atan2(fwd, geo.G),
                                       wrap(s.yaw_rad), 0, 0, 0)
        if name == "VFR_HUD":
            return mav.vfr_hud_encode(float(np.hypot(*s.vel[:2])), float(np.hypot(*s.vel[:2])),
                                      int(math.degrees(s.yaw_rad)) % 360, 50 if self.armed else 0,
                                      float(self.home.alt_m - s.pos[2]), float(-s.vel[2]))
        if name == "POSITION_TARGET_LOCAL_NED":  # ArduCopter reports its target in GUIDED only
            if self.mode != "GUIDED":
                return None
            if self.guided_velocity is not None:
                return mav.position_target_local_ned_encode(self._boot_ms(), D.MAV_FRAME_LOCAL_NED,
                                                            outbound.VELOCITY_MASK, 0, 0, 0,
                                                            *self.guided_velocity.tolist(), 0, 0, 0, 0, 0)
            c = self.copter
            target = c.guided_position if c.guided_position is not None else c.hold_at
            return mav.position_target_local_ned_encode(self._boot_ms(), D.MAV_FRAME_LOCAL_NED,
                                                        outbound.POSITION_MASK, *target.tolist(), 0, 0, 0,
                                                        0, 0, 0, 0, 0)
        if name == "POSITION_TARGET_GLOBAL_INT":  # ArduCopter: the waypoint AUTO flies to (flightmode get_wp)
            c = self.copter
            if self.mode != "AUTO" or not c.mission:
                return None
            wp = c.mission[min(c.wp_index, len(c.mission) - 1)]
            lat, lon, alt = geo.from_ned(self.home, *wp.tolist())
            return mav.position_target_global_int_encode(self._boot_ms(), D.MAV_FRAME_GLOBAL_INT,
                                                         outbound.POSITION_MASK, int(lat * 1e7), int(lon * 1e7),
                                                         float(alt), 0, 0, 0, 0, 0, 0, 0, 0)
        if name == "SYS_STATUS":
            sensors = D.MAV_SYS_STATUS_SENSOR_3D_GYRO | D.MAV_SYS_STATUS_SENSOR_3D_ACCEL | \
                D.MAV_SYS_STATUS_SENSOR_GPS | D.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
            return mav.sys_status_encode(sensors, sensors, sensors, 200, 12600, 1000, 80, 0, 0, 0, 0, 0, 0)
        if name == "HOME_POSITION":
            return mav.home_position_encode(int(self.home.lat_deg * 1e7), int(self.home.lon_deg * 1e7),
                                            int(self.home.alt_m * 1000), 0, 0, 0, [1, 0, 0, 0], 0, 0, 0)
        if name == "EXTENDED_SYS_STATE":
            landed = D.MAV_LANDED_STATE_ON_GROUND if self.landed else D.MAV_LANDED_STATE_IN_AIR
            return mav.extended_sys_state_encode(D.MAV_VTOL_STATE_UNDEFINED, landed)
        if name == "AUTOPILOT_VERSION":
            caps = D.MAV_PROTOCOL_CAPABILITY_MAVLINK2 | D.MAV_PROTOCOL_CAPABILITY_COMMAND_INT | \
                D.MAV_PROTOCOL_CAPABILITY_MISSION_INT | D.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED | \
                D.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT
            return mav.autopilot_version_encode(caps, (4 << 24) | (7 << 16), 0, 0, 0, [0] * 8, [0] * 8, [0] * 8,
                                                0x1209, 0x5740, 1)
        return None

    def _send_one(self, msg_id: int) -> bool:
        entry = dialect.mavlink_map.get(msg_id)
        msg = self._build(entry.msgname) if entry is not None else None
        if msg is None:
            return False
        self._send(msg)
        return True

    async def _heartbeat(self) -> None:
        ticker = Ticker(self.clock, 1.0)
        while True:
            if not self.replaying:
                self._send_heartbeat()
            await ticker.wait()

    def _send_heartbeat(self) -> None:
        self._announced_mode = self.mode
        self._send(self._heartbeat_msg())

    def _announce_mode(self) -> None:
        """ArduCopter sends a HEARTBEAT as soon as its mode changes (its recordings show the new mode a few
        milliseconds after the COMMAND_ACK), not only at its 1 Hz rate."""
        if not self.replaying and self.mode != self._announced_mode:
            self._send_heartbeat()

    async def _telemetry(self) -> None:
        ticker = Ticker(self.clock, PHYSICS_HZ)
        while True:
            t = self.t
            if not self.replaying and t >= self._drop_ownship_until:
                for name, hz in list(self.stream_hz.items()):
                    if name == "ADSB_VEHICLE" or hz <= 0:
                        continue
                    due = self._next_stream.get(name, t)
                    if t >= due - 1e-9:
                        msg = self._build(name)
                        if msg is not None:
                            self._send(msg)
                        self._next_stream[name] = max(due + 1.0 / hz, t)
            self._traffic(t)
            await ticker.wait()

    def _traffic(self, t: float) -> None:
        """The scripted intruders' reports due now, as ADSB_VEHICLE."""
        if "ADSB_VEHICLE" not in self.stream_hz:
            return  # quiet until asked, as ArduPilot on a companion port
        D = dialect
        flags = D.ADSB_FLAGS_VALID_COORDS | D.ADSB_FLAGS_VALID_ALTITUDE | D.ADSB_FLAGS_VALID_HEADING | \
            D.ADSB_FLAGS_VALID_VELOCITY | D.ADSB_FLAGS_VALID_CALLSIGN | D.ADSB_FLAGS_VALID_SQUAWK
        for r in self.traffic.reports(t, self.home):
            spec = r.spec
            self._send(self.codec.mav.adsb_vehicle_encode(
                spec.icao, int(r.lat_deg * 1e7), int(r.lon_deg * 1e7), D.ADSB_ALTITUDE_TYPE_GEOMETRIC,
                int(r.alt_msl_m * 1000), int(r.heading_deg * 100) % 36000, int(r.ground_speed_mps * 100),
                int(r.climb_mps * 100), spec.callsign.encode()[:8], spec.emitter_type, int(round(spec.latency_s)),
                flags, 1200))
        for other, icao in self.peers:  # other drones: their true state, once a second
            if t < self._next_peer_report.get(icao, -math.inf):
                continue
            self._next_peer_report[icao] = t + 1.0
            st = other.loop.state
            lat, lon, alt = geo.from_ned(other.home, *st.pos)
            heading = math.degrees(math.atan2(st.vel[1], st.vel[0])) % 360.0
            self._send(self.codec.mav.adsb_vehicle_encode(
                icao, int(float(lat) * 1e7), int(float(lon) * 1e7), D.ADSB_ALTITUDE_TYPE_GEOMETRIC,
                int(float(alt) * 1000), int(heading * 100) % 36000, int(float(np.hypot(st.vel[0], st.vel[1])) * 100),
                int(-st.vel[2] * 100), f"UAV{icao & 0xFFFF:04X}".encode(), D.ADSB_EMITTER_TYPE_UAV, 0, flags, 1200))

    # -- lifecycle ------------------------------------------------------------------------------------------
    async def run(self) -> None:
        try:
            async with asyncio.TaskGroup() as tg:
                self.tasks = {name: tg.create_task(fn(), name=f"fake-vehicle:{name}") for name, fn in (
                    ("link", self.endpoint.run), ("physics", self._physics), ("heartbeat", self._heartbeat),
                    ("telemetry", self._telemetry))}
                if self.replaying:
                    self.tasks["replay"] = tg.create_task(self._replay(), name="fake-vehicle:replay")
        finally:
            if self._recorder is not None:
                with contextlib.suppress(OSError):
                    self._recorder.close()
