"""Collision-cone NDI and ADRC (seed 001): error model, observer, gains."""

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from daa_service.config import ResolutionConfig
from daa_service.resolution.adrc import AdrcCone, AdrcGains, ExtendedStateObserver, check_gains, fal
from daa_service.resolution.cone_error import cone_error, reachable
from daa_service.resolution.ndi import NdiCone


@given(st.floats(-3, 3).filter(lambda v: v == 0 or abs(v) > 1e-300), st.floats(0.1, 1.0), st.floats(0.01, 0.5))
def test_fal_is_odd_continuous_and_sector_bounded(x, alpha, delta):
    assert fal(-x, alpha, delta) == pytest.approx(-fal(x, alpha, delta))
    assert fal(delta, alpha, delta) == pytest.approx(fal(delta * (1 + 1e-12), alpha, delta), rel=1e-6)
    if x != 0:
        slope = fal(x, alpha, delta) / x
        assert 3.0 ** (alpha - 1) - 1e-12 <= slope <= delta ** (alpha - 1) + 1e-12  # the sector on |x| ≤ 3


def test_default_gains_pass_the_design_checks():
    c = check_gains(AdrcGains())
    assert c["ok"] and c["sector"][0] > 0 and c["observer_ratio"] >= 1.0


def test_eso_converges_on_a_known_constant_disturbance():
    gains = AdrcGains()
    eso = ExtendedStateObserver(gains)
    e, b, d, dt = 0.3, 0.05, 0.02, 0.01
    a = 0.0
    for k in range(3000):
        t = k * dt
        z1, z2 = eso.update(t, e, b, a)
        a = (-gains.k * fal(z1, gains.alpha0, gains.delta0) - z2) / b
        e += (b * a + d) * dt  # the true error dynamics with the unknown disturbance
    assert z2 == pytest.approx(d, abs=1e-3) and abs(e) < 1e-3


def test_b_is_the_sensitivity_of_the_relative_heading_to_the_own_turn():
    d, v_own, v_ob = np.array([600.0, 100.0]), np.array([6.0, 1.0]), np.array([-14.0, 3.0])
    ce = cone_error(d, v_own, v_ob, 150.0)
    # turn the own velocity by a small angle δψ = a·dt/V and compare δψrel with b·a·dt
    a, dt = 0.5, 0.01
    speed = float(np.hypot(*v_own))
    dpsi = a * dt / speed
    c, s = math.cos(dpsi), math.sin(dpsi)
    turned = np.array([v_own[0] * c - v_own[1] * s, v_own[0] * s + v_own[1] * c])
    rel0, rel1 = v_own - v_ob, turned - v_ob
    d_psi_rel = math.atan2(rel1[1], rel1[0]) - math.atan2(rel0[1], rel0[0])
    assert d_psi_rel == pytest.approx(ce.b * a * dt, rel=1e-3)


def test_side_falls_back_to_the_reachable_boundary_for_a_slow_uav():
    assert reachable(0.0, np.array([-15.0, 0.0]), 6.0)  # straight at it: reachable
    assert not reachable(math.pi, np.array([-15.0, 0.0]), 6.0)  # outrunning a faster obstacle: not


@pytest.mark.parametrize("law_cls", [NdiCone, AdrcCone])
def test_head_on_kinematic_encounter_is_resolved_at_the_safety_distance(law_cls):
    cfg = ResolutionConfig(required_miss_m=200.0)
    law = law_cls(cfg)
    pu, psi, po, vo = np.array([0.0, 0.0]), 0.0, np.array([800.0, 0.0]), np.array([-15.0, 0.0])
    v, dt, dmin = 6.0, 0.05, math.inf
    for k in range(1200):
        vu = v * np.array([math.cos(psi), math.sin(psi)])
        d = po - pu
        if float(d @ (vo - vu)) < 0:
            a = law.lateral_accel(k * dt, d, vu, vo, 200.0) if isinstance(law, AdrcCone) else \
                law.lateral_accel(d, vu, vo, 200.0)
            psi += a / v * dt
        pu, po = pu + vu * dt, po + vo * dt
        dmin = min(dmin, float(np.hypot(*(po - pu))))
    assert 195.0 < dmin < 215.0
