"""Collision cone (seed 001) and differential-geometry collision conditions (seed 000)."""

import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from daa_service.angles import rotate, wrap
from daa_service.detection import cone, dg
from daa_service.detection.cpa import horizontal_cpa


# -- collision cone -------------------------------------------------------------------------------------------
@given(st.floats(100, 3000), st.floats(-math.pi, math.pi), st.floats(5, 60), st.floats(-math.pi, math.pi),
       st.floats(0, 40), st.floats(20, 150))
def test_cone_test_agrees_with_closest_approach(r, brg, vu, hu, vo, rs):
    """|λ − ψrel| < γc exactly when the straight-line miss distance is below Rs (and closing)."""
    d = np.array([[r * math.cos(brg), r * math.sin(brg)]])
    v = np.array([[vu * math.cos(hu), vu * math.sin(hu)]])
    v_ob = np.array([[vo * math.cos(hu + 2.0), vo * math.sin(hu + 2.0)]])
    assume(r > rs * 1.01)
    rel = v_ob - v  # obstacle relative to UAV
    cpa = horizontal_cpa(np.c_[d, [0.0]], np.c_[rel, [0.0]], 1e9)
    assume(abs(cpa.horizontal_m[0] - rs) > 1e-3 * rs)
    predicted = bool(cone.collision_predicted(d, v, v_ob, rs)[0])
    assert predicted == (cpa.horizontal_m[0] < rs and cpa.time_s[0] > 0)


def test_side_choice_and_its_boundary():
    # Head-on (|Δψ| = π): avoid with a > 0, toward μ = λ + γc (clockwise of the line of sight).
    assert cone.avoidance_side(0.0, math.pi)[()] == 1
    assert cone.avoidance_side(0.0, 0.3)[()] == -1
    d = np.array([[500.0, 0.0]])
    mu = cone.aim_boundary(d, 100.0, 1)[0]
    assert mu == pytest.approx(math.asin(0.2))
    # a > 0 turns the UAV clockwise; a small clockwise turn moves ψrel clockwise, toward λ + γc.
    v, v_ob = np.array([[20.0, 0.0]]), np.array([[-20.0, 0.0]])
    psi0 = cone.relative_heading(v, v_ob)[0]
    turned = np.array([[20 * math.cos(0.05), 20 * math.sin(0.05)]])
    assert cone.relative_heading(turned, v_ob)[0] > psi0
    assert abs(wrap(mu - cone.relative_heading(turned, v_ob)[0])) < abs(wrap(mu - psi0))


def test_inside_the_safety_distance_everything_collides():
    assert cone.half_angle(50.0, 100.0) == pytest.approx(math.pi / 2)


# -- differential geometry -------------------------------------------------------------------------------------
def min_distance(p_u, t_u, vu, kappa, r_vec, v_a, horizon=60.0, dt=0.002):
    t = np.arange(0, horizon, dt)
    if abs(kappa) < 1e-12:
        pu = p_u + np.outer(t, t_u * vu)
    else:
        ang = kappa * vu * t  # κ > 0: a clockwise (right) arc
        pu = np.array([rotate(t_u, a) for a in ang[:: int(round(0.05 / dt))]])  # coarse tangent samples
        # integrate position exactly for a circle: centre to the right of travel for κ > 0
        n0 = rotate(t_u, math.pi / 2) / kappa
        pu = p_u + n0 + np.array([rotate(-n0, a) for a in ang])
    pa = r_vec + np.outer(t, v_a)
    return float(np.min(np.linalg.norm(pa - pu, axis=1)))


def test_straight_collision_tangent_really_collides():
    # Seed 000's case: intruder at 30 m/s crossing, UAV at 50 m/s, 200 m range.
    r_vec, v_a = np.array([200.0 * math.cos(0.6), 200.0 * math.sin(0.6)]), np.array([0.0, -30.0])
    g = dg.geometry(r_vec, v_a, 50.0)
    assert dg.straight_solvable(g)
    (t_u,) = dg.straight_collision_tangents(g)[:1]
    assert np.linalg.norm(t_u) == pytest.approx(1.0)
    assert min_distance(np.zeros(2), t_u, 50.0, 0.0, r_vec, v_a) < 0.5
    assert dg.leads_to_collision_straight(g, t_u)
    assert not dg.leads_to_collision_straight(g, rotate(t_u, 0.2))


@settings(max_examples=40, deadline=None)
@given(st.floats(-1.2, 1.2), st.floats(0.001, 0.008), st.sampled_from([-1, 1]))
def test_cc_iteration_converges_and_its_course_collides_on_the_curve(bearing, kappa_mag, sign):
    r_vec = np.array([300.0 * math.cos(bearing), 300.0 * math.sin(bearing)])
    v_a = np.array([-20.0, 15.0])
    g = dg.geometry(r_vec, v_a, 50.0)
    sol = dg.curved_collision(g, sign * kappa_mag)
    assume(sol is not None)
    assert sol.converged
    assert min_distance(np.zeros(2), sol.t_u, 50.0, sign * kappa_mag, r_vec, v_a) < 1.0


def test_no_collision_solution_when_the_intruder_is_too_fast_and_abeam():
    g = dg.geometry(np.array([0.0, 300.0]), np.array([100.0, 0.0]), 10.0)  # γ = 0.1, θas = −90°
    assert not dg.straight_solvable(g) and dg.straight_collision_tangents(g) == []


