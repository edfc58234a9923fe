"""DO-365 well clear: properties of the violation interval, and the cylinder volumes."""

import math

import numpy as np
import pytest
from hypothesis import assume, example, given, settings
from hypothesis import strategies as st

from daa_service.detection.wellclear import (FT, NMAC, NMI, SUAS_WELL_CLEAR, WcvTaumod, almost_less,
                                             innermost_violated, time_to_violation)

DWC = WcvTaumod()  # DO-365 DWC: 0.66 nmi, 450 ft, 35 s, TCOA 0
T = 120.0
pos = st.tuples(st.floats(-15000, 15000), st.floats(-15000, 15000), st.floats(-600, 600))
vel = st.tuples(st.floats(-150, 150), st.floats(-150, 150), st.floats(-15, 15))


def interval(s, v, det=DWC, t=T):
    a, b = det.interval(np.array([s], float), np.array([v], float), 0.0, t)
    return float(a[0]), float(b[0])


@settings(max_examples=300)
@given(pos, vel)
def test_interval_is_exactly_where_the_instantaneous_test_holds(s, v):
    s, v = np.array(s), np.array(v)
    t_in, t_out = interval(s, v)
    ts = np.linspace(0, T, 2401)
    viol = DWC.violation(s[None] + np.outer(ts, v), np.repeat(v[None], len(ts), axis=0))
    margin = 0.06
    if t_in < t_out:
        inside = (ts > t_in + margin) & (ts < t_out - margin)
        outside = (ts < t_in - margin) | (ts > t_out + margin)
        assert viol[inside].all() and not viol[outside].any()
    else:
        assert not viol[(ts > margin) & (ts < T - margin)].any()


@given(pos, vel, st.floats(0, 2 * math.pi), pos, vel)
def test_invariant_under_translation_and_rotation(s, v, theta, shift_p, shift_v):
    """Alerting depends only on relative states, and not on which way is north."""
    c, k = math.cos(theta), math.sin(theta)
    rot = np.array([[c, -k, 0], [k, c, 0], [0, 0, 1]])
    so, vo = np.array(shift_p), np.array(shift_v)
    si, vi = so - np.array(s), vo - np.array(v)  # s = so − si
    a = interval(so - si, vo - vi)
    b = interval(rot @ (so - si), rot @ (vo - vi))
    degenerate = min(abs(a[1] - a[0]), abs(b[1] - b[0])) < 1e-6
    if not degenerate:
        assert (a[0] < a[1]) == (b[0] < b[1])
        if a[0] < a[1]:
            assert a == pytest.approx(b, abs=1e-6)


@given(pos, vel)
def test_symmetric_between_ownship_and_intruder(s, v):
    a = interval(s, v)
    b = interval(tuple(-x for x in s), tuple(-x for x in v))
    assert a == pytest.approx(b, abs=1e-9)


@given(pos)
def test_zero_relative_velocity_is_all_or_nothing(s):
    t_in, t_out = interval(s, (0.0, 0.0, 0.0))
    if DWC.violation(np.array([s]), np.zeros((1, 3)))[0]:
        assert (t_in, t_out) == (0.0, T)
    else:
        assert not t_in < t_out


@given(st.floats(-15000, 15000), st.floats(-15000, 15000), vel)
def test_co_altitude_reduces_to_the_horizontal_test(x, y, v):
    v = (v[0], v[1], 0.0)
    t_in, t_out = interval((x, y, 0.0), v)
    far_up = interval((x, y, 2000.0), v)
    assert not far_up[0] < far_up[1]  # 2000 ft apart and level: never
    if t_in < t_out:
        assert DWC.violation(np.array([[x, y, 0]]) + np.array([v]) * (t_in + t_out) / 2, np.array([v]))[0]


@given(st.floats(-20000, 20000), st.floats(-5000, 5000), st.floats(-80, 80))
@example(6580.0, 1224.0, -1.1943441926583962e-166)  # a closing speed whose square underflows: no root to trust
def test_parallel_tracks_conflict_only_when_the_offset_is_inside_dthr(along, offset, closing):
    """Same heading, different speeds: the lateral offset never changes, so it alone decides."""
    assume(abs(abs(offset) - DWC.dthr_m) > 1.0)
    t_in, t_out = interval((along, offset, 0.0), (closing, 0.0, 0.0))
    if abs(offset) > DWC.dthr_m:
        assert not t_in < t_out


def test_head_on_time_to_violation_example():
    # 10 nmi apart, closing at 400 kt, co-altitude: taumod reaches 35 s before the 0.66 nmi circle.
    v = 400 * NMI / 3600
    s = np.array([[10 * NMI, 0, 0]])
    t = time_to_violation(DWC, s, np.array([[-v, 0, 0]]), 180.0)[0]
    # taumod = (D² − r²)/(r·ṙ) ≤ 35 → r² − 35·v·r − D² ≤ 0
    r = (35 * v + math.sqrt((35 * v) ** 2 + 4 * DWC.dthr_m ** 2)) / 2
    assert t == pytest.approx((10 * NMI - r) / v, abs=1e-6)


def test_nmac_and_suas_volumes():
    s = np.array([[100.0, 0, 20.0], [400.0, 0, 50.0], [1000.0, 0, 0.0], [0.0, 0.0, 200.0]])
    assert NMAC.inside(s).tolist() == [True, False, False, False]
    assert SUAS_WELL_CLEAR.inside(s).tolist() == [True, True, False, False]
    assert innermost_violated(s).tolist() == [1, 2, -1, -1]
    assert SUAS_WELL_CLEAR.horizontal_m == pytest.approx(2000 * FT)


@given(st.lists(st.floats(-20000, 20000), min_size=3, max_size=3),
       st.lists(st.floats(-300, 300), min_size=3, max_size=3), st.floats(0.5, 74.0), st.booleans())
def test_the_lookahead_interval_clipped_is_detection_within_the_alerting_time(s, v, horizon, level_flight):
    """Alerting reuses the [0, lookahead] interval for each level's shorter alerting time (alerting.assess)."""
    s, v = np.array([s]), np.array([v])
    if level_flight:
        v[0, 2] = 0.0
    det = WcvTaumod()
    t_in, t_out = det.interval(s, v, 0.0, 75.0)
    a_in, a_out = det.interval(s, v, 0.0, horizon)
    clipped = almost_less(t_in, np.minimum(t_out, horizon))
    assert clipped[0] == almost_less(a_in, a_out)[0]
    if clipped[0]:
        assert t_in[0] == pytest.approx(a_in[0], abs=1e-9)
