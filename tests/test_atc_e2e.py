"""The traffic agent end to end over loopback: four fake vehicles, four services and the agent on one real
Zenoh mesh. Four drones ask to land at one pad, one of them an emergency: it lands first, the others hold —
each at its own fix — and land one at a time in queue order; no two airborne inside the pad's airspace at once;
every clearance acknowledged; each vehicle landed and disarmed at the end. And a vehicle that goes silent is
dropped from the queue while the rest land.

The fleet's drones do not hear each other as ADS-B here: their separation is the agent's job in this test (each
one's detect-and-avoid still guards it against traffic it tracks)."""

from __future__ import annotations

import asyncio
import functools
import math
import multiprocessing
import os
from concurrent.futures import ProcessPoolExecutor

import numpy as np
import pytest

from daa_service import config as config_mod
from daa_service import geo
from daa_service.atc.agent import Agent
from daa_service.atc.landing import Pad
from daa_service.status.traffic_agent import AgentRunner
from daa_service.sim.encounter import FleetMember, fly_fleet
from daa_service.sim.scenario import Scenario, VehicleSpec
from test_status import free_port

pytestmark = [pytest.mark.e2e, pytest.mark.timeout(400)]
PAD = geo.Anchor(51.5, -0.1, 50.0)
SCALE = 10.0
ALT = 40.0
NAMES = ("uav1", "uav2", "uav3", "uav4")


def _member(k: int, port0: int, port: int) -> FleetMember:
    bearing = math.radians(45.0 + 90.0 * k)
    start = 900.0 * np.array([math.cos(bearing), math.sin(bearing)])
    lat, lon, _ = geo.from_ned(PAD, start[0], start[1], 0.0)
    goal = tuple(float(x) for x in 1.6 * start) + (ALT,)  # an AUTO leg outwards until the agent says otherwise
    s = Scenario(NAMES[k], 900.0, VehicleSpec(float(lat), float(lon), PAD.alt_m, True, "AUTO", ALT, 6.0,
                                              (goal,), seed=k + 1))
    status = {"listen": [f"tcp/127.0.0.1:{port}"], "bands_hz": 0.0}
    if k:
        status["connect"] = [f"tcp/127.0.0.1:{port0}"]
    cfg = config_mod.replace(config_mod.Config(), service={"vehicle_id": NAMES[k]}, status=status,
                             cooperative={"enabled": False},
                             atc={"enabled": True, "pad_lat_deg": PAD.lat_deg, "pad_lon_deg": PAD.lon_deg,
                                  "pad_alt_msl_m": PAD.alt_m, "final_course_deg": 0.0, "speed_mps": 12.0})
    return FleetMember(s, cfg, 0xA7C000 + k)


