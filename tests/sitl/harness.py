"""A real ArduCopter SITL for the test suite: the process, a ground station on SERIAL0, an ADS-B injector on
SERIAL2, and the service under test (``daa-service run``, a separate process) on SERIAL1, the companion port.

Everything here is timed on the SITL's own clock (``time_boot_ms`` as the ground station receives it), never on
the wall clock: the SITL runs K× real time and slows down when the machine is busy. Checks are made on what the
SITL reports (its position stream, its heartbeats, what it forwards), not on the service's view.

pymavlink is used directly: this is a ground station and an ADS-B receiver, not the service.
"""

from __future__ import annotations

import math
import os
import select
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402

from daa_service import geo  # noqa: E402

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[1]
PARAMS = HERE / "params"  # copter.parm (ArduPilot's SITL defaults) and ours, in that order

MODES = {"STABILIZE": 0, "ALT_HOLD": 2, "AUTO": 3, "GUIDED": 4, "LOITER": 5, "RTL": 6, "LAND": 9, "BRAKE": 17,
         "AVOID_ADSB": 19}
MODE_NAMES = {v: k for k, v in MODES.items()}
GCS_SYSID = 255
ADSB_SYSID = 42  # the injector: an ADS-B receiver on SERIAL2


def binary() -> Path | None:
    """The ArduCopter SITL binary: ``$DAA_SITL_ARDUCOPTER``, else ``shared/sitl/arducopter`` beside the project
    (or beside a folder above it), else None."""
    env = os.environ.get("DAA_SITL_ARDUCOPTER")
    if env:
        return Path(env) if Path(env).is_file() else None
    return next((p / "shared" / "sitl" / "arducopter" for p in ROOT.parents
                 if (p / "shared" / "sitl" / "arducopter").is_file()), None)


def speedup() -> float:
    return float(os.environ.get("DAA_SITL_SPEEDUP", "10"))


class SitlError(AssertionError):
    pass


def _ned(home: geo.Anchor, lat: float, lon: float) -> tuple[float, float]:
    """North/east of a point from home, on its tangent plane (the project's geodesy)."""
    n, e, _ = geo.to_ned(home, lat, lon, home.alt_m)
    return float(n), float(e)


def _latlon(home: geo.Anchor, n: float, e: float) -> tuple[float, float]:
    lat, lon, _ = geo.from_ned(home, n, e, 0.0)
    return float(lat), float(lon)


# -- the process ---------------------------------------------------------------------------------------------
class Sitl:
    """One ArduCopter SITL process (quad "+"), instance N: SERIAL0 tcp 5760+10N, SERIAL1 +2, SERIAL2 +3."""

    HOME = (51.5, -0.1, 50.0, 0.0)

    def __init__(self, exe: Path, instance: int, speedup_k: float, extra_params: dict[str, float] | None = None):
        self.exe, self.instance, self.speedup = exe, instance, speedup_k
        self.dir = Path(tempfile.mkdtemp(prefix=f"daa-sitl-{instance}-"))
        self.extra_params = extra_params or {}
        self.proc: subprocess.Popen | None = None

    @property
    def gcs_port(self) -> int:
        return 5760 + 10 * self.instance

    @property
    def companion_port(self) -> int:
        return self.gcs_port + 2

    @property
    def adsb_port(self) -> int:
        return self.gcs_port + 3

    def start(self) -> None:
        extra = self.dir / "extra.parm"
        extra.write_text("".join(f"{k} {v}\n" for k, v in self.extra_params.items()))
        defaults = ",".join(str(p) for p in (PARAMS / "copter.parm", PARAMS / "daa-sitl.parm", extra))
        home = ",".join(str(x) for x in self.HOME)
        self.log = open(self.dir / "sitl.log", "wb")
        self.proc = subprocess.Popen(
            [str(self.exe), f"-I{self.instance}", "--model", "+", "--speedup", str(self.speedup),
             "--defaults", defaults, "--home", home, "-w"],
            cwd=self.dir, stdout=self.log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL)
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline:
            if self.proc.poll() is not None:
                raise SitlError(f"SITL exited with {self.proc.returncode}: {self.tail()}")
            try:
                socket.create_connection(("127.0.0.1", self.gcs_port), timeout=0.2).close()
                return
            except OSError:
                time.sleep(0.1)
        raise SitlError(f"SITL did not open tcp {self.gcs_port}: {self.tail()}")

    def tail(self) -> str:
        try:
            return (self.dir / "sitl.log").read_text(errors="replace")[-2000:]
        except OSError:
            return ""

    def stop(self) -> None:
        if self.proc and self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(5)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        if getattr(self, "log", None):
            self.log.close()
        if os.environ.get("DAA_SITL_KEEP"):
            print(f"SITL logs kept in {self.dir}", file=sys.stderr)
        else:
            shutil.rmtree(self.dir, ignore_errors=True)


