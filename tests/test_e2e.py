"""End to end: the service against the fake vehicle over loopback TCP, in fast time."""

import asyncio
import logging
import functools

import numpy as np
import pytest

from daa_service.clock import run_virtual
from daa_service.commander import State
from daa_service import config as config_mod
from daa_service.config import Config
from daa_service.link.codec import MavCodec
from daa_service.link.mav import dialect as D
from daa_service.link.transport import Endpoint
from daa_service.sim import scenario as sc
from daa_service.sim.encounter import fly

from conftest import FIXTURES, until

pytestmark = pytest.mark.e2e
SCALE = 8.0
# The scripted scenarios are scaled to the 150 m / 40 m cylinder baseline, level flight (the status bus has its
# own tests).
CFG = config_mod.replace(Config(), status={"enabled": False}, detection={"alerter": "cylinder"},
                         resolution={"law": "perpendicular", "vertical": "off"})  # the status bus has its own tests
H, V = CFG.detection.horizontal_protection_m, CFG.detection.vertical_protection_m


def scenario(name):
    return sc.load(FIXTURES / "scenarios" / f"{name}.toml")


def assert_resolved_and_resumed(res, s, mission_mode="AUTO", intruder=0):
    sep = res.separation(H, V, intruder)
    assert not sep.lost, f"lost separation: {sep}"
    kinds = [e.kind for e in res.events]
    assert kinds.count("takeover") == 1 and kinds.count("handback_confirmed") == 1, kinds  # no flip-flop
    assert res.final_mode == mission_mode
    assert res.health["setpoints_sent"] > 50
    # The mission resumed: after the hand-back the vehicle closes on the waypoint it was flying to.
    t_back = res.event_times("handback_confirmed")[0]
    wp = np.array(s.vehicle.mission[0][:2])
    at_back = next(r for r in res.trace if r.t_s >= t_back)
    end = res.trace[-1]
    flown = end.t_s - at_back.t_s
    closed = np.linalg.norm(wp - at_back.pos[:2]) - np.linalg.norm(wp - end.pos[:2])
    assert closed > 0.6 * s.vehicle.wp_speed_mps * min(flown, 30.0) or res.wp_index >= 1


@pytest.mark.parametrize("name", ["headon", "crossing"])
def test_encounter_is_resolved_and_the_mission_resumes(name):
    s = scenario(name)
    unequipped = run_virtual(fly(s, None, virtual=True, settle_s=SETTLE_S))
    assert unequipped.separation(H, V).lost  # the geometry really is a conflict
    res = run_virtual(fly(s, CFG, virtual=True, settle_s=SETTLE_S))  # simulated time, real sockets
    assert_resolved_and_resumed(res, s)
    assert res.health["links"]["autopilot"]["bad_crc"] == 0
    assert res.health["accepted"]["ADSB_VEHICLE"] > 10
    # COLLISION reports as ArduPilot sends them: the threat we avoid, with our action, then its all-clear.
    reports = [m for _, m in res.collisions]
    assert any(m.action == D.MAV_COLLISION_ACTION_MOVE_PERPENDICULAR and m.threat_level > 0 for m in reports)
    assert reports[-1].threat_level == D.MAV_COLLISION_THREAT_LEVEL_NONE
    assert all(m.id == s.intruders[0].icao and m.src == D.MAV_COLLISION_SRC_ADSB for m in reports)


def test_a_vehicle_above_the_ceiling_is_said_so_and_never_climbs_to_avoid(caplog):
    """The head-on flown 30 m above home with the ceiling set at 25 m: the service warns once that the vehicle is
    above it (the avoidance has one vertical sense fewer), health says so, and the escape resolves the
    encounter without climbing."""
    s = scenario("headon")
    cfg = config_mod.replace(CFG, resolution={"max_alt_rel_m": 25.0})
    with caplog.at_level(logging.INFO, logger="daa_service.service"):
        res = run_virtual(fly(s, cfg, virtual=True, settle_s=SETTLE_S))
    assert_resolved_and_resumed(res, s)
    above = [r for r in caplog.records if "above the ceiling (resolution.max_alt_rel_m = 25)" in r.getMessage()]
    assert len(above) == 1 and above[0].levelno == logging.WARNING
    assert res.health["outside_altitude_limits"] == "above"
    start = -res.trace[0].pos[2]
    assert max(-r.pos[2] for r in res.trace) < start + 1.0  # never climbed


