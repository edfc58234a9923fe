"""The commander's rules of control, as a pure state machine."""

import numpy as np
import pytest

from daa_service.commander import (Commander, ModeAck, ReportCollision, SendPositionTarget, SendSetpoint, SetMode,
                                   State)
from daa_service.config import CommanderConfig
from daa_service.decision import Decision
from daa_service.model import Advisory, GuidedTarget, Setpoint, Threat, ThreatLevel, VehicleStatus

THREAT = Threat("icao:ABC123", 0xABC123, ThreatLevel.HIGH, 500.0, 20.0, 10.0, 0.0)
ADVISE = Decision(0.0, [THREAT], Advisory("perpendicular", Setpoint(0.0, 6.0, 0.0, 1.57), THREAT, "conflict"),
                  True, "conflict", conflict=True)
CLEAR = Decision(0.0, [Threat("icao:ABC123", 0xABC123, ThreatLevel.NONE, 900.0, 0.0, 800.0, 0.0)], None, False,
                 "clear of conflict for 3 s")


def status(t, mode="AUTO", armed=True):
    return VehicleStatus(t, 1, mode, 0, armed, 3, 2)


def kinds(cmds, kind):
    return [c for c in cmds if isinstance(c, kind)]


@pytest.fixture
def cmd():
    return Commander(CommanderConfig(), collision_action="MOVE_PERPENDICULAR")


def take_over(cmd, t=1.0):
    out = cmd.step(t, status(t - 0.5), 0.1, ADVISE)
    assert kinds(out, SetMode) == [SetMode("GUIDED")]
    out = cmd.step(t + 0.1, status(t + 0.05, "GUIDED"), 0.1, ADVISE)
    assert cmd.state is State.AVOIDING
    return out


def test_no_conflict_no_commands(cmd):
    assert kinds(cmd.step(1.0, status(0.9), 0.1, CLEAR), SetMode) == []
    assert cmd.state is State.MONITORING


def test_takeover_confirm_stream_and_hand_back_to_origin(cmd):
    out = take_over(cmd)
    assert kinds(out, SendSetpoint) == [SendSetpoint(ADVISE.advisory.setpoint)]
    for i in range(10):
        assert len(kinds(cmd.step(1.2 + i * 0.1, status(1.2, "GUIDED"), 0.1, ADVISE), SendSetpoint)) == 1
    out = cmd.step(3.0, status(2.9, "GUIDED"), 0.1, CLEAR)
    assert kinds(out, SetMode) == [SetMode("AUTO")] and kinds(out, SendSetpoint) == []
    assert cmd.state is State.HANDING_BACK
    cmd.step(3.5, status(3.4, "AUTO"), 0.1, CLEAR)
    assert cmd.state is State.MONITORING
    assert [e.kind for e in cmd.events] == ["takeover", "guided", "handback", "handback_confirmed"]
    assert cmd.events[0].mode == "AUTO" and "conflict" in cmd.events[0].reason


def test_acknowledged_mode_change_starts_setpoints_before_the_heartbeat(cmd):
    cmd.step(1.0, status(0.5), 0.1, ADVISE)
    out = cmd.step(1.1, status(0.5), 0.1, ADVISE, ModeAck(1.05, True))
    assert cmd.state is State.AVOIDING and kinds(out, SendSetpoint)
    cmd.step(1.2, status(0.5), 0.1, ADVISE, ModeAck(1.05, True))  # old heartbeat still says AUTO: tolerated
    assert cmd.state is State.AVOIDING
    cmd.step(1.6, status(1.5, "GUIDED"), 0.1, ADVISE)
    cmd.step(1.7, status(1.65, "AUTO"), 0.1, ADVISE)  # after GUIDED was confirmed, AUTO is someone else's doing
    assert cmd.state is State.LOCKED_OUT


def test_stale_ownship_means_no_setpoints_and_no_takeover(cmd):
    assert cmd.step(1.0, status(0.9), 1.5, ADVISE) == [ReportCollision(THREAT, "REPORT")]
    assert cmd.state is State.MONITORING
    take_over(cmd, 2.0)
    assert kinds(cmd.step(2.5, status(2.4, "GUIDED"), 1.01, ADVISE), SendSetpoint) == []
    assert cmd.setpoints_withheld_stale == 1
    assert kinds(cmd.step(2.6, status(2.4, "GUIDED"), 0.2, ADVISE), SendSetpoint)  # fresh again


