"""Cooperative avoidance (cooperative/): seed 002's sectors and their roles, the plans' geometry, the negotiation
between two negotiators wired together, the intent's wire form (golden file) and its checks, the cooperation
role's plausibility check, and drone pairs flown closed loop with both aircraft equipped."""

from __future__ import annotations

import json
import math
import re
from pathlib import Path

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from daa_service import config as config_mod
from daa_service import geo
from daa_service.config import CooperativeConfig
from daa_service.cooperative import negotiation as N
from daa_service.cooperative import sectors as S
from daa_service.cooperative.cooperation import Cooperation, Heard
from daa_service.cooperative.intent import Intent, IntentError, from_wire, to_wire
from daa_service.model import OwnshipState

HERE = Path(__file__).parent


def party(icao, n, e, course_deg, speed, top=20.0):
    c = math.radians(course_deg)
    return S.Party(icao, np.array([n, e], float), speed * np.array([math.cos(c), math.sin(c)]), 1.0, top)


# -- sectors ----------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("own, peer, angle, sector", [
    (0, 180, 0, "A"),  # head-on
    (0, 0, 180, "D"),  # the same course: one overtakes the other
    (0, 90, 90, "B"),  # the peer flies east across our nose: it comes from our left
    (0, 270, 270, "C"),  # flies west: from our right
    (90, 250, 20, "A"), (0, 24, 156, "D"), (0, 26, 154, "B"), (0, 334, 206, "C"),
])
def test_the_relative_collision_angle_and_its_sector(own, peer, angle, sector):
    a = S.collision_angle_deg(math.radians(own), math.radians(peer))
    assert a == pytest.approx(angle) and S.sector(a) == sector


@given(st.floats(0, 360), st.floats(0, 360))
def test_the_sector_seen_from_the_other_aircraft_is_the_mirror(own, peer):
    mine = S.sector(S.collision_angle_deg(math.radians(own), math.radians(peer)))
    theirs = S.sector(S.collision_angle_deg(math.radians(peer), math.radians(own)))
    assume(all(abs(S.collision_angle_deg(math.radians(own), math.radians(peer)) - b) > 1e-6
               for b in (25, 155, 205, 335)))
    assert theirs == {"A": "A", "D": "D", "B": "C", "C": "B"}[mine]


def test_head_on_the_lower_address_offsets_right_by_the_separation_and_the_other_holds():
    a, b = party(7, 0, 0, 0, 15), party(9, 2000, 0, 180, 15)
    for x, y in ((a, b), (b, a)):  # whoever plans, the same roles
        p = S.plan(x, y, 700.0, 60.0)
        assert p.sector == "A" and p.computing == 7
        assert p.role(7).kind == S.OFFSET and p.role(7).offset_m == pytest.approx(700.0)
        assert p.role(9).kind == S.HOLD and p.role(9).speed_mps == pytest.approx(15.0)
        assert S.separation_flown(p, a, b, 200.0) >= 700.0


def test_overtaking_the_rear_aircraft_computes():
    rear, front = party(9, 0, 0, 0, 15), party(3, 800, 0, 0, 6)
    p = S.plan(front, rear, 600.0, 60.0)
    assert p.sector == "D" and p.computing == 9 and p.role(3).kind == S.HOLD


def test_crossing_the_aircraft_with_the_other_on_its_left_speeds_up_the_other_slows():
    # b comes from a's left (a's sector B): a passes first
    a, b = party(5, 0, 0, 0, 10), party(6, 1000, -1000, 90, 10)
    for x, y in ((a, b), (b, a)):
        p = S.plan(x, y, 600.0, 60.0)
        assert p.role(5).kind == p.role(6).kind == S.SPEED
        assert p.role(5).speed_mps > 10.0 > p.role(6).speed_mps >= 1.0
        assert p.role(5).speed_mps <= 20.0
        assert S.separation_flown(p, a, b, 240.0) >= 600.0


