"""Seed 002's MDP vertical logic: the model's pieces, value iteration, the shipped table, the lookup in the tick."""

import dataclasses

import numpy as np
import pytest
from hypothesis import example, given, settings, strategies as st

from daa_service.config import ConfigError, DetectionConfig, ResolutionConfig
from daa_service.decision import Decider
from daa_service.pipeline import decide
from daa_service.resolution import check
from daa_service.resolution.mdp import solve
from daa_service.resolution.mdp.model import MdpParams, centres, overlap, transitions
from daa_service.resolution.mdp.policy import MdpVertical, QLookup, encounter_states, table_for

from test_decision import snap

RES = ResolutionConfig()
SHIPPED = table_for(RES)
ACTS = SHIPPED.params.actions_mps2

# A coarse model that solves in well under a second: the structure, not the numbers.
SMALL = MdpParams(x_edges_m=(-300.0, 0.0, 300.0, 900.0, 1800.0), y_edges_m=(-150.0, -30.0, 0.0, 30.0, 150.0),
                  closure_edges_mps=(0.0, 30.0, 60.0), intruder_vy_edges_mps=(-3.0, -0.5, 0.5, 3.0),
                  own_vy_edges_mps=(-1.5, -0.5, 0.5, 1.5, 2.5), protected_horizontal_m=300.0,
                  protected_vertical_m=30.0)


@given(st.floats(-100, 100), st.floats(0, 50))
def test_an_interval_is_shared_between_the_bins_it_overlaps_and_the_outside(lo, width):
    edges = np.array([-20.0, -5.0, 0.0, 10.0, 40.0])
    f = overlap(np.array(lo), np.array(lo + width), edges)
    assert np.all(f >= 0) and f.sum() <= 1 + 1e-9
    inside = max(0.0, min(lo + width, 40.0) - max(lo, -20.0))
    if width > 1e-6:
        assert f.sum() == pytest.approx(inside / width, abs=1e-6)


def test_transitions_keep_probability_and_hold_our_vertical_speed_inside_its_limits():
    t = transitions(SHIPPED.params)
    for name in ("x", "closure", "intruder_vy", "y"):
        rows = getattr(t, name).sum(axis=-1)
        assert np.all(rows <= 1 + 1e-9) and np.all(rows >= 0), name  # what is missing left the grid
    np.testing.assert_allclose(t.own_vy.sum(axis=-1), 1.0)  # the climb and descent limits hold us in


def test_value_iteration_converges_to_the_stated_bellman_residual():
    table = solve.solve(SMALL)
    assert table.residual < SMALL.residual_tol and table.sweeps < SMALL.max_sweeps
    # one more backup moves no value by more than the tolerance's geometric tail
    again = solve.solve(dataclasses.replace(SMALL, residual_tol=SMALL.residual_tol / 10))
    gap = np.abs(again.q.max(-1) - table.q.max(-1)).max()
    assert gap <= SMALL.residual_tol * SMALL.discount / (1 - SMALL.discount) + 1e-3


def q_at(x, y, closure=45.0, intruder_vy=0.0, own_vy=0.0, table="full"):
    return QLookup(SHIPPED[table])(np.array([[x, y, closure, intruder_vy, own_vy]]))[0]


@pytest.mark.parametrize("x", [2500.0, 1500.0, 800.0, 300.0])
def test_the_policy_climbs_from_an_intruder_below_and_descends_from_one_above(x):
    """Level intruder closing at 45 m/s, we fly level with the whole vertical room."""
    for y in (-60.0, -20.0):
        assert ACTS[np.argmax(q_at(x, y))] > 0, (x, y)
    for y in (20.0, 60.0) if x < 2000 else (60.0,):  # 20 m above, a minute out, it may climb through instead
        assert ACTS[np.argmax(q_at(x, y))] < 0, (x, y)


@pytest.mark.parametrize("y", [-240.0, -200.0, 200.0, 240.0])
def test_once_the_intruder_has_passed_vertically_separated_the_policy_never_closes_on_it(y):
    """Level or away, never towards it. (With the level-flight penalty at 0.5 the table may go on away from it
    for a while — the box method's spread over the horizon, docs/MDP.md; the decider hands back once clear.)"""
    assert ACTS[np.argmax(q_at(-100.0, y))] * np.sign(y) <= 0.0