def _fly(priorities: dict[str, int], silent: str | None = None, gap: str | None = None):
    """``gap``: that vehicle's position streams stop for 4.5 s once it has flown its approach 5 s (longer than a
    plan waits for a position: the pipeline gives the approach up, and it is flown again once the streams are
    back — under CI's load such a gap came by itself once, and the agent cleared the others on it)."""
    ports = [free_port() for _ in NAMES]
    members = [_member(k, ports[0], ports[k]) for k in range(len(NAMES))]
    agent = Agent("atc-test", timeout_s=5.0)
    record: dict = {"order": [], "stages": {}, "runner": None}

    async def hook(vehicles, services, clock):
        runner = AgentRunner(agent, [f"tcp/127.0.0.1:{ports[0]}"], clock=clock)
        record["runner"] = runner
        task = asyncio.create_task(runner.run())
        try:
            while any(s.ingest.local is None or s.ingest.ownship is None for s in services):
                await clock.sleep(0.5)
            while not set(agent.fleet) >= set(NAMES):  # the mesh formed: the agent hears every vehicle's status
                await clock.sleep(0.5)
            for s in services:
                s.request_landing(priorities.get(s.cfg.service.vehicle_id, 0))
            if silent is not None:  # it asked and was told to hold, then its link to the bus goes: its status stops
                while silent not in agent.slots:
                    await clock.sleep(0.5)
                svc = next(s for s in services if s.cfg.service.vehicle_id == silent)
                svc.atc.client.priority = -1
                # nothing more published, whatever its phase: as a vehicle that stopped answering (priority −1
                # alone is a withdrawal, still published once it holds — under CI's load the hold sometimes
                # came first, and the agent heard it leave rather than fall silent)
                svc.atc.status = lambda: None
            approach_t = None
            while True:
                observe(services)
                if gap is not None and "gap_t" not in record:
                    k = NAMES.index(gap)
                    plan = services[k].pipeline.flying_plan
                    if plan is not None and plan.kind == "landing_approach":
                        approach_t = clock.now() if approach_t is None else approach_t
                        if clock.now() - approach_t >= 5.0:
                            vehicles[k].silence_ownship(4.5)
                            record["gap_t"] = clock.now()
                await clock.sleep(0.5)
        finally:
            task.cancel()

    def observe(services) -> None:
        for s in services:
            vid = s.cfg.service.vehicle_id
            stage = s.atc.stage() if s.atc.client.priority >= 0 else "silent"
            if record["stages"].get(vid) != stage:
                record["stages"][vid] = stage
                if stage == "landed":
                    record["order"].append(vid)

    def done(services) -> bool:
        observe(services)
        want = [s for s in services if s.cfg.service.vehicle_id != silent]
        return all(s.atc.client.phase == "landed" for s in want)

    results = asyncio.run(fly_fleet(members, SCALE, 1200.0, hook=hook, hear_each_other=False, until=done))
    return results, agent, record, members


def _airborne_inside(results, members) -> tuple[int, list]:
    """The most vehicles airborne inside the pad's protection radius at any one time (trace rows at 10 Hz),
    and when (t, vehicle, north, east, height, mode) for each."""
    radius = Pad((0.0, 0.0, 0.0), 0.0).protection_radius_m
    n = min(len(r.trace) for r in results)
    most, worst = 0, []
    for i in range(0, n, 5):
        inside = []
        for r, m in zip(results, members):
            row = r.trace[i]
            lat, lon, _ = geo.from_ned(geo.Anchor(m.scenario.vehicle.home_lat_deg, m.scenario.vehicle.home_lon_deg,
                                                  PAD.alt_m), *row.pos)
            n_m, e_m, _ = geo.to_ned(PAD, lat, lon, PAD.alt_m)
            if math.hypot(n_m, e_m) <= radius and -row.pos[2] > 1.0:
                inside.append((round(row.t_s), r.scenario, round(float(n_m)), round(float(e_m)), round(-row.pos[2]),
                               row.mode))
        if len(inside) > most:
            most, worst = len(inside), inside
    return most, worst


def _four() -> dict:
    results, agent, record, members = _fly({"uav3": 4}, gap="uav3")
    return {"order": record["order"], "asked": dict(agent.asked), "inside": _airborne_inside(results, members),
            "history": [(c.kind, c.hold_slot) for c in agent.history], "refused": list(agent.refused),
            "acked": {vid: s.acked for vid, s in agent.sent.items()},
            "gap": "gap_t" in record,
            "results": [(r.scenario, r.final_mode, r.health["commander"], [(e.kind, e.reason) for e in r.events])
                        for r in results]}


def _silent() -> dict:
    results, agent, record, members = _fly({}, silent="uav4")  # the last in the queue: holding when it goes
    return {"dropped": list(agent.dropped), "order": record["order"], "asked": dict(agent.asked)}


def _job(name: str) -> dict:
    return {"four": _four, "silent": _silent, "absorb": _absorb}[name]()


@functools.cache
def flights() -> dict[str, dict]:
    """The three long flights, two at a time (their own ports) — one while the suite's other worker runs another
    module (xdist): real-time flights, not to be slowed by three processes on two cores. Spawned, not forked:
    the suite's process has Zenoh's runtime threads by now, which a fork does not survive."""
    names = ["four", "silent", "absorb"]
    workers = 1 if os.environ.get("PYTEST_XDIST_WORKER") else 2
    with ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn")) as pool:
        return dict(zip(names, pool.map(_job, names)))


