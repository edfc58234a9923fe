"""The tracker's turn-rate estimate (tracking/turn.py): steady on a turn, zero on a straight flight."""

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from daa_service.tracking.turn import MIN_RATE_RADPS, TurnEstimate


def fly(rate_radps: float, speed: float, heading0: float, noise_rad: float, seconds: int, seed: int = 0):
    est, rng = TurnEstimate(), np.random.default_rng(seed)
    for t in range(seconds):
        h = heading0 + rate_radps * t + rng.normal(0.0, noise_rad)
        est.add(float(t), speed * math.cos(h), speed * math.sin(h))
    return est


@settings(max_examples=60, deadline=None)
@given(st.floats(math.radians(1.0), math.radians(6.0)), st.sampled_from([-1.0, 1.0]), st.floats(-math.pi, math.pi))
def test_a_steady_turn_is_measured_whichever_way_and_across_north(rate, sign, heading0):
    est = fly(sign * rate, 60.0, heading0, 0.0, 12)
    assert math.isclose(est.rate_radps, sign * rate, rel_tol=1e-6)


def test_a_straight_flight_with_heading_noise_is_not_a_turn():
    turns = [fly(0.0, 60.0, 1.0, math.radians(1.0), 60, seed).rate_radps for seed in range(50)]
    assert sum(r != 0.0 for r in turns) <= 2


def test_a_turn_in_noise_is_seen_within_the_window_and_a_hover_has_no_heading():
    est = fly(math.radians(2.0), 60.0, 0.0, math.radians(1.0), 10)
    assert abs(est.rate_radps - math.radians(2.0)) < math.radians(0.5)
    slow = fly(math.radians(5.0), 2.0, 0.0, 0.0, 10)
    assert slow.rate_radps == 0.0
    assert abs(fly(MIN_RATE_RADPS / 2, 60.0, 0.0, 0.0, 10).rate_radps) == 0.0
