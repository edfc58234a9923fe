"""When avoidance starts and ends: escalate at once, de-escalate after a hold, judged on the resume velocity."""

import dataclasses

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from daa_service.config import DetectionConfig, ResolutionConfig
from daa_service.decision import Decider, Snapshot, none_reported
from daa_service.pipeline import decide
from daa_service.tracking.dead_reckoning import DeadReckoning
from daa_service.model import AltitudeType, OwnshipState, ThreatLevel, TrafficReport, TrafficSource

CYL = DetectionConfig(alerter="cylinder")  # the decider's mechanics on the baseline's simple geometry


def RES(**kw) -> ResolutionConfig:
    return ResolutionConfig(**({"law": "perpendicular", "vertical": "off"} | kw))  # the baseline, level


def own(t, vn=5.0, ve=0.0):
    return OwnshipState(t, 51.5, -0.1, 80.0, 30.0, vn, ve, 0.0, None)


def snap(t, rel, v_int, vn=5.0, ve=0.0):
    return Snapshot(t, own(t, vn, ve), ("icao:A",), (0xA,), np.array([rel], float), np.array([v_int], float))


def test_escalates_on_the_first_conflicting_tick():
    d = Decider(CYL, RES())
    assert decide(d, snap(0.0, [2000, 0, 0], [-15, 0, 0])).advisory is None  # CPA beyond the 30 s lookahead
    dec = decide(d, snap(0.1, [500, 0, 0], [-15, 0, 0]))
    assert dec.advisory is not None and dec.avoiding
    assert dec.advisory.threat.key == "icao:A" and "predicted inside the 150 m / 40 m cylinder" in dec.advisory.reason
    assert d.trigger == "corrective"


def test_holds_while_the_resume_velocity_would_still_conflict_then_releases_after_the_hold():
    res = RES(clear_hold_s=3.0)
    d = Decider(CYL, res)
    decide(d, snap(0.0, [500, 0, 0], [-15, 0, 0]))
    # Now flying east at 6 m/s, 100 m off the intruder's line: the current velocity is conflict-free,
    # but resuming north would still meet it → keep avoiding.
    dec = decide(d, snap(5.0, [300, -100, 0], [-15, 0, 0], vn=0.0, ve=6.0))
    assert dec.advisory is not None
    # Intruder has passed (behind us, moving away): clear, but only after 3 s of clear.
    times = [10.0, 11.0, 12.0, 12.9]
    for t in times:
        assert decide(d, snap(t, [-200, -250, 0], [-15, 0, 0], vn=0.0, ve=6.0)).advisory is not None
    dec = decide(d, snap(13.0, [-215, -256, 0], [-15, 0, 0], vn=0.0, ve=6.0))
    assert dec.advisory is None and not dec.avoiding and "clear" in dec.reason


def test_a_new_conflict_during_the_hold_restarts_it():
    d = Decider(CYL, RES(clear_hold_s=3.0))
    decide(d, snap(0.0, [500, 0, 0], [-15, 0, 0]))
    decide(d, snap(1.0, [-300, -250, 0], [-15, 0, 0], vn=0.0, ve=6.0))
    decide(d, snap(3.0, [400, 0, 0], [-15, 0, 0], vn=0.0, ve=6.0))  # conflict again
    assert decide(d, snap(4.5, [-300, -250, 0], [-15, 0, 0], vn=0.0, ve=6.0)).advisory is not None
    assert decide(d, snap(7.4, [-300, -250, 0], [-15, 0, 0], vn=0.0, ve=6.0)).advisory is not None
    assert decide(d, snap(7.6, [-300, -250, 0], [-15, 0, 0], vn=0.0, ve=6.0)).advisory is None


def test_a_track_lost_mid_manoeuvre_holds_the_last_escape_then_hands_back():
    d = Decider(CYL, RES(clear_hold_s=3.0))
    first = decide(d, snap(0.0, [500, 0, 0], [-15, 0, 0])).advisory
    empty = Snapshot(1.0, own(1.0), (), (), np.zeros((0, 3)), np.zeros((0, 3)))
    dec = decide(d, empty)
    assert dec.avoiding and dec.advisory.setpoint == first.setpoint and "no traffic" in dec.reason
    assert decide(d, Snapshot(3.9, own(3.9), (), (), np.zeros((0, 3)), np.zeros((0, 3)))).advisory is not None
    dec = decide(d, Snapshot(4.1, own(4.1), (), (), np.zeros((0, 3)), np.zeros((0, 3))))
    assert dec.advisory is None and not dec.avoiding


def test_most_urgent_threat_first():
    d = Decider(CYL, RES())
    s = Snapshot(0.0, own(0.0), ("far", "near", "none"), (1, 2, 3),
                 np.array([[550, 0, 0], [200, 0, 0], [0, 3000, 0]], float),
                 np.array([[-15, 0, 0], [-15, 0, 0], [0, 10, 0]], float))
    dec = decide(d, s)
    assert [t.key for t in dec.threats] == ["near", "far", "none"]
    assert dec.advisory.threat.key == "near"


