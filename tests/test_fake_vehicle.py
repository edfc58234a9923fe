"""The fake vehicle behaves like ArduCopter to a companion on a real TCP socket."""

import asyncio
import collections

import pytest

from daa_service.clock import Clock
from daa_service.link import tlog
from daa_service.link.codec import MavCodec
from daa_service.link.mav import dialect as D
from daa_service.link.transport import Endpoint
from daa_service.sim import scenario as sc
from daa_service.sim.fake_vehicle import FakeVehicle

from conftest import FIXTURES, ROOT

SCALE = 4.0


class Companion:
    def __init__(self, port, clock):
        self.msgs = collections.defaultdict(list)
        self.clock = clock
        self.ep = Endpoint("companion", f"tcp:127.0.0.1:{port}", MavCodec(1, 191), self._rx, clock.now)
        self.task = asyncio.create_task(self.ep.run())

    def _rx(self, ep, msg, t):
        self.msgs[msg.get_type()].append((t, msg))

    @property
    def mav(self):
        return self.ep.codec.mav

    def command(self, cmd, *params):
        params = list(params) + [0] * (7 - len(params))
        self.ep.send(self.mav.command_long_encode(1, 1, cmd, 0, *params))

    def set_mode(self, mode_number):
        self.command(D.MAV_CMD_DO_SET_MODE, D.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, mode_number)

    def velocity(self, vn, ve, vd):
        self.ep.send(self.mav.set_position_target_local_ned_encode(0, 1, 1, D.MAV_FRAME_LOCAL_NED, 3527,
                                                                  0, 0, 0, vn, ve, vd, 0, 0, 0, 0, 0))

    def acks(self, cmd):
        return [m.result for _, m in self.msgs["COMMAND_ACK"] if m.command == cmd]


async def started(vehicle_spec=sc.VehicleSpec(), intruders=(), replay=None, record=None):
    clock = Clock(SCALE)
    v = FakeVehicle(sc.Scenario(vehicle=vehicle_spec, intruders=intruders), "tcpin:127.0.0.1:0", clock,
                    replay=replay, record=record)
    task = asyncio.create_task(v.run())
    await v.endpoint.ready.wait()
    c = Companion(v.endpoint.bound_port, clock)
    await c.ep.ready.wait()
    return clock, v, c, task


async def stop(*tasks):
    for t in tasks:
        t.cancel()
    await asyncio.gather(*tasks, return_exceptions=True)


async def test_quiet_until_asked_then_honours_set_message_interval():
    clock, v, c, task = await started(sc.VehicleSpec(quiet_until_asked=True))
    await clock.sleep(2.0)
    assert c.msgs["HEARTBEAT"] and not c.msgs["GLOBAL_POSITION_INT"]
    c.command(D.MAV_CMD_SET_MESSAGE_INTERVAL, D.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, 200_000)  # 5 Hz
    await clock.sleep(4.2)
    times = [t for t, _ in c.msgs["GLOBAL_POSITION_INT"]]
    assert c.acks(D.MAV_CMD_SET_MESSAGE_INTERVAL) == [D.MAV_RESULT_ACCEPTED]
    assert 4.0 < len(times) / (times[-1] - times[0] + 0.2) < 6.0
    assert not c.msgs["ATTITUDE"]  # only what was asked for
    await stop(task, c.task)


