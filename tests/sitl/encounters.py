"""The SITL encounters (issue 20) and one flight that flies them in turn.

The ownship flies a 10 m/s AUTO racetrack (ArduCopter's WPNAV_SPEED) at 100 m above home; each encounter is
placed on its current line once it flies steadily in AUTO: general-aviation intruders at 45–60 m/s, co-altitude,
zero miss, closest approach a minute after they first appear (ADS-B In sees such traffic from kilometres away).
"""

from __future__ import annotations

import math
import socket
import tomllib
from dataclasses import dataclass

import harness as h

ALT_M = 100.0
LEAD_S = 60.0  # ADS-B sees GA from far: the intruder appears a minute before closest approach
# A long racetrack: every leg leaves room for an encounter and its avoidance before the next turn.
MISSION = [(8000.0, 0.0, ALT_M), (8000.0, 1500.0, ALT_M), (0.0, 1500.0, ALT_M), (0.0, 0.0, ALT_M)]

ENCOUNTERS: dict[str, list[h.Intruder]] = {
    "head-on": [h.Intruder(0xA1, 50.0, 180.0, LEAD_S, callsign="HEADON")],
    "crossing-left": [h.Intruder(0xA2, 50.0, 90.0, LEAD_S, callsign="XLEFT")],
    "crossing-right": [h.Intruder(0xA3, 50.0, -90.0, LEAD_S, callsign="XRIGHT")],
    "oblique": [h.Intruder(0xA4, 45.0, 135.0, LEAD_S, callsign="OBLIQUE")],
    "overtaking": [h.Intruder(0xA5, 45.0, 0.0, LEAD_S, callsign="OVERTAKE")],
    "descending-head-on": [h.Intruder(0xA6, 55.0, 180.0, LEAD_S, dz_m=0.0, climb_mps=-3.0, callsign="DESCEND")],
    "two-intruders": [h.Intruder(0xA7, 50.0, 180.0, LEAD_S, callsign="TWO-A"),
                      h.Intruder(0xA8, 60.0, 90.0, LEAD_S + 5.0, callsign="TWO-B")],
}


class Flight:
    """A SITL, its ground station and injector, the service under test, airborne in AUTO on ``MISSION``."""

    def __init__(self, exe, instance: int, speedup_k: float, service_config: str, reboot_first: bool = False):
        self.sitl = h.Sitl(exe, instance, speedup_k)
        self.config = service_config
        self.reboot_first = reboot_first
        self.reboot: dict | None = None
        self.unasked: dict[str, int] = {}
        self.gcs = self.injector = self.service = self.tap = None

    def __enter__(self) -> "Flight":
        try:
            self.sitl.start()
            self.gcs = h.GroundStation(self.sitl)
            self.injector = h.Injector(self.sitl, self.gcs)
            self.tap = h.Tap(self.sitl.companion_port, self.gcs)
            self.unasked = self._quiet_probe()
            self.service = h.ServiceProcess(self.sitl, self.service_config())
            if self.reboot_first:
                self.reboot = self._reboot()
            self.gcs.take_off(ALT_M)
            self.gcs.upload_mission(MISSION)
            self.gcs.set_mode("AUTO")
        except BaseException:
            self.__exit__(None, None, None)
            raise
        return self

    def service_config(self) -> str:
        """The service's file: the given config with the links and clock this SITL needs."""
        cfg = tomllib.loads(self.config)
        cfg.setdefault("links", {}).update(autopilot=f"tcp:127.0.0.1:{self.tap.port}",
                                           reconnect_initial_s=0.2)
        cfg.setdefault("service", {}).update(time_scale=self.sitl.speedup, vehicle_id=f"sitl{self.sitl.instance}")
        with socket.socket() as s:  # its status bus on a port of its own: the suite runs two modules at a time
            s.bind(("127.0.0.1", 0))
            cfg.setdefault("status", {}).update(listen=[f"tcp/127.0.0.1:{s.getsockname()[1]}"])
        return h.toml(cfg)

    def _quiet_probe(self, seconds: float = 10.0) -> dict[str, int]:
        """What the companion port sends a client that has asked for nothing, over ``seconds`` of SITL time."""
        import collections
        import socket

        sock = socket.create_connection(("127.0.0.1", self.tap.port))
        self.gcs.wait(lambda: self.tap.connections > 0, 10, "the probe's connection", wall=True)
        t0 = self.gcs.t_s
        self.gcs.sleep(seconds)
        counts = collections.Counter(k for t, k in list(self.tap.received) if t >= t0)
        sock.close()
        return dict(counts)

    def _streams_asked(self, after_s: float) -> int:
        return sum(m.command == 511 for _, m in self.tap.of_type("COMMAND_LONG", after_s))  # SET_MESSAGE_INTERVAL

    def _reboot(self) -> dict:
        """The autopilot reboots on the ground while the service runs: the service must find it again and ask
        for its streams anew (a rebooted ArduPilot streams nothing on the companion port)."""
        gcs = self.gcs
        gcs.wait(lambda: self._streams_asked(0.0) > 0, 60, "the service to ask for its streams")

        # up long enough that a restarted clock cannot be mistaken for this one, however long the reconnect takes
        gcs.wait(lambda: gcs.t_s >= 45.0, 120, "45 s of uptime")
        connections = self.tap.connections
        t = gcs.reboot(others=(self.injector.link,))
        gcs.wait(lambda: self._streams_asked(t) > 0, 60, "the service to ask again after the reboot")
        # (the SITL process re-executes: the ground station's link drops, the companion port's need not)
        return {"t_s": t, "boot_s_after": gcs.first_boot_s, "asked_again": self._streams_asked(t),
                "service_reconnected": self.tap.connections > connections}

    def fly(self, name: str, **kw) -> h.Outcome:
        return h.fly_encounter(self.gcs, self.injector, self.tap, name, ENCOUNTERS[name], **kw)

    def __exit__(self, *exc) -> None:
        if self.service:
            self.service.stop()
        for part in (self.tap, self.injector, self.gcs):
            if part:
                part.close()
        self.sitl.stop()


