"""The traffic agent's pure parts: threat levels, queue ordering, landing sequencing and stages, clearances and
their checks on the vehicle's side."""

import math
from types import SimpleNamespace

import numpy as np
import pytest
from hypothesis import example, given, settings, strategies as st

from daa_service import config as config_mod
from daa_service import geo
from daa_service.atc import clearance as cl
from daa_service.atc.agent import Agent
from daa_service.atc.client import LandingClient, avoid_plan
from daa_service.atc.onboard import Onboard
from daa_service.atc.landing import HOLD_SLOTS, Pad
from daa_service.atc.queues import DRONE_SCALE, MILE_M, FOOT_M, Queues, level_now, threat_level
from daa_service.manoeuvres import check
from daa_service.config import Config
from daa_service.manoeuvres.plan import Leg, Plan
from daa_service.model import LocalPosition, OwnshipState, VehicleStatus
from daa_service.commander import SetMode
from daa_service.pipeline import Autopilot, Pipeline

HOME = geo.Anchor(51.5, -0.1, 50.0)


# -- threat levels --------------------------------------------------------------------------------------------------
def test_the_seeds_thresholds_scaled_give_its_levels():
    s = DRONE_SCALE
    for level, h, v in ((1, 2.0, 1000), (2, 1.0, 500), (3, 0.75, 400), (4, 0.5, 300)):
        assert math.isclose(level_now(s * h * MILE_M, s * v * FOOT_M), level)
    assert level_now(s * 3.0 * MILE_M, 0.0) == 0.0  # beyond level 1
    assert level_now(0.0, s * 2000 * FOOT_M) == 0.0  # vertically separated: the lower of the two
    assert 1.0 < level_now(s * 1.32 * MILE_M, s * 950 * FOOT_M) < 2.0  # fractional between thresholds


@settings(max_examples=200, deadline=None)
@given(st.floats(0, 4000), st.floats(0, 4000), st.floats(-150, 150))
def test_levels_grow_as_aircraft_close(h1, h2, v):
    near, far = min(h1, h2), max(h1, h2)
    assert level_now(near, v) >= level_now(far, v)
    assert level_now(near, v) >= level_now(near, 2 * v)


def test_a_closing_pair_is_rated_above_an_opening_one_at_the_same_distance():
    rel = [600.0, 0.0]
    opening = threat_level(rel, [20.0, 0.0], 10.0, 0.0, landing=False)
    closing = threat_level(rel, [-20.0, 0.0], 10.0, 0.0, landing=False)
    assert closing > opening > 0


# -- queues ---------------------------------------------------------------------------------------------------------
def test_landing_order_is_priority_then_first_asked_then_id():
    q = Queues()
    q.request_landing("c", 0, 1.0)
    q.request_landing("a", 0, 1.0)
    q.request_landing("b", 0, 0.5)
    q.request_landing("d", 4, 3.0)
    assert [r.vehicle_id for r in q.landing_order()] == ["d", "b", "a", "c"]
    q.request_landing("c", 4, 9.0)  # an emergency declared later: up the queue, its first request time kept
    assert [r.vehicle_id for r in q.landing_order()] == ["c", "d", "b", "a"]
    with pytest.raises(ValueError):
        q.request_landing("x", 5, 0.0)


def test_the_merged_queue_puts_a_collision_threat_above_a_lower_landing_priority():
    from daa_service.atc.queues import CollisionThreat

    q = Queues()
    q.request_landing("b", 2, 0.0)
    q.request_landing("c", 0, 0.0)
    q.hold("c")
    q.set_collisions([CollisionThreat(("a", "d"), 2.4, 0.0)])
    assert [(e.kind, e.vehicles) for e in q.merged()] == [("collision", ("a", "d")), ("landing", ("b",)),
                                                         ("holding", ("c",))]
    q.set_collisions([])  # re-evaluated: the threat is gone
    q.drop("b")
    assert [e.vehicles for e in q.merged()] == [("c",)]


# -- the agent ------------------------------------------------------------------------------------------------------
def _status(vid, n, e, alt=40.0, prio=0, stage="requested", v=(0.0, 0.0, 0.0)):
    lat, lon, a = geo.from_ned(HOME, n, e, -alt)
    return cl.LandingStatus(vid, prio, stage, float(lat), float(lon), float(a), *v)


