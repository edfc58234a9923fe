"""Fly a scenario against the fake vehicle over loopback, with or without the service, and measure it.

Used by ``daa-service demo`` and by the end-to-end tests: real TCP sockets on 127.0.0.1, real MAVLink framing,
the real service; only the clock may run faster than real time.
"""

from __future__ import annotations

import asyncio
from collections.abc import Awaitable, Callable
from dataclasses import dataclass

import numpy as np

from .. import config as config_mod
from ..clock import Clock, VirtualClock
from ..commander import ControlEvent
from ..config import Config
from ..service import Service
from .fake_vehicle import FakeVehicle, TraceRow
from .scenario import Scenario

Hook = Callable[[FakeVehicle, Service | None, Clock], Awaitable[None]]


@dataclass(frozen=True, slots=True)
class Separation:
    min_horizontal_m: float
    min_vertical_m: float  # vertical separation at the moment of minimum horizontal separation
    min_slant_m: float
    t_min_s: float
    lost: bool  # inside the (horizontal, vertical) protection cylinder at some moment


@dataclass(slots=True)
class EncounterResult:
    scenario: str
    equipped: bool
    trace: list[TraceRow]
    events: list[ControlEvent]
    health: dict | None
    commands_seen: list[tuple[float, str]]
    final_mode: str
    wp_index: int
    collisions: list  # COLLISION messages the vehicle received, (t_s, message)

    def separation(self, horizontal_m: float, vertical_m: float, intruder: int = 0) -> Separation:
        own = np.array([r.pos for r in self.trace])
        other = np.array([r.intruders[intruder] for r in self.trace])
        d = other - own
        h = np.hypot(d[:, 0], d[:, 1])
        v = np.abs(d[:, 2])
        i = int(np.argmin(h))
        return Separation(float(h[i]), float(v[i]), float(np.min(np.linalg.norm(d, axis=1))),
                          self.trace[i].t_s, bool(np.any((h < horizontal_m) & (v < vertical_m))))

    def event_times(self, kind: str) -> list[float]:
        return [e.t_s for e in self.events if e.kind == kind]

    def __repr__(self) -> str:
        # Short: asyncio formats the finished task's result whenever the runner's SIGINT handler is looked up
        # (Python 3.11's signal.getsignal builds a ValueError naming the handler, which holds the task), and the
        # full trace's repr — thousands of rows of arrays — cost 1.2 s each time, a tenth of the demo.
        return (f"EncounterResult(scenario={self.scenario!r}, equipped={self.equipped}, trace=<{len(self.trace)} "
                f"rows>, events={[e.kind for e in self.events]}, final_mode={self.final_mode!r}, "
                f"wp_index={self.wp_index}, collisions=<{len(self.collisions)}>)")


def loopback_config(base: Config, port: int, time_scale: float, keep_links: bool = False) -> Config:
    """``base`` with its autopilot link pointed at the fake vehicle (other links dropped unless ``keep_links``);
    the fake speaks the autopilot ``base`` is configured for."""
    links = {"autopilot": f"tcp:127.0.0.1:{port}", "reconnect_initial_s": 0.1}
    if not keep_links:
        links.update(adsb="", gcs="")
    return config_mod.replace(base, links=links, service={"time_scale": time_scale})


def last_encounter_s(scenario: Scenario) -> float:
    """When the scenario's last scripted closest approach is due (0 without encounter-form intruders)."""
    return max((i.encounter_time_s for i in scenario.intruders), default=0.0)


async def fly(scenario: Scenario, cfg: Config | None, time_scale: float = 1.0, duration_s: float | None = None,
              hook: Hook | None = None, replay: str | None = None, record: str | None = None,
              keep_links: bool = False, settle_s: float | None = None, virtual: bool = False,
              autopilot: str = "ardupilot") -> EncounterResult:
    """Run ``scenario`` for ``duration_s`` (scenario time); ``cfg=None`` flies it unequipped. With ``settle_s``
    the flight ends earlier, once the service has handed back (unequipped: at once), the last scripted intruder
    is past and the vehicle has flown on unchallenged for ``settle_s`` (a second take-over then is still seen).
    ``virtual``: on the running loop's own clock (run it with ``clock.run_virtual``); ``time_scale`` unused.
    The fake vehicle is the autopilot ``cfg`` is for (``autopilot`` when unequipped)."""
    clock = VirtualClock() if virtual else Clock(time_scale)
    kind = cfg.links.autopilot_kind if cfg is not None else autopilot
    vehicle = FakeVehicle(scenario, "tcpin:127.0.0.1:0", clock, replay=replay, record=record, autopilot=kind)
    service = None
    duration = duration_s if duration_s is not None else scenario.duration_s
    async with asyncio.TaskGroup() as tg:
        vtask = tg.create_task(vehicle.run(), name="fake-vehicle")
        await vehicle.endpoint.ready.wait()
        stask = None
        if cfg is not None:
            service = Service(loopback_config(cfg, vehicle.endpoint.bound_port, time_scale, keep_links), clock)
            stask = tg.create_task(service.run(), name="service")
        htask = tg.create_task(hook(vehicle, service, clock), name="hook") if hook else None
        t0 = clock.now()
        if settle_s is None:
            await clock.sleep(duration)
        else:
            past = last_encounter_s(scenario)
            while (t := clock.now() - t0) < duration:
                if service is None:  # unequipped: nothing to hand back
                    back = 0.0
                else:  # handed back (and, to AUTO, confirmed), and not in control since
                    c = service.commander
                    back = next((e.t_s - t0 for e in reversed(c.events) if e.kind.startswith("handback")), None)
                    back = None if c.in_control else back
                if back is not None and t >= past and t - max(back, past) >= settle_s:
                    break
                await clock.sleep(1.0)
        trace_end = len(vehicle.trace)  # the flight is duration_s long; the shutdown after it is not part of it
        if service is not None:
            service.stop()
            await stask
        if htask is not None and not htask.done():
            htask.cancel()
        vtask.cancel()
    return EncounterResult(
        scenario=scenario.name, equipped=cfg is not None, trace=vehicle.trace[:trace_end],
        events=list(service.commander.events) if service else [], health=service.health() if service else None,
        commands_seen=vehicle.commands_seen, final_mode=vehicle.autopilot_mode, wp_index=vehicle.wp_index,
        collisions=vehicle.collisions_received)