def test_under_the_ceiling_the_policy_descends_rather_than_holding_level():
    """An intruder just below at our altitude: the full table would climb; the no-climb one descends through."""
    assert ACTS[np.argmax(q_at(2000.0, -1.6))] > 0
    assert ACTS[np.argmax(q_at(2000.0, -1.6, table="no_climb"))] < 0


def test_the_lookup_is_the_table_at_the_centres_and_continuous_across_bin_edges():
    p = SHIPPED.params
    cs = [centres(e) for e in p.edges]
    i = (5, 7, 2, 3, 2)
    at = q_at(*(c[k] for c, k in zip(cs, i)))
    np.testing.assert_allclose(at, SHIPPED["full"].q[i], rtol=1e-6, atol=1e-3)
    scale = float(np.abs(SHIPPED["full"].q).max())
    base = [c[k] for c, k in zip(cs, i)]
    for d, edges in enumerate(p.edges):
        for e in edges[1:-1]:
            lo, hi = list(base), list(base)
            lo[d], hi[d] = e - 1e-6, e + 1e-6
            assert np.abs(q_at(*lo) - q_at(*hi)).max() < 1e-6 * scale, (d, e)


def test_encounter_states_are_the_seeds_relative_coordinates():
    # intruder 1000 m north, 20 m below, flying south at 40 m/s and climbing 1 m/s; we fly north at 10 m/s
    s = encounter_states(np.array([[1000.0, 0.0, 20.0]]), np.array([[-40.0, 0.0, -1.0]]), np.array([10.0, 0.0, 0.0]))
    np.testing.assert_allclose(s[0], [1000.0, -20.0, 50.0, 1.0, 0.0])
    # passing abeam at 100 m: the along-track distance is what is left to the closest approach
    s = encounter_states(np.array([[0.0, 100.0, 0.0]]), np.array([[-40.0, 0.0, 0.0]]), np.zeros(3))
    assert s[0, 0] == pytest.approx(0.0, abs=1e-9)


def _fly(alt, intruder_rel, intruder_v, seconds=60.0, res=RES, dt=0.5):
    """The vertical part of a flight: the MDP's setpoint each tick, the vehicle following at its acceleration."""
    mdp = MdpVertical(res)
    climb, z, alts = 0.0, alt, []
    rel, vi = np.array(intruder_rel, dtype=float), np.array(intruder_v, dtype=float)
    for k in range(int(seconds / dt)):
        c = mdp.choose(k * dt, rel[None, :] - np.array([0, 0, -(z - alt)]), vi[None, :], np.array([10.0, 0, -climb]), z)
        want = -c.vd_mps
        climb += float(np.clip(want - climb, -res.vertical_accel_mps2 * dt, res.vertical_accel_mps2 * dt))
        z += climb * dt
        rel = rel + (vi - np.array([10.0, 0, 0])) * dt
        alts.append(z)
    return np.array(alts)


def _separation_at_cpa(alt, intruder_rel, intruder_v, dt=0.5):
    """|Δh| when the intruder passes (our ground speed 10 m/s north, it flies south), and the climb's sign
    changes on the way."""
    seconds = intruder_rel[0] / (10.0 - intruder_v[0])
    alts = _fly(alt, intruder_rel, intruder_v, seconds=seconds, dt=dt)
    intruder_alt = alt - intruder_rel[2] - intruder_v[2] * seconds
    signs = np.sign(np.diff(alts)[np.abs(np.diff(alts)) > 0.05 * dt])
    return abs(alts[-1] - intruder_alt), int(np.count_nonzero(np.diff(signs)))


def test_just_under_the_ceilings_threshold_the_vehicle_does_not_dither_level():
    """31.5 m below the ceiling, a level intruder head-on: the table used to be chosen afresh each tick by the
    room alone, so every metre climbed switched to the no-climb table (descend) and every metre back to the full
    one (climb): level flight into an NMAC (the generator's enc001442). One choice, kept."""
    sep, reversals = _separation_at_cpa(RES.max_alt_rel_m - 31.5, [2300.0, 0.0, -1.1], [-57.0, 0.0, 0.0])
    assert sep > 30.48 and reversals == 0