def test_pilot_mode_change_ends_control_until_rearmed(cmd):
    take_over(cmd)
    out = cmd.step(2.0, status(1.9, "LOITER"), 0.1, ADVISE)
    assert kinds(out, SendSetpoint) == [] and kinds(out, SetMode) == []
    assert cmd.state is State.LOCKED_OUT and cmd.events[-1].kind == "override"
    for t in (2.5, 3.0):
        assert kinds(cmd.step(t, status(t, "LOITER"), 0.1, ADVISE), SetMode) == []
    cmd.step(4.0, status(4.0, "LOITER", armed=False), 0.1, CLEAR)
    assert cmd.state is State.LOCKED_OUT
    cmd.step(5.0, status(5.0, "LOITER", armed=True), 0.1, CLEAR)
    assert cmd.state is State.MONITORING


def test_without_stay_out_control_returns_after_the_encounter():
    cmd = Commander(CommanderConfig(stay_out_until_rearmed=False))
    take_over(cmd)
    cmd.step(2.0, status(1.9, "LOITER"), 0.1, ADVISE)
    assert cmd.state is State.LOCKED_OUT
    cmd.step(2.5, status(2.4, "LOITER"), 0.1, ADVISE)
    assert cmd.state is State.LOCKED_OUT
    cmd.step(3.0, status(2.9, "LOITER"), 0.1, CLEAR)
    assert cmd.state is State.MONITORING


def test_mode_change_during_takeover_is_the_pilots(cmd):
    cmd.step(1.0, status(0.9), 0.1, ADVISE)
    cmd.step(1.3, status(1.2, "RTL"), 0.1, ADVISE)
    assert cmd.state is State.LOCKED_OUT


def test_refused_takeover_is_retried_then_abandoned(cmd):
    cmd.step(0.0, status(0.0), 0.1, ADVISE)
    sent = 1
    t = 0.0
    while cmd.state is State.TAKING_OVER and t < 20:
        t += 0.5
        sent += len(kinds(cmd.step(t, status(t), 0.1, ADVISE), SetMode))
    assert sent == CommanderConfig().mode_retries
    assert cmd.state is State.LOCKED_OUT and cmd.events[-1].kind == "gave_up"


def test_takes_over_only_armed_vehicles_in_allowed_modes(cmd):
    cmd.step(1.0, status(0.9, armed=False), 0.1, ADVISE)
    cmd.step(1.1, status(1.0, "LAND"), 0.1, ADVISE)
    cmd.step(1.2, None, 0.1, ADVISE)
    assert cmd.state is State.MONITORING and cmd.events == []


def test_takeover_from_guided_needs_no_mode_change_and_hands_back_by_stopping(cmd):
    out = cmd.step(1.0, status(0.9, "GUIDED"), 0.1, ADVISE)
    assert kinds(out, SetMode) == [] and kinds(out, SendSetpoint)
    out = cmd.step(2.0, status(1.9, "GUIDED"), 0.1, CLEAR)
    assert kinds(out, SetMode) == [] and cmd.state is State.MONITORING


def test_collision_reports_on_level_change_and_at_a_steady_rate(cmd):
    first = kinds(cmd.step(1.0, status(0.9), 0.1, ADVISE), ReportCollision)
    assert first and first[0].threat.level == ThreatLevel.HIGH
    assert kinds(cmd.step(1.5, status(1.4, "GUIDED"), 0.1, ADVISE), ReportCollision) == []
    again = kinds(cmd.step(2.05, status(2.0, "GUIDED"), 0.1, ADVISE), ReportCollision)
    assert again and again[0].action == "MOVE_PERPENDICULAR"
    cleared = kinds(cmd.step(2.2, status(2.1, "GUIDED"), 0.1, CLEAR), ReportCollision)
    assert cleared and cleared[0].threat.level == ThreatLevel.NONE


