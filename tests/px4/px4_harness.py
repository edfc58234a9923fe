"""A real PX4 SITL for the test suite (SIH quadcopter, no Gazebo): the process, a ground station on PX4's GCS link,
and the service under test (``daa-service run``, a separate process, ``autopilot_kind = "px4"``: MAVSDK) on the
onboard/API link. Traffic is a scripted ADS-B receiver on the service's own ``adsb`` link (UDP), since PX4 SIH
has no transponder to inject into.

Timed on PX4's own clock (``time_boot_ms`` as the ground station receives it); checks are made on what PX4
reports on the GCS link (position, heartbeats), not on the service's view. pymavlink directly: this is the world.
"""

from __future__ import annotations

import math
import os
import shutil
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
GCS_SYSID = 255
ADSB_SYSID = 42
HOME = (47.397742, 8.545594, 488.0)  # PX4's default SITL home


def distribution() -> Path | None:
    """The PX4 SITL: ``$DAA_PX4_SITL`` (the folder holding bin/px4 and etc/), else ``shared/px4`` beside the
    project (or beside a folder above it), else None."""
    env = os.environ.get("DAA_PX4_SITL")
    if env:
        return Path(env) if (Path(env) / "bin" / "px4").is_file() else None
    return next((p / "shared" / "px4" for p in ROOT.parents if (p / "shared" / "px4" / "bin" / "px4").is_file()),
                None)


class Px4Error(AssertionError):
    pass


def mode_name(custom_mode: int) -> str:
    from daa_service.link.mav import dialect, mode_name as name

    return name(custom_mode, dialect.MAV_AUTOPILOT_PX4)