def test_without_tracking_reports_are_dead_reckoned_to_now_and_dropped_when_silent():
    o = own(10.0, vn=0.0)
    r = TrafficReport(8.0, "icao:A", TrafficSource.ADSB, 0xA, "", 51.501, -0.1, 80.0, AltitudeType.GEOMETRIC,
                      -10.0, 0.0, 0.0)
    dr = DeadReckoning(timeout_s=10.0)
    dr.step(10.0, [r], o)
    s = dr.predict_all(10.0, o)
    assert s.rel_position_m[0, 0] == pytest.approx(111.26 - 20.0, abs=0.5)
    assert s.rel_position_m[0, 2] == pytest.approx(0.0, abs=0.1)
    assert dr.step(17.9, [], o) == [] and dr.step(18.1, [], o) == ["icao:A"]  # the report is from t = 8 s
    assert dr.predict_all(18.1, o).keys == ()


def test_arbiter_refuses_a_manoeuvre_that_conflicts_with_another_intruder():
    from daa_service.config import ResolutionConfig as RC

    d = Decider(CYL, RC(law="perpendicular", vertical="off", arbiter="candidates"))
    dec = decide(d, _two_intruders())
    assert dec.advisory is not None and dec.advisory.threat.key == "ahead"
    sp = dec.advisory.setpoint
    assert "vertical escape" in dec.advisory.reason  # the right turn was refused
    assert sp.vd_mps != 0.0


def _two_intruders() -> Snapshot:
    # Head-on threat ahead (5 m below); the perpendicular law turns right — toward a second aircraft that is
    # clear of our present course but not of the turn. Climbing away from the first clears the second too.
    return Snapshot(0.0, own(0.0), ("ahead", "east"), (1, 2), np.array([[500, 0, 5], [60, 170, 0]], float),
                    np.array([[-15, 0, 0], [0, 0, 0]], float))


def test_the_bands_fly_a_velocity_that_keeps_both_intruders_out():
    from daa_service.config import ResolutionConfig as RC
    from daa_service.detection import velocity_bands as vb

    res = RC(law="perpendicular", vertical="off")
    d = Decider(CYL, res)
    s = _two_intruders()
    dec = decide(d, s)
    sp = dec.advisory.setpoint
    assert "bands" in dec.advisory.reason  # the law's right turn (toward "east") was not free
    kin = vb.Kinematics(res.max_accel_mps2, res.vertical_accel_mps2, res.response_time_s)
    flown = vb.bands(s.rel_position_m, s.velocity_mps, s.own_velocity_mps, np.array([[sp.vn_mps, sp.ve_mps,
                     sp.vd_mps]]), kin, 150.0, CYL.vertical_protection_m, CYL.lookahead_s)
    assert flown.free[0]


@pytest.mark.parametrize("law", ["ndi", "dg", "perpendicular"])
def test_configured_vertical_escape_goes_with_every_laws_turn(law):
    from daa_service.config import ResolutionConfig as RC

    d = Decider(CYL, RC(law=law, vertical="escape"))
    dec = decide(d, snap(0.0, [500, 0, -5], [-15, 0, 0]))  # threat ahead, 5 m above: descend
    assert dec.advisory is not None and dec.advisory.setpoint.vd_mps > 0.0
    level = decide(Decider(CYL, RC(law=law, vertical="off")), snap(0.0, [500, 0, -5], [-15, 0, 0]))
    assert level.advisory.setpoint.vd_mps == 0.0


def test_guidance_keeps_setpoints_within_vehicle_limits():
    from daa_service import guidance
    from daa_service.config import ResolutionConfig as RC
    from daa_service.model import Setpoint

    cfg = RC(max_speed_mps=10.0, max_bank_deg=30.0, climb_speed_mps=2.0, min_alt_rel_m=10.0)
    sp = guidance.limit(Setpoint(0.0, -30.0, -5.0), np.array([8.0, 0.0, 0.0]), 50.0, cfg)  # a 90° left at 30 m/s
    assert np.hypot(sp.vn_mps, sp.ve_mps) == pytest.approx(10.0)
    turned = np.degrees(np.arctan2(sp.ve_mps, sp.vn_mps))
    assert turned == pytest.approx(-np.degrees(9.80665 * np.tan(np.radians(30)) / 8.0 * 0.5), abs=1e-6)
    assert sp.vd_mps == -2.0
    assert guidance.limit(Setpoint(5.0, 0, 3.0), np.array([5.0, 0, 0]), 9.0, cfg).vd_mps == 0.0  # at the floor


