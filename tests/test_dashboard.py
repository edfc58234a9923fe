"""The dashboard: a live service on Zenoh → the subscriber → a page in headless Chromium (DOM and screenshot)."""

import asyncio
import json
import os
import re
import shutil
import subprocess
import threading
import time
import urllib.request
from pathlib import Path

import numpy as np
import pytest

from daa_service import config as config_mod
from daa_service.config import Config
from daa_service.sim import scenario as sc
from daa_service.sim.encounter import fly
from daa_service.status.dashboard import Dashboard, DashboardState

from conftest import FIXTURES, ROOT
from test_status import free_port

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
if CHROMIUM is None and not os.environ.get("CI"):
    pytest.skip("Debian's chromium is not installed (.ci/run installs it)", allow_module_level=True)


def chromium(*args, tmp):
    assert CHROMIUM, "chromium must be installed for the dashboard test (.ci/run installs it)"
    cmd = [CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
           "--disable-background-networking", "--disable-component-update", "--disable-sync",
           f"--user-data-dir={tmp}", *args]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=90)


def in_thread(coro_factory):
    box = {}

    def run():
        loop = asyncio.new_event_loop()
        box["loop"] = loop
        try:
            box["result"] = loop.run_until_complete(coro_factory())
        except asyncio.CancelledError:
            box["cancelled"] = True  # the test is done with it
        except Exception as exc:  # surfaced by the test
            box["error"] = exc

    t = threading.Thread(target=run, daemon=True)
    t.start()
    return t, box


def get_json(url):
    with urllib.request.urlopen(url, timeout=5) as r:
        return json.loads(r.read())


def test_terminal_view_lists_vehicles_alerts_and_advisories():
    st = DashboardState()
    st.apply("daa/uav7/alive", None, True)
    st.apply("daa/uav7/status", {"mode": "GUIDED", "commander": "avoiding"})
    st.apply("daa/uav7/alerts", {"alerts": [{"key": "icao:1", "reason": "alert level 2: sUAS in 3.0 s"}]})
    st.apply("daa/uav7/advisory", {"advisory": {"law": "perpendicular", "threat": "icao:1"}})
    text = st.terminal_view()
    assert "uav7" in text and "ALIVE" in text and "GUIDED" in text and "icao:1: alert level 2" in text
    assert "advisory perpendicular vs icao:1" in text and "(early)" not in text  # no trigger given: none shown
    st.apply("daa/uav7/advisory", {"advisory": {"law": "dg", "threat": "icao:1", "trigger": "early"}})
    assert "advisory dg vs icao:1 (early)" in st.terminal_view()  # why it took the vehicle


def test_page_shows_a_live_track_and_alert_in_headless_chromium(tmp_path):
    port = free_port()
    # The sUAS alerter keeps its alert up through most of this encounter (the cylinder's clears as soon as the
    # escape starts), so the page has an alert to show whenever it looks.
    cfg = config_mod.replace(Config(), status={"listen": (f"tcp/127.0.0.1:{port}",)}, detection={"alerter": "sUAS"})
    s = sc.load(FIXTURES / "scenarios" / "headon.toml")
    service_thread, service_box = in_thread(lambda: fly(s, cfg, time_scale=2.0, duration_s=70.0))
    dash = Dashboard([f"tcp/127.0.0.1:{port}"], http_port=0, terminal=False)
    dash_thread, dash_box = in_thread(lambda: dash.run(duration_s=60.0))
    try:
        for _ in range(200):
            if dash.bound_port:
                break
            time.sleep(0.05)
        base = f"http://127.0.0.1:{dash.bound_port}/"
        deadline = time.time() + 40
        state, avoided_levels = {}, set()
        while time.time() < deadline:
            state = get_json(base + "state")
            v = state.get("uav1", {})
            tracks = (v.get("tracks") or {}).get("tracks") or []
            avoided_levels |= {t["alert_level"] for t in tracks if t.get("avoided")}
            if v.get("alive") and (v.get("alerts") or {}).get("alerts") and tracks and avoided_levels and \
                    (v.get("bands") or {}).get("direction"):
                break
            time.sleep(0.5)
        assert state["uav1"]["alive"] is True
        avoid_level = state["uav1"]["status"]["avoid_level"]
        # the avoided intruder never shows below the level the service avoids at (it may be more severe)
        assert avoided_levels and min(avoided_levels) >= avoid_level, (avoided_levels, avoid_level)
        dom = chromium("--dump-dom", "--timeout=6000", base, tmp=tmp_path / "profile1").stdout
        assert 'class="vehicle' in dom and 'data-id="uav1"' in dom
        assert 'data-key="icao:A0C001"' in dom and 'class="track lvl' in dom
        assert 'class="alert"' in dom and "closest approach" in dom
        # the control history lists the take-over and why; the protection circle is drawn at the volume's size
        assert '<li data-kind="takeover">' in dom and "predicted inside the sUAS" in dom
        assert 'data-protection-m="609.6"' in dom
        # the direction bands: every heading in exactly one band, the current track's among them
        direction = state["uav1"]["bands"]["direction"]
        spans = [(b["from_deg"], b["to_deg"]) for b in direction["bands"]]
        assert abs(sum(hi - lo for lo, hi in spans) - 360.0) < 0.5 and direction["traffic"] >= 1
        assert direction["region"] in {b["region"] for b in direction["bands"]}
        assert int(re.search(r'data-bands="(\d+)"', dom).group(1)) >= 1
        assert "m above home" in dom and "avoids at level 2" in dom
        for row in re.findall(r'<tr class="track [^"]*avoided"[^>]*>', dom):  # if still avoiding at the snapshot
            assert int(re.search(r'data-level="(\d)"', row).group(1)) >= avoid_level, row
        shot = Path(os.environ.get("DAA_KEEP_SCREENSHOT") or ROOT / "out" / "test-artefacts" / "dashboard.png")
        shot.parent.mkdir(parents=True, exist_ok=True)
        chromium(f"--screenshot={shot}", "--window-size=1280,900", "--timeout=6000", base,
                 tmp=tmp_path / "profile2")
        import matplotlib.image as mpimg

        img = mpimg.imread(shot)[:, :, :3]
        assert img.shape[0] >= 800 and img.shape[1] >= 1200
        # the intruder is drawn in an alert colour (amber/orange/red), not just the grey of "no alert"
        alert_colours = np.array([[0.976, 0.659, 0.145], [0.937, 0.424, 0.0], [0.776, 0.157, 0.157]])
        close = np.min(np.linalg.norm(img[:, :, None, :] - alert_colours[None, None], axis=-1), axis=-1) < 0.08
        assert close.sum() > 50
    finally:
        for box in (service_box, dash_box):
            loop = box.get("loop")
            if loop is not None:
                for task in asyncio.all_tasks(loop):
                    loop.call_soon_threadsafe(task.cancel)
        service_thread.join(20)
        dash_thread.join(20)