# -- the ground station --------------------------------------------------------------------------------------
@dataclass(slots=True)
class Sample:
    t_s: float  # SITL time
    n_m: float
    e_m: float
    alt_rel_m: float
    vn_mps: float
    ve_mps: float
    vd_mps: float


@dataclass(slots=True)
class Record:
    """What the ground station saw, on the SITL's clock."""

    track: list[Sample] = field(default_factory=list)
    modes: list[tuple[float, str]] = field(default_factory=list)  # each change, as the heartbeats show it
    collisions: list[tuple[float, int, int]] = field(default_factory=list)  # (t, threat id, action)
    texts: list[tuple[float, str]] = field(default_factory=list)
    mission_current: list[tuple[float, int]] = field(default_factory=list)


class Mav:
    """A pymavlink TCP client with a reader thread; ``send`` from any thread; ``reconnect`` after a reboot."""

    def __init__(self, port: int, sysid: int, compid: int) -> None:
        self.port, self.sysid, self.compid = port, sysid, compid
        self._lock = threading.Lock()
        self.handlers = []
        self._connect()

    def _connect(self, wall_s: float = 20.0) -> None:
        deadline = time.monotonic() + wall_s
        while True:
            try:
                conn = mavutil.mavlink_connection(f"tcp:127.0.0.1:{self.port}", source_system=self.sysid,
                                                  source_component=self.compid, autoreconnect=False)
                break
            except OSError:
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.2)
        with self._lock:
            self.conn, self.mav = conn, conn.mav
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._read, args=(conn, self._stop), daemon=True,
                                        name=f"mav:{self.port}")
        self._thread.start()

    def send(self, name: str, *args) -> None:
        with self._lock:
            getattr(self.mav, name + "_send")(*args)

    def _read(self, conn, stop: threading.Event) -> None:
        """Until stopped or the peer closes (pymavlink's TCP reader without autoreconnect would spin on it)."""
        sock = conn.port
        while not stop.is_set():
            try:
                if not select.select([sock], [], [], 0.2)[0]:
                    continue
                if sock.recv(1, socket.MSG_PEEK) == b"":
                    return
                while (msg := conn.recv_match(blocking=False)) is not None:
                    if msg.get_type() != "BAD_DATA":
                        for h in self.handlers:
                            h(msg)
            except (OSError, ConnectionError, ValueError):
                return

    def reconnect(self) -> None:
        self.close()
        self._connect()

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2)
        self.conn.close()


