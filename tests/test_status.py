"""The status bus over real Zenoh sessions on loopback: keys, liveliness, the config queryable, a router."""

import asyncio
import json
import socket
import threading
import time

import numpy as np
import pytest

from daa_service import config as config_mod
from daa_service.config import Config
from daa_service.sim import scenario as sc
from daa_service.sim.encounter import fly
from daa_service.status.bus import open_session

from conftest import FIXTURES

TOPICS = ("status", "tracks", "alerts", "advisory", "health")


def free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Collector:
    def __init__(self, session):
        self.samples = []  # (wall time, key, payload)
        self.lock = threading.Lock()
        self.sub = session.declare_subscriber("daa/**", self._on)

    def _on(self, sample):
        with self.lock:
            self.samples.append((time.monotonic(), str(sample.key_expr), json.loads(sample.payload.to_string())))

    def keys(self):
        with self.lock:
            return {k for _, k, _ in self.samples}

    def last(self, key):
        with self.lock:
            return next((p for _, k, p in reversed(self.samples) if k == key), None)


def status_cfg(port, **extra):
    # the payloads are under test: the baseline's simple escape (a level right turn in the head-on) on the cylinder
    return config_mod.replace(Config(), status={"listen": (f"tcp/127.0.0.1:{port}",), "health_hz": 2.0, **extra},
                              detection={"alerter": "cylinder"},
                              resolution={"law": "perpendicular", "vertical": "off"})


def test_service_publishes_every_key_within_a_second_answers_config_and_liveliness_goes_away():
    port = free_port()
    watcher = open_session("peer", connect=[f"tcp/127.0.0.1:{port}"])
    col = Collector(watcher)
    alive_events = []
    live = watcher.liveliness().declare_subscriber("daa/*/alive", lambda s: alive_events.append(str(s.kind)),
                                                   history=True)
    seen = {}

    async def watch(vehicle, service, clock):
        t0 = time.monotonic()
        while time.monotonic() - t0 < 8:
            if {f"daa/uav1/{t}" for t in TOPICS} <= col.keys():
                break
            await asyncio.sleep(0.05)
        first = {}
        for t in TOPICS:
            stamps = [w for w, k, _ in col.samples if k == f"daa/uav1/{t}"]
            first[t] = stamps[0] if stamps else None
        seen["first"] = first
        # every key keeps arriving at least once a second
        await asyncio.sleep(2.0)
        now = time.monotonic()
        seen["recent"] = {t: any(now - w < 1.0 for w, k, _ in col.samples if k == f"daa/uav1/{t}") for t in TOPICS}
        replies = await asyncio.get_running_loop().run_in_executor(
            None, lambda: [r.ok.payload.to_string() for r in watcher.get("daa/uav1/config") if r.ok])
        seen["config"] = json.loads(replies[0]) if replies else None
        alive = await asyncio.get_running_loop().run_in_executor(
            None, lambda: [str(r.ok.key_expr) for r in watcher.liveliness().get("daa/*/alive") if r.ok])
        seen["alive"] = alive

    s = sc.load(FIXTURES / "scenarios" / "headon.toml")
    asyncio.run(fly(s, status_cfg(port), time_scale=1.0, duration_s=6.0, hook=watch))
    time.sleep(1.0)
    try:
        assert all(seen["first"].values()), seen["first"]
        assert all(seen["recent"].values()), seen["recent"]
        st = col.last("daa/uav1/status")
        assert st["schema"] == 1 and st["vehicle_id"] == "uav1" and st["mode"] in ("AUTO", "GUIDED")
        assert st["ownship"]["lat_deg"] == pytest.approx(51.5, abs=0.01)
        tracks = col.last("daa/uav1/tracks")["tracks"]
        assert tracks and tracks[0]["key"] == "icao:A0C001"
        assert seen["config"]["config"]["service"]["vehicle_id"] == "uav1"
        assert seen["config"]["config"]["status"]["listen"] == [f"tcp/127.0.0.1:{port}"]
        assert seen["alive"] == ["daa/uav1/alive"]
        assert alive_events[0].endswith("PUT") and alive_events[-1].endswith("DELETE")  # gone with the service
    finally:
        live.undeclare()
        col.sub.undeclare()
        watcher.close()


