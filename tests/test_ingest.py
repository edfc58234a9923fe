"""Ingest: MAVLink → SI domain types, and every rejection reason."""

import math

import pytest

from daa_service.config import IngestConfig, MavlinkConfig
from daa_service.link.codec import MavCodec
from daa_service.link import outbound
from daa_service.link.ingest import BootClock, Ingest
from daa_service.link.mav import dialect as D
from daa_service.model import AltitudeType, TrafficSource

ALL_FLAGS = D.ADSB_FLAGS_VALID_COORDS | D.ADSB_FLAGS_VALID_ALTITUDE | D.ADSB_FLAGS_VALID_HEADING | \
    D.ADSB_FLAGS_VALID_VELOCITY | D.ADSB_FLAGS_VALID_CALLSIGN


def roundtrip(codec: MavCodec, msg):
    """Through real framing, so fields carry the wire's types and scalings."""
    return MavCodec(1, 191).decode(codec.encode(msg))[0]


def feed(ing: Ingest, codec: MavCodec, msg, t: float):
    ing.handle(roundtrip(codec, msg), t)


@pytest.fixture
def ing():
    return Ingest(MavlinkConfig(), IngestConfig(own_icao=0xC0FFEE, max_traffic_range_m=20_000.0))


def ownship(ing, ap, t=10.0, boot_ms=5000, lat=51.5, lon=-0.1):
    feed(ing, ap, ap.mav.global_position_int_encode(boot_ms, int(lat * 1e7), int(lon * 1e7), 80_000, 30_000,
                                                     500, -100, 20, 9000), t)


def adsb(ap, icao=0xABC123, lat=51.51, lon=-0.1, alt_mm=90_000, hdg_cdeg=18000, speed_cms=1500, vs_cms=200,
         flags=ALL_FLAGS, tslc=1, callsign=b"TEST1", alt_type=D.ADSB_ALTITUDE_TYPE_GEOMETRIC):
    return ap.mav.adsb_vehicle_encode(icao, int(lat * 1e7), int(lon * 1e7), alt_type, alt_mm, hdg_cdeg, speed_cms,
                                      vs_cms, callsign, D.ADSB_EMITTER_TYPE_UAV, tslc, flags, 1200)


def test_heartbeat_gives_mode_and_armed(ing, autopilot_mav):
    feed(ing, autopilot_mav, autopilot_mav.mav.heartbeat_encode(
        D.MAV_TYPE_QUADROTOR, D.MAV_AUTOPILOT_ARDUPILOTMEGA,
        D.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | D.MAV_MODE_FLAG_SAFETY_ARMED, 3, 4), 1.0)
    assert ing.status.mode == "AUTO" and ing.status.armed and ing.status.autopilot == D.MAV_AUTOPILOT_ARDUPILOTMEGA


def test_heartbeats_from_others_do_not_become_ours(ing):
    gcs = MavCodec(255, 190)
    feed(ing, gcs, gcs.mav.heartbeat_encode(D.MAV_TYPE_GCS, D.MAV_AUTOPILOT_INVALID, 0, 0, 4), 1.0)
    assert ing.status is None


def test_global_position_in_si_units(ing, autopilot_mav):
    ownship(ing, autopilot_mav)
    o = ing.ownship
    assert (o.lat_deg, o.lon_deg) == pytest.approx((51.5, -0.1))
    assert (o.alt_msl_m, o.alt_rel_m) == pytest.approx((80.0, 30.0))
    assert (o.vn_mps, o.ve_mps, o.vd_mps) == pytest.approx((5.0, -1.0, 0.2))
    assert o.heading_rad == pytest.approx(math.pi / 2)


def test_vehicle_time_maps_onto_the_service_clock(ing, autopilot_mav):
    # Samples taken 100 ms apart on the vehicle, received with varying delay: the least-delayed one sets the offset.
    for boot_ms, t_recv in ((5000, 10.02), (5100, 10.15), (5200, 10.25)):
        ownship(ing, autopilot_mav, t=t_recv, boot_ms=boot_ms)
    # the sample was 30 ms old (within the offset's creep since the least-delayed one: DRIFT_ALLOWANCE × 0.23 s)
    assert ing.ownship.t_s == pytest.approx(5.2 + (10.02 - 5.0), abs=0.05 * 0.23 + 1e-3)