def test_four_drones_land_one_at_a_time_the_emergency_first():
    f = flights()["four"]
    order = f["order"]
    # the whole record on stdout, which pytest shows in full for a failing test (an assertion's message is cut
    # short): each vehicle's final mode, commander state and events say which one did not land and why (once,
    # under CI's load, the emergency did not)
    print(repr(f))
    assert order[0] == "uav3", f
    assert sorted(order) == sorted(NAMES), f
    # the others in queue order: the same priority, so as first asked (then by id)
    assert order[1:] == sorted(["uav1", "uav2", "uav4"], key=lambda v: (f["asked"][v], v)), f
    most, when = f["inside"]
    assert most <= 1, when
    kinds = {k for k, _ in f["history"]}
    assert kinds >= {"clear_to_land", "enter_holding"}
    assert len({slot for k, slot in f["history"] if k == "enter_holding"}) == 3  # each its own fix
    # every clearance answered, and accepted (the newest to each vehicle is what the agent keeps)
    assert not f["refused"] and all(f["acked"].values()), f["acked"]
    for name, final, commander, events in f["results"]:
        assert final == "LAND" and commander != "avoiding", (name, final)
        kinds = [k for k, _ in events]
        # one take-over, handed back into LAND — or, where a gap in the local position made the pipeline give
        # the plan up (under CI's load it has), handed back into the mode taken and taken again to fly it anew
        again = sum("abandoned" in why for k, why in events if k == "handback")
        takeovers = kinds.count("takeover")
        assert takeovers == kinds.count("handback_confirmed") and 1 <= takeovers <= 1 + again, (name, events)
        if name == "uav3":  # the gap in its position streams gave the approach up, and it was flown again
            assert f["gap"] and again >= 1, (name, events)


def test_a_vehicle_that_stops_answering_is_dropped_and_the_rest_land():
    f = flights()["silent"]
    assert "uav4" in f["dropped"]
    assert f["order"] == sorted(["uav1", "uav2", "uav3"], key=lambda v: (f["asked"][v], v)), f


def test_a_clearance_that_would_lose_well_clear_of_tracked_traffic_is_refused_on_the_bus():
    """One drone asks to land while an intruder it tracks dawdles by the pad: the approach would lose well clear
    of it, so the clear-to-land is refused, the reason on the bus names the track, and nothing is flown."""
    from daa_service.sim.scenario import IntruderSpec

    ports = [free_port()]
    m = _member(0, ports[0], ports[0])
    pad_from_home = geo.to_ned(geo.Anchor(m.scenario.vehicle.home_lat_deg, m.scenario.vehicle.home_lon_deg,
                                          PAD.alt_m), PAD.lat_deg, PAD.lon_deg, PAD.alt_m)
    loiterer = IntruderSpec(icao=0xA0B0C0, speed_mps=3.0, start_n_m=float(pad_from_home[0]),
                            start_e_m=float(pad_from_home[1]) - 150.0, start_alt_rel_m=ALT, course_deg=90.0)
    m = FleetMember(Scenario(m.scenario.name, 300.0, m.scenario.vehicle, (loiterer,)), m.cfg, m.icao)
    agent = Agent("atc-test")

    async def hook(vehicles, services, clock):
        runner = AgentRunner(agent, [f"tcp/127.0.0.1:{ports[0]}"], clock=clock)
        task = asyncio.create_task(runner.run())
        try:
            while services[0].ingest.local is None or not services[0].pipeline.tracker_view() or \
                    not len(services[0].pipeline.tracker_view().keys):
                await clock.sleep(0.5)
            services[0].request_landing(0)
            await asyncio.Event().wait()
        finally:
            task.cancel()

    results = asyncio.run(fly_fleet([m], SCALE, 120.0, hook=hook, hear_each_other=False,
                                    until=lambda services: bool(agent.refused)))
    assert agent.refused, "no refusal heard on the bus"
    why = agent.refused[0].reason
    assert "would lose well clear of" in why and "A0B0C0" in why.upper(), why
    assert not [e for e in results[0].events if e.kind == "takeover"], results[0].events