def test_a_guided_flight_resumes_its_target_after_the_avoidance():
    s = scenario("guided_headon")
    res = asyncio.run(fly(s, CFG, time_scale=SCALE, settle_s=SETTLE_S))
    assert not res.separation(H, V).lost
    kinds = [e.kind for e in res.events]
    assert kinds.count("takeover") == 1 and kinds.count("handback") == 1, kinds
    handback = next(e for e in res.events if e.kind == "handback")
    assert "resuming the GUIDED target (700, 0, -30)" in handback.reason and handback.mode == "GUIDED"
    assert res.final_mode == "GUIDED"
    # After the hand-back the vehicle flies on toward its target at its own speed: the flight resumed.
    target = np.array(s.vehicle.guided_target[:2])
    t_back = handback.t_s
    at_back = next(r for r in res.trace if r.t_s >= t_back + 1.0)
    end = res.trace[-1]
    closed = np.linalg.norm(target - at_back.pos[:2]) - np.linalg.norm(target - end.pos[:2])
    assert closed > 0.8 * s.vehicle.wp_speed_mps * (end.t_s - at_back.t_s - 5.0), (closed, at_back.pos, end.pos)


def test_pilot_mode_change_mid_avoidance_ends_our_control():
    seen = {}

    async def pilot(vehicle, service, clock):
        await until(lambda: service.commander.state is State.AVOIDING, clock, 40)
        await clock.sleep(2.0)
        gcs = Endpoint("gcs", f"tcp:127.0.0.1:{vehicle.endpoint.bound_port}", MavCodec(255, 190),
                       lambda *a: None, clock.now)
        task = asyncio.create_task(gcs.run())
        await gcs.ready.wait()
        gcs.send(gcs.codec.mav.command_long_encode(1, 1, D.MAV_CMD_DO_SET_MODE, 0,
                                                   D.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 5, 0, 0, 0, 0, 0))
        await until(lambda: service.commander.state is State.LOCKED_OUT, clock, 3)
        seen["setpoints_at_override"] = vehicle.setpoints_received
        seen["t_override"] = clock.now()
        await clock.sleep(15.0)
        seen["setpoints_after"] = vehicle.setpoints_received
        task.cancel()

    res = asyncio.run(fly(scenario("headon"), CFG, time_scale=SCALE, duration_s=60.0, hook=pilot))
    assert res.final_mode == "LOITER"
    assert seen["setpoints_after"] - seen["setpoints_at_override"] <= 1  # at most one already in flight
    modes_by_service = [c for c in res.commands_seen if c[1].endswith("from 1/191")]
    assert [c[1].split()[1] for c in modes_by_service] == ["GUIDED"]  # never fought back
    kinds = [e.kind for e in res.events]
    assert "override" in kinds and "handback" not in kinds


def test_stale_ownship_stops_setpoints_until_fresh_again():
    seen = {}

    async def blackout(vehicle, service, clock):
        await until(lambda: service.commander.state is State.AVOIDING, clock, 40)
        await clock.sleep(1.0)
        vehicle.silence_ownship(4.0)
        t0 = clock.now()
        await clock.sleep(1.3)  # ownship older than 1 s from here on
        seen["during_start"] = vehicle.setpoints_received
        await clock.sleep(2.5)
        seen["during_end"] = vehicle.setpoints_received
        await clock.sleep(2.0)  # fresh again
        seen["after"] = vehicle.setpoints_received
        seen["t0"] = t0

    res = asyncio.run(fly(scenario("headon"), CFG, time_scale=SCALE, duration_s=50.0, hook=blackout))
    assert seen["during_end"] == seen["during_start"]
    assert seen["after"] > seen["during_end"] + 5
    assert res.health["setpoints_withheld_stale"] > 10


def test_link_loss_and_reconnection_mid_flight():
    async def cut(vehicle, service, clock):
        await until(lambda: service.ingest.ownship is not None, clock, 10)
        await clock.sleep(1.0)
        for peer in list(vehicle.endpoint._peers):
            peer.transport.abort()  # drop the companion's TCP connection

    s = scenario("headon")
    res = asyncio.run(fly(s, CFG, time_scale=SCALE, hook=cut))
    assert res.health["links"]["autopilot"]["reconnects"] >= 1
    assert_resolved_and_resumed(res, s)