class Px4:
    """One PX4 SITL process, instance N (MAVLink system N+1): the onboard link sends to 127.0.0.1:14540+N, the
    GCS link to our ``gcs_port`` and listens on 18570+N."""

    def __init__(self, dist: Path, instance: int, speed_factor: float = 1.0) -> None:
        self.dist, self.instance, self.speed = dist, instance, speed_factor
        self.dir = Path(tempfile.mkdtemp(prefix=f"daa-px4-{instance}-"))
        self.proc: subprocess.Popen | None = None

    sysid = property(lambda self: self.instance + 1)
    onboard_port = property(lambda self: 14540 + self.instance)
    gcs_port = property(lambda self: 18590 + self.instance)

    def _tree(self) -> Path:
        """A runnable copy: the binary's module aliases as links to it (a copied distribution may hold them as
        plain files naming "px4"), its start-up scripts writable, the GCS link sent to our port."""
        bin_dir = self.dir / "bin"
        bin_dir.mkdir()
        for f in (self.dist / "bin").iterdir():
            if f.name == "px4":
                (bin_dir / "px4").symlink_to(f.resolve())
            elif f.is_symlink() or f.read_bytes()[:4].strip() == b"px4":
                (bin_dir / f.name).symlink_to("px4")
            else:
                shutil.copy(f, bin_dir / f.name)
                (bin_dir / f.name).chmod(0o755)
        etc = self.dir / "etc"
        shutil.copytree(self.dist / "etc", etc)
        for p in etc.rglob("*"):
            p.chmod(0o755 if p.is_dir() else 0o644)
        rc = etc / "init.d-posix" / "px4-rc.mavlink"
        text = rc.read_text()
        old = "mavlink start -x -u $udp_gcs_port_local -r 4000000 -f\n"
        if old not in text:
            raise Px4Error(f"{rc}: the GCS link line to redirect is not there")
        rc.write_text(text.replace(old, f"mavlink start -x -u $udp_gcs_port_local -r 4000000 -f -o {self.gcs_port}\n"))
        return bin_dir

    def start(self) -> None:
        bin_dir = self._tree()
        root = self.dir / "rootfs"
        root.mkdir()
        env = dict(os.environ, PATH=f"{bin_dir}:{os.environ['PATH']}", PX4_SYS_AUTOSTART="10040",
                   PX4_SIM_MODEL="sihsim_quadx", PX4_SIMULATOR="sihsim", PX4_HOME_LAT=str(HOME[0]),
                   PX4_HOME_LON=str(HOME[1]), PX4_HOME_ALT=str(HOME[2]))
        if self.speed != 1.0:
            env["PX4_SIM_SPEED_FACTOR"] = f"{self.speed:g}"
        self._log = open(self.dir / "px4.log", "wb")
        self.proc = subprocess.Popen([str(bin_dir / "px4"), "-d", "-i", str(self.instance), "-w", str(root),
                                      str(self.dir / "etc")], cwd=root, env=env, stdout=self._log,
                                     stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, start_new_session=True)
        deadline = time.monotonic() + 30
        while b"Startup script returned successfully" not in (self.dir / "px4.log").read_bytes():
            if self.proc.poll() is not None or time.monotonic() > deadline:
                raise Px4Error(f"PX4 did not start: {self.tail()}")
            time.sleep(0.1)

    def tail(self, n: int = 20) -> str:
        return "\n".join((self.dir / "px4.log").read_text(errors="replace").splitlines()[-n:])

    def stop(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(5)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        Path(f"/tmp/px4-sock-{self.instance}").unlink(missing_ok=True)
        Path(f"/tmp/px4_lock-{self.instance}").unlink(missing_ok=True)


# -- the ground station ----------------------------------------------------------------------------------------
sys.path.insert(0, str(HERE.parent / "sitl"))
# the ArduCopter SITL's encounters, their judging and the traffic player (NMAC_*: for the tests)
from harness import (NMAC_H_M, NMAC_V_M, Flown, Intruder, Sample, TrafficPlayer,  # noqa: E402,F401
                     approaches, place, toml)


@dataclass(slots=True)
class Record:
    track: list[Sample] = field(default_factory=list)
    modes: list[tuple[float, str]] = field(default_factory=list)
    mission_current: list[tuple[float, int]] = field(default_factory=list)


class GroundStation:
    """PX4's GCS link over UDP: heartbeats, what it records (on PX4's clock), commands, parameters, a mission."""

    def __init__(self, px4: Px4) -> None:
        self.px4 = px4
        self.home = geo.Anchor(*HOME)
        self.rec = Record()
        self.t_s = 0.0
        self.mode = ""
        self.armed = False
        self.mission_seq = -1
        self.acks: deque = deque(maxlen=64)
        self.mission_requests: deque = deque()
        self.params: dict[str, float] = {}
        self._cv = threading.Condition()
        self.conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{px4.gcs_port}", source_system=GCS_SYSID,
                                               source_component=190)
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._threads = [threading.Thread(target=f, daemon=True, name=f"px4-gcs:{f.__name__}")
                         for f in (self._read, self._heartbeats)]
        for t in self._threads:
            t.start()
        self.wait(lambda: self.mode, 30, "PX4 heartbeat", wall=True)

    def send(self, name: str, *args) -> None:
        with self._lock:
            getattr(self.conn.mav, name + "_send")(*args)

    def _read(self) -> None:
        while not self._stop.is_set():
            try:
                msg = self.conn.recv_match(blocking=True, timeout=0.2)
            except (OSError, ValueError):
                continue
            if msg is not None and msg.get_srcSystem() == self.px4.sysid:
                self._on(msg)

    def _on(self, msg) -> None:
        kind = msg.get_type()
        with self._cv:
            if hasattr(msg, "time_boot_ms"):
                self.t_s = max(self.t_s, msg.time_boot_ms / 1000.0)
            if kind == "HEARTBEAT" and msg.get_srcComponent() == 1:
                mode = mode_name(msg.custom_mode)
                if mode != self.mode:
                    self.rec.modes.append((self.t_s, mode))
                self.mode, self.armed = mode, bool(msg.base_mode & 128)
            elif kind == "GLOBAL_POSITION_INT" and msg.lat != 0:
                n, e, _ = geo.to_ned(self.home, msg.lat * 1e-7, msg.lon * 1e-7, self.home.alt_m)
                self.rec.track.append(Sample(msg.time_boot_ms / 1000.0, float(n), float(e), msg.relative_alt / 1000.0,
                                             msg.vx / 100.0, msg.vy / 100.0, msg.vz / 100.0))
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
            elif kind == "PARAM_VALUE":
                self.params[msg.param_id] = msg.param_value
            self._cv.notify_all()

    def _heartbeats(self) -> None:
        while not self._stop.wait(1.0 / max(self.px4.speed, 1.0)):
            try:
                self.send("heartbeat", 6, 8, 0, 0, 0)  # MAV_TYPE_GCS, MAV_AUTOPILOT_INVALID
            except OSError:
                return

    def wait(self, cond, timeout_s: float, what: str, wall: bool = False) -> None:
        """Until ``cond()`` holds, failing after ``timeout_s`` of PX4 time (or wall time)."""
        start_wall, start = time.monotonic(), self.t_s
        with self._cv:
            while not cond():
                elapsed = time.monotonic() - start_wall if wall else self.t_s - start
                if elapsed > timeout_s or (self.px4.proc is not None and self.px4.proc.poll() is not None) or \
                        time.monotonic() - start_wall > 4 * timeout_s / max(self.px4.speed, 1.0) + 30:
                    raise Px4Error(f"timed out waiting for {what} (mode {self.mode}, t {self.t_s:.1f} s)\n"
                                   f"{self.px4.tail()}")
                self._cv.wait(0.2)

    def command(self, cmd: int, *params: float, ack: bool = True) -> int | None:
        p = list(params) + [0.0] * (7 - len(params))
        for _ in range(5):
            self.acks.clear()
            self.send("command_long", self.px4.sysid, 1, cmd, 0, *p)
            if not ack:
                return None
            try:
                self.wait(lambda: any(a[0] == cmd for a in self.acks), 1.5, f"ack of command {cmd}", wall=True)
            except Px4Error:
                continue
            return next(a[1] for a in self.acks if a[0] == cmd)
        raise Px4Error(f"command {cmd} never acknowledged")

    def set_mode(self, name: str) -> int:
        from daa_service.link.mav import set_mode_params

        return self.command(176, *set_mode_params(name, "px4"))

    def set_param(self, name: str, value: float, integer: bool = False) -> None:
        kind = 6 if integer else 9  # MAV_PARAM_TYPE_INT32, REAL32
        if integer:  # PX4 takes an int32 parameter's bytes in the float field
            import struct

            value = struct.unpack("<f", struct.pack("<i", int(value)))[0]
        for _ in range(5):
            self.params.pop(name, None)
            self.send("param_set", self.px4.sysid, 1, name.encode(), value, kind)
            try:
                self.wait(lambda: name in self.params, 1.5, f"parameter {name}", wall=True)
                return
            except Px4Error:
                continue
        raise Px4Error(f"parameter {name} not set")

    def upload_mission(self, waypoints: list[tuple[float, float, float]], speed_mps: float) -> None:
        """Take-off, a speed change, then waypoints as (north_m, east_m, alt_rel_m) from home."""
        items = [("takeoff", 0.0, 0.0, waypoints[0][2]), ("speed", speed_mps)] + [("wp", *w) for w in waypoints]
        self.mission = [None, None] + list(waypoints)
        self.acks.clear()
        self.mission_requests.clear()
        self.send("mission_count", self.px4.sysid, 1, len(items), 0)
        while not any(a[0] == "MISSION_ACK" for a in self.acks):
            self.wait(lambda: self.mission_requests or any(a[0] == "MISSION_ACK" for a in self.acks), 10,
                      "mission request", wall=True)
            while self.mission_requests:
                seq = self.mission_requests.popleft()
                item = items[seq]
                if item[0] == "speed":  # MAV_CMD_DO_CHANGE_SPEED: ground speed
                    self.send("mission_item_int", self.px4.sysid, 1, seq, 2, 178, 0, 1, 1, item[1], -1, 0, 0, 0, 0, 0)
                    continue
                lat, lon, _ = geo.from_ned(self.home, item[1], item[2], 0.0)
                cmd = 22 if item[0] == "takeoff" else 16  # MAV_CMD_NAV_TAKEOFF, NAV_WAYPOINT
                self.send("mission_item_int", self.px4.sysid, 1, seq, 6, cmd, 0, 1, 0, 0, 0, math.nan,
                          int(lat * 1e7), int(lon * 1e7), item[3], 0)  # MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
        result = next(a[1] for a in self.acks if a[0] == "MISSION_ACK")
        if result != 0:
            raise Px4Error(f"mission refused: MISSION_ACK {result}")

    def steady(self, seconds: float = 3.0, speed_mps: float = 9.0) -> bool:
        with self._cv:
            recent = [s for s in self.rec.track[-int(60 * seconds):] if s.t_s >= self.t_s - seconds]
        if not recent or recent[0].t_s > self.t_s - seconds + 0.5:
            return False
        speeds = [math.hypot(s.vn_mps, s.ve_mps) for s in recent]
        courses = np.unwrap([math.atan2(s.ve_mps, s.vn_mps) for s in recent])
        return min(speeds) > speed_mps and float(np.ptp(courses)) < math.radians(2.0) and \
            max(abs(s.vd_mps) for s in recent) < 0.5

    def now_state(self) -> Sample:
        with self._cv:
            return self.rec.track[-1]

    def close(self) -> None:
        self._stop.set()
        for t in self._threads:
            t.join(2)
        self.conn.close()