def _absorb() -> dict:
    """A sequencing clearance (absorb 60 s) to a drone on an AUTO leg: acknowledged on the bus, flown as a speed
    reduction and a path stretch, handed back to AUTO, and the waypoint reached about a minute later than the
    leg flown as it was."""
    import json
    import time

    from daa_service.atc import clearance as cl
    from daa_service.status.bus import open_session

    port = free_port()
    base = _member(0, port, port)
    v = base.scenario.vehicle
    goal = (v.mission[0][0] * 2.0, v.mission[0][1] * 2.0, ALT)  # a long leg outwards
    m = FleetMember(Scenario("seq", 600.0, VehicleSpec(v.home_lat_deg, v.home_lon_deg, v.home_alt_msl_m, True,
                                                       "AUTO", ALT, 10.0, (goal,), seed=9), ()), base.cfg, base.icao)
    record: dict = {"acks": []}

    async def hook(vehicles, services, clock):
        s = services[0]
        while s.ingest.route_target is None or s.ingest.local is None:
            await clock.sleep(0.5)
        await clock.sleep(5.0)
        session = await asyncio.get_running_loop().run_in_executor(
            None, lambda: open_session("peer", connect=[f"tcp/127.0.0.1:{port}"]))
        import zenoh

        acks = session.declare_subscriber("daa/uav1/clearance_ack", zenoh.handlers.RingChannel(16))
        lp = s.ingest.local
        record["t0"], record["at0"] = vehicles[0].t, (lp.x_m, lp.y_m)  # on the vehicle's clock, as its trace
        c = cl.Clearance("atc-test", "uav1", 1, time.time(), 30.0, "absorb_delay", reason="sequencing",
                         delay_s=60.0)
        try:
            while not record["acks"]:
                session.put("daa/uav1/clearance", json.dumps(cl.clearance_to_wire(c)))
                await clock.sleep(1.0)
                while (a := acks.try_recv()) is not None:
                    record["acks"].append(cl.ack_from_wire(json.loads(a.payload.to_string())))
            await asyncio.Event().wait()
        finally:
            acks.undeclare()
            session.close()

    def arrived(services) -> bool:
        s = services[0]
        back = any(e.kind == "handback_confirmed" for e in s.commander.events)
        return back and math.hypot(s.ingest.local.x_m - goal[0], s.ingest.local.y_m - goal[1]) < 30.0

    results = asyncio.run(fly_fleet([m], SCALE, 600.0, hook=hook, hear_each_other=False, until=arrived))
    r = results[0]
    t_arrive = next(row.t_s for row in r.trace if math.hypot(*(row.pos[:2] - np.array(goal[:2]))) < 30.0)
    nominal = record["t0"] + math.hypot(*(np.array(goal[:2]) - np.array(record["at0"]))) / 10.0
    return {"acks": [a.accepted for a in record["acks"]], "events": [e.kind for e in r.events],
            "reason": r.events[0].reason if r.events else "", "final": r.final_mode, "late": t_arrive - nominal}


def test_an_absorb_delay_clearance_is_flown_as_catalogue_manoeuvres_and_the_route_resumed():
    """A sequencing clearance (absorb 60 s) to a drone on an AUTO leg: acknowledged on the bus, flown as a speed
    reduction (and a path stretch where that is not enough), handed back to AUTO, and the waypoint reached about
    a minute later than the leg flown as it was."""
    f = flights()["absorb"]
    assert f["acks"] and f["acks"][0], f
    assert f["events"].count("takeover") == 1 and f["events"].count("handback_confirmed") == 1, f
    assert f["final"] == "AUTO" and "speed_reduction" in f["reason"], f
    assert 45.0 < f["late"] < 80.0, f  # measured: 56 s
