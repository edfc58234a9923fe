"""Seed 002's manoeuvre catalogue: each planner's geometry, as promised, over random cases."""

import math

import numpy as np
import pytest
from hypothesis import assume, example, given, settings, strategies as st

from daa_service import angles
from daa_service.manoeuvres import PlanFollower, Route
from daa_service.manoeuvres import approach, level_off, path_stretch, speed, trombone, vector_turn as vt
from daa_service.manoeuvres.plan import distance

coord = st.floats(-3000, 3000)
spd = st.floats(5, 25)


def _route(*pts, v=15.0):
    return Route(tuple((float(n), float(e), 120.0) for n, e in pts), v)


# -- speed ----------------------------------------------------------------------------------------------------------
@settings(max_examples=100, deadline=None)
@given(coord, coord, st.floats(0, 300), st.floats(2, 14))
def test_a_speed_reduction_keeps_the_path_and_arrives_the_delay_later(n, e, delay, vmin):
    r = _route((n, e), (n + 800, e - 300), v=15.0)
    p = speed.speed_reduction((0.0, 0.0, 120.0), r, 0, 1, delay, vmin)
    assert [leg.to_m for leg in p.legs] == list(r.waypoints_m)
    late = p.duration_s((0.0, 0.0, 120.0)) - r.length_m((0.0, 0.0, 120.0), 0, 1) / r.speed_mps
    assert math.isclose(late, p.delay_s, abs_tol=1e-6) and p.delay_s <= delay + 1e-6
    assert all(vmin - 1e-9 <= leg.speed_mps <= 15.0 for leg in p.legs)
    if p.legs[0].speed_mps > vmin + 1e-9:  # not at the speed floor: the whole delay absorbed
        assert math.isclose(p.delay_s, delay, abs_tol=1e-6)


@settings(max_examples=100, deadline=None)
@given(st.floats(500, 4000), st.floats(200, 1500), st.floats(0, 120), st.floats(50, 300))
def test_holding_speed_arrives_earlier_by_what_it_says(d, slow_from, hold, min_slow):
    r = _route((d * 0.6, 0.0), (d, 0.0), v=15.0)
    start = (0.0, 0.0, 120.0)
    p = speed.hold_speed(start, r, 0, 1, slow_from, 6.0, hold, min_slow)
    s = min(slow_from, d)
    nominal = (d - s) / 15.0 + s / 6.0
    assert math.isclose(nominal - p.duration_s(start), -p.delay_s, abs_tol=1e-6)
    assert -p.delay_s >= 0
    assert {leg.speed_mps for leg in p.legs} <= {15.0, 6.0}


# -- path stretch ---------------------------------------------------------------------------------------------------
@settings(max_examples=150, deadline=None)
@given(coord, coord, st.floats(1, 80), st.sampled_from(["right", "left"]))
def test_a_symmetric_stretch_waypoint_is_on_the_perpendicular_bisector_at_the_turn(n, e, turn_deg, side):
    a, b = (0.0, 0.0, 120.0), (n, e, 120.0)
    assume(distance(a, b) > 50)
    p = path_stretch.symmetric(a, b, 1, 15.0, math.radians(turn_deg), side)
    aux = p.legs[0].to_m
    assert math.isclose(distance(a, aux), distance(aux, b), rel_tol=1e-9)
    turn = angles.angle_between(np.array(b[:2]), np.array(aux[:2]))
    assert math.isclose(turn, math.radians(turn_deg) * (1 if side == "right" else -1), abs_tol=1e-9)
    assert math.isclose(p.length_m(a) - distance(a, b), p.delay_s * 15.0, rel_tol=1e-9)


@settings(max_examples=150, deadline=None)
@given(coord, coord, st.floats(1, 200), spd)
def test_a_stretch_for_a_delay_absorbs_it(n, e, delay, v):
    a, b = (0.0, 0.0, 120.0), (n, e, 120.0)
    assume(distance(a, b) > 200)
    try:
        p = path_stretch.symmetric_for_delay(a, b, 1, v, delay)
    except ValueError:
        assume(False)
    assert math.isclose(p.duration_s(a) - distance(a, b) / v, delay, rel_tol=1e-6)


@settings(max_examples=150, deadline=None)
@given(coord, coord, st.floats(-math.pi, math.pi), st.floats(-1.4, 1.4), st.floats(5, 300), spd)
def test_every_elliptic_stretch_has_the_same_delay(n, e, heading, turn, delay, v):
    a, b = (0.0, 0.0, 120.0), (n, e, 120.0)
    assume(distance(a, b) > 50)
    p = path_stretch.elliptic(a, heading, b, 1, v, delay, turn)
    assert math.isclose(p.duration_s(a) - distance(a, b) / v, delay, rel_tol=1e-6, abs_tol=1e-6)
    bearing = angles.heading_of(np.array(p.legs[0].to_m[:2]))
    assert abs(angles.wrap(bearing - (heading + turn))) < 1e-6