def test_ac_solution_turns_just_enough_for_the_required_miss():
    # The DG paper's case: intruder 30 m/s crossing a 50 m/s UAV, 200 m apart, 25 m required.
    t_meet = 200.0 / math.hypot(50.0, 30.0)
    r_vec, v_a = np.array([50.0 * t_meet, 30.0 * t_meet]), np.array([0.0, -30.0])
    t_u = np.array([1.0, 0.0])
    assert dg.curved_miss(r_vec, v_a, t_u, 50.0, 0.0) < 1.0  # on a collision course
    k_max = 9.80665 * math.tan(math.radians(60)) / 50.0 ** 2
    for turn in (1, -1):
        kappa = dg.avoidance_curvature(r_vec, v_a, t_u, 50.0, 25.0, k_max, turn)
        assert kappa is not None and math.copysign(1, kappa) == turn
        assert dg.curved_miss(r_vec, v_a, t_u, 50.0, kappa) == pytest.approx(25.0, abs=0.1)
        assert 1e-4 < abs(kappa) < 1e-2  # the paper's order of magnitude
    assert dg.avoidance_curvature(r_vec, v_a, t_u, 50.0, 500.0, k_max, 1) is None  # beyond what a turn can do


# -- the AC algorithm (eqs 30–33) ----------------------------------------------------------------------------
def paper_case():
    t_meet = 200.0 / math.hypot(50.0, 30.0)
    return np.array([50.0 * t_meet, 30.0 * t_meet]), np.array([0.0, -30.0])


def test_ac_algorithm_without_curvature_is_the_straight_cad_solution():
    from daa_service.resolution.dg import cad_tangents

    r_vec, v_a = paper_case()
    g = dg.geometry(r_vec, v_a, 50.0)
    straight = cad_tangents(r_vec, v_a, 50.0, 25.0)
    for side in ("cw", "acw"):
        sol = dg.avoidance_condition(g, 0.0, 25.0, side)
        assert sol.converged and sol.evaluations == 1  # step (1) is already the answer
        assert sol.triangle.t_u == pytest.approx(straight[side], abs=1e-9)
        assert math.acos(sol.triangle.cos_theta_m) == pytest.approx(math.pi / 2)


def test_ac_solution_on_the_papers_case_grazes_the_miss_circle_on_the_arc():
    r_vec, v_a = paper_case()
    g = dg.geometry(r_vec, v_a, 50.0)
    for kappa in (-0.006, -0.003, 0.003, 0.006):
        for side in ("cw", "acw"):
            sol = dg.avoidance_condition(g, kappa, 25.0, side)
            assert sol is not None and sol.converged
            assert dg.curved_miss(r_vec, v_a, sol.triangle.t_u, 50.0, kappa) == pytest.approx(25.0, abs=0.05)
            # the arc angle flown to M is κu times the UAV's path length there (θcu = κu·su, eq. 17)
            assert math.copysign(1, sol.triangle.theta_cu) == math.copysign(1, kappa)


def test_ac_sides_pass_the_aircraft_on_opposite_hands():
    r_vec, v_a = paper_case()
    g = dg.geometry(r_vec, v_a, 50.0)
    passes = {}
    for side in ("cw", "acw"):
        t_u = dg.avoidance_condition(g, 0.004, 25.0, side).triangle.t_u
        t = np.linspace(0, 10, 4001)
        rel = r_vec + np.outer(t, v_a) - dg.arc_positions(t_u, 50.0, 0.004, t)  # UAV → aircraft
        k = int(np.argmin(np.linalg.norm(rel, axis=1)))
        v_rel = (rel[k + 1] - rel[k - 1])
        passes[side] = math.copysign(1, rel[k][0] * v_rel[1] - rel[k][1] * v_rel[0])
    assert passes["cw"] == -passes["acw"]


def test_ac_has_no_solution_turning_too_hard_away_from_a_side():
    r_vec, v_a = paper_case()
    g = dg.geometry(r_vec, v_a, 50.0)
    assert dg.avoidance_condition(g, 0.02, 25.0, "cw") is None and dg.avoidance_condition(g, 0.02, 25.0, "acw") is None
    assert dg.avoidance_condition(dg.geometry(np.array([20.0, 0.0]), v_a, 50.0), 0.0, 25.0, "cw") is None  # inside dm


@settings(max_examples=150, deadline=None)
@given(st.floats(-math.pi, math.pi), st.floats(-math.pi, math.pi), st.floats(5.0, 80.0), st.floats(10.0, 60.0),
       st.floats(-0.01, 0.01), st.sampled_from(["cw", "acw"]), st.floats(300.0, 2000.0), st.floats(20.0, 150.0))
def test_ac_solution_flown_on_the_exact_arc_misses_by_dm(bearing, track, v_int, v_uav, kappa, side, range_m, dm):
    r_vec = range_m * np.array([math.cos(bearing), math.sin(bearing)])
    v_a = v_int * np.array([math.cos(track), math.sin(track)])
    sol = dg.avoidance_condition(dg.geometry(r_vec, v_a, v_uav), kappa, dm, side)
    assume(sol is not None)
    assert sol.converged
    # the closest approach of the manoeuvre, up to M (a constant turn kept for ever would come round again)
    t_m = r_vec_to_m(r_vec, dm, sol) / (sol.triangle.dr_over_sa * v_int)
    assert dg.curved_miss(r_vec, v_a, sol.triangle.t_u, v_uav, kappa, horizon_s=1.02 * t_m) == pytest.approx(
        dm, rel=2e-3, abs=0.05)


def r_vec_to_m(r_vec, dm, sol):
    """dr, the length of U → M (eq. 26's dr generalised to any M on the circle)."""
    m_hat = rotate(-dg.unit(r_vec), sol.theta_ms)
    return float(np.linalg.norm(r_vec + dm * m_hat))