class GroundStation:
    """SERIAL0: heartbeats, the streams it records, commands, mission upload, waits on SITL time."""

    def __init__(self, sitl: Sitl) -> None:
        self.sitl = sitl
        self.home = geo.Anchor(*Sitl.HOME[:3])
        self.rec = Record()
        self.t_s = 0.0  # the SITL's clock, from the last time_boot_ms seen (continued across a reboot)
        self._epoch = 0.0
        self.first_boot_s: float | None = None  # the first time_boot_ms on this connection
        self.mode = ""
        self.armed = False
        self.ekf_flags = 0
        self.gps_fix = 0
        self.mission_seq = -1
        self.acks: deque = deque(maxlen=50)
        self.mission_requests: deque = deque(maxlen=50)
        self.params: dict[str, float] = {}
        self.mission: list = []
        self.throttle_mid = False
        self._cv = threading.Condition()
        self.link = Mav(sitl.gcs_port, GCS_SYSID, 190)
        self.link.handlers.append(self._on)
        self._hb = threading.Thread(target=self._heartbeats, daemon=True, name="gcs-heartbeat")
        self._hb_stop = threading.Event()
        self._hb.start()
        self._hello()

    def _hello(self) -> None:
        self.wait(lambda: self.mode != "", 30, "a heartbeat", wall=True)
        for msg_id, hz in ((33, 10), (24, 2), (193, 2), (42, 2)):  # GLOBAL_POSITION_INT, GPS_RAW, EKF, MISSION_CURRENT
            self.command(511, msg_id, 1e6 / hz, ack=False)

    def reboot(self, others: tuple["Mav", ...] = ()) -> float:
        """Reboot the (disarmed) autopilot: MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN. SITL re-executes itself, its TCP
        ports close and reopen; the ground station (and ``others``) reconnect. Returns the SITL time it began."""
        t = self.t_s
        self.command(246, 1, ack=False)
        self.wait(lambda: not self.link._thread.is_alive(), 20, "the link to drop on the reboot", wall=True)
        with self._cv:
            self._epoch, self.mode, self.ekf_flags, self.gps_fix = self.t_s, "", 0, 0
            self.first_boot_s = None
        self.link.reconnect()
        for other in others:
            other.reconnect()
        self._hello()
        self.wait(lambda: self.first_boot_s is not None, 30, "the rebooted clock", wall=True)
        return t

    # -- receiving -------------------------------------------------------------------------------------------
    def _on(self, msg) -> None:
        kind = msg.get_type()
        if msg.get_srcSystem() != 1:
            return
        with self._cv:
            if hasattr(msg, "time_boot_ms"):
                if self.first_boot_s is None:
                    self.first_boot_s = msg.time_boot_ms / 1000.0
                self.t_s = max(self.t_s, self._epoch + msg.time_boot_ms / 1000.0)
            if kind == "HEARTBEAT" and msg.get_srcComponent() == 1:
                mode = MODE_NAMES.get(msg.custom_mode, str(msg.custom_mode))
                if mode != self.mode:
                    self.rec.modes.append((self.t_s, mode))
                self.mode = mode
                self.armed = bool(msg.base_mode & 128)
            elif kind == "GLOBAL_POSITION_INT" and msg.lat != 0:
                n, e = _ned(self.home, msg.lat * 1e-7, msg.lon * 1e-7)
                self.rec.track.append(Sample(self._epoch + msg.time_boot_ms / 1000.0, n, e, msg.relative_alt / 1000.0,
                                             msg.vx / 100.0, msg.vy / 100.0, msg.vz / 100.0))
            elif kind == "EKF_STATUS_REPORT":
                self.ekf_flags = msg.flags
            elif kind == "GPS_RAW_INT":
                self.gps_fix = msg.fix_type
            elif kind == "COMMAND_ACK":
                self.acks.append((msg.command, msg.result))
            elif kind in ("MISSION_REQUEST_INT", "MISSION_REQUEST"):
                self.mission_requests.append(msg.seq)
            elif kind == "MISSION_ACK":
                self.acks.append(("MISSION_ACK", msg.type))
            elif kind == "MISSION_CURRENT":
                if msg.seq != self.mission_seq:
                    self.rec.mission_current.append((self.t_s, msg.seq))
                self.mission_seq = msg.seq
            elif kind == "COLLISION":
                self.rec.collisions.append((self.t_s, msg.id, msg.action))
            elif kind == "STATUSTEXT":
                self.rec.texts.append((self.t_s, msg.text))
            elif kind == "PARAM_VALUE":
                self.params[msg.param_id] = msg.param_value
            self._cv.notify_all()

    def _heartbeats(self) -> None:
        """A heartbeat about every second of SITL time, and once airborne the pilot's throttle stick held at mid:
        in LOITER the stick commands the climb rate, and SITL's own RC input leaves it at the bottom (arming
        needs it there; in the air it is a descent to the ground). Refreshed well within RC_OVERRIDE_TIME (3 s)."""
        n = 0
        while not self._hb_stop.wait(0.2 / self.sitl.speedup):
            try:
                if n % 5 == 0:
                    self.link.send("heartbeat", 6, 8, 0, 0, 0)  # MAV_TYPE_GCS, MAV_AUTOPILOT_INVALID
                if self.throttle_mid:
                    self.link.send("rc_channels_override", 1, 1, 0, 0, 1500, 0, 0, 0, 0, 0)  # 0: not overridden
            except OSError:
                return
            n += 1

    # -- waiting on SITL time ---------------------------------------------------------------------------------
    def wait(self, cond, timeout_s: float, what: str, wall: bool = False) -> None:
        """Until ``cond()`` holds, failing after ``timeout_s`` of SITL time (or wall time, before the clock runs)."""
        with self._cv:
            start = time.monotonic() if wall else self.t_s
            limit = time.monotonic() + max(60.0, 4 * timeout_s / self.sitl.speedup)  # a stalled SITL
            while not cond():
                now = time.monotonic() if wall else self.t_s
                if now - start > timeout_s or time.monotonic() > limit:
                    raise SitlError(f"SITL: no {what} within {timeout_s:.0f} s (mode {self.mode}, "
                                    f"armed {self.armed}, t {self.t_s:.1f} s; last texts "
                                    f"{[t for _, t in self.rec.texts[-5:]]})")
                self._cv.wait(0.2)

    def sleep(self, seconds: float) -> None:
        t_end = self.t_s + seconds
        self.wait(lambda: self.t_s >= t_end, seconds + 5, f"{seconds} s of simulated time")

    # -- commands ---------------------------------------------------------------------------------------------
    def command(self, cmd: int, *params: float, ack: bool = True) -> None:
        p = list(params) + [0.0] * (7 - len(params))
        self.acks.clear()
        self.link.send("command_long", 1, 1, cmd, 0, *p)
        if ack:
            self.wait(lambda: any(a[0] == cmd for a in self.acks), 10, f"ack of command {cmd}")
            result = next(a[1] for a in self.acks if a[0] == cmd)
            if result != 0:
                raise SitlError(f"command {cmd} refused (result {result}); last texts {self.rec.texts[-5:]}")

    def set_mode(self, mode: str) -> None:
        self.command(176, 1, MODES[mode])  # MAV_CMD_DO_SET_MODE, custom mode
        self.wait(lambda: self.mode == mode, 10, f"mode {mode}")

    def set_param(self, name: str, value: float) -> None:
        self.link.send("param_set", 1, 1, name.encode(), value, 9)
        self.wait(lambda: abs(self.params.get(name, math.nan) - value) < 1e-3, 10, f"param {name}")

    def ready_to_arm(self) -> bool:
        return self.gps_fix >= 3 and self.ekf_flags & 0x18 == 0x18  # horizontal position, relative and absolute

    def take_off(self, alt_m: float) -> None:
        """Wait for the EKF, arm in GUIDED, climb to ``alt_m``."""
        self.wait(self.ready_to_arm, 120, "EKF position and GPS fix")
        self.set_mode("GUIDED")
        for _ in range(30):  # pre-arm checks pass a few seconds after the EKF is happy
            try:
                self.command(400, 1)  # MAV_CMD_COMPONENT_ARM_DISARM
                break
            except SitlError:
                self.sleep(2.0)
        self.wait(lambda: self.armed, 10, "arming")
        self.command(22, 0, 0, 0, 0, 0, 0, alt_m)  # MAV_CMD_NAV_TAKEOFF
        self.throttle_mid = True
        self.wait(lambda: self.rec.track and self.rec.track[-1].alt_rel_m > alt_m - 1.5, 120, f"take-off to {alt_m} m")

    def upload_mission(self, waypoints: list[tuple[float, float, float]], speed_mps: float | None = None) -> None:
        """Waypoints as (north_m, east_m, alt_rel_m) from home; item 0 is home; with ``speed_mps`` item 1 sets
        the speed (else WPNAV_SPEED, 10 m/s)."""
        items = [(0.0, 0.0, 0.0)] + ([None] if speed_mps else []) + list(waypoints)
        self.mission = items
        self.acks.clear()
        self.mission_requests.clear()
        self.link.send("mission_count", 1, 1, len(items), 0)
        sent = set()
        while len(sent) < len(items) or not any(a[0] == "MISSION_ACK" for a in self.acks):
            self.wait(lambda: self.mission_requests or any(a[0] == "MISSION_ACK" for a in self.acks), 10,
                      "mission request")
            while self.mission_requests:
                seq = self.mission_requests.popleft()
                if items[seq] is None:  # MAV_CMD_DO_CHANGE_SPEED: ground speed
                    self.link.send("mission_item_int", 1, 1, seq, 2, 178, 0, 1, 1, speed_mps, -1, 0, 0, 0, 0, 0)
                    sent.add(seq)
                    continue
                n, e, alt = items[seq]
                lat, lon = _latlon(self.home, n, e)
                frame = 0 if seq == 0 else 3  # MAV_FRAME_GLOBAL (home), GLOBAL_RELATIVE_ALT
                self.link.send("mission_item_int", 1, 1, seq, frame, 16, 0, 1, 0, 0, 0, 0,
                               int(lat * 1e7), int(lon * 1e7), alt, 0)
                sent.add(seq)
        result = next(a[1] for a in self.acks if a[0] == "MISSION_ACK")
        if result != 0:
            raise SitlError(f"mission refused: MISSION_ACK {result}")

    def steady(self, seconds: float = 3.0) -> bool:
        """Cruising level on a straight line for ``seconds``: speed above 9 m/s, its course within 2° and no climb
        or descent, so that an encounter placed on that line is the one scripted (an accelerating, turning or
        climbing vehicle — back to the mission's altitude after a descent — misplaces it)."""
        with self._cv:
            recent = [s for s in self.rec.track[-int(20 * seconds):] if s.t_s >= self.t_s - seconds]
        if not recent or recent[0].t_s > self.t_s - seconds + 0.5:
            return False
        speeds = [math.hypot(s.vn_mps, s.ve_mps) for s in recent]
        courses = np.unwrap([math.atan2(s.ve_mps, s.vn_mps) for s in recent])
        return min(speeds) > 9.0 and float(np.ptp(courses)) < math.radians(2.0) and \
            max(abs(s.vd_mps) for s in recent) < 0.5

    def now_state(self) -> Sample:
        with self._cv:
            return self.rec.track[-1]

    def close(self) -> None:
        self._hb_stop.set()
        self.link.close()