def test_alerts_and_advisory_carry_reasons_during_an_encounter():
    port = free_port()
    watcher = open_session("peer", connect=[f"tcp/127.0.0.1:{port}"])
    col = Collector(watcher)
    s = sc.load(FIXTURES / "scenarios" / "headon.toml")
    asyncio.run(fly(s, status_cfg(port), time_scale=4.0, duration_s=24.0))
    try:
        alerts = [p for _, k, p in col.samples if k == "daa/uav1/alerts" and p["alerts"]]
        assert alerts and "closest approach" in alerts[-1]["alerts"][0]["reason"]
        adv = [p for _, k, p in col.samples if k == "daa/uav1/advisory" and p["advisory"]]
        assert adv and adv[-1]["advisory"]["law"] == "perpendicular" and adv[-1]["flying"]
        assert {p["advisory"]["trigger"] for p in adv} == {"corrective"}  # why it took the vehicle: the alert
        assert adv[-1]["advisory"]["setpoint"]["ve_mps"] > 5  # the right turn of the head-on
    finally:
        col.sub.undeclare()
        watcher.close()


def test_a_client_connected_through_a_router_receives_the_same_data():
    router_port, service_port = free_port(), free_port()
    router = open_session("router", listen=[f"tcp/127.0.0.1:{router_port}"])
    client = open_session("client", connect=[f"tcp/127.0.0.1:{router_port}"])
    col = Collector(client)
    cfg = status_cfg(service_port, connect=(f"tcp/127.0.0.1:{router_port}",))
    s = sc.load(FIXTURES / "scenarios" / "headon.toml")
    asyncio.run(fly(s, cfg, time_scale=1.0, duration_s=5.0))
    try:
        assert {f"daa/uav1/{t}" for t in TOPICS} <= col.keys()
    finally:
        col.sub.undeclare()
        client.close()
        router.close()


def test_offering_never_blocks_and_drops_the_oldest_when_full():
    from daa_service.config import StatusConfig
    from daa_service.status.bus import StatusBus

    bus = StatusBus(StatusConfig(queue_size=3), "uav9", {})  # not started: nobody drains the queue
    t0 = time.perf_counter()
    for i in range(5):
        bus.offer("status", {"i": i})
    assert time.perf_counter() - t0 < 0.1
    assert bus.drops == 2 and [json.loads(t)["i"] for _, t in bus._queue] == [2, 3, 4]


def test_payloads_carry_schema_and_turn_non_finite_numbers_into_null():
    from daa_service.status import payloads

    p = payloads.health("uav1", 12.5, 1.7e9, {"ownship_age_s": float("inf"), "nested": [float("nan"), 1]})
    assert p["schema"] == payloads.SCHEMA_VERSION and p["vehicle_id"] == "uav1" and p["t_s"] == 12.5
    assert p["health"] == {"ownship_age_s": None, "nested": [None, 1]}
    json.dumps(p, allow_nan=False)
    assert payloads.key("uav1", "tracks") == "daa/uav1/tracks" and payloads.alive_key("x") == "daa/x/alive"


def test_a_peer_without_listen_endpoints_listens_on_loopback_only():
    """Zenoh's default for a peer is every interface (tcp/[::]:0): the dashboard's peer must not open one."""
    from daa_service.status.bus import zenoh_config

    assert json.loads(zenoh_config("peer", connect=("tcp/127.0.0.1:7447",)).get_json("listen/endpoints")) == \
        ["tcp/127.0.0.1:0"]
    assert json.loads(zenoh_config("peer", listen=("tcp/10.0.0.2:7447",)).get_json("listen/endpoints")) == \
        ["tcp/10.0.0.2:7447"]  # what is configured is kept


def test_the_status_bus_over_tls_on_loopback(tmp_path):
    """A service bus listening on TLS with its certificate; a client trusting the CA hears it."""
    import shutil
    import subprocess

    from daa_service.status.bus import StatusBus, Tls

    if shutil.which("openssl") is None:
        pytest.skip("openssl is needed to make the test certificates")
    run = lambda *a: subprocess.run(["openssl", *a], check=True, capture_output=True, cwd=tmp_path)  # noqa: E731
    run("req", "-x509", "-newkey", "rsa:2048", "-nodes", "-keyout", "ca.key", "-out", "ca.pem", "-days", "1",
        "-subj", "/CN=daa-test-ca")
    run("req", "-newkey", "rsa:2048", "-nodes", "-keyout", "bus.key", "-out", "bus.csr", "-subj", "/CN=localhost")
    (tmp_path / "ext.cnf").write_text("subjectAltName=DNS:localhost,IP:127.0.0.1\n")
    run("x509", "-req", "-in", "bus.csr", "-CA", "ca.pem", "-CAkey", "ca.key", "-CAcreateserial", "-out", "bus.pem",
        "-days", "1", "-extfile", "ext.cnf")
    port = free_port()
    cfg = config_mod.replace(Config(), status={
        "listen": [f"tls/localhost:{port}"], "tls_root_ca_file": str(tmp_path / "ca.pem"),
        "tls_certificate_file": str(tmp_path / "bus.pem"), "tls_private_key_file": str(tmp_path / "bus.key")})
    bus = StatusBus(cfg.status, "uav1", config_mod.to_dict(cfg))
    bus.start()
    got = []
    client = open_session("client", connect=[f"tls/localhost:{port}"], tls=Tls(root_ca_file=str(tmp_path / "ca.pem")))
    try:
        client.declare_subscriber("daa/uav1/status", lambda s: got.append(json.loads(s.payload.to_string())))
        deadline = time.monotonic() + 10
        while not got and time.monotonic() < deadline:
            bus.offer("status", {"schema": 1, "vehicle_id": "uav1"})
            time.sleep(0.1)
        assert got and got[0]["vehicle_id"] == "uav1"
        assert config_mod.to_dict(cfg)["status"]["tls_private_key_file"] == "<set>"
    finally:
        client.close()
        bus.stop()