def test_no_speed_change_within_the_limits_is_no_plan_and_then_one_resolves_while_the_other_holds():
    a, b = party(5, 0, 0, 0, 10, top=10.0), party(6, 300, -300, 90, 10, top=10.0)
    assert isinstance(S.plan(a, b, 600.0, 60.0), str)
    p = S.resolve_plan(a, b, "B", lambda x, y: True)
    assert p.computing == 5 and p.role(5).kind == S.RESOLVE and p.role(6).kind == S.HOLD
    p = S.resolve_plan(b, a, "C", lambda x, y: x.icao == 6)  # the lower address cannot: the other resolves
    assert p.computing == 6 and p.role(5).kind == S.HOLD
    assert isinstance(S.resolve_plan(a, b, "B", lambda x, y: False), str)


@settings(max_examples=60, deadline=None)
@given(st.floats(-300, 300), st.floats(1200, 3000), st.floats(8, 20), st.floats(8, 20), st.floats(-20, 20),
       st.floats(400, 800))
def test_an_offset_plan_keeps_the_separation_it_promises(lateral, ahead, v1, v2, skew, separation):
    a, b = party(1, 0, 0, 0, v1), party(2, ahead, lateral, 180 + skew, v2)
    p = S.plan(a, b, separation, 60.0)
    assume(isinstance(p, S.Plan) and p.sector == "A")
    assert S.separation_flown(p, a, b, 240.0) >= separation - 1e-6
    assert sum(r.kind == S.HOLD for _, r in p.roles) >= 1


@settings(max_examples=60, deadline=None)
@given(st.floats(40, 140), st.floats(600, 1500), st.floats(6, 15), st.floats(6, 15), st.floats(300, 700))
def test_a_speed_plan_keeps_the_separation_within_both_limits(course, dist, v1, v2, separation):
    c = math.radians(course)
    a = party(1, 0, 0, 0, v1)
    # b crosses a's track at about the time a gets there
    t = dist / v1
    b = party(2, dist - v2 * t * math.cos(c), -v2 * t * math.sin(c), course, v2)
    p = S.plan(a, b, separation, 60.0)
    assume(isinstance(p, S.Plan) and p.role(1).kind == S.SPEED)
    for x in (a, b):
        assert x.min_speed_mps <= p.role(x.icao).speed_mps <= x.max_speed_mps + 1e-9
    assert S.separation_flown(p, a, b, 240.0) >= S.required_m(separation, a, b) - 1e-6


def test_the_offset_role_steers_onto_its_line_and_then_flies_parallel():
    r = S.Role(S.OFFSET, 0.0, 10.0, 300.0)
    far = r.velocity(0.0, math.radians(45))
    assert far == pytest.approx([10 * math.cos(math.radians(45)), 10 * math.sin(math.radians(45))])
    on = r.velocity(300.0, math.radians(45))
    assert on == pytest.approx([10.0, 0.0])
    assert np.hypot(*r.velocity(290.0, math.radians(45))) == pytest.approx(10.0)


# -- negotiation ------------------------------------------------------------------------------------------------
class Pair:
    """Two negotiators that hear each other's offer one step late."""

    def __init__(self, plan_a, plan_b=None, ok_a=None, ok_b=None, timeout=1.5):
        self.a, self.b = N.Negotiator(1, 2, timeout), N.Negotiator(2, 1, timeout)
        self.plans = {1: plan_a, 2: plan_b or plan_a}
        self.ok = {1: ok_a or (lambda p: None), 2: ok_b or (lambda p: None)}
        self.t = 0.0

    def step(self, engaged=(True, True), deliver=(True, True), fresh=(True, True)):
        oa, ob = self.a.offer, self.b.offer
        self.a.step(self.t, ob if deliver[1] else None, fresh[1], engaged[0], lambda: self.plans[1], self.ok[1])
        self.b.step(self.t, oa if deliver[0] else None, fresh[0], engaged[1], lambda: self.plans[2], self.ok[2])
        self.t += 0.5
        return self.a.state, self.b.state


def _plan(computing=1):
    return S.Plan("A", computing, ((1, S.Role(S.OFFSET, 0.0, 10.0, 600.0)), (2, S.Role(S.HOLD, math.pi, 10.0))))