# -- ADS-B traffic ---------------------------------------------------------------------------------------------
@dataclass(frozen=True, slots=True)
class Intruder:
    """A scripted intruder met on the ownship's current line: closest approach ``t_cpa_s`` after it is placed, at
    ``miss_m`` (to the right of the relative track when positive) and ``dz_m`` above, with course relative to the
    ownship's, optionally climbing (m/s, positive up) from the start."""

    icao: int
    speed_mps: float
    relative_course_deg: float
    t_cpa_s: float
    miss_m: float = 0.0
    dz_m: float = 0.0
    climb_mps: float = 0.0
    callsign: str = "INTRUDR"
    emitter_type: int = 1  # light aircraft


@dataclass(slots=True)
class Flown:
    spec: Intruder
    t0_s: float
    start: np.ndarray  # NED (down) from home at t0
    vel: np.ndarray

    def at(self, t_s: float) -> np.ndarray:
        return self.start + self.vel * (t_s - self.t0_s)


def place(spec: Intruder, t0_s: float, own: Sample) -> Flown:
    """Where the intruder starts so that it meets the ownship's straight-line flight as ``spec`` says."""
    own_p = np.array([own.n_m, own.e_m, -own.alt_rel_m])
    own_v = np.array([own.vn_mps, own.ve_mps, 0.0])
    course = math.atan2(own_v[1], own_v[0]) + math.radians(spec.relative_course_deg)
    vel = np.array([spec.speed_mps * math.cos(course), spec.speed_mps * math.sin(course), -spec.climb_mps])
    rel = vel - own_v
    perp = np.array([-rel[1], rel[0], 0.0])
    perp /= np.linalg.norm(perp)
    at_cpa = own_p + own_v * spec.t_cpa_s + perp * spec.miss_m + np.array([0.0, 0.0, -spec.dz_m])
    return Flown(spec, t0_s, at_cpa - vel * spec.t_cpa_s, vel)


