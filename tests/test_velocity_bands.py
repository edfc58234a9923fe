"""Conflict-free velocities (detection/velocity_bands.py) against the path they promise, sampled densely."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from daa_service.detection import velocity_bands as vb

KIN = vb.Kinematics(accel_mps2=2.4, vertical_accel_mps2=1.0, response_s=0.5)
R, H, T = 600.0, 75.0, 60.0


def own_path(v0: np.ndarray, vc: np.ndarray, t: np.ndarray) -> np.ndarray:
    """The model's own path, integrated: v0 through the response, a linear velocity ramp, then vc."""
    tm = float(vb.manoeuvre_time_s(v0, vc[None], KIN)[0])
    d = KIN.response_s
    with np.errstate(over="ignore"):  # a manoeuvre of a few ulps: the ramp is a step, which the clip gives
        ramp = np.clip((t - d) / tm, 0.0, 1.0) if tm > 0 else (t >= d).astype(float)
    vel = v0 + np.outer(ramp, vc - v0)
    dt = np.diff(t, prepend=0.0)
    return np.cumsum(vel * dt[:, None], axis=0)


def inside(rel: np.ndarray) -> np.ndarray:
    return (np.hypot(rel[:, 0], rel[:, 1]) < R) & (np.abs(rel[:, 2]) < H)


vec = st.tuples(st.floats(-30, 30), st.floats(-30, 30), st.floats(-3, 3)).map(np.array)


@settings(max_examples=150, deadline=None)
@given(st.tuples(st.floats(-3000, 3000), st.floats(-3000, 3000), st.floats(-150, 150)).map(np.array),
       st.tuples(st.floats(-80, 80), st.floats(-80, 80), st.floats(-5, 5)).map(np.array), vec, vec)
def test_free_means_the_flown_path_stays_out_and_entry_is_when_it_enters(p, vi, v0, vc):
    b = vb.bands(p[None], vi[None], v0, vc[None], KIN, R, H, T)
    t = np.linspace(0.0, 5 * T, 150_001)  # the hold is followed past the lookahead, to its closest approach
    rel = p + np.outer(t, vi) - own_path(v0, vc, t)
    dv = vc - v0
    # the ramp's chords stray from the curve by at most |Δv|²/(8a·k²), k = 3 chords
    err = np.hypot(dv[0], dv[1]) ** 2 / (8 * KIN.accel_mps2 * 9) + dv[2] ** 2 / (8 * KIN.vertical_accel_mps2 * 9) + 0.5
    h, z = np.hypot(rel[:, 0], rel[:, 1]), np.abs(rel[:, 2])
    if b.free[0]:
        assert not ((h < R - err) & (z < H - err) & (t <= T)).any()
    else:
        deep = (h < R + err) & (z < H + err)
        if b.entry_s[0] <= 5 * T:
            assert deep.any() and t[np.argmax(deep)] <= b.entry_s[0] + 0.01


def test_head_on_the_current_velocity_is_not_free_but_a_turn_is():
    v0 = np.array([15.0, 0.0, 0.0])
    grid = vb.candidates(v0, 15.0, 2.5, 1.5, True, True)
    b = vb.bands(np.array([[2500.0, 0.0, 0.0]]), np.array([[-40.0, 0.0, 0.0]]), v0, grid, KIN, R, H, T)
    assert not b.free[-1]  # the current velocity (last of the grid) collides
    assert b.free.any() and not b.free[0]  # hovering in its path does not help either


def test_nothing_to_avoid_everything_is_free():
    b = vb.bands(np.zeros((0, 3)), np.zeros((0, 3)), np.array([10.0, 0, 0]), np.eye(3), KIN, R, H, T)
    assert b.free.all()


def test_the_recovery_ranking_tells_a_near_pass_from_a_far_one_at_the_same_height():
    v0 = np.array([0.0, 0.0, 0.0])
    cands = np.array([[0.0, 0.0, 0.0], [0.0, 10.0, 0.0]])  # hover in its path, or move 10 m/s out of it
    b = vb.bands(np.array([[1200.0, 0.0, 70.0]]), np.array([[-60.0, 0.0, 0.0]]), v0, cands, KIN, R, H, T)
    assert not b.free.any()  # 70 m below: inside the 75 m half-height either way
    assert b.clearance[1] == b.clearance[0]  # as deep into the cylinder: 70 of its 75 m
    assert b.spread[1] > b.spread[0]  # but one passes far to the side