def _spread(agent, now, stages, prios=None):
    """Four vehicles well apart (no collision threat between them)."""
    spots = {"a": (0, 0), "b": (0, 2000), "c": (2000, 0), "d": (2000, 2000)}
    for vid, stage in stages.items():
        agent.heard(_status(vid, *spots[vid], prio=(prios or {}).get(vid, 0), stage=stage), now)


def test_one_lands_at_a_time_the_emergency_first_the_others_hold_each_at_its_own_fix():
    ag = Agent()
    _spread(ag, 0.0, dict.fromkeys("abcd", "requested"), {"c": 4})
    out = ag.step(0.0, 1000.0)
    kinds = {c.vehicle_id: c.kind for c in out}
    assert kinds == {"c": "clear_to_land", "a": "enter_holding", "b": "enter_holding", "d": "enter_holding"}
    assert len({c.hold_slot for c in out if c.kind == "enter_holding"}) == 3
    for c in out:
        ag.acknowledged(cl.Ack(c.vehicle_id, c.seq, True, ""))
    # c on its approach (stages 0–2): nobody else is cleared
    for stage in ("0", "1", "2"):
        _spread(ag, 1.0, {"c": stage, "a": "holding", "b": "holding", "d": "holding"}, {"c": 4})
        assert not [c for c in ag.step(1.0, 1001.0) if c.kind == "clear_to_land"]
    # c lined up on final (stage 3): the next by priority, then first asked, then id — a
    _spread(ag, 2.0, {"c": "3", "a": "holding", "b": "holding", "d": "holding"}, {"c": 4})
    out = ag.step(2.0, 1002.0)
    assert [(c.vehicle_id, c.kind) for c in out] == [("a", "clear_to_land")]
    assert out[0].seq == 2  # each vehicle's own sequence


def test_an_emergency_declared_behind_an_early_lander_goes_first_and_the_lander_holds():
    ag = Agent()
    _spread(ag, 0.0, {"a": "requested"})
    assert [(c.vehicle_id, c.kind) for c in ag.step(0.0, 1000.0)] == [("a", "clear_to_land")]
    _spread(ag, 1.0, {"a": "0", "c": "requested"}, {"c": 4})
    out = ag.step(1.0, 1001.0)
    assert [(c.vehicle_id, c.kind) for c in out] == [("a", "enter_holding"), ("c", "clear_to_land")]
    # once past stage 1 a lander is not moved: a later emergency waits for its stage 3
    ag2 = Agent()
    _spread(ag2, 0.0, {"a": "requested"})
    ag2.step(0.0, 1000.0)
    _spread(ag2, 1.0, {"a": "2", "c": "requested"}, {"c": 4})
    assert [(c.vehicle_id, c.kind) for c in ag2.step(1.0, 1001.0)] == [("c", "enter_holding")]


def test_an_unanswered_clearance_is_sent_again_and_a_silent_vehicle_dropped():
    ag = Agent(timeout_s=5.0, resend_s=2.0)
    _spread(ag, 0.0, {"a": "requested", "b": "requested"})
    first = ag.step(0.0, 1000.0)
    assert {c.vehicle_id for c in first} == {"a", "b"}
    ag.acknowledged(cl.Ack("b", next(c.seq for c in first if c.vehicle_id == "b"), True, ""))
    _spread(ag, 2.5, {"b": "holding"})  # a answers nothing, and is heard no more
    again = ag.step(2.5, 1002.5)
    assert [(c.vehicle_id, c.kind) for c in again] == [("a", "clear_to_land")]  # the same clearance again
    assert again[0].seq == next(c.seq for c in first if c.vehicle_id == "a")
    _spread(ag, 6.0, {"b": "holding"})
    out = ag.step(6.0, 1006.0)
    assert "a" in ag.dropped and ag.landing == "b"  # a dropped; the rest proceed: b cleared
    assert [(c.vehicle_id, c.kind) for c in out] == [("b", "clear_to_land")]


def test_a_refused_landing_lets_the_next_one_go():
    ag = Agent()
    _spread(ag, 0.0, {"a": "requested", "b": "requested"})
    out = ag.step(0.0, 1000.0)
    land = next(c for c in out if c.kind == "clear_to_land")
    ag.acknowledged(cl.Ack(land.vehicle_id, land.seq, False, "traffic"))
    other = "b" if land.vehicle_id == "a" else "a"
    _spread(ag, 1.0, {land.vehicle_id: "requested", other: "holding"})
    out = ag.step(1.0, 1001.0)
    assert [(c.vehicle_id, c.kind) for c in out if c.kind == "clear_to_land"] == [(other, "clear_to_land")]