async def test_arm_take_off_in_guided_then_fly_a_velocity():
    clock, v, c, task = await started(sc.VehicleSpec(airborne=False, mission=()))
    await clock.sleep(0.5)
    assert v.landed and not v.armed
    c.set_mode(4)
    c.command(D.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    c.command(D.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 10.0)
    await clock.sleep(1.0)
    c.velocity(3.0, 0.0, 0.0)  # ignored while the GUIDED take-off still climbs, as ArduCopter does
    await clock.sleep(0.5)
    assert abs(v.loop.state.vel[0]) < 0.1
    await clock.sleep(7.0)
    assert -v.loop.state.pos[2] == pytest.approx(10.0, abs=0.6)
    for _ in range(30):
        c.velocity(3.0, 0.0, 0.0)
        await clock.sleep(0.1)
    assert v.loop.state.vel[0] == pytest.approx(3.0, abs=0.2)
    assert c.acks(D.MAV_CMD_COMPONENT_ARM_DISARM) == [D.MAV_RESULT_ACCEPTED]
    assert c.acks(D.MAV_CMD_NAV_TAKEOFF) == [D.MAV_RESULT_ACCEPTED]
    hb = c.msgs["HEARTBEAT"][-1][1]
    assert hb.custom_mode == 4 and hb.base_mode & D.MAV_MODE_FLAG_SAFETY_ARMED
    assert hb.autopilot == D.MAV_AUTOPILOT_ARDUPILOTMEGA and hb.type == D.MAV_TYPE_QUADROTOR
    await stop(task, c.task)


async def test_guided_stops_three_seconds_after_the_last_setpoint():
    clock, v, c, task = await started(sc.VehicleSpec(start_mode="GUIDED"))
    for _ in range(40):
        c.velocity(5.0, 0.0, 0.0)
        await clock.sleep(0.1)
    assert v.loop.state.vel[0] == pytest.approx(5.0, abs=0.2)
    await clock.sleep(2.5)
    assert v.loop.state.vel[0] == pytest.approx(5.0, abs=0.2)  # still flying the last setpoint
    await clock.sleep(4.0)
    assert abs(v.loop.state.vel[0]) < 0.5  # stopped
    await stop(task, c.task)


async def test_auto_resumes_the_current_item_after_guided():
    spec = sc.VehicleSpec(mission=((40.0, 0.0, 30.0), (40.0, 300.0, 30.0)), wp_speed_mps=8.0)
    clock, v, c, task = await started(spec)
    await clock.sleep(10.0)
    assert v.wp_index == 1
    c.set_mode(4)
    for _ in range(30):
        c.velocity(0.0, -4.0, 0.0)
        await clock.sleep(0.1)
    c.set_mode(3)
    await clock.sleep(0.5)
    assert v.mode == "AUTO" and v.wp_index == 1
    assert c.acks(D.MAV_CMD_DO_SET_MODE) == [D.MAV_RESULT_ACCEPTED] * 2
    await clock.sleep(5.0)
    assert v.loop.state.vel[1] > 3.0  # heading east again, for item 1
    c.set_mode(99)
    await clock.sleep(0.3)
    assert c.acks(D.MAV_CMD_DO_SET_MODE)[-1] == D.MAV_RESULT_DENIED
    await stop(task, c.task)


async def test_scripted_intruders_as_adsb_with_turns_climbs_and_dropouts():
    straight = sc.IntruderSpec(icao=0x1, start_n_m=500, course_deg=270, speed_mps=20, report_hz=2)
    turning = sc.IntruderSpec(icao=0x2, start_n_m=-500, speed_mps=30, turn_rate_degps=6, report_hz=2)
    climbing = sc.IntruderSpec(icao=0x3, start_e_m=800, speed_mps=10, climb_mps=3, report_hz=2,
                               dropout_probability=0.5)
    clock, v, c, task = await started(intruders=(straight, turning, climbing))
    await clock.sleep(10.0)
    by = collections.defaultdict(list)
    for _, m in c.msgs["ADSB_VEHICLE"]:
        by[m.ICAO_address].append(m)
    assert 17 <= len(by[1]) <= 22 and 17 <= len(by[2]) <= 22
    assert 4 <= len(by[3]) <= 16  # half dropped
    assert all(abs(m.heading - 27000) < 5 and abs(m.hor_velocity - 2000) < 5 for m in by[1])
    headings = [m.heading / 100 for m in by[2]]
    assert headings[-1] - headings[0] == pytest.approx(6 * 0.5 * (len(headings) - 1), abs=4)
    assert all(m.ver_velocity == 300 for m in by[3])
    assert by[3][-1].altitude > by[3][0].altitude
    await stop(task, c.task)


async def test_replays_a_real_sitl_log_until_commanded_then_flies_on_from_the_last_state():
    log = FIXTURES / "arducopter_handover.tlog"
    recorded = [m for _, m in tlog.read(log) if m.get_type() == "GLOBAL_POSITION_INT"]
    clock, v, c, task = await started(replay=str(log))
    await clock.sleep(3.0)
    got = [m for _, m in c.msgs["GLOBAL_POSITION_INT"]]
    assert len(got) > 20 and v.replaying
    assert [(m.lat, m.lon, m.time_boot_ms) for m in got[:10]] == [(m.lat, m.lon, m.time_boot_ms) for m in recorded[:10]]
    last = got[-1]
    c.set_mode(4)
    await clock.sleep(1.0)
    assert not v.replaying and v.mode == "GUIDED"
    after = [m for _, m in c.msgs["GLOBAL_POSITION_INT"]][-1]
    assert abs(after.lat - last.lat) < 500 and abs(after.lon - last.lon) < 800  # within a few metres
    assert after.time_boot_ms > last.time_boot_ms  # the vehicle's clock carries on
    assert after.relative_alt == pytest.approx(last.relative_alt, abs=1500)
    await stop(task, c.task)


async def test_records_the_session_as_a_tlog_that_pymavlink_reads(tmp_path):
    from pymavlink import mavutil

    path = tmp_path / "session.tlog"
    clock, v, c, task = await started(record=str(path))
    await clock.sleep(1.5)
    c.set_mode(5)
    await clock.sleep(0.5)
    await stop(task, c.task)
    ours = collections.Counter((m.get_type(), m.get_srcComponent()) for _, m in tlog.read(path))
    assert ours[("HEARTBEAT", 1)] >= 1 and ours[("COMMAND_LONG", 191)] == 1 and ours[("COMMAND_ACK", 1)] == 1
    conn = mavutil.mavlink_connection(str(path), dialect="ardupilotmega")
    theirs = collections.Counter()
    while (m := conn.recv_match()) is not None:
        theirs[(m.get_type(), m.get_srcComponent())] += 1
    assert theirs == ours
    stamps = [t for t, _ in tlog.read(path)]
    assert stamps == sorted(stamps)


def test_real_sitl_traffic_decodes_through_ingest():
    """The recorded ArduCopter SITL stream (ownship + simulated ADS-B) passes our validation."""
    from daa_service.config import IngestConfig, MavlinkConfig
    from daa_service.link.ingest import Ingest

    ing = Ingest(MavlinkConfig(), IngestConfig())
    t0 = None
    for t, m in tlog.read(FIXTURES / "arducopter_auto_mission.tlog"):
        t0 = t0 or t
        ing.handle(m, t - t0)
    assert ing.accepted["GLOBAL_POSITION_INT"] > 1000
    assert ing.accepted["ADSB_VEHICLE"] > 100
    assert ing.status.mode == "AUTO" and ing.status.armed
    assert ing.home.lat_deg == pytest.approx(51.5, abs=1e-3)
    assert set(ing.rejected) == {"ownship_no_fix"}  # only the samples from before the GPS fix
    assert len({k for k in ing.traffic}) >= 1


_DEMO = (ROOT / "daa_service" / "presets" / "demo_headon.toml").read_text()


@pytest.mark.parametrize("edit, says", [
    (("report_hz = 2.0", "report_hz = 0.0"), "key 'intruder[0].report_hz': got 0.0, expected a number above 0"),
    (("duration_s = 170.0", "duration_s = -1"), "key 'duration_s': got -1.0"),
    (("miss_distance_m = 0.0", "miss_distance_m = nan"), "key 'intruder[0].miss_distance_m': got nan"),
    (("icao = 0xA0C001", "icao = 0x1FFFFFF"), "key 'intruder[0].icao': got 33554431, expected a number from 0 to "
                                             "16777215"),
    (("wp_speed_mps = 5.0", "wp_speed_mps = -5.0"), "key 'vehicle.wp_speed_mps'"),
    (('start_mode = "AUTO"', 'start_mode = "SPORTY"'), "key 'vehicle.start_mode': got 'SPORTY', expected one of"),
    (("mission = [[700.0, 0.0, 30.0], [700.0, 200.0, 30.0]]", "mission = []"), "AUTO needs at least one waypoint"),
    (("mission = [[700.0, 0.0, 30.0], [700.0, 200.0, 30.0]]", "mission = [[700.0, inf, 30.0]]"),
     "key 'vehicle.mission'"),
])
def test_a_scenario_out_of_range_is_named_at_load(tmp_path, edit, says):
    """Types were checked, ranges were not: a 0 Hz report rate, a NaN miss or an unknown start mode failed with a
    traceback inside the fake vehicle."""
    from daa_service.config import ConfigError

    assert edit[0] in _DEMO
    p = tmp_path / "bad.toml"
    p.write_text(_DEMO.replace(edit[0], edit[1], 1))
    with pytest.raises(ConfigError) as exc:
        sc.load(p)
    assert says in str(exc.value) and str(p) in str(exc.value)


def test_every_scenario_number_has_a_range_and_the_shipped_ones_are_within_them():
    import dataclasses
    import glob

    for cls, prefix in ((sc.Scenario, ""), (sc.VehicleSpec, "vehicle."), (sc.IntruderSpec, "intruder.")):
        for f in dataclasses.fields(cls):
            if f.type in ("float", "int"):
                assert prefix + f.name in sc._RANGES, prefix + f.name
    for path in glob.glob(str(FIXTURES / "scenarios" / "*.toml")):
        sc.load(path)