@settings(max_examples=60, deadline=None)
@given(st.lists(st.floats(-2000, 2000), min_size=3, max_size=3), st.lists(st.floats(-80, 80), min_size=3, max_size=3),
       st.floats(0, 30), st.floats(0, 60))
def test_the_least_cylinder_distance_is_the_sampled_minimum(p, v, t0, span):
    p, v = np.array(p), np.array(v)
    t1 = t0 + span
    exact = float(vb._least_cylinder_distance(p, v, np.array(t0), np.array(t1), R, H))
    t = np.linspace(t0, t1, 4001)
    path = p + np.outer(t, v)
    sampled = np.maximum(np.hypot(path[:, 0], path[:, 1]) / R, np.abs(path[:, 2]) / H)
    assert exact <= sampled.min() + 1e-9  # never more than any point of the piece
    assert exact >= sampled.min() - (np.linalg.norm(v[:2]) / R + abs(v[2]) / H) * span / 4000 - 1e-9


def test_the_recovery_ranking_does_not_credit_a_pass_inside_the_volume_on_both_axes():
    """Head-on with nothing free: a descent that ends 60 m below at 300 m of miss is still inside the volume
    (0.8 of its half-height), a level turn that reaches 90 % of its radius is less deep; the Euclidean distance
    (1.0 against 0.9) ranked them the other way."""
    deep = vb._least_cylinder_distance(np.array([300.0, 0.0, 60.0]), np.zeros(3), np.array(0.0), np.array(1.0), R, H)
    wide = vb._least_cylinder_distance(np.array([540.0, 0.0, 0.0]), np.zeros(3), np.array(0.0), np.array(1.0), R, H)
    assert float(wide) > float(deep)
    assert float(deep) == 0.8 and abs(float(wide) - 0.9) < 1e-12


def test_a_climb_is_credited_only_up_to_the_ceiling():
    """Overtaken from behind with 20 m of room below the ceiling: held to closest approach, a 2.5 m/s climb would
    be 120 m up and look clear of the 75 m half-height; flown, it levels at the ceiling, so the turn away ranks
    better — and a climb with unlimited room still ranks as before."""
    v0 = np.array([10.0, 0.0, 0.0])
    cands = np.array([[10.0, 0.0, -2.5], [1.7, -9.8, 0.0]])  # straight on climbing, or turning away level
    rel, vel = np.array([[-1650.0, 0.0, 0.0]]), np.array([[45.0, 0.0, 0.0]])
    free_air = vb.bands(rel, vel, v0, cands, KIN, R, H, T, rank_all=True)
    capped = vb.bands(rel, vel, v0, cands, KIN, R, H, T, rank_all=True, room_up_m=20.0)
    assert free_air.clearance[0] > free_air.clearance[1]  # the unlimited climb looks best
    assert capped.clearance[1] > capped.clearance[0]  # within the room, the turn is
    assert capped.clearance[0] < 20.0 / H + 1e-6  # no more than the 20 m it can climb, at zero miss


def arc(p0: np.ndarray, v0: np.ndarray, omega: float, t: np.ndarray, duration: float) -> np.ndarray:
    """An intruder turning at ``omega`` (clockwise) for ``duration``, then straight: integrated densely."""
    dt = np.diff(t, prepend=0.0)
    heading = np.arctan2(v0[1], v0[0]) + omega * np.minimum(t, duration)
    speed = np.hypot(v0[0], v0[1])
    vel = np.column_stack([speed * np.cos(heading), speed * np.sin(heading), np.full(len(t), v0[2])])
    return p0 + np.cumsum(vel * dt[:, None], axis=0)


@settings(max_examples=100, deadline=None)
@given(st.tuples(st.floats(-3000, 3000), st.floats(-3000, 3000), st.floats(-150, 150)).map(np.array),
       st.tuples(st.floats(-80, 80), st.floats(-80, 80), st.floats(-5, 5)).map(np.array),
       st.floats(-0.06, 0.06).filter(lambda w: abs(w) > 1e-3), vec, vec)