def test_a_collision_threat_moves_the_lower_priority_aircraft_vertically_then_by_a_turn():
    ag = Agent()
    s = DRONE_SCALE
    ag.heard(_status("a", 0, 0, alt=40.0, prio=3, stage="holding"), 0.0)
    ag.heard(_status("b", 0.9 * s * MILE_M, 0, alt=50.0, prio=0, stage="requested"), 0.0)  # level ~2.2, b above
    out = [c for c in ag.step(0.0, 1000.0) if c.kind == "avoid"]
    assert [(c.vehicle_id, c.avoid) for c in out] == [("b", "climb")]
    ag2 = Agent()
    ag2.heard(_status("a", 0, 0, alt=40.0, prio=3, stage="holding"), 0.0)
    ag2.heard(_status("b", 0.6 * s * MILE_M, 0, alt=45.0, prio=0, stage="requested"), 0.0)  # level ~3.6
    out = [c for c in ag2.step(0.0, 1000.0) if c.kind == "avoid"]
    assert [(c.vehicle_id, c.avoid) for c in out] == [("b", "turn_right")]
    ag3 = Agent()  # both on the agent's procedures (holding, approach): separated by design, not moved
    ag3.heard(_status("a", 0, 0, alt=40.0, prio=3, stage="holding"), 0.0)
    ag3.heard(_status("b", 0.6 * s * MILE_M, 0, alt=45.0, prio=0, stage="2"), 0.0)
    assert not [c for c in ag3.step(0.0, 1000.0) if c.kind == "avoid"]


# -- clearances on the wire ------------------------------------------------------------------------------------------
def test_clearance_ack_and_landing_round_trip_and_bad_ones_name_the_key():
    c = cl.Clearance("atc", "v1", 3, 1000.0, 30.0, "enter_holding", "", 2, "why")
    assert cl.clearance_from_wire(cl.clearance_to_wire(c)) == c
    a = cl.Ack("v1", 3, False, "no")
    assert cl.ack_from_wire(cl.ack_to_wire(a)) == a
    s = _status("v1", 10.0, 20.0)
    back = cl.landing_from_wire(cl.landing_to_wire(s))
    assert back.vehicle_id == "v1" and abs(back.lat_deg - s.lat_deg) < 1e-7
    w = cl.clearance_to_wire(c)
    for key, bad in (("kind", "land_now"), ("seq", 0), ("seq", True), ("valid_s", float("nan")), ("hold_slot", 99),
                     ("avoid", "climb"), ("schema", "daa.clearance/2")):
        with pytest.raises(cl.MessageError, match=f"'{key}'"):
            cl.clearance_from_wire(dict(w, **{key: bad}))
    with pytest.raises(cl.MessageError, match="'agent' missing"):
        cl.clearance_from_wire({k: v for k, v in w.items() if k != "agent"})
    with pytest.raises(cl.MessageError, match="not a JSON object"):
        cl.clearance_from_wire([1, 2])


# -- the vehicle's side -----------------------------------------------------------------------------------------------
PAD = Pad((0.0, 0.0, 0.0), 0.0)


def _handle(client, c, wall=1000.0, conflict=lambda p: ""):
    return client.handle(c, wall, PAD, (-800.0, 300.0, 40.0), 0.0, (), conflict)


def test_a_vehicle_accepts_in_order_refuses_unsafe_stale_and_out_of_order_and_flies_nothing_then():
    v = LandingClient("v1")
    hold = cl.Clearance("atc", "v1", 1, 1000.0, 30.0, "enter_holding", "", 1, "")
    ack, fly = _handle(v, hold)
    assert ack.accepted is False and "no landing requested" in ack.reason and fly is None  # not asked for
    v.request(0)
    land = cl.Clearance("atc", "v1", 2, 1000.0, 30.0, "clear_to_land", "", 0, "")
    ack, fly = _handle(v, land, conflict=lambda p: "would pass 120 m from icao:ABC123 in 14 s")
    assert ack.accepted is False and "icao:ABC123" in ack.reason and fly is None and v.phase == "requested"
    stale = cl.Clearance("atc", "v1", 3, 900.0, 30.0, "clear_to_land", "", 0, "")
    ack, fly = _handle(v, stale)
    assert not ack.accepted and "expired" in ack.reason and fly is None and v.rejected == {"expired": 1}
    other = cl.Clearance("atc", "v2", 4, 1000.0, 30.0, "clear_to_land", "", 0, "")
    assert _handle(v, other) == (None, None) and v.rejected["for another vehicle"] == 1
    ok = cl.Clearance("atc", "v1", 5, 1000.0, 30.0, "clear_to_land", "", 0, "")
    ack, fly = _handle(v, ok)
    assert ack.accepted and fly.plan.kind == "landing_approach" and v.phase == "cleared"
    ack, fly = _handle(v, ok)  # the agent resent it: answered again, nothing flown twice
    assert ack.accepted and fly is None
    assert _handle(v, land) == (None, None)  # an older one: superseded