# -- vector turn ----------------------------------------------------------------------------------------------------
def _flown(p, vi, v, heading, turn, rate, dt=0.02, t_end=400.0):
    """Fly it independently: the heading slewed at ``rate`` to heading + turn, straight after; the closest
    approach to an intruder flying straight."""
    own, rel0, psi, target = np.zeros(2), np.asarray(p, float), heading, heading + turn
    best, t = math.hypot(*rel0), 0.0
    while t < t_end:
        step = max(-rate * dt, min(rate * dt, target - psi))
        psi_mid = psi + step / 2
        psi += step
        own = own + v * dt * angles.direction(psi_mid)
        t += dt
        rel = rel0 + t * np.asarray(vi) - own
        best = min(best, math.hypot(*rel))
        if psi == target and float(rel @ (np.asarray(vi) - v * angles.direction(psi))) > 0:
            break  # turned and opening: the closest approach is behind
    return best


@settings(max_examples=60, deadline=None)
@given(st.floats(1500, 5000), st.floats(-math.pi, math.pi), st.floats(20, 80), st.floats(-0.6, 0.6),
       st.floats(8, 20), st.floats(3, 20), st.sampled_from(["right", "left", "either"]))
@example(3000.0, 0.0, 50.0, 0.0, 15.0, 10.0, "either")  # head-on
@example(2907.0, 3.125, 20.0, 0.0, 16.0, 3.0, "right")  # overshot by more than the narrowing's step (CI found it)
def test_the_vector_turn_keeps_the_separation_with_the_smallest_turn(rng, bearing, vi_speed, off, v, rate_deg, side):
    # an intruder at `bearing`, flying roughly at us (`off` rad off the line of sight)
    p = rng * angles.direction(bearing)
    vi = vi_speed * angles.direction(bearing + math.pi + off)
    rate, sep = math.radians(rate_deg), 609.6
    assume(vt.miss_m(p, vi, v, 0.0) < sep)  # a conflict on the current heading
    try:
        turn = vt.minimum_turn(p, vi, v, 0.0, sep, rate, side)
    except ValueError:
        assume(False)
    assert _flown(p, vi, v, 0.0, turn, rate) >= sep - 1.0
    if abs(turn) > math.radians(2):  # and a turn 1° short of it loses the separation
        assert vt.flown_min_separation_m(p, vi, v, 0.0, turn - math.copysign(math.radians(1), turn), rate) < sep


def test_the_vector_turn_plan_puts_its_waypoint_past_the_closest_point_and_returns_clear():
    start, heading, v = (0.0, 0.0, 120.0), 0.0, 15.0
    plan = vt.vector_turn(start, heading, v, (3000.0, 0.0, 120.0), (-50.0, 0.0, 0.0), 609.6, math.radians(10),
                          (4500.0, 0.0, 120.0), 2)
    aux = np.array(plan.legs[0].to_m[:2])
    turn = angles.heading_of(aux)
    assert 50 < math.degrees(abs(turn)) < 70  # the heading flown is the turn's (within the arc's chord)
    assert plan.legs[-1].to_m == (4500.0, 0.0, 120.0) and plan.rejoin_item == 2 and plan.delay_s > 0
    # the leg back from the waypoint: the intruder, flying on, stays outside the separation
    t_aux = math.hypot(*aux) / v
    intruder_at = np.array([3000.0, 0.0]) + t_aux * np.array([-50.0, 0.0])
    assert vt._leg_separation_m(aux, np.array([4500.0, 0.0]), v, intruder_at, np.array([-50.0, 0.0])) >= 609.6 - 30


def test_no_turn_when_already_inside_is_an_error_not_a_plan():
    with pytest.raises(ValueError):
        vt.minimum_turn([300.0, 0.0], [-50.0, 0.0], 15.0, 0.0, 609.6, math.radians(10))


# -- trombone and delayed turn back --------------------------------------------------------------------------------
@settings(max_examples=80, deadline=None)
@given(st.floats(1, 150), st.floats(500, 2000))
def test_a_trombone_extends_downwind_in_whole_steps_just_enough(delay, downwind):
    # a right-hand pattern to a pad at the origin: downwind north-east of it, base west, final south
    r = _route((downwind, 400.0), (downwind, 0.0), (0.0, 0.0))
    start = (0.0, 400.0, 120.0)
    p = trombone.trombone(start, r, 0, delay, step_m=100.0)
    k = round((p.legs[0].to_m[0] - downwind) / 100.0)
    assert math.isclose(p.legs[0].to_m[0] - downwind, 100.0 * k) and p.legs[0].to_m[1] == 400.0
    assert p.legs[1].to_m == (downwind + 100.0 * k, 0.0, 120.0) and p.legs[2].to_m == (0.0, 0.0, 120.0)
    assert math.isclose(p.delay_s, 2 * 100.0 * k / 15.0)  # out and back: twice the extension
    assert p.delay_s >= delay - 1e-9 or k == trombone.MAX_STEPS
    assert 2 * 100.0 * (k - 1) / 15.0 < delay - 1e-9  # one step fewer would not have been enough


