"""The tick's cooperation role: which tracks are equipped peers, the negotiation with each, and what the decider
flies against a committed one. Pure: plain data and ``now``; the intents come in and go out through the caller.

A track is an equipped peer when a fresh intent (heard within ``intent_timeout_s``) carries its ICAO address and
puts it within ``max_disagreement_m`` of where we track it (else the intent is ignored and counted). Once a
peer's alert level reaches the avoid level, the pair negotiates (its plan made from both intents' states, each
aircraft's own GPS; the course held meanwhile); a committed plan gives the decider the velocity of our role and
the velocity the peer will fly (its commanded one, as it tells it, else its role's). Our own
detect-and-avoid overrides the plan — fallback to the non-cooperative resolution — when another intruder is
at the avoid level, when the pair as both fly now (the peer's tracked velocity, not its word) would come within
0.9× the plan's separation in less than ``last_resort_s``, or when the peer says it flies something else.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from .. import geo
from ..config import CooperativeConfig
from ..model import OwnshipState
from .intent import Intent
from .negotiation import ANSWERED, COMMITTED, FALLBACK, IDLE, PROPOSED, Negotiator, Offer
from .sectors import (HOLD, OFFSET, RESOLVE, Party, Plan, Role, collision_angle_deg, horizon_for, plan, required_m,
                      resolve_plan, sector, separation_flown)


NONCOOPERATIVE, NEGOTIATING = "noncooperative", "negotiating"  # an intent's manoeuvre besides the roles
_PLAN_MARGIN = 1.1  # a plan keeps this much more than the separation: the tracks the bands judge it on are noisy


@dataclass(frozen=True, slots=True)
class Heard:
    """A peer's latest intent and when we received it (service clock)."""

    intent: Intent
    received_s: float


@dataclass(frozen=True, slots=True)
class Advice:
    """Against track ``index``, a committed plan: fly ``velocity``; the peer flies ``peer_velocity``."""

    index: int
    velocity: np.ndarray  # (3,) NED
    peer_velocity: np.ndarray  # (3,)
    role: Role
    plan: Plan
    note: str
    separation_m: float  # what the plan keeps (the sum of both protection radii)


@dataclass(frozen=True, slots=True)
class Outcome:
    advice: dict[int, Advice]  # by track index
    offers: tuple[Offer, ...]
    states: dict[int, str]  # by peer ICAO: the negotiation's state
    fallback: frozenset[int]  # peers' track indices resolved non-cooperatively
    pending: frozenset[int] = frozenset()  # track indices still negotiating, with time to (hold course meanwhile)


def _time_inside(rel: np.ndarray, w: np.ndarray, radius_m: float, vertical_m: float) -> float:
    """When the pair at ``rel`` moving at ``w`` (relative, NED) first comes within ``radius_m`` horizontally while
    within ``vertical_m`` vertically now; inf if never (straight lines)."""
    if abs(float(rel[2])) >= vertical_m:
        return math.inf
    p, v = rel[:2], w[:2]
    a, b, c = float(v @ v), 2.0 * float(p @ v), float(p @ p) - radius_m * radius_m
    if c <= 0.0:
        return 0.0
    disc = b * b - 4.0 * a * c
    if a < 1e-12 or disc < 0.0 or b >= 0.0:
        return math.inf
    return (-b - math.sqrt(disc)) / (2.0 * a)