def test_access_control_keeps_a_spoofed_vehicle_off_the_dashboard(tmp_path):
    """The docs' rules: subscriptions on daa/**, puts only on the fleet's own vehicle. A peer's 'uav9' is dropped."""
    import re

    from daa_service.status.bus import open_session as session_with

    text = (FIXTURES.parent / "docs" / "STATUS.md").read_text()
    rules = re.search(r"```json5\n(.*?)```", text, re.S).group(1)
    (tmp_path / "acl.json5").write_text(rules)
    port = free_port()
    dash = session_with("peer", listen=[f"tcp/127.0.0.1:{port}"], access_control_file=str(tmp_path / "acl.json5"))
    spoofer = open_session("peer", connect=[f"tcp/127.0.0.1:{port}"])
    got = set()
    try:
        dash.declare_subscriber("daa/**", lambda s: got.add(str(s.key_expr)))
        deadline = time.monotonic() + 10
        while "daa/uav1/status" not in got and time.monotonic() < deadline:
            spoofer.put("daa/uav1/status", "{}")
            spoofer.put("daa/uav9/status", "{}")
            time.sleep(0.1)
        assert got == {"daa/uav1/status"}
    finally:
        spoofer.close()
        dash.close()


def test_the_avoided_track_shows_the_avoid_level_even_when_the_cylinder_has_cleared_it():
    """A straight-line detector clears the threat as soon as the escape starts: while the service avoids it, the
    operator still sees it at the avoid level (its detector level kept beside it); the others as detected."""
    from types import SimpleNamespace

    from daa_service.status import payloads

    own = SimpleNamespace(lat_deg=51.5, lon_deg=-0.1, alt_msl_m=100.0)
    view = SimpleNamespace(keys=["icao:1", "icao:2"], icaos=[1, 2], rel_position_m=np.array([[500.0, 0, 0],
                           [-900.0, 100, 0]]), velocity_mps=np.zeros((2, 3)), position_cov=np.zeros((2, 3, 3)),
                           coasting=[False, False])
    body = payloads.tracks("uav1", 1.0, 0.0, own, view, {"icao:1": 0, "icao:2": 0}, avoided="icao:1",
                           avoid_level=1)
    first, second = body["tracks"]
    assert (first["alert_level"], first["detector_level"], first["avoided"]) == (1, 0, True)
    assert (second["alert_level"], second["avoided"]) == (0, False)
    status = payloads.status("uav1", 1.0, 0.0, None, None, "avoiding", "dg", "cylinder", (150.0, 40.0), 1,
                             [SimpleNamespace(t_s=0.5, kind="takeover", reason="predicted inside", mode="AUTO")])
    assert status["protection_m"] == 150.0 and status["avoid_level"] == 1
    assert status["control"] == [{"t_s": 0.5, "kind": "takeover", "reason": "predicted inside", "mode": "AUTO"}]


def test_a_vehicle_the_dashboard_was_not_told_about_is_marked_unknown():
    from daa_service.status.dashboard import DashboardState

    st = DashboardState(allow=("uav1",))
    st.apply("daa/uav1/status", {"mode": "AUTO", "commander": "monitoring"})
    st.apply("daa/uav9/status", {"mode": "AUTO", "commander": "avoiding"})
    assert st.vehicles["uav1"]["known"] and not st.vehicles["uav9"]["known"]
    assert "uav9         gone  UNKNOWN VEHICLE" in st.terminal_view()
    assert DashboardState().vehicles == {} and DashboardState().allow == frozenset()
