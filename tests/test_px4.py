"""End to end on PX4's rules: the service (``autopilot_kind = "px4"``, MAVSDK) against the fake vehicle's PX4
personality over loopback TCP, in fast time. The same encounters and faults as test_e2e.py's ArduPilot ones."""

import asyncio

import pytest

from daa_service import config as config_mod
from daa_service.commander import State
from daa_service.config import Config
from daa_service.link.codec import MavCodec
from daa_service.link.mav import dialect as D
from daa_service.link.transport import Endpoint
from daa_service.sim.encounter import fly

from conftest import until
from test_e2e import CFG as ARDUPILOT_CFG, SCALE, SETTLE_S, assert_resolved_and_resumed, scenario

pytest.importorskip("mavsdk")
pytestmark = pytest.mark.e2e
CFG = config_mod.replace(ARDUPILOT_CFG, links={"autopilot_kind": "px4"},
                         commander={"takeover_from_modes": ("AUTO.MISSION", "AUTO.LOITER")})
SHIPPED = config_mod.replace(Config(), status={"enabled": False}, links={"autopilot_kind": "px4"},
                             commander={"takeover_from_modes": ("AUTO.MISSION", "AUTO.LOITER")})
MISSION = "AUTO.MISSION"
POSCTL_MAIN = 3  # PX4's main mode POSCTL: what a pilot's mode switch selects


def _service_modes(res):
    return [c[1].split()[1] for c in res.commands_seen if c[1].endswith("from 1/191")]


@pytest.mark.parametrize("name", ["crossing", "overtaking"])  # head-on: with the refused OFFBOARD below
def test_px4_encounter_is_resolved_in_offboard_and_the_mission_resumes(name):
    s = scenario(name)
    res = asyncio.run(fly(s, CFG, time_scale=SCALE, settle_s=SETTLE_S))
    assert_resolved_and_resumed(res, s, MISSION)
    assert _service_modes(res) == ["OFFBOARD", MISSION]  # OFFBOARD accepted at once: setpoints led the request
    assert res.health["accepted"]["ADSB_VEHICLE"] > 10
    assert res.health["links"]["autopilot"]["connected"]


def test_px4_two_intruders_with_the_shipped_default():
    s = scenario("two_suas")
    res = asyncio.run(fly(s, SHIPPED, time_scale=SCALE, settle_s=SETTLE_S))
    for i in range(len(s.intruders)):
        assert_resolved_and_resumed(res, s, MISSION, intruder=i)


async def _gcs(vehicle, clock, on_message=lambda *a: None):
    gcs = Endpoint("gcs", f"tcp:127.0.0.1:{vehicle.endpoint.bound_port}", MavCodec(255, 190), on_message,
                   clock.now)
    task = asyncio.create_task(gcs.run())
    await gcs.ready.wait()
    return gcs, task


def test_px4_pilot_mode_change_mid_avoidance_ends_our_control():
    seen = {}

    async def pilot(vehicle, service, clock):
        await until(lambda: service.commander.state is State.AVOIDING, clock, 40)
        await clock.sleep(2.0)
        gcs, task = await _gcs(vehicle, clock)
        gcs.send(gcs.codec.mav.command_long_encode(1, 1, D.MAV_CMD_DO_SET_MODE, 0,
                                                   D.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, POSCTL_MAIN, 0, 0, 0, 0, 0))
        await until(lambda: service.commander.state is State.LOCKED_OUT, clock, 3)
        seen["setpoints_at_override"] = vehicle.setpoints_received
        await clock.sleep(15.0)
        seen["setpoints_after"] = vehicle.setpoints_received
        task.cancel()

    res = asyncio.run(fly(scenario("headon"), CFG, time_scale=SCALE, duration_s=60.0, hook=pilot))
    assert res.final_mode == "POSCTL"
    assert seen["setpoints_after"] - seen["setpoints_at_override"] <= 2  # at most those already in flight
    assert _service_modes(res) == ["OFFBOARD"]  # never fought back
    kinds = [e.kind for e in res.events]
    assert "override" in kinds and "handback" not in kinds


def test_px4_stale_ownship_withholds_setpoints_and_a_long_blackout_meets_px4s_offboard_failsafe():
    """Short: setpoints withheld, then resumed, still OFFBOARD. Long: PX4 itself falls back to AUTO.LOITER once
    setpoints have stopped for its signal timeout + COM_OF_LOSS_T, and the service does not fight it."""
    seen = {}

    async def blackouts(vehicle, service, clock):
        await until(lambda: service.commander.state is State.AVOIDING, clock, 40)
        await clock.sleep(1.0)
        vehicle.silence_ownship(2.0)  # stale from 1.0 s: about 1 s without setpoints, below PX4's 1.5 s
        await clock.sleep(1.45)  # (a setpoint in flight through MAVSDK takes tenths of a second at this scale)
        seen["short_start"] = vehicle.setpoints_received
        await clock.sleep(0.3)
        seen["short_end"] = vehicle.setpoints_received
        await clock.sleep(2.0)
        seen["short_after"] = vehicle.setpoints_received
        seen["mode_after_short"] = vehicle.autopilot_mode
        vehicle.silence_ownship(6.0)
        await until(lambda: vehicle.autopilot_mode == "AUTO.LOITER", clock, 4.0)
        seen["failsafe"] = True

    res = asyncio.run(fly(scenario("headon"), CFG, time_scale=SCALE, duration_s=50.0, hook=blackouts))
    assert seen["short_end"] == seen["short_start"]
    assert seen["short_after"] > seen["short_end"] + 5
    assert seen["mode_after_short"] == "OFFBOARD"
    assert seen.get("failsafe")
    assert res.health["setpoints_withheld_stale"] > 10
    assert _service_modes(res) == ["OFFBOARD"]  # the failsafe's hold is not fought
    assert "override" in [e.kind for e in res.events]


