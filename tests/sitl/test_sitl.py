"""daa-service against the real ArduCopter SITL (issue 20): scripted GA encounters on an AUTO mission, and faults
mid-avoidance, judged from the SITL's own streams on its ground-station port.

One flight with ``configs/arducopter-sitl.toml`` (the shipped default but for the link: tests/test_config.py): a
SITL at ``DAA_SITL_SPEEDUP`` (default 10) with the service as a separate ``daa-service run`` process on the
companion port, flown in a background thread while these tests wait for its results. (One at a time: at 10× the
SITL takes about half a core and the service most of one.)
"""

from __future__ import annotations

import sys
import threading
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))
import encounters as enc  # noqa: E402
import harness as h  # noqa: E402

pytestmark = [pytest.mark.sitl, pytest.mark.timeout(900)]

ROOT = Path(__file__).resolve().parents[2]
CONFIGS = {"arducopter-sitl": (ROOT / "configs" / "arducopter-sitl.toml").read_text()}
PLANS = {"arducopter-sitl": list(enc.ENCOUNTERS) + list(enc.FAULTS)}
# configs/arducopter-sitl.toml is the shipped default but for the link and the vehicle's name (test_config.py
# holds them equal), so this campaign is the default configuration against the real autopilot.
# The ones whose geometry lets a 10 m/s drone keep well clear with room (tests/sitl/bound.py: an escape exists
# until 26–27 s after the intruder appears; taken over at ~8 s, they pass 710–770 m apart against 609.6 m).
# The oblique one sat at the volume's edge (609–622 m) until the early take-over judged the wait for the
# corrective alert (issue 22): 710–732 m in three runs since. The overtaking one has no escape at all (the bound);
# the descending head-on has one, 2 m wide, if taken over by 12.7 s (taken over at ~10 s).
WELL_CLEAR = {"crossing-left", "crossing-right", "oblique"}
SPEEDUP = h.speedup()


class Campaign(threading.Thread):
    """One flight flying its plan in the background; ``result(name)`` waits for that part."""

    def __init__(self, instance: int, config: str, lock) -> None:
        super().__init__(daemon=True, name=f"sitl-{config}")
        self.lock = lock  # one real autopilot at a time (tests/conftest.py)
        self.config = config
        self.instance = instance
        self.results: dict[str, object] = {}
        self.ready = {name: threading.Event() for name in PLANS[config]}
        self.finished = threading.Event()
        self.service_log = ""
        self.service_rc: int | None = None
        self.reboot: dict | None = None
        self.rates: dict[str, float] = {}
        self.unasked: dict[str, int] = {}

    def run(self) -> None:
        error: BaseException | None = None
        try:
            with self.lock(), enc.Flight(h.binary(), self.instance, SPEEDUP, CONFIGS[self.config],
                                         reboot_first=True) as flight:
                self.reboot, self.unasked = flight.reboot, flight.unasked
                for name in PLANS[self.config]:
                    try:
                        self.results[name] = enc.FAULTS[name](flight) if name in enc.FAULTS else flight.fly(name)
                    except h.SitlError as exc:
                        self.results[name] = exc
                    if name == "head-on" and not isinstance(self.results[name], BaseException):
                        # the streams over the AUTO flight before the take-over (in GUIDED ArduCopter sends no
                        # POSITION_TARGET_GLOBAL_INT: there is no waypoint): from 10 s before the intruder appears
                        # (the early take-over comes a second or two after it), within AUTO
                        out = self.results[name]
                        t1 = out.t0_s + (out.first("GUIDED") or 0.0)
                        auto = max((t for t, m in flight.gcs.rec.modes if m == "AUTO" and t <= out.t0_s),
                                   default=out.t0_s)
                        start = max(out.t0_s - 10.0, auto + 1.0)
                        self.rates = {k: flight.tap.rate_hz(k, start, t1) for k in (
                            "GLOBAL_POSITION_INT", "LOCAL_POSITION_NED", "ATTITUDE", "POSITION_TARGET_GLOBAL_INT")}
                    self.ready[name].set()
                self.service_rc = flight.service.stop()
                self.service_log = flight.service.log()
        except BaseException as exc:  # noqa: BLE001 - handed to every test still waiting
            error = exc
        for name, ev in self.ready.items():
            if not ev.is_set():
                self.results[name] = error or h.SitlError("not flown")
                ev.set()
        self.finished.set()

    def result(self, name: str):
        self.ready[name].wait(1200)
        r = self.results.get(name, h.SitlError(f"{name}: no result in time"))
        if isinstance(r, BaseException):
            raise r
        return r


@pytest.fixture(scope="session")
def campaigns(one_autopilot_at_a_time):
    runs = {name: Campaign(i + 1, name, one_autopilot_at_a_time) for i, name in enumerate(CONFIGS)}
    for c in runs.values():
        c.start()
    yield runs
    for c in runs.values():
        c.finished.wait(120)


def _describe(out: h.Outcome) -> str:
    return f"{h.ROW_HEADER}\n{out.row()}"