def test_each_pairs_negotiation_state_and_roles_show_in_the_terminal_and_on_the_page(tmp_path):
    st = DashboardState()
    intent = json.loads((ROOT / "tests" / "golden" / "intent_v1.json").read_text())
    st.apply("daa/uav1/alive", None, True)
    st.apply("daa/uav1/intent", intent)
    line = "cooperative with C00001: commit · sector A, C00000 computes: C00000 offset left 640 m, C00001 hold"
    assert line in st.terminal_view() and "flying: offset" in st.terminal_view()
    # and the traffic agent's queues, a vehicle's landing stage and its latest clearance (docs/ATC.md)
    st.apply("daa/atc/queues", {"schema": "daa.atc_queues/1", "agent": "tower", "t_s": 1.0, "landing": "uav2",
                                "holding": {"uav1": 0}, "dropped": [], "queue": [["landing", 4.0, ["uav2"]],
                                                                                ["holding", 0.0, ["uav1"]]]})
    st.apply("daa/uav1/landing", {"schema": "daa.landing/1", "vehicle_id": "uav1", "priority": 0,
                                  "stage": "holding"})
    st.apply("daa/uav1/clearance", {"schema": "daa.clearance/1", "seq": 2, "kind": "enter_holding", "avoid": "",
                                    "reason": "uav2 is landing: hold at fix 0"})
    atc = ["traffic agent tower: landing uav2 · holding uav1 at fix 0", "landing: priority 0, stage holding",
           "clearance #2: enter_holding — uav2 is landing: hold at fix 0"]
    assert all(x in st.terminal_view() for x in atc)

    from daa_service.status.dashboard import _http

    async def serve():
        server = await asyncio.start_server(lambda r, w: _http(st, r, w), "127.0.0.1", 0)
        box["port"] = server.sockets[0].getsockname()[1]
        async with server:
            await asyncio.sleep(60)

    box: dict = {}
    thread, loop_box = in_thread(serve)
    try:
        for _ in range(200):
            if "port" in box:
                break
            time.sleep(0.05)
        dom = chromium("--dump-dom", "--timeout=4000", f"http://127.0.0.1:{box['port']}/",
                       tmp=tmp_path / "profile").stdout
        assert f'<div class="negotiation">{line}</div>' in dom
        assert '<div class="negotiation">flying: offset</div>' in dom
        for x in atc:
            assert f'<div class="negotiation">{x}</div>' in dom, x
    finally:
        loop = loop_box.get("loop")
        if loop is not None:
            for task in asyncio.all_tasks(loop):
                loop.call_soon_threadsafe(task.cancel)
        thread.join(10)


def test_an_open_event_stream_is_ended_when_the_dashboard_stops():
    """A page's /events stream waits on its queue for ever: the dashboard ends it when it stops, closing the
    socket, even on a loop its owner closes without cancelling what is left (as a thread's loop is; once it was
    left pending, and its writer closed on a closed loop when the coroutine was collected later)."""
    import socket

    dash = Dashboard([f"tcp/127.0.0.1:{free_port()}"], http_port=0, terminal=False)
    loop = asyncio.new_event_loop()
    done = threading.Event()

    def run() -> None:
        try:
            loop.run_until_complete(dash.run(duration_s=3.0))
        finally:
            done.set()

    thread = threading.Thread(target=run, daemon=True)
    thread.start()
    try:
        deadline = time.time() + 30
        while not dash.bound_port and time.time() < deadline:
            time.sleep(0.05)
        client = socket.create_connection(("127.0.0.1", dash.bound_port), timeout=20)
        client.sendall(b"GET /events HTTP/1.1\r\nHost: x\r\n\r\n")
        assert client.recv(64).startswith(b"HTTP/1.1 200 OK")
        assert done.wait(30), "the dashboard did not stop"
        client.settimeout(5)
        rest = b""
        while chunk := client.recv(4096):  # the server closed it: EOF, not a timeout
            rest += chunk
        assert not [t for t in asyncio.all_tasks(loop) if not t.done()]
    finally:
        thread.join(30)
        loop.close()