class TrafficPlayer:
    """Plays intruders as ADSB_VEHICLE at ``rate_hz`` of the simulator's time through ``send(name, *args)``
    (pymavlink's ``<name>_send`` arguments); ``gcs`` gives the time, the ownship and home (its ``home`` anchor,
    ``home_alt_m`` above mean sea level); ``speedup`` only paces the polling."""

    def __init__(self, gcs, send, speedup: float, home_alt_m: float, rate_hz: float = 2.0) -> None:
        self.gcs, self.rate_hz, self._send = gcs, rate_hz, send
        self._speedup, self._home_alt_m = max(speedup, 1.0), home_alt_m
        self.flying: list[Flown] = []
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True, name="adsb-injector")
        self._thread.start()

    def add(self, spec: Intruder) -> Flown:
        flown = place(spec, self.gcs.t_s, self.gcs.now_state())
        with self._lock:
            self.flying.append(flown)
        return flown

    def clear(self) -> None:
        with self._lock:
            self.flying.clear()

    def _run(self) -> None:
        next_t = 0.0
        while not self._stop.is_set():
            t = self.gcs.t_s
            if t < next_t:
                time.sleep(0.1 / self.rate_hz / self._speedup)
                continue
            next_t = t + 1.0 / self.rate_hz
            with self._lock:
                flying = list(self.flying)
            for f in flying:
                p = f.at(t)
                lat, lon = _latlon(self.gcs.home, p[0], p[1])
                heading = math.degrees(math.atan2(f.vel[1], f.vel[0])) % 360
                flags = 0x1 | 0x2 | 0x4 | 0x8 | 0x10  # coords, altitude, heading, velocity, callsign
                try:
                    self._send("adsb_vehicle", f.spec.icao, int(lat * 1e7), int(lon * 1e7), 1,
                               int((self._home_alt_m - p[2]) * 1000), int(heading * 100),
                               int(np.hypot(f.vel[0], f.vel[1]) * 100), int(-f.vel[2] * 100),
                               f.spec.callsign.encode(), f.spec.emitter_type, 0, flags, 1200)
                except OSError:
                    pass  # the receiver's link is down for a moment: the next report goes out on time

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2)


