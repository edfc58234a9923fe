"""daa-service against the real PX4 SITL (issue 21): scripted GA encounters on an AUTO.MISSION leg, avoided in
OFFBOARD through MAVSDK, judged from PX4's own position and heartbeat streams on its GCS link; a pilot's Hold
mid-avoidance. One flight with ``configs/px4-sitl.toml`` (the shipped default but for the link), PX4 at
``DAA_PX4_SPEEDUP`` (default 5) with the service as a separate ``daa-service run`` process, flown in a background
thread while these tests wait for its results.
"""

from __future__ import annotations

import os
import sys
import threading
import tomllib
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))
import px4_harness as h  # noqa: E402

pytestmark = [pytest.mark.px4, pytest.mark.timeout(900)]

ROOT = Path(__file__).resolve().parents[2]
CONFIG = tomllib.loads((ROOT / "configs" / "px4-sitl.toml").read_text())
SPEEDUP = float(os.environ.get("DAA_PX4_SPEEDUP", "5"))
PLAN = ["head-on", "crossing-left", "pilot hold"]

if h.distribution() is None:
    pytest.skip("no PX4 SITL: set DAA_PX4_SITL to a PX4 SITL build (bin/px4 and etc/), or put one in "
                "shared/px4 beside the project", allow_module_level=True)


def _pilot_hold(flight: h.Flight):
    """The ground station selects Hold (AUTO.LOITER) mid-avoidance; once the intruder is past, the mission."""
    marks = {}

    def during(t_past: float) -> None:
        gcs = flight.gcs
        gcs.wait(lambda: gcs.mode == "OFFBOARD", 90, "the take-over")
        t = gcs.t_s
        gcs.wait(lambda: gcs.t_s >= t + 3.0, 10, "3 s of avoidance")
        marks["fault"] = gcs.t_s
        assert gcs.set_mode("AUTO.LOITER") == 0
        gcs.wait(lambda: gcs.t_s >= t_past, 150, "the intruder to pass")
        assert gcs.set_mode("AUTO.MISSION") == 0
    out = flight.fly("pilot hold", during=during)
    out.extra["t_fault_s"] = marks["fault"]
    return out


def _offboard_without_setpoints(flight: h.Flight) -> dict:
    """Airborne in AUTO.MISSION, the ground station asks for OFFBOARD with no setpoint streaming (the service has
    none to send): what PX4 answers, and the mode a while later."""
    gcs = flight.gcs
    t = gcs.t_s
    result = gcs.set_mode("OFFBOARD")
    gcs.wait(lambda: gcs.t_s >= t + 3.0, 10, "3 s after the request")
    acks = [a[1] for a in gcs.acks if a[0] == 176]
    return {"result": result, "acks": acks, "mode": gcs.mode, "modes": [m for tm, m in gcs.rec.modes if tm >= t]}


class Campaign(threading.Thread):
    def __init__(self, lock) -> None:
        super().__init__(daemon=True, name="px4-sitl")
        self.lock = lock  # one real autopilot at a time (tests/conftest.py)
        self.results: dict[str, object] = {}
        self.ready = {name: threading.Event() for name in PLAN}
        self.finished = threading.Event()
        self.service_log, self.service_rc = "", None
        self.offboard_probe: dict | None = None

    def run(self) -> None:
        error: BaseException | None = None
        try:
            with self.lock(), h.Flight(h.distribution(), 4, SPEEDUP, CONFIG) as flight:
                self.offboard_probe = _offboard_without_setpoints(flight)
                for name in PLAN:
                    try:
                        self.results[name] = _pilot_hold(flight) if name == "pilot hold" else flight.fly(name)
                    except (h.Px4Error, AssertionError) as exc:
                        self.results[name] = exc
                    self.ready[name].set()
            self.service_rc, self.service_log = flight.service_rc, flight.service_log
        except BaseException as exc:  # noqa: BLE001 - handed to every test still waiting
            error = exc
        for name, ev in self.ready.items():
            if not ev.is_set():
                self.results[name] = error or h.Px4Error("not flown")
                ev.set()
        self.finished.set()

    def result(self, name: str):
        self.ready[name].wait(900)
        r = self.results.get(name, h.Px4Error(f"{name}: no result in time"))
        if isinstance(r, BaseException):
            raise r
        return r


@pytest.fixture(scope="module")
def campaign(one_autopilot_at_a_time):
    c = Campaign(one_autopilot_at_a_time)
    c.start()
    yield c
    c.finished.wait(120)


@pytest.mark.parametrize("name", ["head-on", "crossing-left"])
def test_an_encounter_against_real_px4_is_avoided_in_offboard_and_the_mission_resumed(campaign, name):
    out = campaign.result(name)
    why = f"{h.ROW_HEADER}\n{out.row()}\nthe service asked for: {out.mode_requests}"
    assert not any(a.nmac for a in out.approaches), why
    assert [m for _, m in out.modes] == ["OFFBOARD", "AUTO.MISSION"], why  # one take-over, one hand-back
    assert out.mode_requests == ["OFFBOARD", "AUTO.MISSION"], why  # OFFBOARD accepted at the first request
    assert out.final_mode == "AUTO.MISSION" and out.item_at_end >= out.item_at_start, why
    assert out.item_at_end > out.item_at_start or out.heading_error_at_end_deg < 30.0, why  # on to its waypoint
    # a 10 m/s drone against 50 m/s traffic: at least a margin beyond the NMAC volume (flying on, 0 m)
    assert min(max(a.min_horizontal_m / h.NMAC_H_M, abs(a.vertical_at_min_m) / h.NMAC_V_M)
               for a in out.approaches) > 1.5, why


def test_real_px4_refuses_offboard_without_a_setpoint_stream(campaign):
    """The rule the commander's lead-in is for (the encounters above show its OFFBOARD accepted at once)."""
    campaign.ready[PLAN[0]].wait(900)
    probe = campaign.offboard_probe
    assert probe is not None, campaign.results
    assert probe["mode"] == "AUTO.MISSION" and "OFFBOARD" not in probe["modes"], probe
    assert 1 in probe["acks"], probe  # MAV_RESULT_TEMPORARILY_REJECTED (after an ACCEPTED: see test_commander)


def test_a_pilots_hold_mid_avoidance_on_real_px4_is_never_fought(campaign):
    out = campaign.result("pilot hold")
    modes = [m for _, m in out.modes]
    assert modes == ["OFFBOARD", "AUTO.LOITER", "AUTO.MISSION"], modes
    assert out.mode_requests == ["OFFBOARD"], out.mode_requests  # no request after the pilot's, none to resume


def test_the_service_ran_clean_against_px4_and_stopped_on_sigterm(campaign):
    campaign.finished.wait(900)
    log = campaign.service_log
    assert campaign.service_rc == 0, f"daa-service exited {campaign.service_rc}"
    assert "Traceback" not in log, log[-3000:]
    assert "clock runs at" not in log, "PX4 did not keep the speed-up"
    assert "override: mode changed to AUTO.LOITER" in log