@pytest.mark.parametrize("target, resumed", [
    (GuidedTarget(0.8, 700.0, 0.0, -30.0, True), True),  # the flight's position target, fresh
    (GuidedTarget(0.8, 0.0, 0.0, 0.0, False), False),  # a velocity target: nothing to go back to
    (GuidedTarget(-5.0, 700.0, 0.0, -30.0, True), False),  # too old to be the flight we interrupted
    (None, False),
])
def test_hand_back_in_guided_resumes_the_flights_target(cmd, target, resumed):
    cmd.step(1.0, status(0.9, "GUIDED"), 0.1, ADVISE, guided_target=target)
    assert cmd.state is State.AVOIDING
    # while we avoid, the autopilot reports our own velocity targets: they must not replace the flight's
    ours = GuidedTarget(1.5, 0.0, 0.0, 0.0, False)
    cmd.step(1.6, status(1.5, "GUIDED"), 0.1, ADVISE, guided_target=ours)
    out = cmd.step(2.0, status(1.9, "GUIDED"), 0.1, CLEAR, guided_target=ours)
    assert cmd.state is State.MONITORING and kinds(out, SetMode) == []
    assert kinds(out, SendPositionTarget) == ([SendPositionTarget(target)] if resumed else [])
    assert ("resuming the GUIDED target" in cmd.events[-1].reason) is resumed


def test_idle_means_a_clear_step_would_change_and_send_nothing(cmd):
    """Fast time skips an idle commander's clear steps: idle must hold only when such a step is a no-op."""
    empty = Decision(0.0, [], None, False, "clear")
    assert cmd.idle and cmd.step(1.0, status(0.9), 0.1, empty) == []
    take_over(cmd, 2.0)
    assert not cmd.idle  # in control
    low = Threat("icao:ABC123", 0xABC123, ThreatLevel.LOW, 900.0, 30.0, 800.0, 0.0)
    watcher = Commander(CommanderConfig())
    watcher.step(5.0, status(4.9), 0.1, Decision(5.0, [low], None, False, "clear"))
    assert not watcher.idle  # a reported threat: the next clear step forgets it
    assert kinds(watcher.step(5.5, status(5.4), 0.1, empty), ReportCollision) == [] and watcher.idle
    blocked = Commander(CommanderConfig())
    blocked.step(6.0, status(5.9, "LAND"), 0.1, ADVISE)  # conflict, but not a mode we take over from
    assert not blocked.idle  # the next clear step clears the reason it logged


def test_takes_over_only_for_a_conflict_in_this_tick(cmd):
    """Blocked in STABILIZE during a conflict, the pilot selects AUTO as it clears: no take-over for an encounter
    that is only holding clear (the decision still advises, but nothing is at the avoid level now)."""
    assert kinds(cmd.step(1.0, status(0.9, "STABILIZE"), 0.1, ADVISE), SetMode) == []
    holding = Decision(2.0, [THREAT], ADVISE.advisory, True, "clear, holding", conflict=False)
    assert kinds(cmd.step(2.0, status(1.9, "AUTO"), 0.1, holding), SetMode) == [] and cmd.state is State.MONITORING
    assert kinds(cmd.step(3.0, status(2.9, "AUTO"), 0.1, ADVISE), SetMode) == [SetMode("GUIDED")]


def test_a_link_cut_after_the_guided_request_is_not_the_pilots_override(cmd):
    """The ACK for GUIDED arrives, then the link drops for 5 s before any new heartbeat: the last heartbeat (from
    before our request) still says AUTO. That is no override; once heard again in GUIDED, the avoidance goes on."""
    assert kinds(cmd.step(1.0, status(0.9), 0.1, ADVISE), SetMode) == [SetMode("GUIDED")]
    cmd.step(1.1, status(0.9), 0.1, ADVISE, ModeAck(1.05, True))
    assert cmd.state is State.AVOIDING
    for t in np.arange(1.2, 6.2, 0.1):  # silence: ownship fresh (say, another link), heartbeat from t = 0.9
        cmd.step(float(t), status(0.9), 0.1, ADVISE, ModeAck(1.05, True))
    assert cmd.state is State.AVOIDING and "override" not in [e.kind for e in cmd.events]
    assert kinds(cmd.step(6.3, status(6.25, "GUIDED"), 0.1, ADVISE), SendSetpoint)  # heard again: still ours
    # A fresh heartbeat in another mode is the pilot's: control ends.
    cmd.step(7.0, status(6.9, "LOITER"), 0.1, ADVISE)
    assert cmd.state is State.LOCKED_OUT