def test_a_direction_the_room_cuts_short_is_planned_without():
    """50 m below the ceiling, an intruder 21 m above, descending slowly: the full table climbs through it (its
    climb is faster than our descent — past the ceiling). The ceiling caps the climb's separation below what the
    descent opens, so the vehicle descends (the generator's enc000394)."""
    alt = RES.max_alt_rel_m - 50.0
    sep, _ = _separation_at_cpa(alt, [2650.0, 0.0, -21.3], [-59.0, 0.0, 0.5])
    alts = _fly(alt, [2650.0, 0.0, -21.3], [-59.0, 0.0, 0.5], seconds=10.0)
    assert alts[-1] < alt and sep > 45.0


def test_the_sense_that_does_not_cross_is_kept_when_it_opens_enough():
    """43 m below the ceiling, a level intruder 16 m below closing at 32 m/s, its measured climb 0.2 m/s: the
    ceiling cuts the climb to ~59 m of separation, the descent (crossing its altitude) would open more on paper
    — and was chosen, waited for, and crossed too late into an NMAC (the generator's enc000617). Climbing does
    not cross and opens enough: climb."""
    alt = RES.max_alt_rel_m - 43.0
    sep, _ = _separation_at_cpa(alt, [1580.0, 0.0, 16.0], [-22.0, 0.0, -0.2])
    alts = _fly(alt, [1580.0, 0.0, 16.0], [-22.0, 0.0, -0.2], seconds=10.0)
    assert alts[-1] > alt + 3.0 and sep > 45.0


@pytest.mark.parametrize("intruder_climb, expect", [(-0.9, "no_climb"), (-2.0, "no_descent")])
def test_a_level_intruders_measured_vertical_speed_does_not_pick_the_crossing_sense(intruder_climb, expect):
    """5 m below the ceiling, an intruder 15 m below, 48 s away. Read as descending at 0.9 m/s (what a level
    aircraft's track shows at a take-over), holding that speed it would be 58 m below us and the climb the sense
    to fly; it was level (the generator's enc000706), the 5 m climb left 20 m: an NMAC. Within 1 m/s the sense
    is chosen as if it were level (descend through it: 57 m); at 2 m/s it is descending, and we climb."""
    mdp = MdpVertical(RES)
    states = np.array([[2730.0, -15.0, 56.5, intruder_climb, 0.0]])
    assert mdp.variant(RES.max_alt_rel_m - 5.0, states) == expect


def test_the_sense_is_kept_when_a_threat_climbs_at_it():
    """Climbing away from an intruder 60 m below; at the ceiling it climbs at 3 m/s and would pass 50 m above us.
    The climb is kept: a reversal (descending through it) was measured as a coin flip against aircraft that level
    off after a climb (3 NMACs saved, 2 caused on the generator's set), and none is flown."""
    mdp = MdpVertical(RES)
    assert mdp.variant(100.0, np.array([[2000.0, -60.0, 50.0, 0.0, 0.0]])) == "no_descent"
    assert mdp.variant(RES.max_alt_rel_m, np.array([[1500.0, -40.0, 50.0, 3.0, 0.0]])) == "no_descent"
    mdp.reset()
    assert mdp.variant(RES.max_alt_rel_m - 20, np.array([[1500.0, 40.0, 50.0, 0.0, 0.0]])) == "no_climb"


@settings(max_examples=25, deadline=None)
@given(st.floats(RES.min_alt_rel_m, RES.max_alt_rel_m), st.floats(-40.0, 40.0), st.floats(-3.0, 3.0))
def test_never_commands_past_the_altitude_floor_or_ceiling(alt, dz, intruder_climb):
    alts = _fly(alt, [1500.0, 0.0, dz], [-40.0, 0.0, -intruder_climb], seconds=40.0)
    assert alts.max() <= max(RES.max_alt_rel_m, alt) + 1e-6
    assert alts.min() >= min(RES.min_alt_rel_m, alt) - 1e-6


def test_the_action_is_held_for_the_models_step():
    mdp = MdpVertical(RES)
    rel, vi, own = np.array([[2000.0, 0.0, 10.0]]), np.array([[-40.0, 0.0, 0.0]]), np.array([10.0, 0.0, 0.0])
    first = mdp.choose(0.0, rel, vi, own, 60.0)
    assert not first.held and first.accel_mps2 > 0 and first.vd_mps < 0  # below us: climb
    later = mdp.choose(0.5, -rel, vi, own, 60.0)  # the picture flips, but inside the step the action holds
    assert later.held and later.vd_mps == first.vd_mps
    assert not mdp.choose(1.0, -rel, vi, own, 60.0).held