def test_a_turning_intruder_is_judged_along_its_turn(p, vi, omega, v0, vc):
    """Free with a turn seen means the own path stays out of the volume around the intruder flying that turn
    (for the lookahead or a quarter turn, then straight), within the chords' error."""
    b = vb.bands(p[None], vi[None], v0, vc[None], KIN, R, H, T, turn_radps=np.array([omega]))
    t = np.linspace(0.0, 5 * T, 150_001)
    duration = min(T, vb.TURN_LIMIT_RAD / abs(omega))
    rel = arc(p, vi, omega, t, duration) - own_path(v0, vc, t)
    dv = vc - v0
    radius = np.hypot(vi[0], vi[1]) / abs(omega)
    err = np.hypot(dv[0], dv[1]) ** 2 / (8 * KIN.accel_mps2 * 9) + dv[2] ** 2 / (8 * KIN.vertical_accel_mps2 * 9) \
        + radius * (1 - np.cos(vb.TURN_CHORD_RAD / 2)) + 0.5
    h, z = np.hypot(rel[:, 0], rel[:, 1]), np.abs(rel[:, 2])
    if b.free[0]:
        assert not ((h < R - err) & (z < H - err) & (t <= T)).any()


def test_an_intruder_turning_into_the_escape_takes_it_away():
    """Flying east 900 m north of a drone that escapes south, the intruder passes clear; seen turning right
    (toward the south) at 3°/s, it sweeps across that escape. Without a turn the bands are the straight ones."""
    own, rel, vi = np.array([10.0, 0.0, 0.0]), np.array([[900.0, -1500.0, 0.0]]), np.array([[0.0, 60.0, 0.0]])
    south = np.array([[-10.0, 0.0, 0.0]])
    assert vb.bands(rel, vi, own, south, KIN, R, H, T).free[0]
    assert not vb.bands(rel, vi, own, south, KIN, R, H, T, turn_radps=np.array([np.radians(3.0)])).free[0]
    same = vb.bands(rel, vi, own, south, KIN, R, H, T, turn_radps=np.zeros(1))
    assert same.free[0] and same.entry_s[0] == np.inf


@settings(max_examples=150, deadline=None)
@given(st.integers(0, 10_000), st.integers(1, 12), st.booleans())
def test_asking_only_which_are_free_gives_the_same_free(seed, n, turning):
    """``first_entry=False`` stops testing a candidate's pieces once one enters: the same ``free`` as the full
    computation, on random crowds, with and without turns and with little room to the ceiling."""
    rng = np.random.default_rng(seed)
    rel = np.column_stack([rng.uniform(-3000, 3000, n), rng.uniform(-3000, 3000, n), rng.uniform(-150, 150, n)])
    vel = np.column_stack([rng.uniform(-70, 70, n), rng.uniform(-70, 70, n), rng.uniform(-5, 5, n)])
    turn = rng.uniform(-0.05, 0.05, n) * (rng.random(n) < 0.5) if turning else None
    v0 = np.array([rng.uniform(-15, 15), rng.uniform(-15, 15), 0.0])
    cands = vb.candidates(v0, 15.0, 2.5, 1.5, True, True)
    args = (rel, vel, v0, cands, KIN, 609.6, 76.2, 60.0)
    kw = dict(room_up_m=float(rng.uniform(0, 50)), room_down_m=100.0, rank=False, turn_radps=turn)
    full = vb.bands(*args, **kw)
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(vb, "_CROWD_TRIPLES", 0)  # a crowd whatever its size
        quick = vb.bands(*args, **kw, first_entry=False)
    assert np.array_equal(full.free, quick.free)
    assert np.array_equal(np.isnan(quick.entry_s), ~full.free) and np.all(np.isinf(quick.entry_s[quick.free]))
    np.testing.assert_array_equal(full.diverging_s, quick.diverging_s)


