"""ArduPilot's move-perpendicular baseline law."""

import math

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from daa_service.config import ResolutionConfig
from daa_service.resolution import Encounter, make_law

LAW = make_law(ResolutionConfig(law="perpendicular"))


def enc(rel, v_int, v_own=(5.0, 0.0, 0.0), alt=30.0):
    return Encounter(np.array(rel, float), np.array(v_int, float), np.array(v_own, float), alt, 200.0)


def test_exact_head_on_turns_right():
    sp = LAW.resolve(0.0, enc([500, 0, 0], [-15, 0, 0]))
    assert sp.ve_mps > 5.9 and abs(sp.vn_mps) < 1e-9  # east = right of a northbound ownship
    assert sp.yaw_rad == math.atan2(sp.ve_mps, sp.vn_mps)


def test_crossing_from_the_left_moves_away_from_its_line():
    # Intruder 300 m west and 300 m north, flying east: we are south of its line, so escape south.
    sp = LAW.resolve(0.0, enc([300, -300, 0], [0, 20, 0]))
    assert sp.vn_mps < -5.9 and abs(sp.ve_mps) < 1e-9


@given(st.floats(-2000, 2000), st.floats(-2000, 2000), st.floats(-60, 60), st.floats(-60, 60))
def test_escape_is_perpendicular_to_the_intruder_and_at_avoid_speed(n, e, vn, ve):
    sp = LAW.resolve(0.0, enc([n, e, 0], [vn, ve, 0]))
    assert math.isclose(math.hypot(sp.vn_mps, sp.ve_mps), ResolutionConfig().avoid_speed_mps, rel_tol=1e-6)
    if math.hypot(vn, ve) > 1 and math.hypot(n, e) > 50:
        # never toward the intruder's flight line
        v_int = np.array([vn, ve]) / math.hypot(vn, ve)
        away = -np.array([n, e])
        perp = away - v_int * (away @ v_int)
        if np.linalg.norm(perp) > 5:
            assert np.array([sp.vn_mps, sp.ve_mps]) @ perp > 0


def test_vertical_escape_respects_floor_and_ceiling():
    law = make_law(ResolutionConfig(law="perpendicular", vertical="escape", min_alt_rel_m=10, max_alt_rel_m=120))
    assert law.resolve(0, enc([200, 0, 20], [-10, 0, 0], alt=50)).vd_mps < 0  # intruder below → climb
    assert law.resolve(0, enc([200, 0, -20], [-10, 0, 0], alt=50)).vd_mps > 0  # above → descend
    assert law.resolve(0, enc([200, 0, -20], [-10, 0, 0], alt=9)).vd_mps == 0  # at the floor
    assert law.resolve(0, enc([200, 0, 20], [-10, 0, 0], alt=121)).vd_mps == 0  # at the ceiling
    level = make_law(ResolutionConfig(law="perpendicular", vertical="off"))
    assert level.resolve(0, enc([200, 0, 20], [-10, 0, 0])).vd_mps == 0