def test_nothing_in_the_grid_means_level_off():
    mdp = MdpVertical(RES)
    c = mdp.choose(0.0, np.array([[9000.0, 0.0, 0.0]]), np.array([[-40.0, 0.0, 0.0]]), np.array([10.0, 0.0, -2.0]),
                   60.0)
    assert c.threats == 0 and c.accel_mps2 < 0 and -c.vd_mps < 2.0  # climbing 2 m/s: slow towards level


@pytest.mark.parametrize("fusion", ["sum", "worst"])
def test_two_threats_sandwiching_us_fuse_into_one_choice(fusion):
    """One intruder 60 m above, one 25 m below, both closing: each alone says something else; fused, one answer
    that does not fly into the nearer one."""
    mdp = MdpVertical(ResolutionConfig(mdp_fusion=fusion))
    rel = np.array([[1500.0, 0.0, -60.0], [1500.0, 50.0, 25.0]])
    vi = np.array([[-40.0, 0.0, 0.0], [-40.0, 0.0, 0.0]])
    c = mdp.choose(0.0, rel, vi, np.array([10.0, 0.0, 0.0]), 60.0)
    assert c.threats == 2
    q = mdp.q(encounter_states(rel, vi, np.array([10.0, 0.0, 0.0])))
    single = [mdp.q(encounter_states(rel[i:i + 1], vi[i:i + 1], np.array([10.0, 0.0, 0.0]))) for i in range(2)]
    expect = single[0] + single[1] if fusion == "sum" else np.minimum(single[0], single[1])
    np.testing.assert_allclose(q, expect, rtol=1e-9)


def test_the_decider_gives_every_law_the_mdps_vertical_and_the_mdp_law_holds_course():
    suas = DetectionConfig(alerter="sUAS")
    d = Decider(suas, ResolutionConfig(law="dg", vertical="mdp"))
    decision = decide(d, snap(0.0, [1500, 0, 15], [-40, 0, 0]))  # below us, closing head-on
    assert decision.avoiding and decision.advisory.setpoint.vd_mps < 0  # climbing
    only = Decider(suas, ResolutionConfig(law="mdp"))
    decision = decide(only, snap(0.0, [1500, 0, 15], [-40, 0, 0]))
    sp = decision.advisory.setpoint
    assert sp.vd_mps < 0 and "MDP" in decision.reason
    assert (sp.vn_mps, sp.ve_mps) == pytest.approx((5.0, 0.0))  # the course AUTO flies, not a turn


def test_a_bad_table_or_setting_is_a_config_error_naming_the_key(tmp_path):
    with pytest.raises(ConfigError, match="resolution.vertical"):
        check(ResolutionConfig(vertical="sideways"), "x.toml")
    with pytest.raises(ConfigError, match="resolution.mdp_fusion"):
        check(ResolutionConfig(mdp_fusion="mean"), "x.toml")
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"not a zip")
    with pytest.raises(ConfigError, match="resolution.mdp_table.*bad.npz"):
        check(ResolutionConfig(vertical="mdp", mdp_table=str(bad)), "x.toml")


def test_the_shipped_table_equals_a_rebuild(tmp_path, capsys):
    """``daa-service mdp build`` reproduces the table the package ships (to the stored tenths; the policy
    wherever its best action leads by more than that)."""
    import json

    from daa_service.cli import main

    out = tmp_path / "rebuilt.npz"
    assert main(["mdp", "build", "--out", str(out), "--json"]) == 0
    facts = json.loads(capsys.readouterr().out)
    assert facts["digest"] == SHIPPED.params.digest()
    assert all(v["bellman_residual"] < facts["residual_tol"] for v in facts["variants"].values())
    rebuilt = solve.load(out)
    assert rebuilt.params == SHIPPED.params
    for name, t in SHIPPED.tables.items():
        np.testing.assert_allclose(rebuilt[name].q, t.q, atol=0.11, err_msg=name)
        top2 = np.sort(t.q, axis=-1)[..., -2:]
        clear = top2[..., 1] - top2[..., 0] > 0.25
        assert np.array_equal(rebuilt[name].policy[clear], t.policy[clear]), name


