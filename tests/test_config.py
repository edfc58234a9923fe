import dataclasses
import tomllib
import typing

import pytest

from daa_service import config, settings
from daa_service.config import ConfigError

from conftest import ROOT


def test_shipped_default_file_is_the_embedded_default():
    assert settings.load(ROOT / "configs" / "default.toml") == config.Config()


def test_sitl_config_points_at_sitl_and_changes_nothing_else():
    """What flies against SITL (tests/sitl/) is the shipped default but for the link and the vehicle's name."""
    cfg = settings.load(ROOT / "configs" / "arducopter-sitl.toml")
    assert cfg.links.autopilot == "tcp:127.0.0.1:5762"
    assert config.replace(cfg, links={"autopilot": config.Config().links.autopilot, "reconnect_max_s": 10.0},
                          service={"vehicle_id": "uav1"}) == config.Config()


def test_default_config_talks_only_to_loopback():
    cfg = config.Config()
    for name in ("autopilot", "adsb", "gcs"):
        value = getattr(cfg.links, name)
        assert value == "" or "127.0.0.1" in value


def test_path_from_environment(tmp_path, monkeypatch):
    p = tmp_path / "c.toml"
    p.write_text('[service]\nvehicle_id = "from-env"\n')
    monkeypatch.setenv(config.CONFIG_ENV, str(p))
    assert settings.load().service.vehicle_id == "from-env"


@pytest.mark.parametrize("text, must_say", [
    ('[detection]\nlookahead_s = "thirty"\n', ["detection.lookahead_s", "'thirty'", "a number in seconds"]),
    ('[service]\ntick_hz = true\n', ["service.tick_hz", "True", "hertz"]),
    ('[mavlink]\ncomponent_id = 1.5\n', ["mavlink.component_id", "1.5", "an integer"]),
    ('[mavlink]\nsystem_id = 300\n', ["mavlink.system_id", "300", "from 1 to 255"]),
    ('[mavlink]\ntarget_component = 256\n', ["mavlink.target_component", "256", "from 0 to 255"]),
    ('[detection]\nlookahed_s = 3\n', ["unknown key", "detection.lookahed_s"]),
    ('[resolution]\nlaw = "magic"\n', ["resolution.law", "magic", "perpendicular"]),
    ('[resolution]\ndg_course = "spiral"\n', ["resolution.dg_course", "spiral", "arc", "straight"]),
    ('[resolution]\nvertical_escape = true\n', ["resolution.vertical_escape", 'vertical = "escape"']),
    ('[resolution]\nvertical = "up"\n', ["resolution.vertical", "up", "mdp"]),
    ('[resolution]\nvertical = "mdp"\nmdp_table = "/nonexistent.npz"\n', ["resolution.mdp_table", "nonexistent"]),
    ('[links]\nautopilot = "carrier-pigeon:1"\n', ["links.autopilot", "unknown scheme"]),
    ('[service]\ntick_hz = 2.0\n', ["service.tick_hz", "from 5 to 200 hertz", "GUIDED setpoint stream"]),
    ('[detection]\nlookahead_s = inf\n', ["detection.lookahead_s", "inf", "positive number up to 600 seconds"]),
    ('[tracking]\ngate_probability = 1.0\n', ["tracking.gate_probability", "below 1"]),
    ('[status]\nqueue_size = 0\n', ["status.queue_size", "from 1 to 100000"]),
    ('[service]\nvehicle_id = "uav/1"\n', ["service.vehicle_id", "Zenoh key chunk"]),
    ('[ingest]\nadsb_sources = ["1-156"]\n', ["ingest.adsb_sources", "1-156", "system:component"]),
    ('[mavlink]\nsigning_key_file = "/nonexistent/key"\n', ["mavlink.signing_key_file", "cannot read"]),
    ('[commander]\ntakeover_from_modes = ["AUTO", "MISSION"]\n', ["takeover_from_modes", "MISSION", "GUIDED"]),
    ('[detection]\nhorizontal_protection_m = -5\n', ["detection.horizontal_protection_m", "positive", "metres"]),
    ('[status]\nconnect = ["garbage"]\n', ["status.connect", "'garbage'", "PROTOCOL/ADDRESS"]),
    ('[status]\nlisten = ["tcp/127.0.0.1"]\n', ["status.listen", "HOST:PORT"]),
    ('detection = 3\n', ["detection", "table"]),
    ('[service\n', ["not valid TOML"]),
])
def test_bad_file_names_key_value_and_unit(tmp_path, text, must_say):
    p = tmp_path / "bad.toml"
    p.write_text(text)
    with pytest.raises(ConfigError) as exc:
        settings.load(p)
    for fragment in must_say:
        assert fragment in str(exc.value)
    assert str(p) in str(exc.value)


def test_missing_file_is_a_clear_error(tmp_path):
    with pytest.raises(ConfigError, match="cannot read config file"):
        settings.load(tmp_path / "nope.toml")


def test_config_is_frozen():
    cfg = config.Config()
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.service.tick_hz = 1.0  # type: ignore[misc]


def test_every_default_key_is_documented_in_default_toml():
    data = tomllib.loads((ROOT / "configs" / "default.toml").read_text())
    for name, cls in typing.get_type_hints(config.Config).items():
        assert set(data[name]) == {f.name for f in dataclasses.fields(cls)}, name


def test_the_config_shown_on_the_bus_keeps_secrets_out():
    cfg = config.replace(config.Config(), mavlink={"signing_key_file": "/etc/daa-service/signing.key"})
    shown = config.to_dict(cfg)
    assert shown["mavlink"]["signing_key_file"] == "<set>" and "signing.key" not in repr(shown)
    assert config.to_dict(config.Config())["mavlink"]["signing_key_file"] == ""


@pytest.mark.parametrize("endpoint, ok", [
    ("tcp/127.0.0.1:7447", True), ("tcp/[::1]:7447", True), ("tls/fleet.example:7448", True),
    ("udp/0.0.0.0:0", True), ("tcp/127.0.0.1:7447?prio=1", True), ("unixsock-stream//tmp/zenoh.sock", True),
    ("serial//dev/ttyUSB0#baudrate=115200", True),
    ("garbage", False), ("tcp/", False), ("/127.0.0.1:7447", False), ("tcp/127.0.0.1", False),
    ("tcp/127.0.0.1:99999", False), ("tcp/:7447", False), ("tcp/127.0.0.1:port", False),
])
def test_a_zenoh_endpoint_is_checked_before_the_bus_would_refuse_it(endpoint, ok):
    """The service used to start with a malformed endpoint and a status bus that never opened (the error only
    in its health report)."""
    assert (config.zenoh_endpoint_problem(endpoint) is None) is ok