def test_service_stopping_mid_avoidance_hands_the_vehicle_back():
    async def stop_early(vehicle, service, clock):
        await until(lambda: service.commander.state is State.AVOIDING, clock, 40)
        await clock.sleep(2.0)
        service.stop()

    res = asyncio.run(fly(scenario("headon"), CFG, time_scale=SCALE, duration_s=40.0, hook=stop_early))
    assert res.commands_seen[-1][1] == "DO_SET_MODE AUTO from 1/191"
    assert res.final_mode == "AUTO"
    assert res.events[-1].kind == "handback" and res.events[-1].reason == "service stopping"


def test_traffic_from_a_separate_adsb_receiver_link():
    """Several endpoints at once: ownship from the autopilot, traffic from an ADS-B receiver on UDP."""
    import socket as _socket

    with _socket.socket(_socket.AF_INET, _socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        adsb_port = s.getsockname()[1]
    seen = {}

    async def receiver(vehicle, service, clock):
        rx = Endpoint("receiver", f"udpout:127.0.0.1:{adsb_port}", MavCodec(1, 156), lambda *a: None, clock.now)
        task = asyncio.create_task(rx.run())
        await rx.ready.wait()
        await until(lambda: service.ingest.ownship is not None, clock, 10)
        o = service.ingest.ownship
        for _ in range(5):
            rx.send(rx.codec.mav.adsb_vehicle_encode(
                0xBEEF01, int((o.lat_deg + 0.002) * 1e7), int(o.lon_deg * 1e7), D.ADSB_ALTITUDE_TYPE_GEOMETRIC,
                int(o.alt_msl_m * 1000), 18000, 1000, 0, b"RX1", 1, 0, 0x1F, 1200))
            await clock.sleep(0.5)
        seen["traffic"] = dict(service.ingest.traffic)
        seen["adsb_link"] = service.endpoints["adsb"].counters.frames
        task.cancel()

    cfg = config_mod.replace(CFG, links={"adsb": f"udpin:127.0.0.1:{adsb_port}"})
    s = sc.Scenario("quiet", 10.0, sc.VehicleSpec(), ())
    asyncio.run(fly(s, cfg, time_scale=2.0, duration_s=6.0, hook=receiver, keep_links=True))
    assert "icao:BEEF01" in seen["traffic"] and seen["adsb_link"] >= 3


def test_service_tick_with_the_suas_alerter():
    """The alerter drives the tick: takeover at the sUAS corrective level, one hand-back, alerts carry reasons.

    The perpendicular baseline at small-UAS speeds cannot keep the full 2000 ft sUAS well clear in this
    head-on (the avoidance-laws issue is about that); here we check the wiring and that it still helps a lot.
    """
    cfg = config_mod.replace(CFG, detection={"alerter": "sUAS"}, resolution={"avoid_speed_mps": 10.0})
    # the 2000 ft volume is left ~30 s after the pass and the alerter's hysteresis holds a few seconds more: the
    # hand-back comes near 100 s, so fly past the scenario's 110 s
    res = run_virtual(fly(scenario("headon"), cfg, virtual=True, duration_s=140.0, settle_s=SETTLE_S))
    kinds = [e.kind for e in res.events]
    assert kinds.count("takeover") == 1 and kinds.count("handback_confirmed") == 1
    assert "sUAS level 2" in res.events[0].reason
    assert res.final_mode == "AUTO"
    assert res.separation(H, V).min_horizontal_m > 300.0  # unequipped: ~0 m


_SEVERAL = ("two_suas", "three_suas")  # scripted inside the small-UAS well clear: flown with the shipped default
_SINGLE_SUAS = ("headon_suas", "crossing_suas", "overtaking_suas")  # the same, one intruder: the default flies them


POOL_WORKERS = 2
SETTLE_S = 20.0  # a flight ends this long after the hand-back once its intruders are past (a flip-flop shows sooner)


def _fly_law(job: tuple[str, str]) -> tuple[str, str, str]:
    """One law on one scripted encounter, in a worker process: ``(law, scenario, what went wrong or "")``.

    Single intruders fly the cylinder configuration with a 200 m aim (``CFG``); several intruders the shipped
    default (sUAS well clear), with the law swapped in; "default": exactly as it ships, on any scenario."""
    law, name = job
    s = scenario(name)
    shipped = name in _SEVERAL or law == "default"  # judged against the shipped alerter's volume
    if shipped:
        cfg = config_mod.replace(Config(), status={"enabled": False})
        if law != "default":
            cfg = config_mod.replace(cfg, resolution={"law": law})
    else:
        cfg = config_mod.replace(CFG, resolution={"law": law, "required_miss_m": 200.0})
    # on simulated time (the loop's clock jumps to its next timer; the sockets are real): no flight waits on
    # the wall clock, and none is disturbed by the others sharing the machine
    res = run_virtual(fly(s, cfg, virtual=True, settle_s=SETTLE_S))
    try:
        if shipped:
            from daa_service.detection.detector import make_detector

            det = make_detector(cfg.detection)
            kinds = [e.kind for e in res.events]
            assert kinds.count("takeover") == 1 and kinds.count("handback_confirmed") == 1, kinds
            assert res.final_mode == "AUTO", res.final_mode
            for i in range(len(s.intruders)):
                sep = res.separation(det.volume_horizontal_m, det.volume_vertical_m, i)
                assert not sep.lost, (i, sep)
        else:
            assert_resolved_and_resumed(res, s)
            if name != "overtaking":  # the 200 m aim flown: the seed laws' required miss distance
                assert res.separation(H, V).min_horizontal_m > 180.0, res.separation(H, V)
        # the COLLISION reports name the law's action (MOVE_HORIZONTALLY for the seed laws)
        from daa_service.resolution import make_law

        action = getattr(D, f"MAV_COLLISION_ACTION_{make_law(cfg.resolution).collision_action}")
        assert any(m.action == action for _, m in res.collisions), "no COLLISION report with the law's action"
    except AssertionError as exc:
        timeline = ", ".join(f"{e.kind} {e.t_s:.1f} s ({e.reason[:60]})" for e in res.events)
        return law, name, f"{str(exc).splitlines()[0] if str(exc) else 'assertion failed'} [events: {timeline}]"
    return law, name, ""


@pytest.mark.timeout(600)  # twenty-one flights, two at a time on simulated time
def test_every_law_flies_every_scripted_encounter_end_to_end():
    """Each seed law, the baseline and the shipped default on the fake vehicle over loopback — head-on,
    crossing, overtaking, two and three intruders: resolved, one take-over and one hand-back, the mission
    resumed. The laws fly the single intruders with the cylinder and a 200 m aim; the default (sUAS alerter, dg
    through the bands arbiter, vertical escape) flies them as it ships, scripted for its volume (`*_suas`: each
    intruder inside the small-UAS well clear, met 100 s in), and every law flies the two and three intruders
    so (each passing outside the well clear). (perpendicular's head-on and crossing have tests of their own.)
    Two flights at a time: they are independent (the suite's other worker runs another module meanwhile)."""
    from concurrent.futures import ProcessPoolExecutor

    from daa_service.detection.detector import make_detector

    det = make_detector(Config().detection)
    for name in (*_SEVERAL, *_SINGLE_SUAS):  # unequipped each would lose well clear: the misses are inside it
        assert all(i.miss_distance_m < det.volume_horizontal_m and abs(i.vertical_offset_m) < det.volume_vertical_m
                   for i in scenario(name).intruders)
    jobs = [(law, name) for name in _SEVERAL for law in ("default", "perpendicular", "ndi", "adrc")]  # longest first
    jobs += [("default", name) for name in _SINGLE_SUAS]
    jobs += [(law, name) for name in ("headon", "crossing") for law in ("dg", "ndi", "adrc")]
    jobs += [(law, "overtaking") for law in ("perpendicular", "adrc", "dg", "ndi")]
    assert _unequipped_loses_separation("overtaking")
    with ProcessPoolExecutor(POOL_WORKERS) as pool:
        failures = [f"{law} on {name}: {why}" for law, name, why in pool.map(_fly_law, jobs) if why]
    assert not failures, "\n".join(failures)


@functools.cache
def _unequipped_loses_separation(name: str) -> bool:
    """The geometry really is a conflict: unequipped, it loses the cylinder's separation."""
    return run_virtual(fly(scenario(name), None, virtual=True, settle_s=SETTLE_S)).separation(H, V).lost