class Injector(TrafficPlayer):
    """An ADS-B receiver on the service's ``adsb`` link (UDP): the intruders, timed on PX4's clock."""

    def __init__(self, gcs: GroundStation, port: int, rate_hz: float = 2.0) -> None:
        self.conn = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=ADSB_SYSID,
                                               source_component=156)
        super().__init__(gcs, lambda name, *args: getattr(self.conn.mav, name + "_send")(*args), gcs.px4.speed,
                         HOME[2], rate_hz)

    def close(self) -> None:
        super().close()
        self.conn.close()


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class ServiceProcess:
    """``daa-service run`` with a config file, its log kept for the checks."""

    def __init__(self, directory: Path, config_text: str) -> None:
        self.path = directory / "service.toml"
        self.path.write_text(config_text)
        self.log_path = directory / "service.log"
        self._log = open(self.log_path, "wb")
        self.proc = subprocess.Popen([sys.executable, "-m", "daa_service", "run", "--config", str(self.path)],
                                     stdout=self._log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                     env=dict(os.environ, PYTHONUNBUFFERED="1"), cwd=ROOT)

    def log(self) -> str:
        return self.log_path.read_text(errors="replace")

    def stop(self) -> int:
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(15)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        self._log.close()
        return self.proc.returncode


# -- a flight and its encounters ---------------------------------------------------------------------------------
ALT_M = 80.0
SPEED_MPS = 10.0
LEAD_S = 60.0
MISSION = [(8000.0, 0.0, ALT_M), (8000.0, 1500.0, ALT_M), (0.0, 1500.0, ALT_M), (0.0, 0.0, ALT_M)]
ENCOUNTERS: dict[str, list[Intruder]] = {
    "head-on": [Intruder(0xC1, 50.0, 180.0, LEAD_S, callsign="HEADON")],
    "crossing-left": [Intruder(0xC2, 50.0, 90.0, LEAD_S, callsign="XLEFT")],
    "pilot hold": [Intruder(0xC3, 50.0, 180.0, LEAD_S, callsign="PILOT")],
}
PX4_PARAMS = {  # what a PX4 integrator sets for a companion DAA (docs/PX4.md), and a quicker climb for the test
    "MPC_TKO_SPEED": (3.0, False), "NAV_DLL_ACT": (0, True), "COM_DISARM_PRFLT": (-1.0, False),
}