def test_the_hand_back_is_judged_on_the_way_to_the_waypoint_auto_resumes():
    """Take-over flying north; AUTO's waypoint lies north-east. Clear at the take-over velocity, but the straight
    line to the waypoint still meets the intruder: keep avoiding until that line is clear too."""
    res = RES(clear_hold_s=0.0)
    d = Decider(CYL, res)
    decide(d, snap(0.0, [500, 0, 0], [-15, 0, 0]))
    assert d.avoiding
    # The waypoint 1 km east of us: the resume velocity is the take-over speed (5 m/s) toward it.
    d.route(np.array([0.0, 1000.0, -20.0]))
    v = d.resume_velocity
    assert np.allclose(v[:2], [0.0, 5.0]) and np.isclose(v[2], -0.1)
    # Intruder 200 m east, standing: north is clear, the way east is not.
    dec = decide(d, snap(5.0, [0, 200, 0], [0, 0, 0], vn=0.0, ve=0.0))
    assert dec.avoiding
    d.route(None)  # no route target: judged on the take-over velocity (north), which is clear
    assert np.allclose(d.resume_velocity, [5.0, 0.0, 0.0])
    assert not decide(d, snap(5.1, [0, 200, 0], [0, 0, 0], vn=0.0, ve=0.0)).avoiding


def test_a_steep_or_a_reached_waypoint_does_not_make_up_a_resume_velocity():
    d = Decider(CYL, RES(climb_speed_mps=2.0, clear_hold_s=3.0))
    decide(d, snap(0.0, [500, 0, 0], [-15, 0, 0]))
    d.route(np.array([100.0, 0.0, -500.0]))  # far above: the climb is capped at the climb speed
    assert np.allclose(d.resume_velocity, [5.0, 0.0, -2.0])
    d.route(np.array([10.0, 0.0, 0.0]))  # within the hold's distance: AUTO moves on to an item we do not know
    assert np.allclose(d.resume_velocity, [5.0, 0.0, 0.0])


def test_seed_002s_rule_by_threat_range():
    from daa_service.decision import seed002_kind

    assert seed002_kind(np.array([1500.0, 0.0, 100.0])) == "vertical"  # within 1 mi and 500 ft
    assert seed002_kind(np.array([1000.0, 500.0, -100.0])) == "turn"  # within ¾ mi and 400 ft
    assert seed002_kind(np.array([1000.0, 0.0, 140.0])) == "vertical"  # ¾ mi but 459 ft apart
    assert seed002_kind(np.array([1700.0, 0.0, 0.0])) is None and seed002_kind(np.array([0.0, 0.0, 160.0])) is None


def test_the_seed_002_preference_climbs_or_descends_on_course_when_the_laws_velocity_is_not_free():
    from daa_service.model import Setpoint

    suas = DetectionConfig(alerter="sUAS")
    picked = {}
    for preference in ("law", "seed002"):
        d = Decider(suas, ResolutionConfig(law="perpendicular", vertical="escape", preference=preference))
        # A head-on 1.3 km ahead (within 1 mi, beyond ¾ mi), 70 m below and closing at 55 m/s.
        s0 = snap(0.0, [1300, 0, 70], [-40, 0, 0], vn=15.0)
        assert decide(d, s0).avoiding
        # A request that is not free (on course, descending onto it): the arbiter picks a free velocity instead.
        sp, note = d._bands(s0, 0, Setpoint(15.0, 0.0, 1.5, 0.0), 2)
        picked[preference] = (sp, note)
    sp, note = picked["seed002"]
    assert "seed 002: climb or descend" in note and sp.vd_mps < -0.1  # climbing away from it
    assert np.isclose(sp.vn_mps, 15.0) and np.isclose(sp.ve_mps, 0.0, atol=1e-9)  # on course
    assert "seed 002" not in picked["law"][1]


def test_the_vertical_preference_climbs_on_course_whenever_that_keeps_clear_with_room():
    suas = DetectionConfig(alerter="sUAS")
    s0 = snap(0.0, [1400, 0, 70], [-20, 0, 0], vn=15.0)  # a head-on 70 m below: a climb on course clears it
    notes = {}
    for preference in ("law", "vertical"):
        d = Decider(suas, ResolutionConfig(law="dg", vertical="escape", preference=preference))
        dec = decide(d, s0)
        notes[preference] = (dec.advisory.setpoint, dec.reason)
    sp, reason = notes["vertical"]
    assert "climb or descend on course" in reason and sp.vd_mps < -0.1
    assert np.isclose(sp.vn_mps, 15.0) and np.isclose(sp.ve_mps, 0.0, atol=1e-9)
    assert abs(notes["law"][0].ve_mps) > 0.5  # the law alone starts turning off the track as well


def test_an_unknown_preference_is_a_configuration_error():
    from daa_service.config import ConfigError, from_dict

    with pytest.raises(ConfigError, match="resolution.preference"):
        from_dict({"resolution": {"preference": "closest"}})


