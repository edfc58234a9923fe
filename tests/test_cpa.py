"""Straight-line closest approach: properties that hold for any geometry."""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from daa_service.detection.cpa import horizontal_cpa, time_of_closest_approach

coord = st.floats(-5000, 5000, allow_nan=False)
speed = st.floats(-80, 80, allow_nan=False)
vec3 = st.tuples(coord, coord, st.floats(-300, 300, allow_nan=False))
vel3 = st.tuples(speed, speed, st.floats(-10, 10, allow_nan=False))


def _rot(theta):
    c, s = np.cos(theta), np.sin(theta)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


@given(vec3, vel3)
def test_cpa_is_the_minimum_over_time(d, v):
    d, v = np.array([d]), np.array([v])
    cpa = horizontal_cpa(d, v, 1e6)
    ts = np.linspace(0, 600, 601)
    traj = d[0, :2] + np.outer(ts, v[0, :2])
    sampled = np.hypot(traj[:, 0], traj[:, 1]).min()
    assert cpa.horizontal_m[0] <= sampled + 1e-6


@given(vec3, vel3, vec3, vel3, st.floats(0, 2 * np.pi))
def test_invariant_under_translation_and_rotation(d, v, shift_p, shift_v, theta):
    """Moving both aircraft by the same offset and velocity, or rotating the scene, changes nothing."""
    p_own, v_own = np.array(shift_p), np.array(shift_v)
    p_int, v_int = p_own + np.array(d), v_own + np.array(v)
    a = horizontal_cpa((p_int - p_own)[None], (v_int - v_own)[None], 120.0)
    r = _rot(theta)
    b = horizontal_cpa((r @ (p_int - p_own))[None], (r @ (v_int - v_own))[None], 120.0)
    np.testing.assert_allclose([a.time_s, a.horizontal_m, a.vertical_m], [b.time_s, b.horizontal_m, b.vertical_m],
                               rtol=1e-6, atol=1e-5)  # inputs of 1e4 m lose ~1e-12 in the shifting


@given(vec3, vel3)
def test_symmetric_between_the_two_aircraft(d, v):
    a = horizontal_cpa(np.array([d]), np.array([v]), 120.0)
    b = horizontal_cpa(-np.array([d]), -np.array([v]), 120.0)
    np.testing.assert_allclose([a.time_s, a.horizontal_m, a.vertical_m], [b.time_s, b.horizontal_m, b.vertical_m],
                               atol=1e-6)


@given(vec3)
def test_zero_relative_velocity_keeps_the_current_separation(d):
    cpa = horizontal_cpa(np.array([d]), np.zeros((1, 3)), 60.0)
    assert cpa.time_s[0] == 0.0
    assert np.isclose(cpa.horizontal_m[0], np.hypot(d[0], d[1]))


@settings(max_examples=50)
@given(st.floats(-1000, 1000), st.floats(1, 50))
def test_parallel_tracks_never_get_closer(offset, along):
    d = np.array([[0.0, offset, 0.0]])
    v = np.array([[along, 0.0, 0.0]])  # same heading, different speed
    assert np.isclose(horizontal_cpa(d, v, 60.0).horizontal_m[0], abs(offset))


def test_head_on_example():
    # 1000 m apart, closing at 20 m/s: CPA in 50 s at zero miss.
    tau = time_of_closest_approach(np.array([[1000.0, 0.0]]), np.array([[-20.0, 0.0]]))
    assert tau[0] == 50.0


def test_vectorised_over_many_intruders():
    rng = np.random.default_rng(0)
    d, v = rng.normal(0, 1000, (200, 3)), rng.normal(0, 30, (200, 3))
    many = horizontal_cpa(d, v, 60.0)
    one = [horizontal_cpa(d[i:i + 1], v[i:i + 1], 60.0).horizontal_m[0] for i in range(200)]
    np.testing.assert_allclose(many.horizontal_m, one)


@given(vec3, vel3)
def test_3d_closest_approach_is_never_beaten_by_sampling(d, v):
    from daa_service.detection.cpa import closest_approach_3d

    tau, miss = closest_approach_3d(np.array([d]), np.array([v]), 300.0)
    ts = np.linspace(0, 300, 601)
    sampled = np.linalg.norm(np.array(d) + np.outer(ts, v), axis=1).min()
    assert 0 <= tau[0] <= 300 and miss[0] <= sampled + 1e-6


def test_vertical_closest_approach():
    from daa_service.detection.cpa import vertical_closest_approach

    t, sep = vertical_closest_approach(np.array([100.0, 100.0, 100.0]), np.array([-5.0, 5.0, -1.0]), 60.0)
    assert t.tolist() == [20.0, 0.0, 60.0] and sep.tolist() == [0.0, 100.0, 40.0]