def test_the_landing_procedure_and_its_stages():
    pad = Pad((100.0, 50.0, 0.0), math.radians(90.0))  # final flown east onto the pad
    p = pad.points()
    assert np.allclose(p["faf"][:2], (100.0, 50.0 - 300.0)) and np.allclose(p["over_pad"][:2], (100.0, 50.0))
    assert np.allclose(p["entry"][:2], (100.0 - 250.0, 50.0))  # downwind on the right of the final: south
    assert [leg.to_m for leg in pad.approach().legs] == [p[k] for k in ("entry", "downwind_end", "faf", "over_pad")]
    assert pad.stage(0, False, False, p["entry"], 0.0) == "0"
    assert pad.stage(3, False, False, p["faf"], math.radians(95.0)) == "3"
    assert pad.stage(3, False, False, p["faf"], math.radians(140.0)) == "2"  # still turning onto final
    assert pad.stage(3, True, False, p["over_pad"], 0.0) == "4"
    assert pad.stage(None, False, True, p["faf"], 0) == "landed"
    fixes = [np.array(pad.hold_fix(k)) for k in range(HOLD_SLOTS)]
    for i in range(HOLD_SLOTS):  # every holding circle clear of the others and of the pad's airspace
        assert math.hypot(*(fixes[i][:2] - np.array(pad.at_m[:2]))) - pad.hold_radius_m > pad.protection_radius_m
        for j in range(i):
            assert math.hypot(*(fixes[i][:2] - fixes[j][:2])) > 2 * pad.hold_radius_m + 150.0


def test_the_conflict_check_flies_the_plan_against_straight_line_traffic():
    plan = Plan("t", (Leg((1000.0, 0.0, 40.0), 10.0),), 0, 0.0)
    start = (0.0, 0.0, 40.0)
    p = check.path(plan, start, 150.0, 2.5, 1.5)
    assert np.allclose(p[10], (100.0, 0.0, 40.0)) and np.allclose(p[-1], (1000.0, 0.0, 40.0))
    head_on = check.first_conflict(plan, start, np.array([[2000.0, 0.0, 40.0]]), np.array([[-30.0, 0.0, 0.0]]),
                                   609.6, 76.2, 60.0, 2.5, 1.5)
    assert head_on is not None and head_on[0] == 0 and 30.0 <= head_on[1] <= 40.0
    above = check.first_conflict(plan, start, np.array([[2000.0, 0.0, 140.0]]), np.array([[-30.0, 0.0, 0.0]]),
                                 609.6, 76.2, 60.0, 2.5, 1.5)
    assert above is None


def test_an_avoid_plan_returns_to_what_was_flown():
    rest = (Leg((0.0, 500.0, 40.0), 8.0),)
    p = avoid_plan("turn_right", (0.0, 0.0, 40.0), 0.0, rest)
    assert p.legs[1:] == rest and math.isclose(math.degrees(math.atan2(p.legs[0].to_m[1], p.legs[0].to_m[0])), 60.0)
    assert avoid_plan("climb", (0.0, 0.0, 40.0), 0.0, ()).legs[0].to_m[2] == 60.0
    # moved off its approach, a lander still lands at the end of it (not back to AUTO, the agent counting on it)
    v = LandingClient("v1")
    v.request(0)
    _, cleared = _handle(v, cl.Clearance("atc", "v1", 1, 1000.0, 30.0, "clear_to_land"))
    approach = cleared.plan.legs
    _, moved = v.handle(cl.Clearance("atc", "v1", 2, 1000.0, 30.0, "avoid", "climb"), 1000.0, PAD,
                        (-800.0, 300.0, 40.0), 0.0, approach[1:], lambda p: "", then_mode=cleared.plan.then_mode)
    assert moved.plan.legs[1:] == approach[1:] and moved.plan.then_mode == "LAND" and v.phase == "cleared"
    assert avoid_plan("climb", (0.0, 0.0, 40.0), 0.0, (), then_mode="LAND").then_mode == ""  # nothing to rejoin