def test_propose_accept_commit_gives_both_the_same_plan():
    pair = Pair(_plan())
    states = [pair.step() for _ in range(4)]
    assert states[0] == (N.PROPOSED, N.PROPOSED)  # both saw the conflict and proposed
    assert states[-1] == (N.COMMITTED, N.COMMITTED)
    assert pair.a.plan == pair.b.plan == _plan()
    assert pair.a.offer.proposer == pair.b.offer.proposer == 1  # the lower address's proposal stood


def test_a_counter_is_committed_when_the_proposer_agrees():
    theirs = S.Plan("B", 1, ((1, S.Role(S.SPEED, 0.0, 12.0)), (2, S.Role(S.SPEED, 1.5, 6.0))))
    pair = Pair(_plan(), theirs, ok_b=lambda p: None if p == theirs else "too fast for us")
    for _ in range(5):
        pair.step()
    assert pair.a.state == pair.b.state == N.COMMITTED and pair.a.plan == pair.b.plan == theirs


def test_a_silent_peer_a_late_answer_or_an_abort_falls_back_on_both_sides():
    silent = Pair(_plan())
    silent.step(engaged=(True, False), deliver=(True, False))
    for _ in range(4):
        silent.step(deliver=(True, False))  # b answers, a never hears it
    assert silent.a.state == N.FALLBACK and "no answer" in silent.a.reason
    silent.step()
    assert silent.b.state == N.FALLBACK  # told so

    gone = Pair(_plan())
    for _ in range(4):
        gone.step()
    assert gone.a.state == N.COMMITTED
    gone.step(fresh=(True, False))
    assert gone.a.state == N.FALLBACK and "silent" in gone.a.reason

    refused = Pair(_plan(), "no plan from here", ok_b=lambda p: "not for us")
    for _ in range(3):
        refused.step()
    assert refused.a.state == refused.b.state == N.FALLBACK


def test_the_override_aborts_and_the_encounter_ends_idle():
    pair = Pair(_plan())
    for _ in range(4):
        pair.step()
    pair.a.override("our own detect-and-avoid")
    pair.step()
    assert pair.a.state == pair.b.state == N.FALLBACK
    for _ in range(8):  # disengaged for twice the answer timeout
        pair.step(engaged=(False, False))
    assert pair.a.state == pair.b.state == N.IDLE and pair.a.offer is None


def test_a_peer_that_let_the_plan_go_rejoins_it_while_the_other_still_flies_it():
    pair = Pair(_plan())
    for _ in range(4):
        pair.step()
    for _ in range(8):
        pair.step(engaged=(False, True))
    assert pair.a.state == N.IDLE and pair.b.state == N.COMMITTED
    pair.step()
    assert pair.a.state == N.COMMITTED and pair.a.plan == pair.b.plan


# -- the intent on the wire ---------------------------------------------------------------------------------------
def _intent():
    plan = S.Plan("A", 0xC00000, ((0xC00000, S.Role(S.OFFSET, 0.25, 12.5, -640.0)),
                                  (0xC00001, S.Role(S.HOLD, 3.39, 11.0))), math.radians(45))
    return Intent("uav1", 0xC00000, 42, 1234.5, -35.3632621, 149.1652371, 704.0, 12.0, 3.1, -0.5, 310.0, 1.0,
                  15.0, commanded=(11.5, 4.0, 0.0), resume=(12.4, 0.0, 0.0), manoeuvre="offset",
                  offers=(N.Offer(0xC00001, 0xC00000, 3, N.COMMIT, plan),))


def test_the_intent_wire_form_matches_its_golden_file_and_round_trips():
    golden = HERE / "golden" / "intent_v1.json"
    wire = to_wire(_intent())
    assert wire == json.loads(golden.read_text())
    back = from_wire(json.loads(json.dumps(wire)))
    assert back.icao == 0xC00000 and back.offers[0].plan.role(0xC00000).offset_m == -640.0
    assert to_wire(back) == wire