class Injector(TrafficPlayer):
    """SERIAL2: the intruders from an ADS-B receiver's system id."""

    def __init__(self, sitl: Sitl, gcs: GroundStation, rate_hz: float = 2.0) -> None:
        self.link = Mav(sitl.adsb_port, ADSB_SYSID, 156)  # MAV_COMP_ID_ADSB
        super().__init__(gcs, self.link.send, sitl.speedup, Sitl.HOME[2], rate_hz)

    def close(self) -> None:
        super().close()
        self.link.close()


# -- the companion link, tapped --------------------------------------------------------------------------------
class Tap:
    """A TCP relay between the service and the SITL's companion port: it parses every frame the service sends
    (stamped with the SITL's clock) and can cut the link (both sockets closed, new connections refused)."""

    def __init__(self, upstream_port: int, gcs: GroundStation) -> None:
        self.upstream_port, self.gcs = upstream_port, gcs
        self.sent: list[tuple[float, object]] = []  # (SITL t, message) from the service
        self.received: list[tuple[float, str]] = []  # (SITL t, message type) from the SITL to the service
        self._server = socket.create_server(("127.0.0.1", 0))
        self.port = self._server.getsockname()[1]
        self._open = threading.Event()
        self._open.set()
        self._socks: list[socket.socket] = []
        self._lock = threading.Lock()
        self.connections = 0
        threading.Thread(target=self._accept, daemon=True, name="tap-accept").start()

    def _accept(self) -> None:
        while True:
            try:
                client, _ = self._server.accept()
            except OSError:
                return
            if not self._open.is_set():
                client.close()
                continue
            try:
                upstream = socket.create_connection(("127.0.0.1", self.upstream_port), timeout=5)
            except OSError:
                client.close()
                continue
            with self._lock:
                self._socks += [client, upstream]
                self.connections += 1
            threading.Thread(target=self._pump, args=(client, upstream, self._parser(), self.sent, False),
                             daemon=True).start()
            threading.Thread(target=self._pump, args=(upstream, client, self._parser(), self.received, True),
                             daemon=True).start()

    @staticmethod
    def _parser():
        parser = mavutil.mavlink.MAVLink(None)
        parser.robust_parsing = True
        return parser

    def _pump(self, src: socket.socket, dst: socket.socket, parser, into: list, kinds_only: bool) -> None:
        try:
            while data := src.recv(65536):
                for msg in parser.parse_buffer(data) or []:
                    into.append((self.gcs.t_s, msg.get_type() if kinds_only else msg))
                dst.sendall(data)
        except OSError:
            pass
        for s in (src, dst):
            try:
                s.shutdown(socket.SHUT_RDWR)
            except OSError:
                pass
            s.close()

    def cut(self) -> None:
        self._open.clear()
        with self._lock:
            for s in self._socks:
                try:
                    s.shutdown(socket.SHUT_RDWR)
                except OSError:
                    pass
            self._socks.clear()

    def restore(self) -> None:
        self._open.set()

    def rate_hz(self, kind: str, t0_s: float, t1_s: float) -> float:
        """How often the SITL sent ``kind`` to the service in [t0, t1) of its time."""
        return sum(1 for t, k in list(self.received) if k == kind and t0_s <= t < t1_s) / (t1_s - t0_s)

    def of_type(self, kind: str, after_s: float = -math.inf) -> list[tuple[float, object]]:
        return [(t, m) for t, m in list(self.sent) if t >= after_s and m.get_type() == kind]

    def close(self) -> None:
        self.cut()
        self._server.close()