def test_with_none_at_the_avoid_level_the_law_resolves_the_threat_that_blocks_the_hand_back():
    """A took us over and has passed (its resume is clear); B, below the avoid level, lies on the way back:
    the law now flies against B, not on away from A (which fled ahead of a head-on intruder for minutes)."""
    d = Decider(DetectionConfig(alerter="sUAS"), ResolutionConfig(law="perpendicular"))
    keys, icaos = ("icao:A", "icao:B"), (0xA, 0xB)
    vel = np.array([[0.0, -15.0, 0.0], [-15.0, 0.0, 0.0]])
    first = decide(d, Snapshot(0.0, own(0.0), keys, icaos, np.array([[300.0, 500, 0], [3000, 0, 0]]), vel))
    assert first.advisory.threat.key == "icao:A"
    later = Snapshot(40.0, own(40.0, vn=0.0, ve=10.0), keys, icaos, np.array([[300.0, -900, 0], [1200, -400, 0]]),
                     vel)
    dec = decide(d, later)
    assert dec.avoiding and max(t.alert_level for t in dec.threats) < 2
    assert dec.advisory.threat.key == "icao:B"


@pytest.mark.parametrize("vertical", ["escape", "mdp"])
def test_no_climb_is_flown_faster_than_the_vehicle_can_stop_from_below_the_ceiling(vertical):
    """Climbing at 2.5 m/s just under the ceiling with an intruder below: every setpoint is one the vehicle
    stops from in time, v·τ + v²/(2a) ≤ d."""
    res = ResolutionConfig(law="dg", vertical=vertical)
    d = Decider(DetectionConfig(alerter="sUAS"), res)
    for alt in (100.0, 117.0, 118.0, 119.5, 120.0):
        o = OwnshipState(0.0, 51.5, -0.1, 80.0 + alt, alt, 5.0, 0.0, -2.5, None)
        dec = decide(d, Snapshot(0.0, o, ("icao:A",), (0xA,), np.array([[900.0, 0, 20]]), np.array([[-40.0, 0, 0]])))
        v, a, tau = -dec.advisory.setpoint.vd_mps, res.vertical_accel_mps2, res.response_time_s
        assert v * tau + max(v, 0.0) ** 2 / (2 * a) <= max(res.max_alt_rel_m - alt, 0.0) + 1e-9, (alt, v)
        d.reset()


def test_the_route_preference_slows_or_backs_up_along_the_route_where_the_law_turns_off_it():
    """A crossing from the right at 30 m/s that would meet us head-on in the middle 45 s from now: backing up
    along the route lets it pass ahead, on the mission's line; the law alone turns off it."""
    suas = DetectionConfig(alerter="sUAS")
    picked = {}
    for preference in ("law", "route"):
        d = Decider(suas, ResolutionConfig(law="dg", vertical="escape", preference=preference))
        dec = decide(d, snap(0.0, [15 * 45, 30 * 45, 0], [0, -30, 0], vn=15.0))
        picked[preference] = (dec.advisory.setpoint, dec.reason)
    sp, reason = picked["route"]
    assert "on the route's line" in reason
    assert sp.vn_mps < 15.0 and abs(sp.ve_mps) < 1e-9 and abs(sp.vd_mps) < 1e-9  # slower on the line, level
    assert abs(picked["law"][0].ve_mps) > 0.5 and "route" not in picked["law"][1]


def test_the_bands_keep_their_own_choice_while_it_stays_free():
    """Once the law's velocity is not free the bands choose one that is, and keep it on the next tick although
    the law now asks for something else that is not free either (re-choosing from a swinging law flew to and
    fro between opposite escapes)."""
    from daa_service.model import Setpoint

    d = Decider(DetectionConfig(alerter="sUAS"), ResolutionConfig(law="perpendicular", vertical="escape"))
    s0 = snap(0.0, [1300, 0, 70], [-40, 0, 0], vn=15.0)
    assert decide(d, s0).avoiding
    first, note = d._bands(s0, 0, Setpoint(15.0, 0.0, 1.5, 0.0), 2)  # on course, descending onto it: not free
    assert "nearest conflict-free" in note
    s1 = snap(0.5, [1272, 0, 70], [-40, 0, 0], vn=15.0)
    again, note = d._bands(s1, 0, Setpoint(14.0, -5.0, 1.5, 0.0), 2)  # another request, not free either
    assert "holding the conflict-free velocity" in note
    assert (again.vn_mps, again.ve_mps, again.vd_mps) == (first.vn_mps, first.ve_mps, first.vd_mps)
    d.reset()
    assert d._held is None  # a new encounter chooses afresh