def test_boot_clock_detects_reboot():
    c = BootClock()
    c.to_service(100_000, 200.0)
    assert c.to_service(1_000, 300.0) == pytest.approx(300.0)
    assert c.reboots == 1


def test_a_simulator_a_few_percent_off_its_nominal_speed_up_stays_fresh():
    """A SITL at a nominal 5× that keeps up only 97.6 % of it (PX4 SIH, measured): fresh data stays fresh."""
    c = BootClock()
    for k in range(3000):  # 300 s of ours at 10 Hz, 0-20 ms of link jitter
        t = 100.0 + 0.1 * k
        mapped = c.to_service(int(20_000 + 97.6 * k), t + 0.01 * (k % 3))
    assert t - mapped < 0.1 and not c.rate_mismatch


def test_a_vehicle_clock_at_another_rate_than_ours_is_a_time_scale_mismatch(ing, autopilot_mav, caplog):
    """A SITL at 5× against time_scale 1: its time_boot_ms runs five times ours. Said once, loudly, and in health,
    once three 10 s windows in a row have read it."""
    for k in range(350):  # 35 s of ours at 10 Hz; 175 s of the vehicle's
        ownship(ing, autopilot_mav, t=100.0 + 0.1 * k + 0.01 * (k % 3), boot_ms=20_000 + 500 * k)
        if k == 250:  # two windows read 5×: not yet
            assert ing.boot_clocks[1].rate == pytest.approx(5.0, rel=0.01) and not ing.boot_clocks[1].rate_mismatch
    clock = ing.boot_clocks[1]
    assert clock.rate == pytest.approx(5.0, rel=0.01) and clock.rate_mismatch
    said = [r for r in caplog.records if "time_scale must equal" in r.getMessage()]
    assert len(said) == 1 and "5.00×" in said[0].getMessage()
    same = BootClock()
    for k in range(150):  # our rate, with 0–20 ms of link jitter: no mismatch
        same.to_service(20_000 + 100 * k, 100.0 + 0.1 * k + 0.01 * (k % 3))
    assert same.rate == pytest.approx(1.0, abs=0.01) and not same.rate_mismatch


def test_a_simulator_that_stalls_for_one_window_is_not_a_time_scale_mismatch():
    """A 10× SITL on a loaded machine stops for 0.3 s of wall time (3 s of ours): the window around it reads
    0.7×, the next ones 1× again. Not a wrong time_scale (one window read 0.70× in the suite's SITL campaign, and
    the service logged an error); a clock that stays at 0.7× is, from its third window."""
    c, boot = BootClock(), 20_000.0
    for k in range(600):  # 60 s of ours at 10 Hz
        boot += 0.0 if 150 <= k < 180 else 100.0  # a 3 s stall
        c.to_service(int(boot), 100.0 + 0.1 * k + 0.01 * (k % 3))
        assert not c.rate_mismatch, k
    slow = BootClock()
    for k in range(350):
        slow.to_service(int(20_000 + 70.0 * k), 100.0 + 0.1 * k)
    assert slow.rate == pytest.approx(0.7, rel=0.02) and slow.rate_mismatch


def test_adsb_decoded_with_velocity_and_backdated_by_tslc(ing, autopilot_mav):
    feed(ing, autopilot_mav, adsb(autopilot_mav, tslc=2), 50.0)
    r = ing.traffic["icao:ABC123"]
    assert r.t_s == pytest.approx(48.0)
    assert r.source is TrafficSource.ADSB and r.icao == 0xABC123 and r.callsign == "TEST1"
    assert r.alt_m == pytest.approx(90.0) and r.alt_type is AltitudeType.GEOMETRIC
    assert (r.vn_mps, r.ve_mps, r.vd_mps) == pytest.approx((-15.0, 0.0, -2.0), abs=1e-9)  # heading 180°, climbing


def test_adsb_without_heading_or_velocity_has_no_velocity(ing, autopilot_mav):
    flags = D.ADSB_FLAGS_VALID_COORDS | D.ADSB_FLAGS_VALID_ALTITUDE
    feed(ing, autopilot_mav, adsb(autopilot_mav, flags=flags, alt_type=D.ADSB_ALTITUDE_TYPE_PRESSURE_QNH), 5.0)
    r = ing.traffic["icao:ABC123"]
    assert not r.has_velocity and r.callsign == "" and r.alt_type is AltitudeType.BARO