# -- the service under test ----------------------------------------------------------------------------------
class ServiceProcess:
    """``daa-service run`` on SERIAL1 with a config file, its log kept for the checks."""

    def __init__(self, sitl: Sitl, config_text: str) -> None:
        self.path = sitl.dir / "service.toml"
        self.path.write_text(config_text)
        self.log_path = sitl.dir / "service.log"
        self._log = open(self.log_path, "wb")
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        self.proc = subprocess.Popen([sys.executable, "-m", "daa_service", "run", "--config", str(self.path)],
                                     stdout=self._log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, env=env,
                                     cwd=ROOT)

    def log(self) -> str:
        return self.log_path.read_text(errors="replace")

    def lines(self, marker: str) -> list[str]:
        return [line for line in self.log().splitlines() if marker in line]

    def stop(self) -> int:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(15)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        self._log.close()
        return self.proc.returncode


# -- an encounter, judged from the SITL's own stream ------------------------------------------------------------
NMAC_H_M, NMAC_V_M = 152.4, 30.48  # 500 ft, 100 ft
WC_H_M, WC_V_M = 609.6, 76.2  # small-UAS well clear: 2000 ft, 250 ft


@dataclass(frozen=True, slots=True)
class Approach:
    callsign: str
    min_horizontal_m: float
    vertical_at_min_m: float
    min_slant_m: float
    nmac: bool
    lowc: bool


@dataclass(slots=True)
class Outcome:
    name: str
    approaches: list[Approach]
    modes: list[tuple[float, str]]  # the changes within the encounter, on the SITL clock
    takeovers: int
    handbacks: int
    item_at_start: int
    item_at_end: int
    heading_error_at_end_deg: float  # the ownship's course against the bearing to its current waypoint
    collisions: int  # COLLISION messages seen on the ground station's port
    setpoints_after_handback: int
    final_mode: str
    t0_s: float
    t_end_s: float
    max_offset_m: float  # the farthest the ownship went from its line at the start
    closing_mps: float = math.nan  # how fast it closed on its waypoint over the last 10 s (3D)

    def first(self, mode: str) -> float | None:
        return next((t - self.t0_s for t, m in self.modes if m == mode), None)

    def row(self) -> str:
        a = min(self.approaches, key=lambda x: x.min_horizontal_m)
        to = self.first("GUIDED")
        return (f"| {self.name} | {a.min_horizontal_m:.0f} | {a.vertical_at_min_m:.0f} | "
                f"{sum(x.nmac for x in self.approaches)} | {sum(x.lowc for x in self.approaches)} | "
                f"{'-' if to is None else f'{to:.1f}'} | {self.takeovers} | {self.handbacks} | "
                f"{self.max_offset_m:.0f} | {self.collisions} | {' → '.join(m for _, m in self.modes)} |")


ROW_HEADER = ("| encounter | min horizontal m | vertical there m | NMAC | LoWC | take-over s | take-overs | "
              "hand-backs | max offset m | COLLISION msgs | modes |\n|---|---|---|---|---|---|---|---|---|---|---|")


def approaches(track: list[Sample], flown: list[Flown]) -> list[Approach]:
    out = []
    t = np.array([s.t_s for s in track])
    own = np.array([[s.n_m, s.e_m, -s.alt_rel_m] for s in track])
    for f in flown:
        d = np.array([f.at(ti) for ti in t]) - own
        h = np.hypot(d[:, 0], d[:, 1])
        v = np.abs(d[:, 2])
        i = int(np.argmin(h))
        out.append(Approach(f.spec.callsign, float(h[i]), float(v[i]), float(np.min(np.linalg.norm(d, axis=1))),
                            bool(np.any((h < NMAC_H_M) & (v < NMAC_V_M))), bool(np.any((h < WC_H_M) & (v < WC_V_M)))))
    return out


