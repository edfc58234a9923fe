"""The differential-geometry evasion law (seed 000): its CAD course, its Lyapunov law, the paper's case."""

import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from daa_service.angles import angle_between
from daa_service.detection.cpa import horizontal_cpa
from daa_service.resolution.dg import DgGuidance, cad_tangents
from daa_service.evaluation.reproduce import dg_case


@given(st.floats(200, 3000), st.floats(-math.pi, math.pi), st.floats(-math.pi, math.pi), st.floats(5, 60),
       st.floats(5, 60), st.floats(20, 150))
def test_flying_a_cad_tangent_straight_passes_at_exactly_the_miss_distance(r, brg, course, vu, va, dm):
    assume(r > 2 * dm)
    r_vec = np.array([r * math.cos(brg), r * math.sin(brg)])  # (north, east)
    v_a = va * np.array([math.cos(course), math.sin(course)])
    for t_u in cad_tangents(r_vec, v_a, vu, dm).values():
        assert abs(np.linalg.norm(t_u) - 1) < 1e-9
        rel_v = v_a - vu * t_u  # aircraft relative to UAV
        cpa = horizontal_cpa(np.r_[r_vec, 0.0][None], np.r_[rel_v, 0.0][None], 1e9)
        assert abs(cpa.horizontal_m[0] - dm) < 1e-6 * r


def test_lyapunov_function_decreases_under_the_law():
    law = DgGuidance(gain_per_s=1.0, kappa_max_per_m=1.0)
    heading, speed, desired, dt = 0.0, 20.0, 0.8, 0.01
    v_prev = math.inf
    for k in range(300):
        kappa, err = law.curvature(k * dt, heading, speed, desired)
        v = 0.5 * err * err
        assert v <= v_prev + 1e-15
        v_prev = v
        heading += kappa * speed * dt
    assert v_prev < 0.5 * 0.8 ** 2 * math.exp(-2 * 1.0 * 2.9)  # dV/dt = −2K·V


def test_reproduces_the_papers_encounter():
    r = dg_case()
    assert r["min_distance_m"] >= r["required_miss_m"]
    assert r["min_distance_m"] < r["required_miss_m"] + 2.0  # the course is the CAD one, not a wide detour
    assert 1e-3 < r["max_abs_curvature_per_m"] < 1e-2  # the paper: curvature of order 1e-3 to 1e-2 1/m
    assert r["lyapunov_below_1e-4_at_s"] is not None and r["lyapunov_below_1e-4_at_s"] < 7.0


def test_just_enough_curvature_is_the_exact_arcs_and_starts_on_the_ac_solution():
    from daa_service.detection import dg
    from daa_service.resolution.dg import needed_curvature

    t_meet = 200.0 / math.hypot(50.0, 30.0)
    r_vec, v_a = np.array([50.0 * t_meet, 30.0 * t_meet]), np.array([0.0, -30.0])
    t_u, k_max = np.array([1.0, 0.0]), 9.80665 * math.tan(math.radians(60)) / 50.0 ** 2
    for side, turn in (("cw", 1), ("acw", -1)):
        kappa = needed_curvature(r_vec, v_a, t_u, 50.0, 25.0, side, k_max)
        # the triangle-form AC answer agrees with bisection on the sampled arc
        assert kappa == pytest.approx(dg.avoidance_curvature(r_vec, v_a, t_u, 50.0, 25.0, k_max, turn), rel=1e-3)
        sol = dg.avoidance_condition(dg.geometry(r_vec, v_a, 50.0), kappa, 25.0, side)
        assert abs(angle_between(t_u, sol.triangle.t_u)) < 1e-6
    clear = np.array([math.cos(-0.5), math.sin(-0.5)])  # north-west, beyond the acw solution: straight clears
    assert needed_curvature(r_vec, v_a, clear, 50.0, 25.0, "acw", k_max) == 0.0