@pytest.mark.parametrize("edit, key", [
    (lambda d: d.pop("icao"), "icao"),
    (lambda d: d.update(schema="daa.intent/2"), "schema"),
    (lambda d: d.update(lat_deg=float("nan")), "lat_deg"),
    (lambda d: d.update(velocity_mps=[1, 2]), "velocity_mps"),
    (lambda d: d["offers"][0].update(phase="maybe"), "offers[0].phase"),
    (lambda d: d["offers"][0]["plan"]["roles"][1].update(kind="loop"), "offers[0].plan.roles[1].kind"),
    (lambda d: d.update(seq="7"), "seq"),
])
def test_a_malformed_intent_is_refused_naming_the_key(edit, key):
    d = json.loads(json.dumps(to_wire(_intent())))
    edit(d)
    with pytest.raises(IntentError, match=re.escape(f"key '{key}'")):
        from_wire(d)


# -- the cooperation role ------------------------------------------------------------------------------------------
def test_a_peer_claiming_a_position_a_kilometre_from_our_track_is_ignored_and_counted():
    own = OwnshipState(10.0, -35.36, 149.16, 700.0, 100.0, 10.0, 0.0, 0.0, None)
    anchor = geo.Anchor(own.lat_deg, own.lon_deg, own.alt_msl_m)
    lat, lon, alt = geo.from_ned(anchor, 2000.0, 1000.0, 0.0)  # we track it at (2000, 0)
    peer = Intent("uav2", 0xC00001, 1, 10.0, float(lat), float(lon), float(alt), -10.0, 0.0, 0.0, 310.0, 1.0, 15.0,
                  offers=(N.Offer(0xC00000, 0xC00001, 1, N.PROPOSE, _plan(0xC00001)),))
    coop = Cooperation(CooperativeConfig(), 0xC00000)
    out = coop.step(10.0, own, (0xC00001,), np.array([[2000.0, 0.0, 0.0]]), np.array([[-10.0, 0.0, 0.0]]), 76.2,
                    np.array([3]), np.array([30.0]), 3,
                    False, {0xC00001: Heard(peer, 10.0)}, 620.0, 15.0, 30.0, lambda i, v: True,
                    lambda *a: True)
    assert coop.ignored == {"position disagrees with our track": 1}
    assert not out.advice and not out.offers  # nothing answered, nothing flown


# -- drone pairs in the closed loop ---------------------------------------------------------------------------------
def _line(name, start, course_deg, speed, alt=80.0, t_end=200.0):
    from daa_service.evaluation.encounters import Aircraft

    t = np.arange(0.0, t_end + 1e-9, 1.0)
    c = math.radians(course_deg)
    v = np.array([speed * math.cos(c), speed * math.sin(c), 0.0])
    return Aircraft(name, t, np.array([start[0], start[1], -alt]) + np.outer(t, v), np.tile(v, (len(t), 1)), 14)


def _pair(name, a, b):
    from daa_service.evaluation.encounters import HOME, Encounter

    return Encounter(name, _line("ownship", *a), (_line("intruder", *b),), HOME, 1.0, {"class": "drone"})


def test_a_head_on_pair_flown_cooperatively_has_one_aircraft_offset_and_the_other_hold():
    from daa_service.evaluation import metrics
    from daa_service.evaluation.closed_loop import LoopSpec, fly_pairs
    from daa_service.evaluation.pairs import COOPERATIVE, NONCOOPERATIVE, mirrored, mode_config

    enc = _pair("headon", ((0, 0), 0, 12.0), ((2900, 20), 180, 12.0))
    out = {}
    for mode in (COOPERATIVE, NONCOOPERATIVE):
        (a, b), = fly_pairs([enc], mode_config(config_mod.Config(), mode), LoopSpec(), [np.random.default_rng(5)])
        rel = b.pos_m - a.pos_m
        dev = (metrics.max_lateral_deviation(a.pos_m, enc.ownship.pos_m),
               metrics.max_lateral_deviation(b.pos_m, enc.intruders[0].pos_m))
        out[mode] = (float(np.hypot(rel[:, 0], rel[:, 1]).min()), dev, mirrored(enc, a, b), a, b)
    sep, dev, mirror, a, b = out[COOPERATIVE]
    assert sep >= 2000 * 0.3048 and not mirror
    assert min(dev) < 15.0 < max(dev)  # one offsets, the other holds its line
    assert all("cooperative" in e.reason for e in a.events + b.events if e.kind == "takeover")
    assert out[NONCOOPERATIVE][0] >= 2000 * 0.3048
    assert not any("cooperative" in e.reason for e in out[NONCOOPERATIVE][3].events)