def test_no_take_over_while_the_autopilot_is_silent(cmd):
    assert cmd.step(10.0, status(6.5), 0.1, ADVISE) == [ReportCollision(THREAT, "REPORT")]  # 3.5 s of silence
    assert cmd.state is State.MONITORING
    assert kinds(cmd.step(10.1, status(10.05), 0.1, ADVISE), SetMode) == [SetMode("GUIDED")]  # heard again


def test_px4_setpoints_lead_the_offboard_request_and_keep_streaming_until_it_is_confirmed():
    from daa_service.config import AUTOPILOT_MODES

    px4 = Commander(CommanderConfig(takeover_from_modes=("AUTO.MISSION",)), modes=AUTOPILOT_MODES["px4"])
    out = px4.step(1.0, status(0.5, "AUTO.MISSION"), 0.1, ADVISE)
    assert [type(c) for c in out if not isinstance(c, ReportCollision)] == [SendSetpoint, SetMode]
    assert kinds(out, SetMode) == [SetMode("OFFBOARD")]
    refused = px4.step(1.1, status(0.5, "AUTO.MISSION"), 0.1, ADVISE, ModeAck(1.05, accepted=False))
    assert kinds(refused, SendSetpoint) and kinds(refused, SetMode) == [SetMode("OFFBOARD")]  # streams, retries
    waiting = px4.step(1.2, status(0.5, "AUTO.MISSION"), 0.1, ADVISE)
    assert kinds(waiting, SendSetpoint) and not kinds(waiting, SetMode)
    assert kinds(px4.step(1.3, status(1.2, "AUTO.MISSION"), 2.0, ADVISE), SendSetpoint) == []  # never stale
    px4.step(1.4, status(1.35, "OFFBOARD"), 0.1, ADVISE)
    assert px4.state is State.AVOIDING
    out = px4.step(2.0, status(1.9, "OFFBOARD"), 0.1, CLEAR)
    assert kinds(out, SetMode) == [SetMode("AUTO.MISSION")]
    # ArduPilot's GUIDED takes no lead-in: setpoints wait for the mode
    ardu = Commander(CommanderConfig())
    assert kinds(ardu.step(1.0, status(0.5), 0.1, ADVISE), SendSetpoint) == []


def test_a_mode_acknowledged_but_never_entered_is_asked_again_not_taken_for_an_override():
    """PX4 SITL, measured: DO_SET_MODE OFFBOARD without a setpoint stream is acknowledged ACCEPTED, then
    TEMPORARILY_REJECTED, and the heartbeats keep AUTO.MISSION. Whichever ack the tick saw, the commander asks
    again (streaming) rather than calling it a pilot's override."""
    from daa_service.config import AUTOPILOT_MODES

    px4 = Commander(CommanderConfig(takeover_from_modes=("AUTO.MISSION",)), modes=AUTOPILOT_MODES["px4"])
    px4.step(1.0, status(0.5, "AUTO.MISSION"), 0.1, ADVISE)
    px4.step(1.1, status(0.5, "AUTO.MISSION"), 0.1, ADVISE, ModeAck(1.05, accepted=True))
    assert px4.state is State.AVOIDING
    out = px4.step(2.0, status(1.9, "AUTO.MISSION"), 0.1, ADVISE)  # heard after the request: still the mission
    assert kinds(out, SetMode) == [] and px4.state is State.AVOIDING
    out = px4.step(3.2, status(3.1, "AUTO.MISSION"), 0.1, ADVISE)  # past mode_confirm_timeout_s
    assert kinds(out, SetMode) == [SetMode("OFFBOARD")] and kinds(out, SendSetpoint)
    assert px4.state is State.TAKING_OVER and "override" not in [e.kind for e in px4.events]
    px4.step(3.4, status(3.35, "OFFBOARD"), 0.1, ADVISE)
    assert px4.state is State.AVOIDING
    # once the mode was ours, the mission mode coming back is someone else's doing
    px4.step(3.6, status(3.55, "AUTO.MISSION"), 0.1, ADVISE)
    assert px4.state is State.LOCKED_OUT and px4.events[-1].kind == "override"
