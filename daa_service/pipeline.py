"""One vehicle's decision tick, written once: tracker → detector → decider → commander.

``Pipeline.tick`` is the whole tick as a generator. It yields the pieces of work that batch well across
vehicles — ``TrackStep`` (associate and filter the new reports), ``Predict`` (every track at now, relative to the
ownship), ``Screen`` (could any track alert?) and ``Detect`` (geometry and alert filters) — is resumed with each
one's result, and returns the ``Tick``: the decision and the commands to send. ``Pipeline.step`` does each piece
of work at once, for this one vehicle: that is the service. The fast-time evaluation (``evaluation/batch.py``)
steps thousands of pipelines in lockstep and does each piece of work for all of them in one vectorised call.
Either way, what is decided and commanded comes from this code alone.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Generator
from dataclasses import dataclass, replace

import numpy as np

from . import geo
from .commander import Command, Commander, ModeAck, State
from .config import AUTOPILOT_MODES, Config
from .cooperative.cooperation import NEGOTIATING, NONCOOPERATIVE, Cooperation, Heard
from .cooperative.intent import Intent
from .decision import Decider, Decision, Snapshot, snapshot_from_tracks
from .detection.detector import Assessment, Detector, assess, filtered, make_detector, within_screen
from .resolution.aim import aim_miss_m
from .manoeuvres import Plan, PlanFollower
from .model import (Advisory, GuidedTarget, LocalPosition, OwnshipState, RouteTarget, Setpoint, TrafficReport,
                    VehicleStatus)
from .tracking.dead_reckoning import DeadReckoning
from .tracking.manager import TrackManager, TrackView

log = logging.getLogger(__name__)
_PLAN_GIVE_UP_S = 3.0  # a plan whose local position stays stale this long is given up (GUIDED's own timeout)


@dataclass(frozen=True, slots=True)
class Autopilot:
    """What the commander needs to know of the autopilot this tick."""

    status: VehicleStatus | None
    mode_ack: ModeAck | None = None  # the latest DO_SET_MODE acknowledgement
    guided_target: GuidedTarget | None = None  # the position target a GUIDED flight is flying to
    route_target: RouteTarget | None = None  # the waypoint AUTO flies to (and will resume toward)
    local_position: LocalPosition | None = None  # where the vehicle is in its local frame (GUIDED targets' frame)


@dataclass(frozen=True, slots=True)
class Tick:
    t_s: float
    decision: Decision | None  # None until the ownship is known
    commands: list[Command]
    view: TrackView | None  # the tracks the decision was made on
    intent: Intent | None = None  # what to tell equipped peers (cooperative/), None when not cooperating


# -- the work a tick yields ------------------------------------------------------------------------------------
@dataclass(slots=True)  # a message of the tick's, made tens of thousands of times a second in fast time
class TrackStep:
    """Advance the tracker to ``t_s`` with the new reports; the answer is the keys of tracks deleted."""

    tracker: TrackManager | DeadReckoning
    t_s: float
    reports: list[TrafficReport]
    ownship: OwnshipState | None

    def run(self) -> list[str]:
        return self.tracker.step(self.t_s, self.reports, self.ownship)


@dataclass(slots=True)
class Predict:
    """Every confirmed track at ``t_s`` relative to the ownship (a ``TrackView``)."""

    tracker: TrackManager | DeadReckoning
    t_s: float
    ownship: OwnshipState

    def run(self) -> TrackView:
        return self.tracker.predict_all(self.t_s, self.ownship)


@dataclass(slots=True)
class Screen:
    """Could any of the snapshot's tracks alert? (any within the detector's screen)"""

    detector: Detector
    snapshot: Snapshot

    def run(self) -> bool:
        s = self.snapshot
        return bool(within_screen(self.detector, s.rel_position_m, s.velocity_mps - s.own_velocity_mps).any())


@dataclass(slots=True)
class Detect:
    """The snapshot's assessment at the ownship's velocity (alert filters advanced), and — while avoiding —
    which pairs are clear at the velocity the vehicle will resume: ``(Assessment, clear or None)``."""

    detector: Detector
    snapshot: Snapshot
    resume_velocity: np.ndarray | None
    traffic_on_resume: np.ndarray | None = None  # (N, 3): the traffic's velocities then, where not its own now

    def run(self) -> tuple[Assessment, np.ndarray | None]:
        return detect(self.detector, self.snapshot, self.resume_velocity, self.traffic_on_resume)


Work = TrackStep | Predict | Screen | Detect


def route_offset(ownship: OwnshipState, target: RouteTarget | None) -> np.ndarray | None:
    """The route target relative to the ownship (north, east, down metres), None when there is none."""
    if target is None:
        return None
    alt = target.alt_msl_m if math.isfinite(target.alt_msl_m) else ownship.alt_msl_m  # height unknown: level
    n, e, d = geo.to_ned(geo.Anchor(ownship.lat_deg, ownship.lon_deg, ownship.alt_msl_m), target.lat_deg,
                         target.lon_deg, alt)
    return np.array([float(n), float(e), float(d)])


def detect(detector: Detector, snap: Snapshot, resume_velocity: np.ndarray | None,
           traffic_on_resume: np.ndarray | None = None) -> tuple[Assessment, np.ndarray | None]:
    """``Detect`` for one vehicle: one geometry call over the pairs at the ownship's velocity and, while
    avoiding, at the resume velocity too (as ``evaluation.batch`` does for many vehicles: the call's fixed cost
    is most of it against a few intruders, and a third of the tick's detection against 200)."""
    rel_v = snap.velocity_mps - snap.own_velocity_mps
    if resume_velocity is None:
        return assess(detector, snap.t_s, snap.keys, snap.rel_position_m, rel_v, snap.position_cov,
                      snap.velocity_cov), None
    traffic = snap.velocity_mps if traffic_on_resume is None else traffic_on_resume

    def twice(x):
        return None if x is None else np.concatenate([x, x])

    n = len(snap.keys)
    g = detector.geometry(twice(snap.rel_position_m), np.concatenate([rel_v, traffic - resume_velocity]),
                          twice(snap.position_cov), twice(snap.velocity_cov))  # pure, pair by pair
    own = g.rows(slice(0, n))
    return detector.assessment(own, filtered(detector, snap.keys, own.levels, snap.t_s, own.early)), g.clear[n:]


def decide(decider: Decider, snap: Snapshot) -> Decision:
    """The decision on one snapshot, its detection done at once (benchmarks and tests of the decider)."""
    return decider.step(snap, *detect(decider.detector, snap, decider.resume_velocity))


def make_tracker(cfg: Config) -> TrackManager | DeadReckoning:
    return TrackManager(cfg.tracking) if cfg.tracking.enabled else DeadReckoning(cfg.ingest.traffic_timeout_s)


# -- the pipeline ----------------------------------------------------------------------------------------------
class Pipeline:
    """One vehicle's tracker, detector, decider and commander, and its one tick."""

    def __init__(self, cfg: Config, tracker: TrackManager | DeadReckoning | None = None,
                 detector: Detector | None = None) -> None:
        self.cfg = cfg
        self.tracker = tracker if tracker is not None else make_tracker(cfg)
        self.detector = detector if detector is not None else make_detector(cfg.detection)
        self.decider = Decider(cfg.detection, cfg.resolution, detector=self.detector)
        self.commander = Commander(cfg.commander, self.decider.law.collision_action,
                                   AUTOPILOT_MODES[cfg.links.autopilot_kind])
        self.last: Tick | None = None
        self._picture: tuple[Snapshot, Assessment, np.ndarray | None, OwnshipState] | None = None
        self._engaged_before = False  # a decision to avoid before the last tick
        self.cooperation = Cooperation(cfg.cooperative, cfg.ingest.own_icao)
        self._seq = 0  # our intents' sequence
        self._plan: PlanFollower | None = None  # a planned manoeuvre being flown (fly())
        self.plan_ended: tuple[Plan, str] | None = None  # the last plan and its end: flown, abandoned, stopped

    def step(self, t_s: float, reports: list[TrafficReport], ownship: OwnshipState | None,
             autopilot: Autopilot, heard: dict[int, Heard] | None = None) -> Tick:
        """The tick with its work done at once (the service: one vehicle)."""
        gen = self.tick(t_s, reports, ownship, autopilot, heard)
        answer = None
        try:
            while True:
                answer = gen.send(answer).run()
        except StopIteration as done:
            return done.value

    def tick(self, t_s: float, reports: list[TrafficReport], ownship: OwnshipState | None,
             autopilot: Autopilot, heard: dict[int, Heard] | None = None) -> Generator[Work, object, Tick]:
        """The whole tick; yields its work and is resumed with the answers (see the module's docstring).
        ``heard``: equipped peers' latest intents by ICAO address (cooperative/)."""
        heard = heard if heard and self.cooperation.enabled else {}
        self._engaged_before = self._engaged_before or self.decider.avoiding
        gone = yield TrackStep(self.tracker, t_s, reports, ownship)
        self.detector.forget(gone)
        decision, view = None, None
        if ownship is not None:
            view = yield Predict(self.tracker, t_s, ownship)
            snap = snapshot_from_tracks(view, ownship)
            asked = any(o.to == self.cooperation.own_icao for h in heard.values() for o in h.intent.offers)
            if self.decider.avoiding or asked or len(view.keys) and (yield Screen(self.detector, snap)):
                self.decider.route(self._resume_offset(ownship, autopilot))
                resume = self.decider.resume_velocity
                later = self._peers_on_resume(snap, heard) if resume is not None and heard else None
                assessment, resume_clear = yield Detect(self.detector, snap, resume, later)
                self._picture = (snap, assessment, resume_clear, ownship)
                coop = self._cooperate(snap, assessment, heard) if heard else None
                decision = self.decider.step(snap, assessment, resume_clear, coop)
            else:  # nothing within reach: not assessed (its alert filters wait), and the answer is "clear"
                decision = Decision(t_s, [], None, False, "clear")
                if self.commander.idle and self._plan is None:  # and a clear tick would change nothing
                    self.last = Tick(t_s, decision, [], view, self._intent(t_s, ownship, decision, view))
                    return self.last
        if self._plan is not None and decision is not None:
            decision = self._planned(t_s, decision, ownship, autopilot)
        return self._command(t_s, ownship, autopilot, decision, view)

    # -- planned manoeuvres (manoeuvres/) ---------------------------------------------------------------------
    def fly(self, plan: Plan | None, autopilot: Autopilot) -> None:
        """Fly ``plan`` (points in the autopilot's local frame: north, east, altitude above its origin) from
        where the vehicle is now; detect-and-avoid overrides it whenever it has an advisory of its own."""
        if plan is None:  # stop: the next tick hands back (if nothing else keeps us in control)
            if self._plan is not None:
                log.info("manoeuvre %s stopped", self._plan.plan.kind)
                self.plan_ended = (self._plan.plan, "stopped")
            self._plan = None
            return
        here = autopilot.local_position
        if here is None:
            raise ValueError("no local position from the autopilot: a plan has no frame to be flown in")
        self._plan = PlanFollower(plan, (here.x_m, here.y_m, -here.z_m))
        self.plan_ended = None
        log.info("manoeuvre %s planned: %s (%d legs, rejoin item %d, %+.0f s)", plan.kind, plan.note,
                 len(plan.legs), plan.rejoin_item, plan.delay_s)

    @property
    def flying_plan(self) -> Plan | None:
        return self._plan.plan if self._plan is not None else None

    @property
    def plan_leg(self) -> int | None:
        """The leg of the plan being flown, None without one."""
        return self._plan.leg if self._plan is not None else None

    def tracker_view(self) -> TrackView | None:
        """The tracks of the last tick."""
        return self.last.view if self.last is not None else None

    def remaining_legs(self) -> tuple:
        return self._plan.plan.legs[self._plan.leg:] if self._plan is not None else ()

    def _planned(self, t_s: float, decision: Decision, ownship: OwnshipState | None,
                 autopilot: Autopilot) -> Decision:
        """The plan's leg as this tick's advisory, unless detect-and-avoid has one (it always wins)."""
        if decision.advisory is not None:
            return decision
        here, plan = autopilot.local_position, self._plan.plan
        age = math.inf if here is None or ownship is None else t_s - here.t_s
        if age > _PLAN_GIVE_UP_S:
            reason = f"manoeuvre {plan.kind} abandoned: no local position for {age:.1f} s"
            log.warning("%s", reason)
            self._plan, self.plan_ended = None, (plan, "abandoned")
            return replace(decision, reason=reason)  # detect-and-avoid's own, and the hand-back says why
        if age > self.cfg.commander.ownship_max_age_s:  # a gap: stop and hold, from nothing stale, until it ends
            reason = f"manoeuvre {plan.kind}: local position {age:.1f} s old, holding"
            return Decision(t_s, decision.threats, Advisory(f"manoeuvre:{plan.kind}", Setpoint(0.0, 0.0, 0.0), None,
                                                            reason), True, reason, conflict=True)
        v = self._plan.step((here.x_m, here.y_m, -here.z_m), self.cfg.resolution.climb_speed_mps,
                            self.cfg.resolution.descent_speed_mps, max(0.0, age))
        if v is None:
            log.info("manoeuvre %s flown: %s", plan.kind, f"then {plan.then_mode}" if plan.then_mode
                     else f"back to the route (item {plan.rejoin_item})")
            self._plan, self.plan_ended = None, (plan, "flown")
            self.commander.hand_back_to(plan.then_mode)
            return Decision(t_s, decision.threats, None, False, f"manoeuvre {plan.kind} flown")
        reason = f"manoeuvre {plan.kind}: leg {self._plan.leg + 1} of {len(plan.legs)}"
        c = self._plan.carrot  # a position on the path with the velocity as its feed-forward
        advisory = Advisory(f"manoeuvre:{plan.kind}", Setpoint(v[0], v[1], -v[2], None, (c[0], c[1], -c[2])), None,
                            reason)
        return Decision(t_s, decision.threats, advisory, True, reason, conflict=True)

    def _peers_on_resume(self, snap: Snapshot, heard: dict[int, Heard]) -> np.ndarray | None:
        """The traffic's velocities once we hand back: an equipped peer that is avoiding too resumes its own
        route then (its intent says at what velocity); None when no peer is."""
        out = None
        timeout = self.cfg.cooperative.intent_timeout_s
        for i, icao in enumerate(snap.icaos):
            h = heard.get(icao) if icao else None
            if h is not None and h.intent.resume is not None and snap.t_s - h.received_s <= timeout:
                out = snap.velocity_mps.copy() if out is None else out
                out[i] = h.intent.resume
        return out

    def _cooperate(self, snap: Snapshot, a: Assessment, heard: dict[int, Heard]):
        d = self.decider
        return self.cooperation.step(
            snap.t_s, snap.ownship, snap.icaos, snap.rel_position_m, snap.velocity_mps, self.detector.volume_vertical_m,
            a.levels, a.time_to_volume_s, a.avoid_level,
            d.avoiding, heard, d.separation_m(snap.own_velocity_mps), d.top_speed_mps(snap),
            self.detector.lookahead_s, lambda i, v: d.free_of_others(snap, i, v), d.can_resolve,
            (self.cfg.resolution.response_time_s, self.cfg.resolution.max_accel_mps2),
            lambda i: aim_miss_m(self.cfg.resolution, self.detector.volume_horizontal_m,
                                 float(np.hypot(*snap.own_velocity_mps[:2])), float(a.cpa.time_s[i]),
                                 None if snap.position_cov is None else snap.position_cov[i],
                                 None if snap.velocity_cov is None else snap.velocity_cov[i]))

    def _manoeuvre(self, used, decision: Decision, view: TrackView | None) -> str:
        """What the intent says we fly while avoiding: our role, holding while we negotiate, or our own
        resolution."""
        if used is not None:
            return used.role.kind
        threat = decision.advisory.threat
        if threat is None:  # a planned manoeuvre: no negotiation over it
            return NONCOOPERATIVE
        pending, top = self.cooperation.last.pending, threat.key
        if pending and view is not None and top in view.keys and view.keys.index(top) in pending:
            return NEGOTIATING
        return NONCOOPERATIVE

    def _intent(self, t_s: float, ownship: OwnshipState | None, decision: Decision | None,
                view: TrackView | None) -> Intent | None:
        """What we tell equipped peers this tick: where we are and go, and our side of each negotiation."""
        if ownship is None or not self.cooperation.enabled:
            return None
        self._seq += 1
        avoiding = decision is not None and decision.avoiding and decision.advisory is not None
        used = self.decider.advice_used if avoiding else None
        sp = decision.advisory.setpoint if avoiding else None
        own_v = np.array([ownship.vn_mps, ownship.ve_mps, ownship.vd_mps])
        return Intent(self.cfg.service.vehicle_id, self.cooperation.own_icao, self._seq, t_s, ownship.lat_deg,
                      ownship.lon_deg, ownship.alt_msl_m, ownship.vn_mps, ownship.ve_mps, ownship.vd_mps,
                      0.5 * self.decider.separation_m(own_v), self.cfg.cooperative.min_speed_mps,
                      max(self.cfg.resolution.max_speed_mps, float(np.hypot(own_v[0], own_v[1]))),
                      None if sp is None else (sp.vn_mps, sp.ve_mps, sp.vd_mps),
                      None if not avoiding or self.decider.resume_velocity is None
                      else tuple(float(x) for x in self.decider.resume_velocity),
                      self._manoeuvre(used, decision, view) if avoiding else "",
                      self.cooperation.last.offers)

    def _resume_offset(self, ownship: OwnshipState, autopilot: Autopilot) -> np.ndarray | None:
        """Where the vehicle goes when handed back, relative to it (NED m): AUTO's waypoint, or the position
        target of the GUIDED flight we took over (the commander sends it back); None when unknown."""
        mode = self.commander.origin_mode or (autopilot.status.mode if autopilot.status else None)
        if mode == self.commander.modes.mission:
            return route_offset(ownship, autopilot.route_target)
        if mode == "GUIDED":  # ArduPilot's: a GUIDED flight we took over resumes its position target
            target = self.commander.origin_target if self.commander.origin_mode else autopilot.guided_target
            here = autopilot.local_position
            if target is not None and target.uses_position and here is not None:
                return np.array([target.n_m - here.x_m, target.e_m - here.y_m, target.d_m - here.z_m])
        return None

    def _command(self, t_s: float, ownship: OwnshipState | None, autopilot: Autopilot, decision: Decision | None,
                 view: TrackView | None) -> Tick:
        age = math.inf if ownship is None else t_s - ownship.t_s
        was_in_control = self.commander.in_control
        commands = self.commander.step(t_s, autopilot.status, age, decision, autopilot.mode_ack,
                                       autopilot.guided_target)
        if was_in_control and self.commander.state is State.LOCKED_OUT:
            self.decider.reset()  # the encounter is no longer ours to judge from the take-over velocity
        self.last = Tick(t_s, decision, commands, view, self._intent(t_s, ownship, decision, view))
        return self.last

    def fork(self, cfg: Config, tracker: TrackManager | DeadReckoning, detector: Detector,
             autopilot: Autopilot) -> tuple[Pipeline, Tick]:
        """The same vehicle flying ``cfg`` (another law) instead, at a tick whose decision was this pipeline's
        first to avoid: ``tracker`` and ``detector`` are copies of this one's perception; the decider and
        commander are new — as this pipeline's were until this tick — and decide this tick again from the same
        snapshot and assessment. (The evaluation flies every law's common past once and forks here.)"""
        if self._engaged_before or self._picture is None or self.last is None:
            raise RuntimeError("fork: only at the first tick that decided to avoid")
        other = Pipeline(cfg, tracker, detector)
        snap, assessment, resume_clear, ownship = self._picture
        decision = other.decider.step(snap, assessment, resume_clear)
        return other, other._command(snap.t_s, ownship, autopilot, decision, self.last.view)
