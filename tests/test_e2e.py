"""End to end: the service against the fake vehicle over loopback TCP, in fast time."""

import asyncio

import numpy as np
import pytest

from daa_service.commander import State
from daa_service.config import Config
from daa_service.link.codec import MavCodec
from daa_service.link.mav import dialect as D
from daa_service.link.transport import Endpoint
from daa_service.sim import scenario as sc
from daa_service.sim.encounter import fly

from conftest import FIXTURES

pytestmark = pytest.mark.e2e
SCALE = 8.0
CFG = Config()
H, V = CFG.detection.horizontal_protection_m, CFG.detection.vertical_protection_m


async def until(cond, clock, timeout_s):
    t0 = clock.now()
    while not cond():
        if clock.now() - t0 > timeout_s:
            raise AssertionError("condition not reached in time")
        await clock.sleep(0.05)


def scenario(name):
    return sc.load(FIXTURES / "scenarios" / f"{name}.toml")


def assert_resolved_and_resumed(res, s):
    sep = res.separation(H, V)
    assert not sep.lost, f"lost separation: {sep}"
    kinds = [e.kind for e in res.events]
    assert kinds.count("takeover") == 1 and kinds.count("handback_confirmed") == 1, kinds  # no flip-flop
    assert res.final_mode == "AUTO"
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
    unequipped = asyncio.run(fly(s, None, time_scale=20.0))
    assert unequipped.separation(H, V).lost  # the geometry really is a conflict
    res = asyncio.run(fly(s, CFG, time_scale=SCALE))
    assert_resolved_and_resumed(res, s)
    assert res.health["links"]["autopilot"]["bad_crc"] == 0
    assert res.health["accepted"]["ADSB_VEHICLE"] > 10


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