class Cooperation:
    """Every negotiation of one vehicle; ``step`` once a tick after detection."""

    def __init__(self, cfg: CooperativeConfig, own_icao: int) -> None:
        self.cfg = cfg
        self.own_icao = own_icao
        self.negotiators: dict[int, Negotiator] = {}
        self._refs: dict[int, tuple[geo.Anchor, Plan]] = {}  # an offset's course line, from the commit
        self.ignored: dict[str, int] = {}  # intents not used, by reason
        self.last: Outcome = Outcome({}, (), {}, frozenset())

    @property
    def enabled(self) -> bool:
        return self.cfg.enabled and self.own_icao > 0

    def _ignore(self, reason: str) -> None:
        self.ignored[reason] = self.ignored.get(reason, 0) + 1

    def step(self, now: float, ownship: OwnshipState, icaos: tuple[int | None, ...], rel_position_m: np.ndarray,
             track_velocity_mps: np.ndarray, vertical_m: float, levels: np.ndarray, time_to_volume_s: np.ndarray,
             avoid_level: int, avoiding: bool,
             heard: Mapping[int, Heard], separation_m: float, max_speed_mps: float,
             lookahead_s: float, others_free, can_resolve, kinematics: tuple[float, float] = (0.57, 2.4),
             track_aim=None) -> Outcome:
        """``rel_position_m``, ``track_velocity_mps``: the tracks (relative, absolute); ``vertical_m``: the
        volume's half-height; ``separation_m``: our protection radius × 2 (the peer's is in its intent);
        ``others_free(i, v)``: is velocity ``v`` (3,) free of every intruder but track ``i`` (the bands);
        ``can_resolve(rel, v_other, v0, top)``: has an aircraft at velocity ``v0`` (top speed ``top``) a
        conflict-free velocity against one at ``rel`` (relative position) flying ``v_other`` (the bands);
        ``kinematics``: (response s, acceleration m/s²) of the vehicles, for the plans' lag; ``track_aim(i)``: the
        miss our resolution aims for against track ``i`` (its uncertainty included): the separation a plan keeps
        is at least that, as the bands judge it on that track."""
        if not self.enabled:
            return self.last
        anchor = geo.Anchor(ownship.lat_deg, ownship.lon_deg, ownship.alt_msl_m)
        own_v = np.array([ownship.vn_mps, ownship.ve_mps, ownship.vd_mps])
        advice, states, fallback, pending = {}, {}, set(), set()
        engage_level = max(1, avoid_level)  # negotiated at the avoid level (docs/COOPERATIVE.md: measured)
        peers = {}
        for i, icao in enumerate(icaos):
            h = heard.get(icao) if icao else None
            if h is None or now - h.received_s > self.cfg.intent_timeout_s and icao not in self.negotiators:
                continue
            peers[i] = h
        for i, h in peers.items():
            it = h.intent
            fresh = now - h.received_s <= self.cfg.intent_timeout_s
            age = max(0.0, now - h.received_s)
            n, e, d = (float(x) for x in geo.to_ned(anchor, it.lat_deg, it.lon_deg, it.alt_msl_m))
            claimed = np.array([n + it.vn_mps * age, e + it.ve_mps * age, d + it.vd_mps * age])
            if fresh and float(np.linalg.norm(claimed - rel_position_m[i])) > self.cfg.max_disagreement_m:
                self._ignore("position disagrees with our track")
                fresh = False
            neg = self.negotiators.get(it.icao)
            if neg is None:
                neg = self.negotiators[it.icao] = Negotiator(self.own_icao, it.icao, self.cfg.answer_timeout_s)
            engaged = int(levels[i]) >= engage_level or avoiding and neg.state != IDLE
            me = Party(self.own_icao, np.zeros(2), own_v[:2], self.cfg.min_speed_mps, max_speed_mps, *kinematics)
            them = Party(it.icao, claimed[:2], np.array([it.vn_mps, it.ve_mps]), it.min_speed_mps, it.max_speed_mps,
                         *kinematics)  # the peer's lag taken as ours
            need = 0.5 * separation_m + it.protection_radius_m  # seed 002: the sum of both protection radii
            if track_aim is not None:
                need = max(need, track_aim(i))

            def resolvable(x: Party, y: Party) -> bool:
                rel = np.array([*(y.pos_m - x.pos_m), 0.0])
                return can_resolve(rel, np.array([*y.vel_mps, 0.0]), np.array([*x.vel_mps, 0.0]), x.max_speed_mps)

            def acceptable(p: Plan, me=me, them=them, need=need, i=i, resolvable=resolvable) -> str | None:
                mine, theirs = p.role(self.own_icao), p.role(them.icao)
                if mine is None or theirs is None:
                    return "the plan has no role for us"
                if mine.speed_mps > me.max_speed_mps + 0.5 or mine.speed_mps < me.min_speed_mps - 0.5:
                    return f"our role's {mine.speed_mps:.1f} m/s is outside our speed limits"
                if RESOLVE in (mine.kind, theirs.kind):
                    x, y = (me, them) if mine.kind == RESOLVE else (them, me)
                    if not resolvable(x, y):
                        return "in our view the resolving aircraft has no conflict-free velocity"
                else:
                    flown = separation_flown(p, me, them, horizon_for(lookahead_s, 0.0) * 2)
                    if flown < 0.9 * required_m(need, me, them):
                        return f"in our view it keeps only {flown:.0f} m of {need:.0f} m"
                if mine.kind != RESOLVE:
                    v = mine.velocity(0.0, p.intercept_rad)
                    if not others_free(i, np.array([v[0], v[1], 0.0])):
                        return "our role is not free of the other traffic"
                return None

            def make_plan(me=me, them=them, need=need, acceptable=acceptable, resolvable=resolvable) -> Plan | str:
                p = plan(me, them, _PLAN_MARGIN * need, lookahead_s)
                if isinstance(p, Plan) and acceptable(p) is None:
                    return p
                s = sector(collision_angle_deg(me.course_rad, them.course_rad))
                q = resolve_plan(me, them, s, resolvable)
                if isinstance(q, Plan) and acceptable(q) is None:
                    return q
                return f"{p if isinstance(p, str) else acceptable(p)}; {q if isinstance(q, str) else acceptable(q)}"

            offer = next((o for o in it.offers if o.to == self.own_icao), None) if fresh else None
            state = neg.step(now, offer, fresh, engaged, make_plan, acceptable)
            if state == COMMITTED:
                others = np.flatnonzero(levels >= avoid_level)
                if any(j != i for j in others.tolist()):
                    neg.override("another intruder at the avoid level")
                elif (t_in := _time_inside(rel_position_m[i], track_velocity_mps[i] - own_v, 0.9 * need,
                                           vertical_m)) < self.cfg.last_resort_s:
                    neg.override(f"{t_in:.1f} s from {0.9 * need:.0f} m of it as both fly now")
                elif it.manoeuvre == NONCOOPERATIVE and now - neg.committed_s > self.cfg.answer_timeout_s:
                    neg.override("the peer flies its own resolution, not its role")
            states[it.icao] = neg.state
            if neg.state == FALLBACK:
                fallback.add(i)
            elif neg.state in (PROPOSED, ANSWERED) and time_to_volume_s[i] > self.cfg.last_resort_s:
                pending.add(i)
            if neg.state == COMMITTED:
                advice[i] = self._advice(i, neg.plan, ownship, anchor, it, need)
            else:
                self._refs.pop(it.icao, None)
        for icao in [k for k, neg in self.negotiators.items() if neg.state == IDLE and k not in states]:
            del self.negotiators[icao]  # gone from the picture
        offers = tuple(neg.offer for neg in self.negotiators.values() if neg.offer is not None)
        self.last = Outcome(advice, offers, states, frozenset(fallback), frozenset(pending))
        return self.last

    def _advice(self, i: int, p: Plan, ownship: OwnshipState, anchor: geo.Anchor, it: Intent,
                separation_m: float) -> Advice:
        mine, theirs = p.role(self.own_icao), p.role(it.icao)
        cross = 0.0
        if mine.kind == OFFSET:
            ref = self._refs.get(it.icao)
            if ref is None or ref[1] is not p:
                ref = self._refs[it.icao] = (anchor, p)
            n, e, _ = geo.to_ned(ref[0], ownship.lat_deg, ownship.lon_deg, ownship.alt_msl_m)
            cross = -math.sin(mine.course_rad) * float(n) + math.cos(mine.course_rad) * float(e)
        v = mine.velocity(cross, p.intercept_rad, self.cfg.offset_gain_per_s)
        if it.commanded is not None and it.manoeuvre == theirs.kind:
            peer_v = np.array(it.commanded, dtype=float)
        elif theirs.kind == RESOLVE:  # not yet flying it: as it flies now
            peer_v = np.array([it.vn_mps, it.ve_mps, it.vd_mps])
        else:
            pv = theirs.velocity(0.0, p.intercept_rad)
            peer_v = np.array([pv[0], pv[1], 0.0])
        side = "right" if mine.offset_m > 0 else "left"
        what = {HOLD: "hold course", OFFSET: f"offset {side} {abs(mine.offset_m):.0f} m",
                RESOLVE: "resolve, the peer holds"}.get(
            mine.kind, f"{mine.speed_mps:.1f} m/s")
        note = f" (cooperative, sector {p.sector}: {what})"
        return Advice(i, np.array([v[0], v[1], 0.0]), peer_v, mine, p, note, separation_m)
