"""The differential-geometry evasion law (seed 000): its CAD course, its Lyapunov law, the paper's case."""

import math

import numpy as np
from hypothesis import assume, given
from hypothesis import strategies as st

from daa_service.detection.cpa import horizontal_cpa
from daa_service.resolution.dg import DgGuidance, cad_tangents
from daa_service.sim.reproduce import dg_case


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
