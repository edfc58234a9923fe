"""Never leave the vehicle stranded: failing tasks are contained and restarted, a failed tick hands the vehicle
back, and a take-over needs a conflict now. Against the fake vehicle over loopback, in fast time."""

import asyncio

import numpy as np
import pytest

from daa_service import config as config_mod
from daa_service.commander import State
from daa_service.config import Config
from daa_service.model import AltitudeType, OwnshipState, TrafficReport, TrafficSource, VehicleStatus
from daa_service.pipeline import Autopilot, Pipeline
from daa_service.sim import scenario as sc
from daa_service.sim.encounter import fly

from conftest import FIXTURES, until

# The scripted scenarios are scaled to the 150 m / 40 m cylinder baseline, level flight (the status bus has its
# own tests).
CFG = config_mod.replace(Config(), status={"enabled": False}, detection={"alerter": "cylinder"},
                         resolution={"law": "perpendicular", "vertical": "off"})
SCALE = 8.0


def _fail_once(obj, name, exc):
    """Make ``obj.name`` raise ``exc`` on its next call, then behave again."""
    original = getattr(obj, name)
    state = {"raised": False}

    def wrapper(*args, **kwargs):
        if not state["raised"]:
            state["raised"] = True
            raise exc
        return original(*args, **kwargs)

    setattr(obj, name, wrapper)
    return state


@pytest.mark.e2e
def test_a_failing_law_tracker_commander_and_ingest_are_contained_and_the_vehicle_is_handed_back():
    seen = {}

    async def faults(vehicle, service, clock):
        await until(lambda: service.commander.state is State.AVOIDING, clock, 40)
        law = _fail_once(service.decider.law, "resolve", ValueError("f(a) and f(b) must have different signs"))
        await until(lambda: law["raised"], clock, 5)
        await until(lambda: vehicle.mode == "AUTO", clock, 5)  # handed back while the tick restarts
        seen["mode_after_law_failure"] = vehicle.mode
        await until(lambda: service.commander.state is State.AVOIDING, clock, 10)  # and avoiding again
        seen["avoiding_again"] = True
        for obj, name in ((service.pipeline.tracker, "step"), (service.commander, "step"),
                          (service.ingest, "handle")):
            state = _fail_once(obj, name, np.linalg.LinAlgError("Singular matrix"))
            await until(lambda: state["raised"], clock, 5)
        seen["ticks_before"] = service.tick_stats.ticks
        await clock.sleep(2.0)
        seen["ticks_after"] = service.tick_stats.ticks

    res = asyncio.run(fly(sc.load(FIXTURES / "scenarios" / "headon.toml"), CFG, time_scale=SCALE, duration_s=90.0,
                          hook=faults))
    assert seen["mode_after_law_failure"] == "AUTO" and seen["avoiding_again"]
    failures = res.health["task_failures"]
    assert failures == {"tick": 3, "ingest": 1}, failures  # law, tracker and commander all fail in the tick
    handbacks = [e for e in res.events if e.kind == "handback" and "decision tick failed: ValueError" in e.reason]
    assert len(handbacks) == 1
    assert seen["ticks_after"] > seen["ticks_before"] + 5  # the tick runs on
    assert res.final_mode == "AUTO" and not res.separation(CFG.detection.horizontal_protection_m,
                                                           CFG.detection.vertical_protection_m).lost


def _report(t, north_m, vn):
    lat = 51.5 + north_m / 111_250.0
    return TrafficReport(t, "icao:A0C001", TrafficSource.ADSB, 0xA0C001, "X", lat, -0.1, 80.0,
                         AltitudeType.GEOMETRIC, vn, 0.0, 0.0, 14)


def test_no_take_over_for_an_encounter_already_clearing_when_the_pilot_selects_auto():
    """A conflict while in STABILIZE (no take-over), the intruder turns away, and the pilot selects AUTO while the
    decision still holds clear: no GUIDED for that encounter."""
    p = Pipeline(CFG)
    own = lambda t: OwnshipState(t, 51.5, -0.1, 80.0, 30.0, 0.0, 0.0, 0.0, None)  # noqa: E731  hovering
    mode, modes, blocked = "STABILIZE", [], False
    for k in range(80):
        t = 0.5 * k
        # head-on from 400 m at 15 m/s; from 4 s on the intruder climbs away at 20 m/s, 100 m higher already
        up = 0.0 if t < 4.0 else 100.0 + 20.0 * (t - 4.0)
        r = _report(t, 400.0 - 15.0 * t, -15.0)
        r = TrafficReport(r.t_s, r.key, r.source, r.icao, r.callsign, r.lat_deg, r.lon_deg, 80.0 + up, r.alt_type,
                          r.vn_mps, r.ve_mps, 0.0 if t < 4.0 else -20.0, r.emitter_type)
        tick = p.step(t, [r], own(t), Autopilot(VehicleStatus(t, 1, mode, 0, True, 3, 2)))
        modes += [c.mode for c in tick.commands if hasattr(c, "mode")]
        d = tick.decision
        blocked = blocked or (d is not None and d.conflict and p.commander.state is State.MONITORING)
        if d is not None and d.reason.startswith("clear, holding"):
            mode = "AUTO"  # the pilot's switch, while the encounter is clearing
    assert blocked and mode == "AUTO"  # the scene happened as described
    assert modes == [] and not [e for e in p.commander.events if e.kind == "takeover"]