@dataclass(frozen=True, slots=True)
class FleetMember:
    """One drone of a fleet flown on one machine: its scenario (mission, no need for scripted intruders), its
    service's configuration (None: unequipped) and its ADS-B address, which the others hear it by."""

    scenario: Scenario
    cfg: Config | None
    icao: int


async def fly_fleet(members: list[FleetMember], time_scale: float, duration_s: float, settle_s: float = 10.0,
                    hook: Callable[[list[FakeVehicle], list[Service | None], Clock], Awaitable[None]] | None = None,
                    hear_each_other: bool = True,
                    until: Callable[[list[Service | None]], bool] | None = None) -> list[EncounterResult]:
    """Every member's fake vehicle and service over loopback, each vehicle hearing the others as ADS-B
    traffic (their true state at 1 Hz; in each result's trace after its scripted intruders) unless not
    ``hear_each_other``. The services find each other on the status bus their configurations give (listen and
    connect endpoints). Ends after ``duration_s`` (scenario time), or earlier once ``until(services)`` holds —
    by default, once every service that took over has handed back and ``settle_s`` has passed since the last
    hand-back."""
    clock = Clock(time_scale)
    vehicles = [FakeVehicle(m.scenario, "tcpin:127.0.0.1:0", clock,
                            autopilot=m.cfg.links.autopilot_kind if m.cfg is not None else "ardupilot")
                for m in members]
    for v, m in zip(vehicles, members):
        for other, o in zip(vehicles, members):
            if other is not v and hear_each_other:
                v.add_peer(other, o.icao)
    services: list[Service | None] = []
    async with asyncio.TaskGroup() as tg:
        vtasks = [tg.create_task(v.run(), name=f"fake-vehicle-{k}") for k, v in enumerate(vehicles)]
        for v in vehicles:
            await v.endpoint.ready.wait()
        stasks = []
        for k, (v, m) in enumerate(zip(vehicles, members)):
            if m.cfg is None:
                services.append(None)
                continue
            s = Service(loopback_config(m.cfg, v.endpoint.bound_port, time_scale), clock)
            services.append(s)
            stasks.append(tg.create_task(s.run(), name=f"service-{k}"))
        htask = tg.create_task(hook(vehicles, services, clock), name="hook") if hook else None
        t0 = clock.now()
        while (t := clock.now() - t0) < duration_s:
            if until is not None:
                if until(services):
                    break
                await clock.sleep(1.0)
                continue
            backs = []
            for s in (x for x in services if x is not None):
                c = s.commander
                took = any(e.kind == "takeover" for e in c.events)
                back = next((e.t_s - t0 for e in reversed(c.events) if e.kind.startswith("handback")), None)
                backs.append(None if c.in_control or took and back is None else (back or 0.0))
            if backs and all(b is not None for b in backs) and any(b for b in backs) \
                    and t - max(backs) >= settle_s:
                break
            await clock.sleep(1.0)
        ends = [len(v.trace) for v in vehicles]
        for s in (x for x in services if x is not None):
            s.stop()
        for task in stasks:
            await task
        if htask is not None and not htask.done():
            htask.cancel()
        for task in vtasks:
            task.cancel()
    return [EncounterResult(scenario=m.scenario.name, equipped=s is not None, trace=v.trace[:end],
                            events=list(s.commander.events) if s else [], health=s.health() if s else None,
                            commands_seen=v.commands_seen, final_mode=v.autopilot_mode, wp_index=v.wp_index,
                            collisions=v.collisions_received)
            for v, s, m, end in zip(vehicles, services, members, ends)]
