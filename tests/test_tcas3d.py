"""TCAS3D (DAIDALUS's TCAS II detector): its violation interval against its own instantaneous test, sampled along
the straight-line relative motion — across sensitivity levels too, for a climbing or descending ownship. (The
golden files, tests/daidalus/expected/*__TCAS3D.csv, are level flight: one sensitivity level each.)"""

import numpy as np
from hypothesis import assume, example, given, settings, strategies as st

from daa_service.detection.alerting import load_conf
from conftest import ROOT

CONF = load_conf(ROOT / "tests" / "daidalus" / "configs" / "TCAS3D.conf")
RA = CONF.alerters[0].levels[1].detector  # the RA table (HMD filter on)
TA = CONF.alerters[0].levels[0].detector  # the TA table (no HMD filter)
T = 60.0


def _inside_at(det, s, v, so, vo, t):
    return bool(det.violation(s + t * v, v, (so + t * vo, vo))[0])


def _level_windows(det, own_alt, own_vz):
    """The stretches of [0, T] over which the ownship stays in one sensitivity level."""
    cuts = sorted(t for t in ((bound - own_alt) / own_vz for bound in det.levels_m if own_vz) if 0.0 < t < T)
    edges = [0.0, *cuts, T]
    return list(zip(edges[:-1], edges[1:]))


@settings(max_examples=150, deadline=None)
@given(st.floats(-15000, 15000), st.floats(-15000, 15000), st.floats(-400, 400),  # s (m)
       st.floats(-250, 250), st.floats(-250, 250), st.floats(-15, 15),  # v (m/s)
       st.floats(100, 9000), st.floats(-40, 40), st.sampled_from(["TA", "RA"]))
@example(0.0, 0.0, 0.0, 0.0, 7.0, 0.0, 100.0, 11.0, "RA")  # climbs out of SL 3's DMOD, then into SL 4's
def test_the_interval_is_where_the_instantaneous_test_holds(sx, sy, sz, vx, vy, vz, own_alt, own_vz, which):
    """Within each sensitivity level's stretch the interval is exactly where the test holds; over a level change
    the interval is their hull (as DAIDALUS's RA3D: one [in, out] per aircraft, gaps between levels filled)."""
    # above the ground throughout: RA3D, as DAIDALUS's, stops at the lowest level's lower bound (0 m)
    assume(own_alt + T * own_vz > 1.0)
    det = TA if which == "TA" else RA
    s, v = np.array([[sx, sy, sz]]), np.array([[vx, vy, vz]])
    so, vo = np.array([[0.0, 0.0, own_alt]]), np.array([[0.0, 0.0, own_vz]])
    t_in, t_out = (float(x[0]) for x in det.interval(s, v, 0.0, T, (so, vo)))
    stretches = []
    for a, b in _level_windows(det, own_alt, own_vz):
        lo, hi = (float(x[0]) for x in det.interval(s, v, a, b, (so, vo)))
        if lo < hi:
            stretches.append((lo, hi))
    if stretches:
        assert np.isclose(t_in, min(lo for lo, _ in stretches)) and np.isclose(t_out, max(hi for _, hi in stretches))
    else:
        assert not t_in < t_out
    for t in np.linspace(0.0, T, 121):
        if any(min(abs(t - lo), abs(t - hi)) < 0.2 for lo, hi in stretches) or \
                min(abs(t - t_in), abs(t - t_out)) < 0.2:
            continue  # at an edge either answer is right
        inside = any(lo < t < hi for lo, hi in stretches)
        if which == "RA" and not inside:
            continue  # the HMD filter judges the whole remaining path: not a test of the instant alone
        assert _inside_at(det, s[0], v[0], so[0], vo[0], t) == inside, (t, stretches)


def test_a_climbing_ownship_meets_the_next_levels_thresholds():
    """Head-on at 200 m/s closure, co-altitude: level flight at 900 m (2953 ft, SL 4: TAU 30 s) against a climb
    from 300 m (984 ft, SL 2: no RA) at 20 m/s, which crosses into SL 3 and SL 4 on the way."""
    s, v = np.array([[9000.0, 0.0, 0.0]]), np.array([[-200.0, 0.0, 0.0]])
    level = TA.interval(s, v, 0.0, T, (np.array([[0.0, 0.0, 900.0]]), np.zeros((1, 3))))
    climbing = TA.interval(s, v, 0.0, T, (np.array([[0.0, 0.0, 300.0]]), np.array([[0.0, 0.0, 20.0]])))
    assert TA.level(900.0) == 4 and TA.level(300.0) == 2
    assert float(climbing[0][0]) > float(level[0][0])  # lower levels' smaller TAU: the alert comes later
    assert float(climbing[0][0]) < float(climbing[1][0])  # and it comes
