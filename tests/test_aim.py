"""The miss a law aims for (resolution/aim.py): the volume plus the track's and the vehicle's margins."""

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from daa_service import config, settings
from daa_service.config import ConfigError, ResolutionConfig
from daa_service.detection.detector import make_detector
from daa_service.resolution.aim import aim_miss_m, aim_vertical_m, horizontal_sigma_m, vertical_sigma_m

CFG = ResolutionConfig()


@given(st.floats(0.0, 100.0), st.floats(0.0, 10.0), st.floats(0.0, 120.0), st.floats(0.0, 40.0))
def test_the_aim_is_outside_the_volume_and_grows_with_uncertainty_and_time(sp, sv, t, speed):
    pos, vel = np.diag([sp * sp, (sp / 2) ** 2, 1.0]), np.diag([sv * sv, sv * sv, 1.0])
    aim = aim_miss_m(CFG, 610.0, speed, t, pos, vel)
    assert aim >= 610.0
    assert aim == pytest.approx(610.0 + 2.0 * np.sqrt(sp * sp + sv * sv * t * t) + speed * CFG.response_time_s)
    assert aim_miss_m(CFG, 610.0, speed, t + 10.0, pos, vel) >= aim
    assert aim_miss_m(CFG, 610.0, speed, t, 4 * pos, vel) >= aim


def test_without_covariance_or_cpa_the_margin_is_the_response():
    assert horizontal_sigma_m(None, None, 30.0) == 0.0
    assert aim_miss_m(CFG, 150.0, 10.0, float("inf")) == pytest.approx(150.0 + 10.0 * CFG.response_time_s)


def test_a_configured_miss_raises_the_aim_and_never_lowers_it():
    raised = ResolutionConfig(required_miss_m=900.0)
    assert aim_miss_m(raised, 610.0, 10.0, 30.0) == 900.0


def test_a_configured_miss_inside_the_volume_is_refused(tmp_path):
    p = tmp_path / "c.toml"
    p.write_text('[resolution]\nrequired_miss_m = 300.0\n')  # the default sUAS volume is 2000 ft (609.6 m)
    with pytest.raises(ConfigError, match=r"c.toml.*resolution.required_miss_m.*300.*609.6"):
        settings.load(p)
    p.write_text('[detection]\nalerter = "cylinder"\n[resolution]\nrequired_miss_m = 300.0\n')  # 150 m cylinder
    assert settings.load(p).resolution.required_miss_m == 300.0


def test_the_detectors_say_how_big_their_volume_is():
    assert make_detector(config.DetectionConfig()).volume_horizontal_m == pytest.approx(2000 * 0.3048)
    assert make_detector(config.DetectionConfig(alerter="cylinder")).volume_horizontal_m == 150.0


def test_the_response_time_is_the_fitted_guided_models():
    import json
    from importlib import resources

    fit = json.loads(resources.files("daa_service.presets").joinpath("guided_response.json").read_text())["constants"]
    expected = fit["dead_time_s"] + 1.0 / fit["velocity_gain_per_s"]
    assert CFG.response_time_s == pytest.approx(expected, abs=0.005)


@given(st.floats(0.0, 30.0), st.floats(0.0, 3.0), st.floats(0.0, 120.0), st.floats(-5.0, 5.0))
def test_the_vertical_aim_is_the_half_height_plus_the_altitudes_uncertainty_and_the_response(sz, svz, t, vz):
    pos, vel = np.diag([400.0, 400.0, sz * sz]), np.diag([4.0, 4.0, svz * svz])
    aim = aim_vertical_m(CFG, 76.2, vz, t, pos, vel)
    assert aim == pytest.approx(76.2 + 2.0 * np.sqrt(sz * sz + svz * svz * t * t) + abs(vz) * CFG.response_time_s)
    assert aim_vertical_m(CFG, 76.2, vz, t + 10.0, pos, vel) >= aim >= 76.2
    assert vertical_sigma_m(None, None, t) == 0.0 and aim_vertical_m(CFG, 76.2, 0.0, t) == 76.2
