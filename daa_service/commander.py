"""The commander: the only code that moves the vehicle. A pure state machine of plain data and ``now``.

It turns decisions into commands (mode changes, velocity setpoints, COLLISION reports) that the service sends,
and keeps the rules of taking control:

* take over only an armed vehicle, in an allowed mode, from fresh ownship data; remember the mode taken from;
* stream setpoints only while GUIDED is ours and the ownship is at most ``ownship_max_age_s`` old (on PX4 the
  control mode is OFFBOARD, which is refused unless setpoints already stream: they start with the request);
* anyone else's mode change ends our control at once; stay out until the vehicle is re-armed (configurable);
* hand back to the mode we took over from when the decision says clear (AUTO resumes its mission);
* log every takeover and hand-back with its reason.
"""

from __future__ import annotations

import enum
import logging
from dataclasses import dataclass

from .config import AUTOPILOT_MODES, AutopilotModes, CommanderConfig
from .decision import Decision, none_reported
from .model import Advisory, GuidedTarget, Setpoint, Threat, ThreatLevel, VehicleStatus

log = logging.getLogger(__name__)

class State(enum.Enum):
    MONITORING = "monitoring"
    TAKING_OVER = "taking_over"
    AVOIDING = "avoiding"
    HANDING_BACK = "handing_back"
    LOCKED_OUT = "locked_out"


_TARGET_FRESH_S = 3.0  # a GUIDED target reported longer ago than this is not the flight we interrupt


@dataclass(frozen=True, slots=True)
class SetMode:
    mode: str


@dataclass(frozen=True, slots=True)
class SendSetpoint:
    setpoint: Setpoint


@dataclass(frozen=True, slots=True)
class SendPositionTarget:
    """Resume a GUIDED flight: the position target it was flying to when we took over."""

    target: GuidedTarget


@dataclass(frozen=True, slots=True)
class ReportCollision:
    threat: Threat
    action: str  # MAV_COLLISION_ACTION name without the prefix: "REPORT", "MOVE_PERPENDICULAR", …


Command = SetMode | SendSetpoint | SendPositionTarget | ReportCollision


@dataclass(frozen=True, slots=True)
class ControlEvent:
    """A takeover, hand-back or loss of control, kept for the health summary and the demo's report."""

    t_s: float
    kind: str  # "takeover", "guided_confirmed", "handback", "handback_confirmed", "override", "gave_up", …
    reason: str
    mode: str = ""


@dataclass(frozen=True, slots=True)
class ModeAck:
    t_s: float
    accepted: bool


@dataclass(frozen=True, slots=True)
class _Tick:
    """One step's inputs, as the state handlers see them."""

    now: float
    status: VehicleStatus | None
    ownship_age_s: float
    fresh: bool  # ownship no older than ownship_max_age_s
    decision: Decision | None
    advisory: Advisory | None
    mode_ack: ModeAck | None
    guided_target: GuidedTarget | None