def test_px4_service_stopping_mid_avoidance_hands_the_vehicle_back_to_the_mission():
    async def stop_early(vehicle, service, clock):
        await until(lambda: service.commander.state is State.AVOIDING, clock, 40)
        await clock.sleep(2.0)
        service.stop()

    res = asyncio.run(fly(scenario("headon"), CFG, time_scale=SCALE, duration_s=40.0, hook=stop_early))
    assert res.commands_seen[-1][1] == f"DO_SET_MODE {MISSION} from 1/191"
    assert res.final_mode == MISSION
    assert res.events[-1].kind == "handback" and res.events[-1].reason == "service stopping"


def test_px4_refuses_offboard_without_a_setpoint_stream_and_the_service_streams_first():
    seen = {}

    async def probe(vehicle, service, clock):
        await until(lambda: service.ingest.status is not None, clock, 10)
        acks = []
        gcs, task = await _gcs(vehicle, clock, lambda ep, msg, t: acks.append(msg)
                               if msg.get_type() == "COMMAND_ACK" else None)
        gcs.send(gcs.codec.mav.command_long_encode(1, 1, D.MAV_CMD_DO_SET_MODE, 0,
                                                   D.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 6, 0, 0, 0, 0, 0))
        await until(lambda: acks, clock, 3)
        seen["ack"], seen["mode"] = acks[0].result, vehicle.autopilot_mode
        task.cancel()

    res = asyncio.run(fly(scenario("headon"), CFG, time_scale=SCALE, settle_s=SETTLE_S, hook=probe))
    assert seen["ack"] == D.MAV_RESULT_TEMPORARILY_REJECTED and seen["mode"] == MISSION
    assert_resolved_and_resumed(res, scenario("headon"), MISSION)
    assert _service_modes(res) == ["OFFBOARD", MISSION]


def test_the_demo_flies_px4_through_mavsdk(tmp_path):
    """``daa-service demo --autopilot px4`` (on a shorter head-on, the cylinder): resolved, handed back to
    AUTO.MISSION."""
    import json
    import subprocess
    import sys

    from conftest import FIXTURES

    short = (FIXTURES / "scenarios" / "headon.toml").read_text().replace("duration_s = 110.0", "duration_s = 75.0")
    scen = tmp_path / "headon.toml"
    scen.write_text(short)
    conf = tmp_path / "cylinder.toml"  # the scripted scenario's scale (test_e2e.py's CFG): a quick hand-back
    conf.write_text('[status]\nenabled = false\n[detection]\nalerter = "cylinder"\n'
                    '[resolution]\nlaw = "perpendicular"\nvertical = "off"\n')
    out = subprocess.run([sys.executable, "-m", "daa_service", "demo", "--autopilot", "px4", "--json", "--scenario",
                          str(scen), "--config", str(conf), "--out", str(tmp_path)], capture_output=True, text=True,
                         timeout=120)
    assert out.returncode == 0, out.stdout + out.stderr
    summary = json.loads(out.stdout.splitlines()[-1])
    assert summary["autopilot"] == "px4" and summary["clock"] == "real time ×10"
    assert summary["resolved"] and summary["mission_resumed"] and len(summary["takeover_s"]) == 1


def test_the_px4_backend_speaks_mavsdk_urls_and_hands_on_messages_in_pymavlink_shape():
    from daa_service.link.connstr import parse_connection_string
    from daa_service.link.px4 import DirectMessage, fields_of, mavsdk_url
    from daa_service.link import outbound
    from daa_service.model import Setpoint

    urls = {s: mavsdk_url(parse_connection_string(s)) for s in (
        "udpin:127.0.0.1:14540", "udpout:10.0.0.2:14580", "tcp:127.0.0.1:5760", "tcpin:0.0.0.0:5760",
        "/dev/ttyTHS1,921600")}
    assert urls == {"udpin:127.0.0.1:14540": "udpin://127.0.0.1:14540",
                    "udpout:10.0.0.2:14580": "udpout://10.0.0.2:14580", "tcp:127.0.0.1:5760": "tcpout://127.0.0.1:5760",
                    "tcpin:0.0.0.0:5760": "tcpin://0.0.0.0:5760", "/dev/ttyTHS1,921600": "serial:///dev/ttyTHS1:921600"}
    msg = DirectMessage("HEARTBEAT", 4, 1, {"custom_mode": 50593792, "autopilot": 12, "base_mode": 29, "type": 2})
    assert (msg.get_type(), msg.get_srcSystem(), msg.get_srcComponent(), msg.custom_mode) == ("HEARTBEAT", 4, 1,
                                                                                              50593792)
    with pytest.raises(AttributeError):
        msg.lat  # noqa: B018
    mav = D.MAVLink(None, srcSystem=1, srcComponent=191)
    fields = fields_of(outbound.velocity_setpoint(mav, 4, 1, Setpoint(1.0, -2.0, 0.5, None), 1234))
    assert fields["type_mask"] == outbound.VELOCITY_MASK
    assert (fields["vx"], fields["vy"], fields["vz"]) == (1.0, -2.0, 0.5)
    assert "mavpackettype" not in fields and fields["target_system"] == 4
    from daa_service.link.mav import mode_name, set_mode_params
    assert mode_name(50593792, D.MAV_AUTOPILOT_PX4) == "AUTO.LOITER"  # main 4, sub 3
    assert set_mode_params("AUTO.MISSION", "px4") == (1.0, 4.0, 4.0) and set_mode_params("GUIDED", "ardupilot")[1] == 4