@pytest.mark.e2e
def test_a_service_killed_mid_avoidance_is_followed_by_one_that_gives_the_mission_back(tmp_path):
    """SIGKILL (no hand-back) while avoiding leaves the vehicle in GUIDED; the restarted service finds its
    control record, takes the vehicle up again and hands it back to AUTO — not to GUIDED."""
    from daa_service.clock import Clock
    from daa_service.service import Service
    from daa_service.sim.encounter import loopback_config
    from daa_service.sim.fake_vehicle import FakeVehicle

    async def scene():
        clock = Clock(SCALE)
        vehicle = FakeVehicle(sc.load(FIXTURES / "scenarios" / "headon.toml"), "tcpin:127.0.0.1:0", clock)
        vtask = asyncio.create_task(vehicle.run())
        await vehicle.endpoint.ready.wait()
        cfg = loopback_config(config_mod.replace(CFG, service={"state_dir": str(tmp_path)}),
                              vehicle.endpoint.bound_port, SCALE)
        first = Service(cfg, clock)
        run1 = asyncio.create_task(first.run())
        await until(lambda: first.commander.state is State.AVOIDING and vehicle.mode == "GUIDED", clock, 40)
        await until(lambda: (tmp_path / "control.json").exists(), clock, 2)
        run1.cancel()  # killed: nothing handed back
        await asyncio.gather(run1, return_exceptions=True)
        assert vehicle.mode == "GUIDED"
        second = Service(cfg, clock)
        run2 = asyncio.create_task(second.run())
        await until(lambda: vehicle.mode == "AUTO", clock, 60)
        await until(lambda: not (tmp_path / "control.json").exists(), clock, 5)
        second.stop()
        await run2
        vtask.cancel()
        await asyncio.gather(vtask, return_exceptions=True)
        return second.commander.events

    events = asyncio.run(scene())
    kinds = [(e.kind, e.mode) for e in events]
    assert kinds[0] == ("resumed", "AUTO") and ("handback", "AUTO") in kinds and ("handback_confirmed", "AUTO") in kinds


def test_a_control_record_is_trusted_only_when_it_is_this_vehicles_and_recent(tmp_path):
    from daa_service import control_record as cr

    cr.save(tmp_path, cr.ControlRecord("uav1", "AUTO", 1000.0))
    assert cr.load(tmp_path, "uav1", now_wall=1010.0).origin_mode == "AUTO"
    assert cr.load(tmp_path, "uav2", now_wall=1010.0) is None
    assert cr.load(tmp_path, "uav1", now_wall=1000.0 + cr.MAX_AGE_S + 1) is None
    assert (tmp_path / cr.FILE_NAME).stat().st_mode & 0o077 == 0  # not readable by others
    (tmp_path / cr.FILE_NAME).write_text("{not json")
    assert cr.load(tmp_path, "uav1") is None
    cr.clear(tmp_path)
    cr.clear(tmp_path)  # twice is fine
    assert cr.load(tmp_path, "uav1") is None