@settings(max_examples=200, deadline=None)
@given(st.floats(-800, 4400), st.floats(-300, 300), st.floats(-10, 120), st.floats(-15, 15), st.floats(-3, 3))
def test_the_single_threat_path_is_the_vectorised_lookup(x, y, closure, intruder_vy, own_vy):
    from daa_service.resolution.mdp.policy import encounter_state

    lookup = QLookup(SHIPPED["full"])
    state = np.array([x, y, closure, intruder_vy, own_vy])
    np.testing.assert_allclose(lookup.one(state), lookup(state[None])[0], rtol=1e-9, atol=1e-6)
    rel, vel, own = np.array([x, y, -closure]), np.array([-closure, intruder_vy, own_vy]), np.array([5.0, -1.0, 0.5])
    np.testing.assert_allclose(encounter_state(rel, vel, own), encounter_states(rel[None], vel[None], own)[0])


def test_the_vertical_bound_resolves_what_time_allows_and_no_more():
    """The perfect-knowledge vertical bound (evaluation/vertical_bound.py): a co-altitude head-on meeting at
    t = 70 s at 80 m above ground. Taken over 40 s before, climbing 2.5 m/s clears the NMAC's 100 ft; 5 s
    before, neither sense can; near the ceiling the climb stops under it and the descent is the better one."""
    from daa_service.evaluation import encounters as E
    from daa_service.evaluation.vertical_bound import best_separation_m

    def head_on(height_m):
        t = np.arange(0.0, 140.0, 1.0)
        own = E.Aircraft("ownship", t, np.column_stack([20.0 * t, 0 * t, -height_m + 0 * t]),
                         np.tile([20.0, 0, 0], (len(t), 1)))
        intr = E.Aircraft("ga", t, np.column_stack([80.0 * 70 - 60.0 * t, 0 * t, -height_m + 0 * t]),
                          np.tile([-60.0, 0, 0], (len(t), 1)), 1)
        return E.Encounter("head-on", own, (intr,), E.HOME)

    early = best_separation_m(head_on(80.0), 30.0, RES)
    assert 30.48 < early <= RES.climb_speed_mps * 40.0
    assert best_separation_m(head_on(80.0), 65.0, RES) < 30.48
    under_ceiling = best_separation_m(head_on(RES.max_alt_rel_m - 5.0), 30.0, RES)
    inside_s = 70.0 - 152.4 / 80.0 - 30.0 - RES.response_time_s  # descending until the NMAC radius is entered
    assert under_ceiling == pytest.approx(RES.descent_speed_mps * inside_s
                                          - RES.descent_speed_mps ** 2 / (2 * RES.vertical_accel_mps2), abs=0.5)


@settings(max_examples=150, deadline=None, derandomize=True)  # fixed examples: two lookups' last-ulp ties
@given(st.floats(-800, 4400), st.floats(-300, 300), st.floats(-60, 60), st.floats(-6, 6), st.floats(-2.0, 3.0),
       st.floats(RES.min_alt_rel_m - 5, RES.max_alt_rel_m + 5))
@example(1215.0, 0.0, 0.0, -0.5, 3.0, 5.0)  # climbing past the limit below the floor: tied actions (CI found it)
def test_the_single_threat_choice_is_the_general_one(x, y, vn, vz, climb, alt):
    """choose() against one threat takes a plain-float path; the same threat given twice goes the general way
    (summed Q: the same best action). Both must fly the same setpoint."""
    rel, vel, own = np.array([[x, 40.0, -y]]), np.array([[vn, -3.0, -vz]]), np.array([12.0, 1.0, -climb])
    one, two = MdpVertical(RES), MdpVertical(RES)
    a = one.choose(0.0, rel, vel, own, alt)
    b = two.choose(0.0, np.repeat(rel, 2, axis=0), np.repeat(vel, 2, axis=0), own, alt)
    assert b.threats == 2 * a.threats and a.held == b.held
    if (a.vd_mps, a.accel_mps2) != (b.vd_mps, b.accel_mps2):
        # only a tie between actions (the table holds vertical speeds past its ends alike) broken differently by
        # the two interpolations' last-ulp differences: equally good actions
        from daa_service.resolution.mdp.policy import encounter_state

        q = one._lookups[one._variant].one(encounter_state(rel[0], vel[0], own))
        ka, kb = (int(np.argmin(np.abs(ACTS - c.accel_mps2))) for c in (a, b))
        assert abs(q[ka] - q[kb]) <= 1e-6 * max(1.0, float(np.abs(q).max()))