@dataclass(slots=True)
class Outcome:
    name: str
    approaches: list
    modes: list[tuple[float, str]]
    item_at_start: int
    item_at_end: int
    final_mode: str
    heading_error_at_end_deg: float
    t0_s: float
    t_end_s: float
    mode_requests: list[str]  # the service's DO_SET_MODE requests, as its log shows them
    extra: dict = field(default_factory=dict)

    @property
    def takeovers(self) -> int:
        return sum(1 for _, m in self.modes if m == "OFFBOARD")

    def row(self) -> str:
        a = min(self.approaches, key=lambda x: x.min_horizontal_m)
        return (f"| {self.name} | {a.min_horizontal_m:.0f} | {a.vertical_at_min_m:.0f} | "
                f"{sum(x.nmac for x in self.approaches)} | {sum(x.lowc for x in self.approaches)} | "
                f"{' → '.join(m for _, m in self.modes)} |")


ROW_HEADER = "| encounter | min horizontal m | vertical there m | NMAC | LoWC | modes |\n|---|---|---|---|---|---|"


class Flight:
    """PX4 up and flying its mission in AUTO.MISSION with the service on its onboard link; ``fly(name)``."""

    def __init__(self, dist: Path, instance: int, speed: float, config: dict[str, dict]) -> None:
        self.px4 = Px4(dist, instance, speed)
        self.config = config
        self.gcs: GroundStation | None = None
        self.injector: Injector | None = None
        self.service: ServiceProcess | None = None

    def __enter__(self) -> "Flight":
        try:
            self._start()
        except BaseException:
            self.__exit__()
            raise
        return self

    def _start(self) -> None:
        px4 = self.px4
        px4.start()
        self.gcs = gcs = GroundStation(px4)
        for name, (value, integer) in PX4_PARAMS.items():
            gcs.set_param(name, value, integer)
        adsb_port = free_udp_port()
        cfg = {k: dict(v) for k, v in self.config.items()}
        cfg.setdefault("service", {}).update(time_scale=px4.speed, vehicle_id=f"px4-sitl-{px4.instance}")
        cfg.setdefault("links", {}).update(autopilot_kind="px4", autopilot=f"udpin:127.0.0.1:{px4.onboard_port}",
                                            adsb=f"udpin:127.0.0.1:{adsb_port}")
        cfg.setdefault("mavlink", {}).update(target_system=px4.sysid, system_id=px4.sysid)
        cfg.setdefault("status", {}).update(enabled=False)
        self.service = ServiceProcess(px4.dir, toml(cfg))
        self.injector = Injector(gcs, adsb_port)
        gcs.upload_mission(MISSION, SPEED_MPS)
        deadline = time.monotonic() + 60
        while gcs.command(400, 1.0) != 0:  # MAV_CMD_COMPONENT_ARM_DISARM: until its pre-arm checks pass
            if time.monotonic() > deadline:
                raise Px4Error(f"PX4 never armed\n{px4.tail()}")
            time.sleep(1.0)
        if gcs.set_mode("AUTO.MISSION") != 0:
            raise Px4Error("AUTO.MISSION refused")
        gcs.wait(lambda: gcs.rec.track and gcs.rec.track[-1].alt_rel_m > ALT_M - 2.0, 200, "the take-off")
        if "PX4 system" not in self.service.log():
            raise Px4Error(f"the service never found PX4:\n{self.service.log()[-2000:]}")

    def fly(self, name: str, during=None, after_s: float = 20.0, timeout_s: float = 400.0) -> Outcome:
        """From steady AUTO.MISSION flight, play the encounter and wait until it is past and the mission flies
        again. ``during(t_past_s)`` runs once the intruders are placed (a pilot's action mid-encounter)."""
        gcs, intruders = self.gcs, ENCOUNTERS[name]
        gcs.wait(lambda: gcs.mode == "AUTO.MISSION" and gcs.steady(speed_mps=SPEED_MPS - 1.0), 240,
                 "steady AUTO.MISSION flight")
        t0, n_modes, item0 = gcs.t_s, len(gcs.rec.modes), gcs.mission_seq
        log0 = len(self.service.log())
        flown = [self.injector.add(s) for s in intruders]
        t_past = t0 + max(s.t_cpa_s for s in intruders) + 10.0
        if during is not None:
            during(t_past)

        def done() -> bool:  # past, back in the mission, and on it for after_s (a second take-over shows)
            back = [t for t, m in gcs.rec.modes[n_modes:] if m == "AUTO.MISSION"]
            return gcs.t_s >= t_past and gcs.mode == "AUTO.MISSION" and gcs.t_s - max(back, default=t_past) >= after_s
        gcs.wait(done, timeout_s, f"end of encounter {name}")
        self.injector.clear()
        with gcs._cv:
            track = [s for s in gcs.rec.track if t0 <= s.t_s <= gcs.t_s]
            modes = list(gcs.rec.modes[n_modes:])
            item_end, t_end = gcs.mission_seq, gcs.t_s
        last = track[-1]
        wp = gcs.mission[item_end] if 0 <= item_end < len(gcs.mission) and gcs.mission[item_end] else (0, 0, 0)
        bearing = math.degrees(math.atan2(wp[1] - last.e_m, wp[0] - last.n_m))
        course = math.degrees(math.atan2(last.ve_mps, last.vn_mps))
        requests = [line.split("requesting mode ")[1].strip() for line in self.service.log()[log0:].splitlines()
                    if "requesting mode " in line]
        return Outcome(name, approaches(track, flown), modes, item0, item_end, gcs.mode,
                       abs((course - bearing + 180.0) % 360.0 - 180.0), t0, t_end, requests)

    def __exit__(self, *exc) -> None:
        if self.service is not None:
            self.service_rc = self.service.stop()
            self.service_log = self.service.log()
        for part in (self.injector, self.gcs):
            if part is not None:
                part.close()
        self.px4.stop()