# -- faults mid-avoidance --------------------------------------------------------------------------------------
FAULT_INTRUDER = [h.Intruder(0xB1, 50.0, 180.0, LEAD_S, callsign="FAULT")]


@dataclass(slots=True)
class Fault:
    outcome: h.Outcome
    t_fault_s: float  # SITL time the fault began
    t_restored_s: float = math.nan
    min_speed_in_fault_mps: float = math.nan
    tap_connections: int = 0
    setpoints_after_fault: int = 0  # from half a second after it began
    mode_requests_after_fault: int = 0


def _fault(flight: Flight, name: str, inject) -> Fault:
    marks: dict[str, float] = {}

    def during(t_past: float) -> None:
        gcs = flight.gcs
        gcs.wait(lambda: gcs.mode == "GUIDED", 60, "the take-over")
        gcs.sleep(3.0)
        inject(marks, t_past)
    out = h.fly_encounter(flight.gcs, flight.injector, flight.tap, name, FAULT_INTRUDER, during=during)
    fault = Fault(out, marks["fault"], marks.get("restored", math.nan), tap_connections=flight.tap.connections)
    end = marks.get("restored", marks["fault"] + 10.0)
    speeds = [math.hypot(s.vn_mps, s.ve_mps) for s in flight.gcs.rec.track if marks["fault"] <= s.t_s <= end]
    fault.min_speed_in_fault_mps = min(speeds, default=math.nan)
    fault.setpoints_after_fault = len(flight.tap.of_type("SET_POSITION_TARGET_LOCAL_NED", marks["fault"] + 0.5))
    fault.mode_requests_after_fault = sum(m.command == 176  # MAV_CMD_DO_SET_MODE
                                          for _, m in flight.tap.of_type("COMMAND_LONG", marks["fault"]))
    return fault


def link_cut(flight: Flight, cut_s: float = 8.0) -> Fault:
    """The companion link drops mid-avoidance for ``cut_s`` (longer than GUID_TIMEOUT) and comes back."""
    def inject(marks, t_past):
        marks["fault"] = flight.gcs.t_s
        flight.tap.cut()
        flight.gcs.sleep(cut_s)
        flight.tap.restore()
        marks["restored"] = flight.gcs.t_s
    return _fault(flight, "link cut", inject)


def pilot_takes_loiter(flight: Flight) -> Fault:
    """The ground station switches to LOITER mid-avoidance; once the intruder is past, the pilot resumes AUTO.
    Last in a flight: the service stays out until the vehicle is re-armed."""
    def inject(marks, t_past):
        marks["fault"] = flight.gcs.t_s
        flight.gcs.set_mode("LOITER")
        flight.gcs.wait(lambda: flight.gcs.t_s >= t_past, 120, "the intruder to pass")
        flight.gcs.set_mode("AUTO")
    return _fault(flight, "pilot LOITER", inject)


FAULTS = {"link cut": link_cut, "pilot LOITER": pilot_takes_loiter}
