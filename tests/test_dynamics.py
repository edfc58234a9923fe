"""The fake vehicle's GUIDED response against the real ArduCopter SITL recording it was fitted to."""

import json
from importlib import resources

import numpy as np
import pytest

from daa_service.sim.dynamics import CopterState, Response, VelocityLoop
from daa_service.sim.fit import load_recording, residual, simulate


@pytest.fixture(scope="module")
def recording(request):
    from conftest import FIXTURES

    return load_recording(FIXTURES / "arducopter_guided_velocity.tlog")


def test_shipped_constants_reproduce_the_recorded_steps(recording):
    doc = json.loads(resources.files("daa_service.presets").joinpath("guided_response.json").read_text())
    r = Response.recorded()
    rmse = residual(recording, r)
    assert rmse == pytest.approx(doc["rmse_mps"], abs=0.01)
    assert rmse < 0.15  # over steps up to 10 m/s


def test_step_to_5_mps_takes_about_3_s_like_the_recording(recording):
    v = simulate(recording, Response.recorded())
    t = recording.sample_t
    step_t = recording.command_t[np.argmax(recording.command_v[:, 0] > 4.9)]
    reach_model = t[(t > step_t) & (v[:, 0] > 4.5)][0] - step_t
    reach_real = t[(t > step_t) & (recording.sample_v[:, 0] > 4.5)][0] - step_t
    assert 1.5 < reach_real < 3.5
    assert reach_model == pytest.approx(reach_real, abs=0.3)


def test_limits_are_honoured():
    r = Response.recorded()
    loop = VelocityLoop(r, CopterState())
    loop.command(0.0, np.array([30.0, 0.0, -9.0]))
    acc_peak = 0.0
    for k in range(1000):
        prev = loop.state.vel.copy()
        loop.step(k * 0.02, 0.02)
        acc_peak = max(acc_peak, float(np.hypot(*(loop.state.vel - prev)[:2])) / 0.02)
    assert np.hypot(*loop.state.vel[:2]) == pytest.approx(r.max_speed_mps, abs=0.05)
    assert -loop.state.vel[2] == pytest.approx(r.max_climb_mps, abs=0.05)
    assert acc_peak <= r.max_accel_mps2 + 1e-6


def test_fit_recovers_a_good_response_from_a_poor_start(recording):
    """The fitting tool itself: from deliberately wrong constants it finds ones that match the recording."""
    import dataclasses

    from daa_service.sim.fit import Recording, fit

    first = recording.sample_t < 16.0  # the first steps only, to keep the test short
    part = Recording(recording.command_t[recording.command_t < 16.0], recording.command_v[recording.command_t < 16.0],
                     recording.sample_t[first], recording.sample_v[first])
    poor = dataclasses.replace(Response(), dead_time_s=0.6, velocity_gain_per_s=0.8, max_accel_mps2=1.2)
    before = residual(part, poor)
    best, after = fit(part, poor)
    assert after < 0.5 * before
    assert after < 0.2
    assert 1.8 < best.max_accel_mps2 < 3.0  # the recorded ramp is ~2.4 m/s²


def test_the_fake_vehicle_stays_within_its_stated_error_of_the_real_sitl():
    """`daa-service bench fidelity`: SITL's recorded GUIDED steps played into the fake vehicle over loopback —
    its velocity within 0.15 m/s RMSE of SITL's, its mode changes shown as quickly (within 0.2 s)."""
    from daa_service.sim import fidelity

    r = fidelity.measure(time_scale=10.0)
    assert r.samples > 500
    assert r.velocity_rmse_mps <= fidelity.VELOCITY_TARGET_MPS, r
    assert len(r.fake_mode_latency_s) == len(r.sitl_mode_latency_s) >= 4
    assert r.latency_gap_s <= fidelity.LATENCY_TARGET_S and max(r.fake_mode_latency_s) < 0.2, r