@settings(max_examples=300, deadline=None)
@given(st.floats(-math.pi, math.pi), st.floats(-math.pi, math.pi), st.floats(160, 2000), st.floats(300, 2000))
def test_the_way_to_a_fix_goes_round_the_pads_airspace(b1, b2, r1, r2):
    from daa_service.atc.landing import _distance_to_segment

    pad = Pad((0.0, 0.0, 0.0), 0.0)
    a = (r1 * math.cos(b1), r1 * math.sin(b1), 40.0)
    b = (r2 * math.cos(b2), r2 * math.sin(b2), 40.0)
    pts = [np.array(a[:2]), *(np.array(w[:2]) for w in pad.around(a, b)), np.array(b[:2])]
    clear = pad.protection_radius_m + 100.0
    closest = min(_distance_to_segment(np.zeros(2), p, q) for p, q in zip(pts, pts[1:]))
    # (from inside the margin, a way that comes no more than 1 m closer than the start is flown as it is)
    assert closest >= min(clear, r1, r2) - 1.0


def test_the_bus_takes_checked_clearances_and_counts_the_malformed():
    """On a real Zenoh session: a good clearance reaches the tick; malformed ones are counted by reason, never
    handed on (so never answered or flown)."""
    import json
    import time

    from daa_service.config import StatusConfig
    from daa_service.status.bus import StatusBus, open_session
    from test_status import free_port

    port = free_port()
    bus = StatusBus(StatusConfig(listen=(f"tcp/127.0.0.1:{port}",)), "uav1", {})
    bus.start()
    agent = open_session("peer", connect=[f"tcp/127.0.0.1:{port}"])
    try:
        good = cl.clearance_to_wire(cl.Clearance("atc", "uav1", 1, 1000.0, 30.0, "clear_to_land"))
        got, deadline = [], time.monotonic() + 10.0
        while not got and time.monotonic() < deadline:  # until the bus's subscriber is there
            agent.put("daa/uav1/clearance", json.dumps(good))
            time.sleep(0.1)
            got = bus.clearances()
        assert got and got[0].kind == "clear_to_land"
        time.sleep(0.3)
        bus.clearances()
        for bad in ({**good, "kind": "land_now"}, {**good, "seq": -3}, "{not json"):
            agent.put("daa/uav1/clearance", bad if isinstance(bad, str) else json.dumps(bad))
        while time.monotonic() < deadline and sum(bus.summary()["clearances_rejected"].values()) < 3:
            time.sleep(0.05)
        rejected = bus.summary()["clearances_rejected"]
        assert rejected.get("not JSON") == 1 and sum(rejected.values()) == 3, rejected
        assert any("'kind'" in k for k in rejected) and any("'seq'" in k for k in rejected), rejected
        assert not bus.clearances()
    finally:
        agent.close()
        bus.stop()


def test_a_request_withdrawn_while_holding_gets_a_leave_holding_and_the_vehicle_goes_back_to_its_route():
    ag = Agent()
    _spread(ag, 0.0, {"a": "requested", "b": "requested"})
    first = ag.step(0.0, 1000.0)
    held = next(c.vehicle_id for c in first if c.kind == "enter_holding")
    _spread(ag, 1.0, {held: "holding"}, {held: -1})  # b withdraws, still at its fix
    out = ag.step(1.0, 1001.0)
    assert [(c.vehicle_id, c.kind) for c in out] == [(held, "leave_holding")]
    assert held not in ag.queues.landing and held not in ag.slots
    v = LandingClient(held)
    v.request(0)
    _handle(v, cl.Clearance("atc", held, 1, 1000.0, 30.0, "enter_holding", "", 0, ""))
    v.cancel()
    assert v.phase == "holding" and v.priority == -1  # still holding until told to leave
    ack, fly = _handle(v, cl.Clearance("atc", held, 2, 1000.0, 30.0, "leave_holding", "", 0, ""))
    assert ack.accepted and fly is not None and fly.plan is None and v.phase == ""  # the plan stops: AUTO resumes
    v.request(0)
    _handle(v, cl.Clearance("atc", held, 3, 1000.0, 30.0, "clear_to_land", "", 0, ""))
    with pytest.raises(ValueError, match="already cleared"):
        v.cancel()