def test_a_held_climb_is_flown_level_once_level_flight_would_do():
    """The bands hold the climbing escape they chose while it stays free, but fly it level as soon as its
    horizontal velocity alone keeps clear (held to the 120 m ceiling, a climb cost the demo a minute back)."""
    from daa_service.model import Setpoint

    d = Decider(DetectionConfig(alerter="sUAS"), ResolutionConfig(law="perpendicular", vertical="escape",
                                                                   preference="law"))
    o = OwnshipState(0.0, 51.5, -0.1, 110.0, 60.0, 10.0, 0.0, 0.0, None)
    s = Snapshot(0.0, o, ("icao:A",), (0xA,), np.array([[1300.0, 0.0, 110.0]]), np.array([[-40.0, 0.0, 0.0]]))
    d._resume_velocity, d._aim_m = np.array([10.0, 0.0, 0.0]), 620.0
    d._held = np.array([0.0, 10.0, -2.5])  # east, climbing: chosen on an earlier tick
    sp, note = d._bands(s, 0, Setpoint(10.0, 0.0, 1.5, 0.0), 2)  # the law: on, descending onto it (not free)
    assert "holding the conflict-free velocity, level" in note
    assert (sp.vn_mps, sp.ve_mps, sp.vd_mps) == (0.0, 10.0, 0.0)
    assert d._held.tolist() == [0.0, 10.0, 0.0]


def _high(t, rel, v_int, vn=15.0):
    """``snap`` with the ownship 115 m up: 5 m under the ceiling, 105 m above the floor."""
    o = OwnshipState(t, 51.5, -0.1, 165.0, 115.0, vn, 0.0, 0.0, None)
    return Snapshot(t, o, ("icao:A",), (0xA,), np.array([rel], float), np.array([v_int], float))


def test_at_the_preventive_alert_it_takes_over_when_nothing_is_free_of_the_corrective_volume_any_more():
    """A head-on at 100 m/s, 35 s from the corrective volume: only the preventive alert (40 s) is up. Nothing a
    level 15 m/s drone can fly keeps it out of the volume any more, so it takes over now; a 20 m/s intruder at
    the same alert leaves plenty of escapes, so it waits; and with the option off it waits. (With a climb or
    descent allowed, running away while descending 105 m to the floor would still be free here.)"""
    suas = DetectionConfig(alerter="sUAS")
    fast = _high(0.0, [609.6 + 35 * 115, 0, 0], [-100, 0, 0])
    slow = _high(0.0, [609.6 + 35 * 35, 0, 0], [-20, 0, 0])
    d = Decider(suas, ResolutionConfig(law="dg", vertical="off"))
    assert d.detector.geometry(fast.rel_position_m, fast.velocity_mps - fast.own_velocity_mps).levels.tolist() == [1]
    dec = decide(d, fast)
    assert dec.avoiding and dec.conflict and "would leave no conflict-free velocity" in dec.reason
    assert not decide(Decider(suas, ResolutionConfig(law="dg", vertical="off")), slow).avoiding
    assert not decide(Decider(suas, ResolutionConfig(law="dg", vertical="off", early_takeover=False)), fast).avoiding


def test_at_the_preventive_alert_it_takes_over_when_waiting_for_the_corrective_one_would_leave_nothing():
    """A 40 m/s head-on 38 s from the corrective volume: escapes with room are still free now, but not if the
    drone flew on the 8 s until the corrective alert (30 s) before manoeuvring: it takes over now. A 20 m/s
    intruder leaves escapes after the wait too: it waits."""
    from daa_service.decision import _ROOM
    from daa_service.detection import velocity_bands as vb

    suas = DetectionConfig(alerter="sUAS")
    s = _high(0.0, [609.6 + 38 * 55, 0, 0], [-40, 0, 0])
    d = Decider(suas, ResolutionConfig(law="dg", vertical="off"))
    assert d.detector.geometry(s.rel_position_m, s.velocity_mps - s.own_velocity_mps).levels.tolist() == [1]
    cands = vb.candidates(s.own_velocity_mps, 15.0, 0.0, 0.0, False, False)
    aim = d._aim(s, 0, 0.0)
    d._aim_m = 0.0
    assert vb.bands(s.rel_position_m, s.velocity_mps, s.own_velocity_mps, cands, d._kin, d._grown(_ROOM, aim),
                    _ROOM * d.detector.volume_vertical_m, d.detector.lookahead_s).free.any()  # free now
    assert d.trigger == ""
    dec = decide(d, s)
    assert dec.avoiding and "waiting for the corrective alert would leave no conflict-free velocity" in dec.reason
    assert d.trigger == "early"  # what the evaluation counts unnecessary alerts by
    slow = _high(0.0, [609.6 + 38 * 35, 0, 0], [-20, 0, 0])
    assert not decide(Decider(suas, ResolutionConfig(law="dg", vertical="off")), slow).avoiding
    # an equipped peer is left to the negotiation (it starts at the avoid level): no early take-over against it
    from daa_service.cooperative.cooperation import Outcome
    from daa_service.pipeline import detect

    peer = Decider(suas, ResolutionConfig(law="dg", vertical="off"))
    heard = Outcome({}, (), {0xA: "idle"}, frozenset())
    assert not peer.step(s, *detect(peer.detector, s, None), cooperative=heard).avoiding