class Commander:
    def __init__(self, cfg: CommanderConfig, collision_action: str = "REPORT",
                 modes: AutopilotModes = AUTOPILOT_MODES["ardupilot"]) -> None:
        self._cfg = cfg
        self.modes = modes
        self._control = modes.control  # GUIDED on ArduPilot, OFFBOARD on PX4
        self._collision_action = collision_action
        self.state = State.MONITORING
        self.origin_mode: str | None = None
        self.origin_target: GuidedTarget | None = None  # a GUIDED flight's position target at take-over
        self._requested_at = 0.0
        self._tries = 0
        self._heartbeat_confirmed = False
        self._saw_disarmed = False
        self._blocked_reason = ""
        self._stale = False
        self._silent_since: float | None = None
        self.events: list[ControlEvent] = []
        self.setpoints_sent = 0
        self.setpoints_withheld_stale = 0
        self._last_report: dict[str, tuple[float, ThreatLevel]] = {}

    # -- helpers --------------------------------------------------------------------------------------------
    @property
    def in_control(self) -> bool:
        return self.state in (State.TAKING_OVER, State.AVOIDING, State.HANDING_BACK)

    @property
    def idle(self) -> bool:
        """Monitoring with nothing pending: a step with no advisory and no threats would change nothing and send
        nothing (fast time skips it)."""
        return self.state is State.MONITORING and not self._last_report and not self._blocked_reason

    def record(self, now: float, kind: str, reason: str, mode: str = "") -> None:
        self.events.append(ControlEvent(now, kind, reason, mode))
        log.warning("%s: %s%s", kind, reason, f" (mode {mode})" if mode else "")

    def _request(self, now: float, mode: str) -> list[Command]:
        self._requested_at = now
        self._tries += 1
        return [SetMode(mode)]

    def _lose_control(self, now: float, status: VehicleStatus) -> None:
        self.record(now, "override", f"mode changed to {status.mode} by someone else; our control ends", status.mode)
        self.origin_mode = None
        # Out until re-armed, or (stay_out_until_rearmed = false) for the rest of this encounter.
        self.state = State.LOCKED_OUT
        self._saw_disarmed = not status.armed

    # -- the step -------------------------------------------------------------------------------------------
    def step(self, now: float, status: VehicleStatus | None, ownship_age_s: float, decision: Decision | None,
             mode_ack: ModeAck | None = None, guided_target: GuidedTarget | None = None) -> list[Command]:
        """Advance one tick. ``mode_ack`` is the latest DO_SET_MODE acknowledgement, if any; ``guided_target``
        the autopilot's latest reported target (a GUIDED flight resumes it when we hand back).

        Each state has its handler; a state entered during the tick is handled in the same tick when it comes
        later in the order (a take-over from GUIDED avoids at once), except that a hand-back is only confirmed
        from the next tick on."""
        tick = _Tick(now, status, ownship_age_s, ownship_age_s <= self._cfg.ownship_max_age_s, decision,
                     decision.advisory if decision is not None else None, mode_ack, guided_target)
        cmds: list[Command] = []
        avoided = False
        for state, handle in ((State.LOCKED_OUT, self._locked_out), (State.MONITORING, self._monitoring),
                              (State.TAKING_OVER, self._taking_over), (State.AVOIDING, self._avoiding),
                              (State.HANDING_BACK, self._handing_back)):
            if self.state is state and not (state is State.HANDING_BACK and avoided):
                cmds += handle(tick)
                avoided = avoided or state is State.AVOIDING
        return cmds + self._reports(now, decision)

    def _locked_out(self, t: _Tick) -> list[Command]:
        status = t.status
        if status is not None and not status.armed:
            self._saw_disarmed = True
        rearmed = self._cfg.stay_out_until_rearmed and self._saw_disarmed and status is not None and status.armed
        encounter_over = not self._cfg.stay_out_until_rearmed and t.advisory is None
        if rearmed or encounter_over:
            self.record(t.now, "unlocked", "re-armed" if rearmed else "encounter over")
            self.state = State.MONITORING
        return []

    def _monitoring(self, t: _Tick) -> list[Command]:
        if t.advisory is None:
            self._blocked_reason = ""
            return []
        if not t.decision.conflict:
            return []  # an encounter we could not take over and that is clearing now is not one to take over
        why_not = self._why_not_take_over(t.status, t.fresh, t.now)
        if why_not:
            if why_not != self._blocked_reason:
                log.warning("conflict but not taking over: %s", why_not)
            self._blocked_reason = why_not
            return []
        status, target = t.status, t.guided_target
        assert status is not None
        self._blocked_reason = ""
        self.origin_mode = status.mode
        self._tries = 0
        self._heartbeat_confirmed = False
        self.record(t.now, "takeover", t.advisory.reason, status.mode)
        fresh_target = target is not None and target.uses_position and t.now - target.t_s <= _TARGET_FRESH_S
        self.origin_target = target if status.mode == self._control and fresh_target else None
        if status.mode == self._control:  # already ours to steer: avoid at once
            self._heartbeat_confirmed = True
            self.state = State.AVOIDING
            return []
        self.state = State.TAKING_OVER
        return self._lead_in(t) + self._request(t.now, self._control)

    def _lead_in(self, t: _Tick) -> list[Command]:
        """PX4 switches to OFFBOARD only with setpoints already streaming: they go out while we ask for it."""
        if not self.modes.setpoints_before_control or t.advisory is None or not t.fresh:
            return []
        self.setpoints_sent += 1
        return [SendSetpoint(t.advisory.setpoint)]

    def _taking_over(self, t: _Tick) -> list[Command]:
        status, ack = t.status, t.mode_ack
        assert status is not None
        acked = ack is not None and ack.t_s >= self._requested_at
        heard = status.t_s >= self._requested_at  # a heartbeat sent after our request: the mode now
        if status.mode == self._control or (acked and ack.accepted):
            self._heartbeat_confirmed = status.mode == self._control
            self.state = State.AVOIDING
            self.record(t.now, "guided", f"{self._control} confirmed" if self._heartbeat_confirmed
                        else f"{self._control} acknowledged")
        elif heard and status.mode != self.origin_mode:
            self._lose_control(t.now, status)
        elif not heard and t.now - status.t_s > self._cfg.heartbeat_timeout_s:
            self._silent(t.now, status)
        elif (acked and not ack.accepted) or t.now - self._requested_at > self._cfg.mode_confirm_timeout_s:
            return self._retry_or_give_up(t)
        elif t.now > self._requested_at:  # (the tick that asked has sent its setpoint with the request)
            return self._lead_in(t)
        return []

    def _retry_or_give_up(self, t: _Tick) -> list[Command]:
        if self._tries >= self._cfg.mode_retries:
            self.record(t.now, "gave_up", f"{self._control} refused or not confirmed after {self._tries} tries")
            self.state = State.LOCKED_OUT
            self._saw_disarmed = False
            return []
        self.state = State.TAKING_OVER
        return self._lead_in(t) + self._request(t.now, self._control)

    def _avoiding(self, t: _Tick) -> list[Command]:
        status = t.status
        assert status is not None
        heard = status.t_s >= self._requested_at
        if status.mode == self._control:
            self._heartbeat_confirmed = True
        elif not heard:
            self._silent(t.now, status)  # only the heartbeat from before our request: the mode is not known yet
        elif not self._heartbeat_confirmed and status.mode == self.origin_mode:
            if t.now - self._requested_at > self._cfg.mode_confirm_timeout_s:
                # Acknowledged, yet the mode never came (PX4 acks OFFBOARD, then refuses it without a setpoint
                # stream): nobody else changed the mode, so not an override — ask again, or give up.
                return self._retry_or_give_up(t)
        elif self._heartbeat_confirmed or status.mode != self.origin_mode:
            self._lose_control(t.now, status)
            return []
        if not status.armed:
            self.record(t.now, "released", "vehicle disarmed")
            self.state = State.MONITORING
            return []
        if t.advisory is None:
            return self._hand_back(t)
        if not t.fresh:
            if not self._stale:
                log.error("ownship %.1f s old: setpoints suspended", t.ownship_age_s)
            self._stale = True
            self.setpoints_withheld_stale += 1
            return []
        if self._stale:
            log.warning("ownship fresh again: setpoints resume")
        self._stale = False
        self.setpoints_sent += 1
        return [SendSetpoint(t.advisory.setpoint)]

    def _hand_back(self, t: _Tick) -> list[Command]:
        return self._give_back(t.now, t.decision.reason if t.decision is not None else "no decision")

    def _give_back(self, now: float, reason: str) -> list[Command]:
        """Back to the mode we took over from; a GUIDED flight gets its position target back instead."""
        if self.origin_mode == self._control:
            # Nothing to switch back to: rejoin the GUIDED flight by giving the autopilot back its target.
            cmds: list[Command] = []
            target = self.origin_target
            if target is not None:
                cmds.append(SendPositionTarget(target))
                reason += f"; resuming the GUIDED target ({target.n_m:.0f}, {target.e_m:.0f}, {target.d_m:.0f}) m NED"
            self.record(now, "handback", reason, self._control)
            self.origin_target = None
            self.state = State.MONITORING
            return cmds
        self._tries = 0
        self.record(now, "handback", reason, self.origin_mode or "")
        self.state = State.HANDING_BACK
        return self._request(now, self.origin_mode or self.modes.hold)

    def _handing_back(self, t: _Tick) -> list[Command]:
        status = t.status
        assert status is not None
        fresh_status = status.t_s >= self._requested_at
        if status.mode == self.origin_mode and fresh_status:
            self.record(t.now, "handback_confirmed", f"{status.mode} confirmed", status.mode)
            self.origin_mode = None
            self.state = State.MONITORING
        elif fresh_status and status.mode not in (self._control, self.origin_mode):
            self.record(t.now, "handback_superseded", f"mode changed to {status.mode} during hand-back", status.mode)
            self.origin_mode = None
            self.state = State.MONITORING
        elif not fresh_status and t.now - status.t_s > self._cfg.heartbeat_timeout_s:
            self._silent(t.now, status)  # keep asking when it is heard again, not give up on a cut link
        elif t.now - self._requested_at > self._cfg.mode_confirm_timeout_s:
            if self._tries >= self._cfg.mode_retries:
                self.record(t.now, "gave_up", f"hand-back to {self.origin_mode} not confirmed")
                self.state = State.LOCKED_OUT
                self._saw_disarmed = False
            else:
                return self._request(t.now, self.origin_mode or self.modes.hold)
        return []

    def adopt(self, now: float, status: VehicleStatus, origin_mode: str, reason: str) -> bool:
        """Resume control a previous run of ours held (its control record says from ``origin_mode``): only of a
        vehicle still in GUIDED. The next ticks avoid or, clear, hand back to ``origin_mode``."""
        if self.state is not State.MONITORING or status.mode != self._control:
            return False
        self.origin_mode, self.origin_target = origin_mode, None
        self._requested_at, self._tries, self._heartbeat_confirmed = status.t_s, 0, True
        self.state = State.AVOIDING
        self.record(now, "resumed", reason, origin_mode)
        return True

    def hand_back_to(self, mode: str) -> None:
        """The coming hand-back goes to ``mode`` instead of the mode taken from (a landing approach ends in the
        autopilot's LAND)."""
        if self.in_control and mode:
            log.info("hand-back will be to %s (taken from %s)", mode, self.origin_mode)
            self.origin_mode = mode
            self.origin_target = None

    def hand_back_now(self, now: float, reason: str) -> list[Command]:
        """Give control back at once, outside the tick (the tick failed, the service stops); the hand-back is
        then confirmed by the next ticks as usual."""
        return self._give_back(now, reason) if self.in_control else []

    def _silent(self, now: float, status: VehicleStatus) -> None:
        """The autopilot has not been heard since our request (a link cut, a reboot): log it once per silence."""
        if now - status.t_s > self._cfg.heartbeat_timeout_s and self._silent_since != status.t_s:
            self._silent_since = status.t_s
            log.error("no autopilot heartbeat for %.1f s: mode unknown, waiting for it (%s)", now - status.t_s,
                      self.state.value)

    def _why_not_take_over(self, status: VehicleStatus | None, fresh: bool, now: float) -> str:
        if status is None:
            return "no heartbeat from the autopilot"
        if now - status.t_s > self._cfg.heartbeat_timeout_s:
            return f"no autopilot heartbeat for {self._cfg.heartbeat_timeout_s:g} s"
        if not status.armed:
            return "vehicle disarmed"
        if status.mode not in self._cfg.takeover_from_modes:
            return f"mode {status.mode} is not one we take over from"
        if not fresh:
            return "ownship data is stale"
        return ""

    def _reports(self, now: float, decision: Decision | None) -> list[Command]:
        """COLLISION messages as ArduPilot sends them: on a change of threat level, and at a steady rate."""
        if decision is None or not self._last_report and none_reported(decision.threats):
            return []  # nothing reported and nothing to report
        out: list[Command] = []
        period = 1.0 / self._cfg.collision_report_hz
        adv = decision.advisory
        avoided = adv.threat.key if adv is not None and adv.threat is not None and self.in_control else None
        seen = set()
        for threat in decision.threats:
            last = self._last_report.get(threat.key)
            if threat.level == ThreatLevel.NONE and last is None:
                continue
            seen.add(threat.key)
            if last is None or last[1] != threat.level or now - last[0] >= period:
                action = self._collision_action if threat.key == avoided else "REPORT"
                out.append(ReportCollision(threat, action))
                self._last_report[threat.key] = (now, threat.level)
            if threat.level == ThreatLevel.NONE and last is not None and last[1] == ThreatLevel.NONE:
                del self._last_report[threat.key]
        for key in [k for k in self._last_report if k not in seen]:
            del self._last_report[key]
        return out