def test_a_vehicle_not_landing_is_watched_from_its_status_and_moved_for_one_that_lands():
    ag = Agent()
    s = DRONE_SCALE
    ag.heard(_status("a", 0, 0, alt=40.0, prio=0, stage="holding"), 0.0)
    lat, lon, alt = geo.from_ned(HOME, 0.6 * s * MILE_M, 0.0, -45.0)
    ag.seen("b", float(lat), float(lon), float(alt), 0.0, 0.0, 0.0, 0.0)  # passing by, no landing request
    out = [c for c in ag.step(0.0, 1000.0) if c.kind == "avoid"]
    assert [(c.vehicle_id, c.avoid) for c in out] == [("b", "turn_right")]  # the one not landing moves
    ag.seen("a", 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0)  # a status of one that has asked: its landing status stands
    assert ag.fleet["a"].status.stage == "holding"
    ag.seen("b", float(lat), float(lon), float(alt), 0.0, 0.0, 0.0, 2.0, armed=False)  # on the ground: no threat
    assert "b" not in ag.fleet
    ag.landed.append("c")
    ag.seen("c", float(lat), float(lon), float(alt), 0.0, 0.0, 0.0, 2.0)  # landed here, parked: no threat
    assert "c" not in ag.fleet


def test_the_dashboard_shows_the_agents_queues_and_each_vehicles_landing_and_clearance():
    from dataclasses import asdict

    from daa_service.status.dashboard import DashboardState

    ag = Agent("tower")
    _spread(ag, 0.0, {"a": "requested", "b": "requested"}, {"b": 4})
    out = ag.step(0.0, 1000.0)
    st = DashboardState()
    st.apply("daa/atc/queues", {"schema": "daa.atc_queues/1", "agent": "tower", "t_s": 0.0, **asdict(ag.state())})
    st.apply("daa/a/landing", cl.landing_to_wire(_status("a", 0, 0, stage="requested")))
    st.apply("daa/a/clearance", cl.clearance_to_wire(next(c for c in out if c.vehicle_id == "a")))
    st.apply("daa/a/clearance_ack", cl.ack_to_wire(cl.Ack("a", 1, False, "would lose well clear of icao:A1")))
    view = st.terminal_view()
    assert "traffic agent tower: landing b · holding a at fix 0" in view
    assert "landing 4.0: b" in view and "landing 0.0: a" in view  # (holding once its status says so)
    assert "landing: priority 0, stage requested" in view
    assert "clearance #1: enter_holding — b is landing: hold at fix 0" in view
    assert "answered #1: refused: would lose well clear of icao:A1" in view


@settings(max_examples=100, deadline=None)
@given(st.floats(500, 3000), st.floats(1, 300), st.floats(6, 20))
@example(597.0, 86.5, 6.9375)  # 0.45 s beyond the slowest speed's: not worth a stretch (the planner's 0.5 s)
def test_an_absorb_delay_slows_first_then_stretches_at_the_slower_speed(dist, delay, v):
    from daa_service.atc.client import absorb_delay_plan

    here, wp = (0.0, 0.0, 40.0), (dist, 0.0, 40.0)
    try:
        p = absorb_delay_plan(here, wp, v, delay)
    except ValueError:  # more than a stretch within 80° can absorb
        assert delay > dist / (0.5 * v) * (1 / math.cos(math.radians(80)) - 1)
        return
    assert math.isclose(p.duration_s(here) - dist / v, p.delay_s, rel_tol=1e-6, abs_tol=1e-6)
    assert abs(p.delay_s - delay) <= 0.5 + 1e-6 and p.legs[-1].to_m == wp
    slowest = 0.5 * v
    if delay <= dist / slowest - dist / v + 0.5:  # the speed reduction alone could (within the planner's 0.5 s)
        assert p.kind == "speed_reduction"
    else:
        assert p.kind == "speed_reduction+symmetric_path_stretch"
        assert all(math.isclose(leg.speed_mps, slowest) for leg in p.legs)


def test_an_absorb_delay_clearance_checks_its_delay_and_needs_a_route():
    w = cl.clearance_to_wire(cl.Clearance("atc", "v1", 1, 1000.0, 30.0, "absorb_delay", delay_s=40.0))
    assert cl.clearance_from_wire(w).delay_s == 40.0
    for bad in ({**w, "delay_s": 0.0}, {**w, "kind": "clear_to_land"}):
        with pytest.raises(cl.MessageError, match="'delay_s'"):
            cl.clearance_from_wire(bad)
    v = LandingClient("v1")
    c = cl.clearance_from_wire(w)
    ack, fly = v.handle(c, 1000.0, PAD, (0.0, 0.0, 40.0), 0.0, (), lambda p: "")
    assert not ack.accepted and "no route" in ack.reason
    ack, fly = v.handle(cl.Clearance("atc", "v1", 2, 1000.0, 30.0, "absorb_delay", delay_s=40.0), 1000.0, PAD,
                        (0.0, 0.0, 40.0), 0.0, (), lambda p: "", route_m=(2000.0, 0.0, 40.0), speed_mps=10.0)
    assert ack.accepted and fly.plan.kind == "speed_reduction" and abs(fly.plan.delay_s - 40.0) < 1e-6