def test_eval_equipped_both_reports_cooperative_against_non_cooperative(tmp_path, capsys):
    from daa_service.cli import main
    from daa_service.evaluation import encounters as E

    encs = [_pair("enc000000", ((0, 0), 0, 12.0), ((2900, 20), 180, 12.0)),
            _pair("enc000001", ((0, 0), 0, 12.0), ((1500, -1500), 90, 12.0))]
    for e in encs:
        E.save(e, tmp_path / f"{e.name}.daa")
    ga = _pair("enc000002", ((0, 0), 0, 12.0), ((2900, 20), 180, 50.0))
    E.save(dataclasses_replace_class(ga, "ga"), tmp_path / "enc000002.daa")
    assert main(["eval", str(tmp_path), "--equipped", "both", "--workers", "1", "--no-plots", "--json",
                 "--out", str(tmp_path / "out")]) == 0
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert summary["equipped"] == "both" and summary["encounters"] == 2  # the GA encounter is not a pair
    rows = {r["law"]: r for r in summary["rows"]}
    assert set(rows) == {"unequipped", "cooperative", "non-cooperative"}
    assert rows["cooperative"]["nmac_equipped"] == 0 and rows["cooperative"]["lowc_equipped"] == 0
    assert set(summary["mirrored"]) == set(summary["retaken"]) == {"cooperative", "non-cooperative"}
    assert (tmp_path / "out" / "encounters.csv").read_text().count("\n") == 5  # header + 2 × 2


def dataclasses_replace_class(enc, kind):
    import dataclasses

    return dataclasses.replace(enc, params={"class": kind})


# -- the intents on a real Zenoh session --------------------------------------------------------------------------
def test_the_bus_keeps_peers_newest_checked_intents_and_counts_what_it_drops():
    import time

    from daa_service.config import StatusConfig
    from daa_service.status.bus import StatusBus, open_session
    from test_status import free_port

    port = free_port()
    bus = StatusBus(StatusConfig(listen=(f"tcp/127.0.0.1:{port}",)), "uav1", {})
    bus.start()
    peer = open_session("peer", connect=[f"tcp/127.0.0.1:{port}"])
    try:
        good = to_wire(_intent())
        theirs = {**good, "vehicle_id": "uav2", "icao": 0xC00001}
        heard, seq, deadline = {}, 10, time.monotonic() + 10.0
        while not heard and time.monotonic() < deadline:  # until the bus's subscriber is there
            seq += 1
            peer.put("daa/uav2/intent", json.dumps({**theirs, "seq": seq}))
            time.sleep(0.1)
            heard = bus.intents()
        assert set(heard) == {0xC00001} and heard[0xC00001].vehicle_id == "uav2"
        time.sleep(0.3)
        heard |= bus.intents()
        last = heard[0xC00001].seq
        base = dict(bus.summary()["intents_rejected"])  # copies sent before the first was heard
        for msg, key in (({**theirs, "seq": last + 1, "lat_deg": 91.0}, "uav2"), ({**theirs, "seq": last - 1}, "uav2"),
                         ({**theirs, "seq": last + 2, "vehicle_id": "uav3"}, "uav2"), ({**good, "seq": 999}, "uav1"),
                         (["not", "an", "object"], "uav2")):
            peer.put(f"daa/{key}/intent", json.dumps(msg))
        expected = {"key 'lat_deg': got 91.0, expected -90 to 90": 1, "vehicle_id does not match the key": 1,
                    "expected a JSON object, got list": 1,
                    "older than one already heard": 1 + base.get("older than one already heard", 0)}
        while time.monotonic() < deadline and bus.summary()["intents_rejected"] != expected:
            time.sleep(0.05)
        assert bus.summary()["intents_rejected"] == expected
        assert not bus.intents()  # nothing new: the bad, the older, the liar's and our own echo all dropped
    finally:
        peer.close()
        bus.stop()