def test_the_bands_room_is_a_quarter_of_the_volume_beyond_the_aim_not_a_quarter_of_its_margins():
    """The aim already holds the track's 2σ at the closest approach and the vehicle's response (resolution/aim.py);
    the room beyond it is for what neither covers (a late manoeuvre), a quarter of the volume's radius. Grown
    as 1.25 × the aim, a 790 m aim asked 988 m and flew misses near 1 km (measured: docs/EVALUATION.md)."""
    from daa_service.decision import _ROOM

    d = Decider(DetectionConfig(alerter="sUAS"), ResolutionConfig(law="dg"))
    radius = d.detector.volume_horizontal_m
    assert _ROOM == 1.25 and d._grown(1.0, 790.0) == 790.0
    assert d._grown(_ROOM, 790.0) == pytest.approx(790.0 + 0.25 * radius)
    assert d._grown(_ROOM, radius) == pytest.approx(_ROOM * radius)  # no margins: as before


def test_the_wait_for_the_corrective_alert_is_judged_with_the_aim_of_that_moment():
    """A 30 m/s head-on at the preventive alert, its track's velocity known to 1 m/s: the aim's margin (2σ of
    the track at the closest approach) is that of the closest approach 66 s ahead now, but of 57 s once the
    corrective alert has come, when the escape would be flown. Judged with today's wider aim, waiting would
    leave nothing with room; with the aim it would then fly, it leaves some: it waits."""
    from daa_service.decision import _ROOM
    from daa_service.detection import velocity_bands as vb
    from daa_service.pipeline import detect
    from daa_service.resolution.aim import aim_miss_m

    suas = DetectionConfig(alerter="sUAS")
    s = dataclasses.replace(_high(0.0, [609.6 + 38 * 45, 0, 0], [-30, 0, 0]),
                            position_cov=np.diag([25.0, 25.0, 25.0])[None],
                            velocity_cov=np.diag([1.0, 1.0, 0.25])[None])
    d = Decider(suas, ResolutionConfig(law="dg", vertical="off"))
    a, _ = detect(d.detector, s, None)
    assert a.levels.tolist() == [1]
    wait = float(a.time_to_volume_s[0]) - d.detector.alerter.levels[a.avoid_level - 1].alerting_time_s
    t_cpa = float(a.cpa.time_s[0])
    assert 5.0 < wait < t_cpa

    def free_after_wait(t_s: float) -> bool:
        aim = aim_miss_m(d._res, d.detector.volume_horizontal_m, 15.0, t_s, s.position_cov[0], s.velocity_cov[0])
        kin = dataclasses.replace(d._kin, response_s=d._kin.response_s + wait)
        cands = vb.candidates(s.own_velocity_mps, 15.0, 0.0, 0.0, False, False)
        return bool(vb.bands(s.rel_position_m, s.velocity_mps, s.own_velocity_mps, cands, kin, d._grown(_ROOM, aim),
                             _ROOM * d.detector.volume_vertical_m, d.detector.lookahead_s, rank=False).free.any())

    assert not free_after_wait(t_cpa) and free_after_wait(t_cpa - wait)
    assert not decide(d, s).avoiding


def test_within_the_preventive_alerts_early_time_the_wait_is_judged_before_the_alert_itself():
    """A 40 m/s head-on 46 s from the corrective volume: no alert yet (the preventive one comes at 40 s), but
    within the preventive level's early alerting time (50 s), and waiting for the corrective alert would leave
    nothing with room: it takes over now. 55 s out it waits (against 60–80 m/s GA a slow drone's last escape
    came before the preventive alert)."""
    suas = DetectionConfig(alerter="sUAS")
    s = _high(0.0, [609.6 + 46 * 55, 0, 0], [-40, 0, 0])
    d = Decider(suas, ResolutionConfig(law="dg", vertical="off"))
    assert d.detector.geometry(s.rel_position_m, s.velocity_mps - s.own_velocity_mps).levels.tolist() == [0]
    dec = decide(d, s)
    assert dec.avoiding and "waiting for the corrective alert would leave no conflict-free velocity" in dec.reason
    # no alert level, but the intruder we avoid is reported (COLLISION, threat level LOW), as is the advisory's
    assert dec.threats[0].alert_level == 0 and dec.threats[0].level == ThreatLevel.LOW
    assert dec.advisory.threat.level == ThreatLevel.LOW and not none_reported(dec.threats)
    far = _high(0.0, [609.6 + 55 * 55, 0, 0], [-40, 0, 0])
    assert not decide(Decider(suas, ResolutionConfig(law="dg", vertical="off")), far).avoiding
    # the vertical-only law flies no bands: it waits for the preventive alert (its choices that far out are weak)
    assert not decide(Decider(suas, ResolutionConfig(law="mdp")), s).avoiding