@pytest.mark.parametrize("kwargs, reason", [
    ({"flags": ALL_FLAGS & ~D.ADSB_FLAGS_VALID_COORDS}, "no_valid_coords"),
    ({"flags": ALL_FLAGS & ~D.ADSB_FLAGS_VALID_ALTITUDE}, "no_valid_altitude"),
    ({"icao": 0xC0FFEE}, "own_icao"),
    ({"tslc": 9}, "too_old"),
    ({"hdg_cdeg": 36500}, "bad_heading"),
    ({"lat": 0.0, "lon": 0.0}, "bad_position"),
    ({"lat": 91.0}, "bad_position"),
    ({"alt_mm": 30_000_000}, "bad_altitude"),
    ({"speed_cms": 60_000}, "implausible_speed"),
    ({"vs_cms": 9_000}, "implausible_speed"),
    ({"lat": 53.0}, "too_far"),
])
def test_adsb_rejections_are_counted_with_reason(ing, autopilot_mav, kwargs, reason):
    ownship(ing, autopilot_mav)
    feed(ing, autopilot_mav, adsb(autopilot_mav, **kwargs), 20.0)
    assert ing.traffic == {}
    assert ing.rejected == {reason: 1}
    assert ing.recent_rejections[-1].reason == reason


def test_out_of_order_report_is_rejected(ing, autopilot_mav):
    feed(ing, autopilot_mav, adsb(autopilot_mav, tslc=0), 30.0)
    feed(ing, autopilot_mav, adsb(autopilot_mav, tslc=3, lat=51.52), 31.0)  # sample from t=28, older than t=30
    assert ing.rejected["out_of_order"] == 1
    assert ing.traffic["icao:ABC123"].lat_deg == pytest.approx(51.51)


def test_cooperative_drone_position_becomes_traffic(ing, autopilot_mav):
    ownship(ing, autopilot_mav)
    peer = MavCodec(42, 1)
    feed(ing, peer, peer.mav.global_position_int_encode(1000, 515010000, -1000000, 70_000, 20_000, 0, 300, 0, 0), 11.0)
    r = ing.traffic["mav:42"]
    assert r.source is TrafficSource.MAVLINK and r.icao is None and r.ve_mps == pytest.approx(3.0)
    assert r.emitter_type == 14  # a drone (ADS-B's UAV category): the tracker gives it the IMM's turns
    assert ing.ownship.lat_deg == pytest.approx(51.5)  # our own ownship untouched


def test_nan_local_position_is_rejected(ing, autopilot_mav):
    nan = float("nan")
    feed(ing, autopilot_mav, autopilot_mav.mav.local_position_ned_encode(100, nan, 0, 0, 0, 0, 0), 1.0)
    assert ing.local is None and ing.rejected["ownship_nan"] == 1


def test_traffic_expires(ing, autopilot_mav):
    feed(ing, autopilot_mav, adsb(autopilot_mav, tslc=0), 30.0)
    ing.expire_traffic(39.0)
    assert "icao:ABC123" in ing.traffic
    ing.expire_traffic(41.0)
    assert ing.traffic == {}


def test_the_autopilots_guided_target(ing, autopilot_mav):
    m = autopilot_mav.mav
    feed(ing, autopilot_mav, m.position_target_local_ned_encode(1000, D.MAV_FRAME_LOCAL_NED, outbound.POSITION_MASK,
                                                                 700.0, 5.0, -30.0, 0, 0, 0, 0, 0, 0, 0, 0), 2.0)
    tg = ing.guided_target
    assert tg.uses_position and (tg.n_m, tg.e_m, tg.d_m) == (700.0, 5.0, -30.0)
    feed(ing, autopilot_mav, m.position_target_local_ned_encode(1100, D.MAV_FRAME_LOCAL_NED, outbound.VELOCITY_MASK,
                                                                 0, 0, 0, 3.0, 0, 0, 0, 0, 0, 0, 0), 2.1)
    assert not ing.guided_target.uses_position  # a velocity target is not a place to go back to
    nan = float("nan")
    feed(ing, autopilot_mav, m.position_target_local_ned_encode(1200, D.MAV_FRAME_LOCAL_NED, outbound.POSITION_MASK,
                                                                 nan, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0), 2.2)
    assert ing.rejected["target_nan"] == 1 and not ing.guided_target.uses_position


def _mode(ing, ap, custom_mode: int, t: float) -> None:
    feed(ing, ap, ap.mav.heartbeat_encode(D.MAV_TYPE_QUADROTOR, D.MAV_AUTOPILOT_ARDUPILOTMEGA,
                                          D.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | D.MAV_MODE_FLAG_SAFETY_ARMED,
                                          custom_mode, 4), t)