def fly_encounter(gcs: GroundStation, injector: Injector, tap: Tap, name: str, intruders: list[Intruder],
                  after_s: float = 30.0, timeout_s: float = 300.0, during=None) -> Outcome:
    """From steady AUTO flight, play ``intruders`` and wait until they are past and the mission flies again.
    ``during(t_past_s)``, if given, runs once the intruders are placed (a fault injected mid-encounter)."""
    gcs.wait(lambda: gcs.mode == "AUTO" and gcs.steady(), 180, "steady AUTO flight")
    t0 = gcs.t_s
    start = gcs.now_state()
    n_modes, n_coll = len(gcs.rec.modes), len(gcs.rec.collisions)
    item0 = gcs.mission_seq
    flown = [injector.add(s) for s in intruders]
    t_past = t0 + max(s.t_cpa_s for s in intruders) + 10.0
    if during is not None:
        during(t_past)

    def done() -> bool:
        if gcs.t_s < t_past or gcs.mode != "AUTO":
            return False
        back = [t for t, m in gcs.rec.modes[n_modes:] if m == "AUTO"]
        return gcs.t_s - max(back, default=t_past) >= after_s or gcs.t_s > t_past + after_s
    gcs.wait(done, timeout_s, f"end of encounter {name}")
    injector.clear()
    t_end = gcs.t_s
    with gcs._cv:
        track = [s for s in gcs.rec.track if t0 <= s.t_s <= t_end]
        modes = list(gcs.rec.modes[n_modes:])
        collisions = len(gcs.rec.collisions) - n_coll
        item_end = gcs.mission_seq
    takeovers = sum(1 for _, m in modes if m == "GUIDED")
    handbacks = sum(1 for i, (_, m) in enumerate(modes) if m == "AUTO" and i > 0 and modes[i - 1][1] == "GUIDED")
    t_back = max((t for t, m in modes if m == "AUTO"), default=math.inf)
    # a setpoint in flight while the mode changes is not one "after": half a second of grace
    after = len(tap.of_type("SET_POSITION_TARGET_LOCAL_NED", t_back + 0.5))
    last = track[-1]
    wn, we, walt = gcs.mission[item_end] if 0 <= item_end < len(gcs.mission) and gcs.mission[item_end] \
        else (0, 0, 0)
    bearing = math.degrees(math.atan2(we - last.e_m, wn - last.n_m))
    course = math.degrees(math.atan2(last.ve_mps, last.vn_mps))
    heading_error = abs((course - bearing + 180.0) % 360.0 - 180.0)
    # how fast it closes on that waypoint over the last 10 s (3D: climbing back to it counts)
    before = next((s for s in reversed(track) if s.t_s <= last.t_s - 10.0), track[0])

    def to_wp(s) -> float:
        return math.dist((s.n_m, s.e_m, s.alt_rel_m), (wn, we, walt))
    closing = (to_wp(before) - to_wp(last)) / max(last.t_s - before.t_s, 1e-9)
    # the start's line: its position and course
    u = np.array([start.vn_mps, start.ve_mps]) / max(math.hypot(start.vn_mps, start.ve_mps), 1e-9)
    rel = np.array([[s.n_m - start.n_m, s.e_m - start.e_m] for s in track])
    offset = float(np.max(np.abs(rel[:, 0] * u[1] - rel[:, 1] * u[0]))) if len(rel) else 0.0
    return Outcome(name, approaches(track, flown), modes, takeovers, handbacks, item0, item_end, heading_error,
                   collisions, after, gcs.mode, t0, t_end, offset, closing)


def toml(tables: dict[str, dict]) -> str:
    """A config of tables of scalars and lists as TOML (enough for a service config)."""
    def value(v) -> str:
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, str):
            return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
        if isinstance(v, (list, tuple)):
            return "[" + ", ".join(value(x) for x in v) + "]"
        return repr(v)
    return "".join(f"[{name}]\n" + "".join(f"{k} = {value(v)}\n" for k, v in body.items()) + "\n"
                   for name, body in tables.items())
