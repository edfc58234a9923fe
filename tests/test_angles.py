"""The one angle convention (daa_service/angles.py): clockwise from north, positive turns right, (−π, π]."""

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from daa_service import angles
from daa_service.detection import cone, dg

finite = st.floats(-50.0, 50.0)


@given(finite)
def test_wrap_lands_in_the_half_open_interval_and_keeps_the_direction(a):
    w = angles.wrap(a)
    assert -math.pi < w <= math.pi
    assert math.cos(w) == pytest.approx(math.cos(a), abs=1e-9) and math.sin(w) == pytest.approx(math.sin(a), abs=1e-9)
    assert float(angles.wrap(np.array([a]))[0]) == pytest.approx(w, abs=1e-12)  # scalars and arrays agree


def test_wrap_of_pi_is_pi():
    assert angles.wrap(math.pi) == math.pi and angles.wrap(-math.pi) == math.pi


@given(st.floats(-math.pi, math.pi), st.floats(-3.0, 3.0), st.floats(0.1, 100.0))
def test_rotation_adds_to_the_heading(h, turn, length):
    v = length * angles.direction(h)
    turned = angles.rotate(v, turn)
    assert np.linalg.norm(turned) == pytest.approx(length)
    assert angles.angle_between(v, turned) == pytest.approx(angles.wrap(turn), abs=1e-9)
    assert angles.wrap(angles.heading_of(turned) - h - turn) == pytest.approx(0.0, abs=1e-9)


def test_positive_is_clockwise_seen_from_above():
    north, east = np.array([1.0, 0.0]), np.array([0.0, 1.0])
    assert angles.heading_of(east) == pytest.approx(math.pi / 2)
    assert angles.rotate(north, math.pi / 2) == pytest.approx(east)
    assert angles.angle_between(north, east) == pytest.approx(math.pi / 2)
    assert angles.headings(np.array([north, east, -east])) == pytest.approx([0.0, math.pi / 2, -math.pi / 2])


def test_the_geometries_share_the_sense():
    # A positive curvature in the DG geometry turns right, as a positive lateral acceleration does in the cone's.
    t = np.linspace(0.0, 10.0, 11)
    path = dg.arc_positions(np.array([1.0, 0.0]), 20.0, 0.01, t)
    assert path[-1][1] > 0.0  # flying north, a right turn heads east
    assert cone.line_of_sight(np.array([[0.0, 1.0]]))[0] == pytest.approx(angles.heading_of([0.0, 1.0]))