def test_evasion_settles_on_its_design_curvature_and_v_decreases():
    r = dg_case(design_curvature_per_m=0.001)
    active = [row for row in r["rows"] if row["curvature_per_m"] != 0.0]
    lyap = [row["lyapunov"] for row in active[1:]]  # from the second tick, when dθ̂/dt is known
    assert all(b <= a + 1e-12 for a, b in zip(lyap, lyap[1:]))
    assert r["side"] == "acw" and r["design_curvature_per_m"] == -0.001  # a left turn: κ < 0
    gap = [abs(row["curvature_per_m"] + 0.001) for row in active if 0.5 < row["t_s"] < 3.0]
    assert all(b <= a for a, b in zip(gap, gap[1:])) and gap[-1] < 0.4e-3  # onto the constant-curvature arc
    assert r["min_distance_m"] >= r["required_miss_m"]


def test_just_enough_evasion_flies_a_constant_curvature_from_the_start():
    r = dg_case(design_curvature_per_m=None)
    kappas = [row["curvature_per_m"] for row in r["rows"] if 0.05 < row["t_s"] < 3.0]
    assert max(kappas) - min(kappas) < 0.1 * abs(r["design_curvature_per_m"])
    assert r["required_miss_m"] <= r["min_distance_m"] < r["required_miss_m"] + 1.0


@pytest.mark.parametrize("name", ["perpendicular", "ndi", "adrc", "dg", "bluesky_mvp"])
def test_every_law_steers_clear_of_a_hovering_drone(name):
    """A hovering intruder (zero velocity: no tangent, γ = ∞ in the DG geometry) gets a finite escape that
    keeps the required miss, flying each law's setpoints as velocities."""
    from daa_service.config import ResolutionConfig
    from daa_service.resolution import Encounter, bluesky_mvp, make_law

    if name == "bluesky_mvp" and not bluesky_mvp.available():
        pytest.skip("BlueSky not installed")
    law = make_law(ResolutionConfig(law=name, required_miss_m=100.0, avoid_speed_mps=10.0))
    law.reset()
    own, vel, hover = np.array([0.0, 0.0]), np.array([10.0, 0.0]), np.array([600.0, 10.0])
    dmin, dt = math.inf, 0.1
    for k in range(900):
        rel = hover - own
        if float(rel @ -vel) < 0 and np.hypot(*rel) < 400.0:  # closing and near: the law flies
            sp = law.resolve(k * dt, Encounter(np.r_[rel, 0.0], np.zeros(3), np.r_[vel, 0.0], 50.0, 100.0))
            vel = np.array([sp.vn_mps, sp.ve_mps])
            assert np.all(np.isfinite(vel))
        own = own + vel * dt
        dmin = min(dmin, float(np.hypot(*(hover - own))))
    assert dmin >= 90.0  # the required 100 m, less the lag of flying each setpoint for one tick


_vec = st.one_of(st.just((0.0, 0.0, 0.0)), st.tuples(*[st.floats(-2000, 2000)] * 3))
_vel = st.one_of(st.just((0.0, 0.0, 0.0)), st.tuples(*[st.floats(-80, 80)] * 3))


@settings(max_examples=60, deadline=None)
@given(_vec, _vel, _vel, st.sampled_from(["perpendicular", "ndi", "adrc", "dg"]))
def test_every_law_answers_any_geometry_with_a_finite_setpoint(rel, v_int, v_own, name):
    """Zero range, zero velocities, intruder right overhead, equal velocities: never an exception or a NaN."""
    import warnings

    from daa_service.config import ResolutionConfig
    from daa_service.resolution import Encounter, make_law

    law = make_law(ResolutionConfig(law=name))
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a 0/0 on the way is a bug even when the answer comes out finite
        for t in (0.0, 0.5, 1.0):
            sp = law.resolve(t, Encounter(np.array(rel), np.array(v_int), np.array(v_own), 50.0, 200.0))
            assert np.all(np.isfinite([sp.vn_mps, sp.ve_mps, sp.vd_mps]))