def test_a_delayed_turn_back_flies_on_then_turns_a_right_angle():
    r = _route((1000.0, 0.0), (0.0, 200.0))  # north, then a sharp right turn back south-east
    p = trombone.delayed_turn_back((0.0, 0.0, 120.0), r, 0, 300.0)
    a1, a2 = np.array(p.legs[0].to_m[:2]), np.array(p.legs[1].to_m[:2])
    assert np.allclose(a1, [1300.0, 0.0])
    assert math.isclose(angles.angle_between(a1 - [1000.0, 0.0], a2 - a1), math.pi / 2)
    assert p.legs[2].to_m == r.waypoints_m[1] and p.delay_s > 0
    with pytest.raises(ValueError, match="over 90"):
        trombone.delayed_turn_back((0.0, 0.0, 120.0), _route((1000.0, 0.0), (1500.0, 500.0)), 0, 300.0)


# -- fanning, compound, level-off ----------------------------------------------------------------------------------
@settings(max_examples=100, deadline=None)
@given(st.floats(-2000, 2000), st.floats(800, 4000), st.floats(1, 120))
def test_fanning_intercepts_further_out_within_60_degrees(east, north, delay):
    pad, course = (0.0, 0.0, 120.0), math.pi  # final approach flown southwards onto the pad
    start = (north, east, 120.0)
    try:
        p = approach.fanning(start, pad, 3, course, 500.0, 15.0, delay)
    except ValueError:
        assume(False)
    f = p.legs[0].to_m
    assert abs(f[1]) < 1e-9 and f[0] >= 500.0 - 1e-9  # on the final approach, no closer than nominal
    assert approach.intercept_angle_rad(start, f, course) <= approach.MAX_INTERCEPT_RAD + 1e-9
    base = distance(start, (500.0, 0.0)) + 500.0
    assert math.isclose(p.length_m(start) - base, p.delay_s * 15.0, rel_tol=1e-6, abs_tol=1e-6)
    assert p.delay_s <= delay + 1e-6


def test_a_compound_manoeuvre_absorbs_what_fanning_alone_cannot():
    start, pad = (2000.0, 1500.0, 120.0), (0.0, 0.0, 120.0)
    fan = approach.fanning(start, pad, 3, math.pi, 500.0, 15.0, 100.0)
    assert 10.0 < fan.delay_s < 20.0  # the 60° limit stops it short (16 s: 634 m further out)
    c = approach.compound(start, pad, 3, math.pi, 500.0, 15.0, 100.0)
    assert c.kind == "compound" and math.isclose(c.delay_s, 100.0, rel_tol=1e-6)
    assert math.isclose(c.duration_s(start) - (distance(start, (500.0, 0.0)) + 500.0) / 15.0, 100.0, rel_tol=1e-6)
    assert c.legs[1].to_m == fan.legs[0].to_m and c.legs[-1].to_m == pad


@settings(max_examples=100, deadline=None)
@given(st.floats(10, 60), st.floats(120, 200), st.floats(5, 120))
def test_a_level_off_is_the_highest_eligible_level(alt, conflict, hold):
    start, nxt = (0.0, 0.0, alt), (3000.0, 0.0, 120.0)
    top = conflict - 76.2
    if top >= 120.0 or math.floor(top / 5) * 5 < alt + 15:  # the climb ends clear / no room for a level
        with pytest.raises(ValueError):
            level_off.temporary_level_off(start, nxt, 1, 15.0, 120.0, conflict, hold)
        return
    p = level_off.temporary_level_off(start, nxt, 1, 15.0, 120.0, conflict, hold)
    level = p.legs[0].to_m[2]
    assert alt + 15 <= level <= conflict - 76.2 and level % 5 == 0 and level + 5 > top
    assert math.isclose(p.legs[0].to_m[0], min(15.0 * hold, 3000.0)) and p.legs[1].to_m[2] == 120.0


# -- following a plan ----------------------------------------------------------------------------------------------
def test_the_follower_flies_every_leg_end_and_finishes():
    start = (0.0, 0.0, 100.0)
    plan = path_stretch.symmetric(start, (2000.0, 0.0, 120.0), 1, 15.0, math.radians(30))
    f = PlanFollower(plan, start)
    pos, dt, closest = np.array(start), 0.1, [math.inf] * len(plan.legs)
    for _ in range(5000):
        v = f.step(tuple(pos), 2.5, 1.5)
        if v is None:
            break
        pos = pos + dt * np.array(v)
        for i, leg in enumerate(plan.legs):
            closest[i] = min(closest[i], distance(pos, leg.to_m))
    assert f.done and max(closest) <= f.accept_m + 1.5
    assert abs(pos[2] - 120.0) < 1.0