def test_clear_but_far_below_the_mission_it_climbs_back_before_handing_back():
    """Taken over at 30 m, clear again at 12 m after a descent: it flies the way back while climbing (ArduPilot
    would resume along the straight line to its waypoint, kilometres near the floor), and starts the hold only
    within 5 m of the altitude it took the vehicle at."""
    def at(t, alt, vd=0.0):
        o = OwnshipState(t, 51.5, -0.1, 50.0 + alt, alt, 5.0, 0.0, vd, None)
        return Snapshot(t, o, ("icao:A",), (0xA,), np.array([[-3000.0, 0, 0]]), np.array([[-15.0, 0, 0]]))

    d = Decider(CYL, RES(clear_hold_s=3.0))
    start = Snapshot(0.0, own(0.0), ("icao:A",), (0xA,), np.array([[500.0, 0, 0]]), np.array([[-15.0, 0, 0]]))
    assert decide(d, start).avoiding  # taken at 30 m
    dec = decide(d, at(20.0, 12.0))  # the intruder far behind and leaving: clear
    assert dec.avoiding and "back to the mission's altitude (-18 m)" in dec.reason
    assert dec.advisory.setpoint.vd_mps < -0.5 and dec.advisory.setpoint.vn_mps == pytest.approx(5.0)
    for t in (21.0, 22.0, 23.0, 24.0):
        assert decide(d, at(t, 12.0)).avoiding  # still below: no hold, no hand-back
    assert decide(d, at(30.0, 27.0)).avoiding  # within 5 m: the hold starts
    assert not decide(d, at(33.5, 28.0)).avoiding  # and ends


@settings(max_examples=300, deadline=None)
@given(st.floats(-20, 200), st.floats(0.2, 5.0), st.floats(0.0, 3.0), st.floats(0.5, 8.0), st.floats(0.5, 8.0))
def test_vertical_room_stops_before_the_limits_and_no_sooner(alt_m, accel, tau, climb, descent):
    """v·τ + v²/(2a) ≤ d to the ceiling (floor), within the climb (descent) limit, with equality unless the limit
    binds: the fastest speed from which the vehicle still stops in time."""
    import math

    from daa_service.guidance import vertical_room

    res = ResolutionConfig(vertical_accel_mps2=accel, response_time_s=tau, climb_speed_mps=climb,
                           descent_speed_mps=descent, min_alt_rel_m=10.0, max_alt_rel_m=120.0)
    up, down = vertical_room(alt_m, res)
    for v, room, limit in ((up, res.max_alt_rel_m - alt_m, climb), (down, alt_m - res.min_alt_rel_m, descent)):
        assert 0.0 <= v <= limit
        stop = v * tau + v * v / (2 * accel)
        assert stop <= max(room, 0.0) + 1e-6
        if v < limit - 1e-9:
            assert math.isclose(stop, max(room, 0.0), rel_tol=1e-9, abs_tol=1e-6)


@settings(max_examples=200, deadline=None)
@given(st.lists(st.floats(-20, 200), min_size=1, max_size=60))
def test_the_altitude_limits_watch_tells_each_change_once(heights):
    """Outside the limits is said at once; back within only once clear of them by the hysteresis; every answer
    is a change, and the state always agrees with the heights (never "above" below the ceiling less the
    hysteresis, nor "" outside the limits)."""
    from daa_service.guidance import LIMIT_HYSTERESIS_M, AltitudeLimitsWatch

    res = ResolutionConfig(min_alt_rel_m=10.0, max_alt_rel_m=120.0)
    w, before = AltitudeLimitsWatch(res), ""
    for h in heights:
        said = w.step(h)
        assert said is None or said != before  # told once per change
        assert (said is None) == (w.state == before)
        if h > 120.0:
            assert w.state == "above"
        elif h < 10.0:
            assert w.state == "below"
        elif 10.0 + LIMIT_HYSTERESIS_M <= h <= 120.0 - LIMIT_HYSTERESIS_M:
            assert w.state == ""
        before = w.state


def test_the_altitude_limits_watch_holds_at_the_edge():
    from daa_service.guidance import AltitudeLimitsWatch

    w = AltitudeLimitsWatch(ResolutionConfig(min_alt_rel_m=10.0, max_alt_rel_m=120.0))
    assert [w.step(h) for h in (60.0, 121.0, 119.5, 120.5, 118.9, 117.0, 5.0, 11.0, 13.0)] == \
        [None, "above", None, None, None, "", "below", None, ""]


def _turning(t, rel, vel, turn_degps, vn=10.0):
    o = OwnshipState(t, 51.5, -0.1, 80.0, 60.0, vn, 0.0, 0.0, None)
    return Snapshot(t, o, ("icao:A",), (0xA,), np.array([rel], float), np.array([vel], float),
                    turn_rate_radps=np.array([np.radians(turn_degps)]))