def test_a_vehicles_own_alert_of_another_of_the_fleet_raises_the_pairs_threat_level():
    ag = Agent()
    # far apart on the agent's own pairwise check (level 0), but a's detector alerts on b (warning, level 3)
    ag.heard(_status("a", 0, 0, alt=40.0, prio=2, stage="holding"), 0.0)
    ag.heard(_status("b", 3000, 0, alt=40.0, prio=0, stage="requested"), 0.0)
    ag.identified("b", 0xABC001)
    ag.alerted("a", 0xABC001, 3, 0.0)
    ag.alerted("a", 0x123456, 3, 0.0)  # a track that is not one of the fleet: not the agent's to resolve
    out = [c for c in ag.step(0.0, 1000.0) if c.kind == "avoid"]
    assert [(c.vehicle_id, c.avoid) for c in out] == [("b", "turn_right")] and "level 4.0" in out[0].reason
    assert [e.priority for e in ag.queues.merged() if e.kind == "collision"] == [4.0]
    ag.heard(_status("a", 0, 0, alt=40.0, prio=2, stage="holding"), 5.0)
    ag.heard(_status("b", 3000, 0, alt=40.0, prio=0, stage="requested"), 5.0)
    ag.step(5.0, 1005.0)  # the alert is 5 s old: gone
    assert not [e for e in ag.queues.merged() if e.kind == "collision"]


class _Onboard:
    """A service's traffic-agent side on a real pipeline and commander, the autopilot's mode following the
    commands, 600 m south and 300 m east of the pad; ``step``/``take`` at a time, the local position fresh
    unless ``measured_s`` says when it was last measured."""

    def __init__(self) -> None:
        cfg = config_mod.replace(Config(), status={"enabled": False},
                                 atc={"enabled": True, "pad_lat_deg": HOME.lat_deg, "pad_lon_deg": HOME.lon_deg,
                                      "pad_alt_msl_m": HOME.alt_m, "final_course_deg": 0.0})
        self.pipe = Pipeline(cfg)
        self.ing = SimpleNamespace(local=None, ownship=None, route_target=None, status=None)
        self.onboard = Onboard(cfg, self.pipe, self.ing)
        self.mode = "AUTO"
        self.lat, self.lon, _ = geo.from_ned(HOME, -600.0, 300.0, 0.0)

    def at(self, t: float, here=(0.0, 0.0), measured_s: float | None = None) -> Autopilot:
        ing = self.ing
        ing.status = VehicleStatus(t, 1, self.mode, 3, True, 3, 2)
        ing.ownship = OwnshipState(t, float(self.lat), float(self.lon), HOME.alt_m + 40.0, 40.0, 8.0, 0.0, 0.0, None)
        ing.local = LocalPosition(t if measured_s is None else measured_s, here[0], here[1], -40.0, 8.0, 0.0, 0.0)
        return Autopilot(ing.status, local_position=ing.local)

    def step(self, t: float, here=(0.0, 0.0), measured_s: float | None = None) -> None:
        tick = self.pipe.step(t, [], self.ing.ownship, self.at(t, here, measured_s))
        self.mode = next((c.mode for c in tick.commands if isinstance(c, SetMode)), self.mode)

    def take(self, t: float, *clearances, here=(0.0, 0.0), measured_s: float | None = None) -> list:
        return self.onboard.take(list(clearances), 1000.0 + t, self.at(t, here, measured_s), t)

    def gap(self, until_s: float = 5.0) -> tuple[str, str]:
        """The local position stops at 1.5 s: the plan flown is given up at 4.5 s; (its kind, how it ended)."""
        for t in (0.5, 1.0, 1.5, 2.0, 3.0, 4.5, until_s):
            self.step(t, measured_s=min(t, 1.5))
        ended, how = self.pipe.plan_ended
        return ended.kind, how


