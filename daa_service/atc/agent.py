"""Seed 002's ground traffic agent: it keeps the fleet's queues (queues.py) from what each vehicle publishes
(``daa.landing/1``: its request, stage and state), and each second serves the merged queue from the top:

* a collision threat at level 2 (within the scaled 1 mi and 500 ft) gets one aircraft an "avoid": climb or
  descend away from the other; at level 3 and closer, a turn (right). The aircraft told is the one with the
  lower landing priority, never the one landing;
* landing: one aircraft lands at a time; the highest-priority request is cleared to land when nobody is landing
  or the one landing has reached stage 3 (lined up on final); every other request is told to hold, each at its
  own holding fix;
* a vehicle silent for ``timeout_s`` is dropped from every queue, and the rest proceed.

Clearances carry a sequence number per vehicle and a validity; one not acknowledged is sent again every
``resend_s`` while valid. Pure: plain data and ``now`` in, clearances out; the Zenoh side is
status/traffic_agent.py.
"""

from __future__ import annotations

import itertools
import logging
import math
from dataclasses import dataclass, field

from .. import geo
from .clearance import Ack, Clearance, LandingStatus
from .landing import HOLD_SLOTS
from .queues import TURN_LEVEL, VERTICAL_LEVEL, CollisionThreat, Queues, threat_level

log = logging.getLogger(__name__)
REFUSED_HOLD_S = 10.0  # a vehicle that refused to land is not asked again before this
_PROCEDURAL = frozenset({"holding", "0", "1", "2", "3", "4"})
ALERT_FRESH_S = 3.0  # a vehicle's alert counts this long (alerts are published at 2 Hz)


@dataclass(slots=True)
class _Sent:
    clearance: Clearance
    sent_s: float
    acked: bool | None = None  # None: no answer yet; True accepted; False refused
    answer: str = ""


@dataclass(slots=True)
class _Vehicle:
    status: LandingStatus
    heard_s: float


@dataclass(slots=True)
class AgentState:
    """What the dashboard shows: the merged queue, who is landing, who holds where, the clearances."""

    queue: list = field(default_factory=list)
    landing: str | None = None
    holding: dict[str, int] = field(default_factory=dict)
    dropped: list[str] = field(default_factory=list)