def test_a_turning_intruder_is_avoided_before_its_straight_line_alerts_and_not_handed_back_into_its_turn():
    """GA 1.9 km away flying west at 61 m/s, its straight line 1.2 km clear of a drone flying north: no alert.
    Turning left at 2°/s (towards the drone), flown on along that turn it would be inside the corrective volume
    within its alerting time: taken over now (against the straight-line alert the take-over came 4–5 s after the
    turn was tracked, with nothing free left). Turning the other way, or straight, it is left alone. Once
    avoiding, a hand-back is not started while the resume velocity would meet it along its turn."""
    suas = DetectionConfig(alerter="sUAS")
    rel, vel = [1200.0, 1500.0, 0.0], [-10.0, -60.0, 0.0]
    d = Decider(suas, ResolutionConfig(law="dg"))
    s = _turning(0.0, rel, vel, -2.0)
    assert d.detector.geometry(s.rel_position_m, s.velocity_mps - s.own_velocity_mps).levels.tolist() == [0]
    dec = decide(d, s)
    assert dec.avoiding and dec.reason.startswith("icao:A turning at 2.0°/s left: flown on along its turn")
    assert d.trigger == "turning"
    for turn in (2.0, 0.0):
        assert not decide(Decider(suas, ResolutionConfig(law="dg")), _turning(0.0, rel, vel, turn)).avoiding
    assert not decide(Decider(suas, ResolutionConfig(law="dg", early_takeover=False)), s).avoiding  # the option
    # avoiding, the straight-line alert clear and the resume velocity clear of its straight line: not released
    # while the turn goes on (the resume velocity, north, meets it along its turn) ...
    held = [decide(d, _turning(0.5 * k, rel, vel, -2.0)) for k in range(1, 12)]
    assert all(x.avoiding and x.reason.startswith("avoiding a turning intruder") for x in held)
    # ... and released after the hold once the turn is no longer seen
    after = [decide(d, _turning(6.0 + 0.5 * k, rel, vel, 0.0)) for k in range(0, 12)]
    assert after[0].avoiding and not after[-1].avoiding


def test_the_turning_intruder_that_meets_us_is_named_among_many_turning_far_away():
    rng = np.random.default_rng(3)
    far = np.column_stack([rng.uniform(8000, 20000, 40) * np.cos(a := rng.uniform(0, 2 * np.pi, 40)),
                           rng.uniform(8000, 20000, 40) * np.sin(a), np.zeros(40)])
    rel = np.vstack([far[:20], [[1200.0, 1500.0, 0.0]], far[20:]])
    vel = np.tile([-10.0, -60.0, 0.0], (len(rel), 1))
    keys = tuple(f"icao:{i:02d}" for i in range(len(rel)))
    o = OwnshipState(0.0, 51.5, -0.1, 80.0, 60.0, 10.0, 0.0, 0.0, None)
    s = Snapshot(0.0, o, keys, tuple(range(len(rel))), rel, vel, turn_rate_radps=np.full(len(rel), np.radians(-2.0)))
    dec = decide(Decider(DetectionConfig(alerter="sUAS"), ResolutionConfig(law="dg")), s)
    assert dec.avoiding and dec.reason.startswith("icao:20 turning at 2.0°/s left")


def test_the_bands_keep_the_tracks_altitude_uncertainty_as_a_vertical_margin():
    """A head-on intruder passing 85 m below, level: outside the 76.2 m half-height, so with its altitude known
    exactly the law's level flight on course is free and flown; with the track's altitude uncertain (σ 10 m,
    its rate 0.5 m/s) it is not — the vertical aim (resolution/aim.py) — and the bands fly something else."""
    from daa_service.model import Setpoint

    o = OwnshipState(0.0, 51.5, -0.1, 160.0, 110.0, 10.0, 0.0, 0.0, None)
    flown = {}
    for sz, svz in ((0.0, 0.0), (10.0, 0.5)):
        s = Snapshot(0.0, o, ("icao:A",), (0xA,), np.array([[1300.0, 0.0, 85.0]]), np.array([[-40.0, 0.0, 0.0]]),
                     np.array([np.diag([25.0, 25.0, sz * sz])]), np.array([np.diag([0.25, 0.25, svz * svz])]))
        d = Decider(DetectionConfig(alerter="sUAS"), ResolutionConfig(law="perpendicular", vertical="off",
                                                                       preference="law"))  # level bands
        d._resume_velocity = np.array([10.0, 0.0, 0.0])
        d._aim(s, 0, 26.0)
        flown[sz] = d._bands(s, 0, Setpoint(10.0, 0.0, 0.0, 0.0), 2)
    (exact, exact_note), (uncertain, uncertain_note) = flown[0.0], flown[10.0]
    assert exact_note == "" and (exact.vn_mps, exact.ve_mps, exact.vd_mps) == (10.0, 0.0, 0.0)
    assert uncertain_note != "" and (uncertain.vn_mps, uncertain.ve_mps, uncertain.vd_mps) != (10.0, 0.0, 0.0)