def test_an_approach_given_up_in_a_position_gap_is_flown_again_and_only_its_end_reported_as_on_final():
    """Once, under CI's load, the local position went stale for longer than a plan waits: the pipeline gave the
    cleared approach up and handed back to AUTO, and the vehicle reported stage 3 (on final) from then on, so the
    agent cleared the others. The clearance still stands: the stage says "0" until the approach is flown again —
    from where the vehicle is, once the position is fresh — and "3" only once it is flown to its end."""
    v = _Onboard()
    pipe, onboard = v.pipe, v.onboard
    onboard.request_landing(0)
    acks = v.take(0.0, cl.Clearance("atc", "uav1", 1, 1000.0, 30.0, "clear_to_land"))
    assert [a.accepted for a in acks] == [True] and pipe.flying_plan.kind == "landing_approach"
    assert onboard.stage() == "0"
    assert v.gap() == ("landing_approach", "abandoned") and pipe.flying_plan is None
    assert v.mode == "AUTO" and onboard.stage() == "0"  # handed back, and not "3": not lined up on final
    v.take(5.0, measured_s=1.5)
    assert pipe.flying_plan is None  # still stale: nothing flown from it
    v.take(5.5, here=(20.0, 0.0))
    plan = pipe.flying_plan
    assert plan is not None and plan.kind == "landing_approach" and onboard.stage() == "0"
    assert pipe.remaining_legs() == plan.legs  # from where the vehicle is now, from its first leg
    t = 5.5
    for leg in (plan.legs[0], *plan.legs):  # taken over again, then flown to its end: LAND asked, and stage 3
        t += 1.0
        v.step(t, leg.to_m[:2])
    ended, how = pipe.plan_ended
    assert pipe.flying_plan is None and (ended.kind, how) == ("landing_approach", "flown")
    assert v.mode == "LAND" and onboard.stage() == "3"
    events = [(e.kind, e.reason) for e in pipe.commander.events]
    assert [k for k, _ in events] == ["takeover", "guided", "handback", "handback_confirmed", "takeover", "guided",
                                      "handback"], events
    assert "abandoned: no local position" in events[2][1] and "flown" in events[6][1]


def test_a_plan_given_up_is_flown_again_only_once_clear_of_the_traffic_and_a_holding_at_its_fix():
    """The plan flown again is checked as a new clearance is: while it would lose well clear of a track it waits
    (stage 0, the reason logged once); a holding given up is flown again to its own fix."""
    v = _Onboard()
    v.onboard.request_landing(0)
    v.take(0.0, cl.Clearance("atc", "uav1", 1, 1000.0, 30.0, "enter_holding", "", 2, ""))
    assert v.pipe.flying_plan.kind == "holding" and v.onboard.stage() == "holding"
    assert v.gap() == ("holding", "abandoned")
    busy = ["would lose well clear of icao:ABC123 in 20 s (300 m)"]
    v.onboard._conflict = lambda plan: busy[0]  # the check's answer, as a track on the way would give it
    for t in (5.5, 6.0):
        v.take(t)
        assert v.pipe.flying_plan is None and v.onboard.stage() == "holding"
    busy[0] = ""
    v.take(6.5)
    plan = v.pipe.flying_plan
    fix = np.array(Pad((600.0, -300.0, 0.0), 0.0).hold_fix(2)[:2])  # the pad in this vehicle's local frame
    assert plan.kind == "holding" and math.hypot(*(np.array(plan.legs[-1].to_m[:2]) - fix)) == \
        pytest.approx(Pad((0.0, 0.0, 0.0), 0.0).hold_radius_m, abs=1.0)


def test_the_clearance_in_force_is_planned_again_from_where_the_vehicle_is():
    pad = Pad((0.0, 0.0, 0.0), 0.0)
    v = LandingClient("v1")
    v.request(0)
    assert v.replan(pad, (-500.0, 0.0, 40.0)) is None  # asked, not cleared: nothing to fly
    _handle(v, cl.Clearance("atc", "v1", 1, 1000.0, 30.0, "enter_holding", "", 2, ""))
    hold = v.replan(pad, (-500.0, 0.0, 40.0))
    fix = np.array(pad.hold_fix(2)[:2])
    on_circle = math.hypot(*(np.array(hold.legs[-1].to_m[:2]) - fix))
    assert hold.kind == "holding" and on_circle == pytest.approx(pad.hold_radius_m)
    _handle(v, cl.Clearance("atc", "v1", 2, 1000.0, 30.0, "clear_to_land", "", 0, ""))
    assert v.replan(pad, (-500.0, 0.0, 40.0)).legs == pad.approach((-500.0, 0.0, 40.0)).legs
    assert v.replan(None, (-500.0, 0.0, 40.0)) is None