@settings(max_examples=120, deadline=None)
@given(st.integers(0, 10_000), st.integers(1, 40), st.booleans())
def test_a_crowds_ranking_with_nothing_free_picks_as_the_full_ranking(seed, n, turning):
    """With nothing free, a crowd's ranking (``_ranked_in_a_crowd``: candidates bounded against the nearest few
    intruders first) ranks exactly as the full computation: the same shallowest set, the same depths and spreads
    there, the same first entries where they break the spread's tie, and the same candidate chosen as the decider
    chooses it."""
    rng = np.random.default_rng(seed)
    ang = rng.uniform(0, 2 * np.pi, n)
    dist = rng.uniform(300, 2500, n)
    rel = np.column_stack([dist * np.cos(ang), dist * np.sin(ang), rng.uniform(-80, 80, n)])
    speed = rng.uniform(10, 70, n)  # converging on the ownship, most of them: rarely anything free
    vel = np.column_stack([-speed * np.cos(ang), -speed * np.sin(ang), rng.uniform(-3, 3, n)])
    vel[:, :2] += rng.normal(0, 5, (n, 2))
    turn = rng.uniform(-0.05, 0.05, n) * (rng.random(n) < 0.5) if turning else None
    v0 = np.array([rng.uniform(-15, 15), rng.uniform(-15, 15), 0.0])
    cands = vb.candidates(v0, 15.0, 2.5, 1.5, True, True)
    args = (rel, vel, v0, cands, KIN, 609.6, 76.2, 60.0)
    kw = dict(room_up_m=float(rng.uniform(0, 50)), room_down_m=100.0, turn_radps=turn)
    full = vb.bands(*args, **kw, rank_all=True)
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(vb, "_CROWD_TRIPLES", 0)  # the crowd's path whatever the crowd
        crowd = vb.bands(*args, **kw, first_entry=False)
    assert np.array_equal(full.free, crowd.free)
    if full.free.any():
        assert crowd.clearance is None
        return
    ranked = full.clearance >= full.clearance.max() - vb.RECOVERY_STEP
    assert np.array_equal(ranked, np.isfinite(crowd.spread))
    np.testing.assert_array_equal(full.clearance[ranked], crowd.clearance[ranked])
    assert np.all(crowd.clearance[~ranked] < full.clearance.max() - vb.RECOVERY_STEP)
    np.testing.assert_array_equal(full.spread[ranked], crowd.spread[ranked])
    tie = crowd.spread == crowd.spread.max()  # where the entry breaks the spread's tie: worked out there alone
    np.testing.assert_array_equal(full.entry_s[tie], crowd.entry_s[tie])
    assert np.isnan(crowd.entry_s[~tie]).all()
    pick = np.lexsort((-full.entry_s, -np.where(ranked, full.spread, -np.inf)))[0]
    assert np.lexsort((-crowd.entry_s, -crowd.spread))[0] == pick


@settings(max_examples=100, deadline=None)
@given(st.integers(0, 10_000), st.integers(1, 30), st.booleans())
def test_room_asked_only_of_what_the_aim_leaves_free_is_the_same_room(seed, n, crowd):
    """The decider asks the roomy cylinder only of the candidates free of the aim's, which lies inside it
    (``only``): the same ``free`` as asking every candidate, in a crowd and out of it."""
    rng = np.random.default_rng(seed)
    rel = np.column_stack([rng.uniform(-4000, 4000, n), rng.uniform(-4000, 4000, n), rng.uniform(-150, 150, n)])
    vel = np.column_stack([rng.uniform(-70, 70, n), rng.uniform(-70, 70, n), rng.uniform(-5, 5, n)])
    v0 = np.array([rng.uniform(-15, 15), rng.uniform(-15, 15), 0.0])
    cands = vb.candidates(v0, 15.0, 2.5, 1.5, True, True)
    pp = vb.paths(rel, vel, v0, cands, KIN, 60.0, float(rng.uniform(0, 50)), 100.0)
    aim, aim_v = float(rng.uniform(609.6, 900.0)), float(rng.uniform(76.2, 120.0))
    with pytest.MonkeyPatch.context() as mp:
        if crowd:
            mp.setattr(vb, "_CROWD_TRIPLES", 0)
        tight = vb.bands_of(pp, aim, aim_v, rank=False, first_entry=False)
        every = vb.bands_of(pp, 1.25 * aim, max(1.25 * 76.2, aim_v), rank=False, first_entry=False)
        asked = vb.bands_of(pp, 1.25 * aim, max(1.25 * 76.2, aim_v), rank=False, first_entry=False, only=tight.free)
    assert np.array_equal(every.free, asked.free)
    assert not (asked.free & ~tight.free).any()