class Agent:
    def __init__(self, name: str = "atc", timeout_s: float = 5.0, valid_s: float = 30.0, resend_s: float = 2.0,
                 avoid_every_s: float = 15.0) -> None:
        self.name = name
        self.timeout_s, self.valid_s, self.resend_s, self.avoid_every_s = timeout_s, valid_s, resend_s, avoid_every_s
        self.queues = Queues()
        self.fleet: dict[str, _Vehicle] = {}
        self.sent: dict[str, _Sent] = {}  # the newest clearance to each vehicle
        self.history: list[Clearance] = []
        self.landing: str | None = None  # the latest cleared to land, until the next is
        self.cleared: set[str] = set()  # cleared to land and not landed (nor refused, nor dropped)
        self.landed: list[str] = []
        self.slots: dict[str, int] = {}
        self.dropped: list[str] = []
        self.refused: list[Ack] = []
        self.asked: dict[str, float] = {}  # when each vehicle first asked to land (kept after it has)
        self._seq: dict[str, itertools.count] = {}
        self._last_avoid: dict[str, float] = {}
        self._refused_until: dict[str, float] = {}
        self._leaving: list[str] = []  # withdrawn while holding: to be told to leave
        self._icao_of: dict[int, str] = {}
        self._alerts: dict[tuple[str, int], tuple[int, float]] = {}  # (alerting vehicle, track ICAO): level, when
        self._now = 0.0

    # -- input ------------------------------------------------------------------------------------------------
    def heard(self, status: LandingStatus, now: float) -> None:
        if status.vehicle_id in self.dropped:
            self.dropped.remove(status.vehicle_id)  # back after a silence: a new start
        self.fleet[status.vehicle_id] = _Vehicle(status, now)

    def seen(self, vehicle_id: str, lat_deg: float, lon_deg: float, alt_msl_m: float, vn_mps: float, ve_mps: float,
             vd_mps: float, now: float, armed: bool = True) -> None:
        """A vehicle's position from its status (``daa/*/status``): every vehicle of the fleet in the air is in
        the collision watch, whether it asks to land or not. One that has asked is kept from its landing status;
        one on the ground (disarmed, or landed here) is nobody's threat."""
        v = self.fleet.get(vehicle_id)
        if not armed or vehicle_id in self.landed:
            if v is not None and v.status.priority < 0 and not v.status.stage:
                del self.fleet[vehicle_id]
            return
        if v is not None and (v.status.priority >= 0 or v.status.stage):
            return
        self.fleet[vehicle_id] = _Vehicle(LandingStatus(vehicle_id, -1, "", lat_deg, lon_deg, alt_msl_m, vn_mps,
                                                        ve_mps, vd_mps), now)

    def identified(self, vehicle_id: str, icao: int) -> None:
        """A vehicle's ADS-B address, from its intent (``daa/*/intent``, where it publishes one): the others'
        alerts name it by that address."""
        self._icao_of[icao] = vehicle_id

    def alerted(self, vehicle_id: str, icao: int, alert_level: int, now: float) -> None:
        """A vehicle's own alert on a track (``daa/*/alerts``): when the track is another of the fleet, the pair
        is a collision threat at least at the seed's level alert_level + 1 (the detector's preventive alert is
        the seed's "1 mi and 500 ft", its warning the closest)."""
        self._alerts[(vehicle_id, icao)] = (alert_level, now)

    def acknowledged(self, ack: Ack) -> None:
        s = self.sent.get(ack.vehicle_id)
        if s is None or s.clearance.seq != ack.seq:
            return  # an answer to one already superseded
        s.acked, s.answer = ack.accepted, ack.reason
        if not ack.accepted:
            self.refused.append(ack)
            log.warning("%s refused %s: %s", ack.vehicle_id, s.clearance.kind, ack.reason)
            if s.clearance.kind == "clear_to_land":
                self.cleared.discard(ack.vehicle_id)
                self._refused_until[ack.vehicle_id] = self._now + REFUSED_HOLD_S
                if self.landing == ack.vehicle_id:
                    self.landing = None  # it cannot land now: the next one may

    # -- the second's work ------------------------------------------------------------------------------------
    def step(self, now: float, wall_s: float) -> list[Clearance]:
        self._now = now
        self._forget_silent(now)
        self._update_queues(now)
        out: list[Clearance] = [self._issue(vid, "leave_holding", now, wall_s, "landing request withdrawn")
                                for vid in self._leaving]
        self._leaving = []
        for entry in self.queues.merged():
            if entry.kind == "collision":
                out += self._resolve(entry.vehicles, entry.priority, now, wall_s)
        out += self._sequence_landings(now, wall_s)
        out += self._resend(now, wall_s, {c.vehicle_id for c in out})
        return out

    def _forget_silent(self, now: float) -> None:
        for vid, v in list(self.fleet.items()):
            if now - v.heard_s > self.timeout_s:
                log.warning("%s silent for %.0f s: dropped from the queues", vid, now - v.heard_s)
                self._drop(vid)
                self.dropped.append(vid)

    def _drop(self, vid: str) -> None:
        self.fleet.pop(vid, None)
        self.queues.drop(vid)
        self.slots.pop(vid, None)
        self.sent.pop(vid, None)
        self.cleared.discard(vid)
        if self.landing == vid:
            self.landing = None

    def _update_queues(self, now: float) -> None:
        for vid, v in list(self.fleet.items()):
            s = v.status
            if s.stage == "landed":
                if vid not in self.landed:
                    self.landed.append(vid)
                    log.info("%s landed", vid)
                self._drop(vid)
                continue
            if s.priority < 0 and (vid in self.queues.landing or vid in self.slots):
                self._withdraw(vid, s.stage == "holding")
            if s.priority >= 0:
                self.queues.request_landing(vid, s.priority, now)
                self.asked.setdefault(vid, now)
            if s.stage == "holding":
                self.queues.hold(vid)
            elif vid in self.queues.holding:
                self.queues.release(vid)
        threats = []
        ids = sorted(self.fleet)
        if ids:
            ref = self.fleet[ids[0]].status
            anchor = geo.Anchor(ref.lat_deg, ref.lon_deg, ref.alt_msl_m)
            pos = {vid: geo.to_ned(anchor, self.fleet[vid].status.lat_deg, self.fleet[vid].status.lon_deg,
                                   self.fleet[vid].status.alt_msl_m) for vid in ids}
            for a, b in itertools.combinations(ids, 2):
                sa, sb = self.fleet[a].status, self.fleet[b].status
                if "4" in (sa.stage, sb.stage):
                    continue  # one is landing on the pad under the autopilot's LAND: not to be moved
                rel = [float(pos[b][0] - pos[a][0]), float(pos[b][1] - pos[a][1])]
                vel = [sb.vn_mps - sa.vn_mps, sb.ve_mps - sa.ve_mps]
                dz = -(float(pos[b][2]) - float(pos[a][2]))
                landing = any(s.stage not in ("",) for s in (sa, sb))
                level = max(threat_level(rel, vel, dz, -(sb.vd_mps - sa.vd_mps), landing),
                            self._alerted_level(a, b, now))
                if level > 0:
                    threats.append(CollisionThreat((a, b), level, now))
        self.queues.set_collisions(threats)

    def _alerted_level(self, a: str, b: str, now: float) -> float:
        """The seed's level the pair's own alerts of each other give (fresh within ``ALERT_FRESH_S``)."""
        best = 0.0
        for (who, icao), (lvl, t) in list(self._alerts.items()):
            if now - t > ALERT_FRESH_S:
                del self._alerts[(who, icao)]
                continue
            other = self._icao_of.get(icao)
            if lvl > 0 and {who, other} == {a, b}:
                best = max(best, float(min(4, lvl + 1)))
        return best

    def _withdraw(self, vid: str, holding: bool) -> None:
        """A request withdrawn: out of the landing queue (still watched for collisions); told to leave its
        holding fix if it holds."""
        log.info("%s withdrew its landing request", vid)
        self.queues.landing.pop(vid, None)
        self.queues.release(vid)
        self.slots.pop(vid, None)
        self.cleared.discard(vid)
        if self.landing == vid:
            self.landing = None
        if holding:
            self._leaving.append(vid)

    def _issue(self, vid: str, kind: str, now: float, wall_s: float, reason: str, avoid: str = "",
               slot: int = 0) -> Clearance:
        seq = next(self._seq.setdefault(vid, itertools.count(1)))
        c = Clearance(self.name, vid, seq, wall_s, self.valid_s, kind, avoid, slot, reason)
        self.sent[vid] = _Sent(c, now)
        self.history.append(c)
        log.info("clearance %s #%d to %s: %s", kind + (f" {avoid}" if avoid else ""), seq, vid, reason)
        return c

    def _resolve(self, pair: tuple[str, str], level: float, now: float, wall_s: float) -> list[Clearance]:
        if level < VERTICAL_LEVEL:
            return []
        if all(self.fleet[v].status.stage in _PROCEDURAL for v in pair):
            return []  # both on the agent's own procedures (holding fixes, the approach): separated by design
        prio = {vid: self.queues.landing[vid].priority if vid in self.queues.landing else -1 for vid in pair}
        movable = [vid for vid in pair if vid not in self.cleared]  # never one cleared to land
        if not movable:
            return []
        vid = min(movable, key=lambda v: (prio[v], v))
        if now - self._last_avoid.get(vid, -math.inf) < self.avoid_every_s:
            return []
        self._last_avoid[vid] = now
        other = pair[1] if vid == pair[0] else pair[0]
        if level >= TURN_LEVEL:
            avoid = "turn_right"
        else:
            avoid = "climb" if self.fleet[vid].status.alt_msl_m >= self.fleet[other].status.alt_msl_m else "descend"
        return [self._issue(vid, "avoid", now, wall_s, f"collision threat level {level:.1f} with {other}", avoid)]

    def _sequence_landings(self, now: float, wall_s: float) -> list[Clearance]:
        out = self._make_way_for_an_emergency(now, wall_s)
        current = self.fleet.get(self.landing) if self.landing else None
        free = current is None or current.status.stage in ("3", "4", "landed")
        for req in self.queues.landing_order():
            vid = req.vehicle_id
            if vid in self.cleared or now < self._refused_until.get(vid, -math.inf):
                continue  # already landing, or refused a moment ago: the next one goes first
            if free:
                self.slots.pop(vid, None)
                self.landing, free = vid, False
                self.cleared.add(vid)
                out.append(self._issue(vid, "clear_to_land", now, wall_s,
                                       f"landing priority {req.priority}: next to land"))
            elif vid not in self.slots:
                taken = set(self.slots.values())
                slot = next((k for k in range(HOLD_SLOTS) if k not in taken), None)
                if slot is None:
                    continue  # every fix taken: it waits where it is, asked again next second
                self.slots[vid] = slot
                out.append(self._issue(vid, "enter_holding", now, wall_s,
                                       f"{self.landing} is landing: hold at fix {slot}", slot=slot))
        return out

    def _make_way_for_an_emergency(self, now: float, wall_s: float) -> list[Clearance]:
        """An emergency waiting behind a lander still early on its way in (not yet past stage 1) and of lower
        priority: that one is told to hold, and the emergency goes first. (Seed 002 sends no second aircraft
        while one is in stages 0–2; re-sequencing the first is ours.)"""
        current = self.fleet.get(self.landing) if self.landing else None
        if current is None or current.status.stage not in ("requested", "0", "1"):
            return []
        waiting = [r for r in self.queues.landing_order() if r.vehicle_id not in self.cleared]
        mine = self.queues.landing.get(self.landing)
        if not waiting or waiting[0].priority < 4 or mine is None or mine.priority >= waiting[0].priority:
            return []
        vid = self.landing
        slot = next((k for k in range(HOLD_SLOTS) if k not in set(self.slots.values())), None)
        if slot is None:
            return []  # nowhere to send it: it lands, the emergency next
        self.cleared.discard(vid)
        self.landing = None
        self.slots[vid] = slot
        return [self._issue(vid, "enter_holding", now, wall_s,
                            f"emergency {waiting[0].vehicle_id} lands first: hold at fix {slot}", slot=slot)]

    def _resend(self, now: float, wall_s: float, just_sent: set[str]) -> list[Clearance]:
        out = []
        for vid, s in self.sent.items():
            if vid in just_sent or s.acked is not None or now - s.sent_s < self.resend_s:
                continue
            if wall_s - s.clearance.issued_wall_s > s.clearance.valid_s:
                continue  # expired unanswered: the queue logic issues a new one if it still applies
            s.sent_s = now
            out.append(s.clearance)
        return out

    def state(self) -> AgentState:
        return AgentState([(e.kind, round(e.priority, 2), list(e.vehicles)) for e in self.queues.merged()],
                          self.landing, dict(self.slots), list(self.dropped))