def test_the_waypoint_auto_flies_to_is_kept_through_guided(ing, autopilot_mav):
    m = autopilot_mav.mav

    def target(frame, lat, lon, alt, t):
        feed(ing, autopilot_mav, m.position_target_global_int_encode(
            int(t * 1000), frame, outbound.POSITION_MASK, int(lat * 1e7), int(lon * 1e7), alt,
            0, 0, 0, 0, 0, 0, 0, 0), t)

    target(D.MAV_FRAME_GLOBAL_INT, 51.51, -0.1, 80.0, 1.0)
    assert ing.route_target is None  # no heartbeat yet: not known to be AUTO's
    _mode(ing, autopilot_mav, 3, 1.5)  # AUTO
    target(D.MAV_FRAME_GLOBAL_INT, 51.51, -0.1, 80.0, 2.0)
    rt = ing.route_target
    assert (round(rt.lat_deg, 6), round(rt.lon_deg, 6), rt.alt_msl_m, rt.t_s) == (51.51, -0.1, 80.0, 2.0)
    _mode(ing, autopilot_mav, 4, 3.0)  # GUIDED (ours): its targets are not the mission's
    target(D.MAV_FRAME_GLOBAL_INT, 51.6, -0.2, 90.0, 3.5)
    assert ing.route_target == rt
    _mode(ing, autopilot_mav, 3, 4.0)
    target(D.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT, 51.52, -0.1, 30.0, 4.5)
    assert math.isnan(ing.route_target.alt_msl_m)  # terrain-relative: the direction, not the height
    target(D.MAV_FRAME_GLOBAL_INT, 0.0, 0.0, 80.0, 5.0)
    assert ing.rejected["target_invalid"] == 1 and ing.route_target.t_s == 4.5


def test_adsb_only_from_the_autopilot_or_the_adsb_link_unless_listed(ing, autopilot_mav):
    stranger = MavCodec(42, 1)  # another system on the autopilot link: not an ADS-B source
    ing.handle(roundtrip(stranger, adsb(stranger)), 30.0)
    ing.handle(roundtrip(MavCodec(255, 190), adsb(MavCodec(255, 190))), 30.0)  # a ground station: neither
    assert "icao:ABC123" not in ing.traffic and ing.rejected["adsb_source"] == 2
    ing.handle(roundtrip(stranger, adsb(stranger)), 30.5, link="adsb")  # a receiver on its own link
    assert "icao:ABC123" in ing.traffic
    listed = Ingest(MavlinkConfig(), IngestConfig(adsb_sources=("42:*",)))
    listed.handle(roundtrip(stranger, adsb(stranger)), 30.0)
    listed.handle(roundtrip(autopilot_mav, adsb(autopilot_mav, icao=0xABC124)), 30.0)
    assert set(listed.traffic) == {"icao:ABC123"} and listed.rejected["adsb_source"] == 1


def test_auto_waypoints_from_a_real_arducopter_recording():
    """ArduCopter SITL (sitl_fixtures/arducopter_handover.tlog): in AUTO it reports the waypoint it flies to in
    POSITION_TARGET_GLOBAL_INT (frame GLOBAL, altitude AMSL); in our GUIDED spell it reports none, and the
    mission's waypoint is kept for the hand-back."""
    from pymavlink import mavutil

    from conftest import FIXTURES

    ing = Ingest(MavlinkConfig(), IngestConfig())
    log = mavutil.mavlink_connection(str(FIXTURES / "arducopter_handover.tlog"), dialect="ardupilotmega")
    seen = []  # (mode, route target) whenever the target changes
    while (msg := log.recv_match()) is not None:
        if msg.get_srcSystem() != 1 or msg.get_srcComponent() != 1:
            continue
        ing.handle(msg, msg._timestamp)
        mode = ing.status.mode if ing.status else None
        if ing.route_target is not None and (not seen or seen[-1][1] != ing.route_target):
            seen.append((mode, ing.route_target))
    assert seen and {mode for mode, _ in seen} == {"AUTO"}
    first = seen[0][1]
    assert abs(first.lat_deg - 51.5) < 1e-3 and abs(first.lon_deg + 0.1) < 1e-3 and 60 < first.alt_msl_m < 100
    assert ing.rejected["target_invalid"] == 0