@pytest.mark.e2e
@pytest.mark.parametrize("same_key", [True, False])
def test_a_signed_autopilot_link_over_loopback(tmp_path, same_key):
    """The vehicle signs with its key (as ArduPilot after SETUP_SIGNING); a service with that key hears it and is
    heard; with another key every frame is refused and counted, and nothing is believed."""
    from daa_service.clock import Clock
    from daa_service.link import signing
    from daa_service.service import Service
    from daa_service.sim.encounter import loopback_config
    from daa_service.sim.fake_vehicle import FakeVehicle

    key = bytes(range(32))
    signing.write_key(tmp_path / "key", key if same_key else bytes(range(100, 132)))

    async def scene():
        clock = Clock(SCALE)
        vehicle = FakeVehicle(sc.load(FIXTURES / "scenarios" / "headon.toml"), "tcpin:127.0.0.1:0", clock,
                              signing_key=key)
        vtask = asyncio.create_task(vehicle.run())
        await vehicle.endpoint.ready.wait()
        cfg = loopback_config(config_mod.replace(CFG, mavlink={"signing_key_file": str(tmp_path / "key")}),
                              vehicle.endpoint.bound_port, SCALE)
        service = Service(cfg, clock)
        run = asyncio.create_task(service.run())
        counters = service.autopilot.endpoint.codec.counters
        if same_key:
            await until(lambda: service.ingest.ownship is not None and service.ingest.status is not None, clock, 10)
            await until(lambda: vehicle.codec.counters.frames > 3, clock, 5)  # our heartbeats, signed, accepted
        else:
            await until(lambda: counters.bad_signature > 3, clock, 10)  # its heartbeats (streams wait to be asked)
        heard = (service.ingest.status is not None, counters.bad_signature, vehicle.codec.counters.bad_signature)
        service.stop()
        await run
        vtask.cancel()
        await asyncio.gather(vtask, return_exceptions=True)
        return heard

    status_seen, refused_by_us, refused_by_vehicle = asyncio.run(scene())
    if same_key:
        assert status_seen and refused_by_us == 0 and refused_by_vehicle == 0
    else:
        assert not status_seen and refused_by_us > 3 and refused_by_vehicle > 0


def test_a_hostile_link_of_100k_frames_raises_nothing_and_commands_nothing():
    """The suite's short version of `daa-service bench fuzz` (1,000,000 frames there)."""
    from daa_service.fuzz import bench_fuzz

    r = bench_fuzz(100_000, seed=1)
    assert r["unhandled_exceptions"] == 0, r["first_exception"]
    assert r["commands_caused"] == 0 and r["rss_growth_mb"] < 20
    assert r["ownship_known"] and r["mode"] == "AUTO"  # the autopilot's own stream still believed
    assert r["bad_crc"] > 1000 and r["rejected"]["adsb_source"] > 100  # and the hostile part really was hostile


@pytest.mark.e2e
def test_a_failing_status_payload_is_contained_and_avoidance_goes_on():
    """The status bus's payloads fail (a bug in one): counted, the bus goes on, the vehicle is still avoided."""
    port = _free_tcp_port()
    cfg = config_mod.replace(CFG, status={"enabled": True, "listen": [f"tcp/127.0.0.1:{port}"]})
    seen = {}

    async def broken_status(vehicle, service, clock):
        original = service._payload

        def payload(topic, now):
            if topic == "alerts":
                raise KeyError("a bug in the alerts payload")
            return original(topic, now)

        service._payload = payload
        await until(lambda: service.status_errors >= 3 and service.bus.published > 5, clock, 30)
        await until(lambda: service.commander.state is State.AVOIDING, clock, 40)
        seen["errors"], seen["published"] = service.status_errors, service.bus.published

    res = asyncio.run(fly(sc.load(FIXTURES / "scenarios" / "headon.toml"), cfg, time_scale=SCALE, duration_s=60.0,
                          hook=broken_status))
    assert seen["errors"] >= 3 and seen["published"] > 5
    assert [e.kind for e in res.events].count("takeover") == 1 and res.final_mode == "AUTO"


def _free_tcp_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_a_guided_flights_hand_back_is_judged_on_the_way_back_to_its_target():
    """Taken over from GUIDED flying north to a position target 1 km east of it: while avoiding, the resume
    velocity heads for that target (the commander sends it back), at the take-over speed."""
    from daa_service.model import GuidedTarget, LocalPosition

    p = Pipeline(CFG)
    own = lambda t: OwnshipState(t, 51.5, -0.1, 80.0, 30.0, 5.0, 0.0, 0.0, None)  # noqa: E731
    target = GuidedTarget(0.0, 0.0, 1000.0, -30.0, True)
    here = LocalPosition(0.0, 0.0, 0.0, -30.0, 5.0, 0.0, 0.0)
    for k in range(10):  # the head-on from 400 m: the take-over comes within a few ticks
        t = 0.5 * k
        p.step(t, [_report(t, 400.0 - 15.0 * t, -15.0)], own(t),
               Autopilot(VehicleStatus(t, 1, "GUIDED", 0, True, 3, 2), None, target, None, here))
        if p.decider.avoiding:
            break
    assert p.decider.avoiding and p.commander.origin_target == target
    # now the autopilot reports our velocity target, not the flight's: the one taken over is what counts
    p.step(5.0, [_report(5.0, 325.0, -15.0)], own(5.0), Autopilot(VehicleStatus(5.0, 1, "GUIDED", 0, True, 3, 2),
                                                                    None, None, None, here))
    assert np.allclose(p.decider.resume_velocity[:2], [0.0, 5.0])