@pytest.mark.parametrize("config", list(CONFIGS))
@pytest.mark.parametrize("name", list(enc.ENCOUNTERS))
def test_an_encounter_against_the_real_autopilot(campaigns, config, name):
    """No NMAC; one take-over and one hand-back; the mission resumed at the item it was flying; COLLISION reports
    on the ground station's port; no setpoint after the hand-back; well clear where the geometry allows it."""
    out = campaigns[config].result(name)
    why = _describe(out)
    assert not any(a.nmac for a in out.approaches), why
    assert (out.takeovers, out.handbacks) == (1, 1), why
    assert out.final_mode == "AUTO" and out.item_at_end >= out.item_at_start, why
    # flying on to its waypoint (toward it, or closing on it: climbing back to it after a descent), or past it
    # already (a slowed escape may end the leg in the racetrack's turn)
    assert out.item_at_end > out.item_at_start or out.heading_error_at_end_deg < 30.0 or out.closing_mps > 1.0, \
        (why, out.heading_error_at_end_deg, out.closing_mps)
    assert out.collisions > 0, why
    assert out.setpoints_after_handback == 0, why
    # Where well clear is out of reach once the alert comes (a 10 m/s drone against 45–60 m/s traffic), at least
    # a margin beyond the NMAC volume, across or above/below it: flying on unequipped, each passes at 0 m.
    assert min(max(a.min_horizontal_m / h.NMAC_H_M, abs(a.vertical_at_min_m) / h.NMAC_V_M)
               for a in out.approaches) > 1.5, why
    if name in WELL_CLEAR:
        assert not any(a.lowc for a in out.approaches), why


def test_a_link_cut_mid_avoidance_is_survived_and_the_vehicle_handed_back(campaigns):
    """The companion link drops for longer than GUIDED's setpoint timeout: ArduCopter stops and holds in GUIDED;
    the service reconnects, flies on and hands back once clear — one take-over, one hand-back, no NMAC."""
    f = campaigns["arducopter-sitl"].result("link cut")
    why = _describe(f.outcome)
    assert f.tap_connections >= 2, "the service never reconnected"
    assert f.min_speed_in_fault_mps < 1.0, f"the SITL did not stop on GUID_TIMEOUT ({f.min_speed_in_fault_mps})"
    assert not any(a.nmac for a in f.outcome.approaches), why
    assert (f.outcome.takeovers, f.outcome.handbacks) == (1, 1), why
    assert f.outcome.final_mode == "AUTO" and f.outcome.setpoints_after_handback == 0, why


def test_the_pilots_loiter_mid_avoidance_is_never_fought(campaigns):
    """A ground station's LOITER mid-avoidance ends our control: no setpoint and no mode request after it, and
    the pilot's own AUTO later is left alone."""
    f = campaigns["arducopter-sitl"].result("pilot LOITER")
    modes = [m for _, m in f.outcome.modes]
    assert modes == ["GUIDED", "LOITER", "AUTO"], modes
    assert f.setpoints_after_fault == 0 and f.mode_requests_after_fault == 0, (f.setpoints_after_fault,
                                                                               f.mode_requests_after_fault)


def test_an_autopilot_reboot_is_followed_and_the_streams_asked_for_again(campaigns):
    """Before take-off the SITL reboots (MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN) under the running service: it sees
    the autopilot's clock start again and asks for its streams anew (a rebooted ArduPilot streams nothing on
    the companion port); the flight then goes on (every encounter above)."""
    c = campaigns["arducopter-sitl"]
    c.ready[next(iter(c.ready))].wait(1200)
    assert c.reboot is not None, c.results
    assert c.reboot["boot_s_after"] < c.reboot["t_s"] - 10.0, c.reboot  # it did reboot: its clock started again
    assert c.reboot["asked_again"] > 0, c.reboot


def test_the_companion_port_streams_nothing_until_asked_then_at_the_rates_asked(campaigns):
    """What the fake vehicle imitates (``quiet_until_asked``, SET_MESSAGE_INTERVAL honoured), on the real port:
    a client that asked for nothing gets heartbeats only; in AUTO cruise, each stream comes at the rate the
    service asked for (the shipped [mavlink] rates) within 15 %."""
    from daa_service.config import Config

    c = campaigns["arducopter-sitl"]
    c.ready["head-on"].wait(1200)
    # 10 s of SITL time to a client that asked for nothing: heartbeats at 1 Hz, one-off notices at most
    streamed = {k: n for k, n in c.unasked.items() if k not in ("HEARTBEAT", "TIMESYNC") and n > 2}
    assert c.unasked.get("HEARTBEAT", 0) >= 8 and not streamed, c.unasked
    out = c.results["head-on"]
    m = Config().mavlink
    for kind, hz in (("GLOBAL_POSITION_INT", m.position_rate_hz), ("LOCAL_POSITION_NED", m.position_rate_hz),
                     ("ATTITUDE", m.attitude_rate_hz), ("POSITION_TARGET_GLOBAL_INT", m.target_rate_hz)):
        got = c.rates[kind]
        assert abs(got - hz) <= 0.15 * hz, f"{kind}: {got:.2f} Hz, asked {hz:g} Hz ({out.name})"


def test_the_service_ran_clean_and_stopped_on_sigterm(campaigns):
    for name, c in campaigns.items():
        c.finished.wait(1200)
        assert c.service_rc == 0, f"{name}: daa-service exited {c.service_rc}: {c.service_log[-6000:]}"
        assert "Traceback" not in c.service_log, f"{name}: {c.service_log[-3000:]}"
        assert "clock runs at" not in c.service_log, f"{name}: the SITL did not keep the speed-up"
    assert "override: mode changed to LOITER" in campaigns["arducopter-sitl"].service_log
