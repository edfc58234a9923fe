"""The decision tick's pure core: snapshot → threats → advisory, with asymmetric hysteresis.

Escalate at once (the first tick a conflict is predicted), de-escalate only after every threat has stayed clear
for ``clear_hold_s`` — judged against the velocity the vehicle will fly once we hand back (the one it had when
we took over), not the escape velocity, or the conflict would look solved the moment we turn away. That is the
AUTO ↔ AVOID_ADSB flip-flop seen in ArduPilot SITL that this avoids.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from .config import DetectionConfig, ResolutionConfig
from .cooperative.cooperation import Advice, Outcome
from .cooperative.sectors import HOLD, RESOLVE
from .detection.alerting import most_urgent_order
from .detection import velocity_bands
from .detection.detector import Assessment, Detector, make_detector
from . import guidance
from .model import Advisory, OwnshipState, Setpoint, Threat, ThreatLevel
from .resolution import Encounter, Law, make_law
from .resolution.aim import aim_miss_m, aim_vertical_m
from .tracking.manager import TrackView


@dataclass(frozen=True, slots=True)
class Snapshot:
    """Every intruder predicted to ``t_s`` relative to the ownship, as arrays for vectorised detection."""

    t_s: float
    ownship: OwnshipState
    keys: tuple[str, ...]
    icaos: tuple[int | None, ...]
    rel_position_m: np.ndarray  # (N, 3) NED
    velocity_mps: np.ndarray  # (N, 3) NED, absolute
    position_cov: np.ndarray | None = None  # (N, 3, 3) from the tracker, for sensor-uncertainty mitigation
    velocity_cov: np.ndarray | None = None
    turn_rate_radps: np.ndarray | None = None  # (N,) the tracker's turn-rate estimate, clockwise positive

    @property
    def own_velocity_mps(self) -> np.ndarray:
        o = self.ownship
        return np.array([o.vn_mps, o.ve_mps, o.vd_mps])


def snapshot_from_tracks(view: TrackView, ownship: OwnshipState) -> Snapshot:
    """The tracker's confirmed tracks at the tick time (positions already relative to the ownship)."""
    return Snapshot(view.t_s, ownship, view.keys, view.icaos, view.rel_position_m, view.velocity_mps,
                    view.position_cov, view.velocity_cov, view.turn_rate_radps)


def _turns(snap: Snapshot, which: np.ndarray) -> np.ndarray | None:
    """The tracker's turn rates of the intruders ``which`` selects (None when it has none)."""
    return None if snap.turn_rate_radps is None else snap.turn_rate_radps[which]


def threats(snap: Snapshot, a: Assessment) -> list[Threat]:
    """Most urgent first: higher alert level, then sooner into the volume, then nearer."""
    if not len(snap.keys):
        return []
    c = a.cpa
    cols = (a.levels, c.range_m, c.time_s, c.horizontal_m, c.vertical_m, a.time_to_volume_s)
    if len(snap.keys) > 1:
        order = most_urgent_order(a.levels, a.time_to_volume_s, c.range_m)
        columns = zip(order.tolist(), *(x[order].tolist() for x in cols))
    else:
        columns = zip((0,), *(x.tolist() for x in cols))
    avoid = a.avoid_level
    return [Threat(snap.keys[i], snap.icaos[i],
                   ThreatLevel.HIGH if lvl >= avoid else ThreatLevel.LOW if lvl > 0 else ThreatLevel.NONE,
                   rng, tcpa, hmiss, vmiss, lvl, ttv, a.volume)
            for i, lvl, rng, tcpa, hmiss, vmiss, ttv in columns]


class RankedThreats(Sequence):
    """``threats(snap, a)``, built on first use: most ticks are clear, and then only the highest level is asked."""

    __slots__ = ("_snap", "_a", "_items", "max_alert_level", "avoided")

    def __init__(self, snap: Snapshot, a: Assessment) -> None:
        self._snap, self._a, self._items = snap, a, None
        self.max_alert_level = int(a.levels.max()) if len(a.levels) else 0
        self.avoided: str | None = None

    def avoiding(self, key: str) -> Threat:
        """The threat ``key``, which we are avoiding: reported at least LOW. A take-over ahead of its alert (the
        early take-over's question) or the hold after its alert has gone is still action against it, and the
        ground station is told so (COLLISION with our action), not that it is no threat."""
        self.avoided = key
        items = self._built()
        j = next(j for j, t in enumerate(items) if t.key == key)
        if items[j].level == ThreatLevel.NONE:
            items[j] = dataclasses.replace(items[j], level=ThreatLevel.LOW)
        return items[j]

    def _built(self) -> list[Threat]:
        if self._items is None:
            self._items = threats(self._snap, self._a)
        return self._items

    def __getitem__(self, i):
        return self._built()[i]

    def __iter__(self):
        return iter(self._built())

    def __len__(self) -> int:
        return len(self._snap.keys)

    def __eq__(self, other) -> bool:
        return isinstance(other, Sequence) and list(self) == list(other)

    def __repr__(self) -> str:
        return repr(self._built())


def none_reported(threats: Sequence[Threat]) -> bool:
    """Every threat at MAVLink threat level NONE (nothing for a COLLISION report)."""
    if isinstance(threats, RankedThreats):  # NONE exactly when the alert level is 0, and nothing is avoided
        return threats.max_alert_level == 0 and threats.avoided is None
    return all(t.level == ThreatLevel.NONE for t in threats)


def max_alert_level(threats: Sequence[Threat]) -> int:
    if isinstance(threats, RankedThreats):
        return threats.max_alert_level
    return max((t.alert_level for t in threats), default=0)


_ROOM = 1.25  # the bands' first try: the aim grown by (this − 1) of the volume's radius again (``_grown``)
_ALT_TOLERANCE_M = 5.0  # handed back within this of the altitude it was taken at
_ROUTE_SPEEDS = (1.0, 0.75, 0.5, 0.25, 0.0, -0.25, -0.5)  # the "route" preference: fractions of the cruise


@dataclass(frozen=True, slots=True)
class Decision:
    t_s: float
    threats: Sequence[Threat]  # most urgent first
    advisory: Advisory | None
    avoiding: bool
    reason: str
    conflict: bool = False  # an intruder at the avoid level this tick (only that starts a take-over)


MILE_M, FOOT_M = 1609.344, 0.3048


def seed002_kind(rel_ned: np.ndarray) -> str | None:
    """Seed 002's escape by threat range: within 1 mi and 500 ft (its level 2) climb or descend; closer — within
    ¾ mi and 400 ft (level 3) — turn; farther, no preference."""
    h, v = float(np.hypot(rel_ned[0], rel_ned[1])), abs(float(rel_ned[2]))
    if h <= 0.75 * MILE_M and v <= 400 * FOOT_M:
        return "turn"
    if h <= MILE_M and v <= 500 * FOOT_M:
        return "vertical"
    return None


# What starts a manoeuvre (``Decider.trigger``): an intruder at the avoid level; the early take-over (waiting
# for that alert would leave nothing free); a turn seen that would bring one inside within the alerting time; a
# cooperative plan agreed with a peer.
TRIGGERS = ("corrective", "early", "turning", "cooperative")


class Decider:
    """Owns when avoidance starts and ends; the detector says how bad, the law says how to fly meanwhile."""

    def __init__(self, detection: DetectionConfig, resolution: ResolutionConfig, law: Law | None = None,
                 detector: Detector | None = None) -> None:
        self._res = resolution
        self.detector = detector or make_detector(detection)
        self.law = law or make_law(resolution)
        self._mdp = None  # seed 002's MDP: the law itself ("mdp"), or every law's vertical
        if self.law.name == "mdp":
            self._mdp = self.law.vertical
        elif resolution.vertical == "mdp":
            from .resolution.mdp.policy import MdpVertical

            self._mdp = MdpVertical(resolution)
        self._resume_velocity: np.ndarray | None = None  # the velocity at take-over
        self._route_ned: np.ndarray | None = None  # where AUTO will fly on hand-back, relative to the ownship
        self._clear_since: float | None = None
        self._active_key: str | None = None
        self._last_advisory: Advisory | None = None
        self._aim_m = self._aim_v_m = 0.0
        self._held: np.ndarray | None = None  # the bands' own choice while the law's velocity is not free
        self._origin_alt_m = 0.0  # the altitude at take-over: given back at it
        self._cooperating = False  # the last advisory flew a cooperative role
        self.advice_used: Advice | None = None  # and which (the intent tells the peer)
        # What started the manoeuvre flown now, or the last one: one of TRIGGERS ("" before any)
        self.trigger = ""
        self._flown_plan = None  # the last cooperative plan flown (its agreement starts no second take-over)
        # the intruders of the last hand-back: the early take-over asks no more about them while they are tracked
        # (judged clear at the resume velocity, the mission's way back brought the question up again and took
        # the vehicle a second time, for a miss outside the volume); their corrective alerts still take over
        self._handed_back: frozenset[str] = frozenset()
        self._kin = velocity_bands.Kinematics(resolution.max_accel_mps2, resolution.vertical_accel_mps2,
                                              resolution.response_time_s)

    @property
    def avoiding(self) -> bool:
        return self._resume_velocity is not None

    def reset(self) -> None:
        """Forget the encounter (the commander lost or gave up control)."""
        self._resume_velocity = None
        self._clear_since = None
        self._active_key = None
        self._last_advisory = None
        self._aim_m = self._aim_v_m = 0.0
        self._held = None
        self._cooperating = False
        self.advice_used = None

    def route(self, offset_ned: np.ndarray | None) -> None:
        """This tick's route target relative to the ownship (north, east, down m), or None when unknown."""
        self._route_ned = offset_ned

    @property
    def resume_velocity(self) -> np.ndarray | None:
        """The velocity the vehicle will fly once handed back, while avoiding: the detector judges the hand-back
        against it. AUTO resumes its current item by flying straight to its waypoint at the mission's speed
        (the speed at take-over); without a route target, the velocity it had at take-over."""
        v0 = self._resume_velocity
        d = self._route_ned
        if v0 is None or d is None:
            return v0
        speed = float(np.hypot(v0[0], v0[1]))
        horizontal = float(np.hypot(d[0], d[1]))
        if horizontal < max(speed * self._res.clear_hold_s, 1.0):
            return v0  # at the waypoint: AUTO goes on to the next item, which we do not know
        res = self._res
        vd = float(np.clip(speed * d[2] / horizontal, -res.climb_speed_mps, res.descent_speed_mps))
        return np.array([speed * d[0] / horizontal, speed * d[1] / horizontal, vd])

    def step(self, snap: Snapshot, a: Assessment, resume_clear: np.ndarray | None = None,
             cooperative: Outcome | None = None) -> Decision:
        """``a``: the detector's assessment of the snapshot's pairs at the ownship's velocity; ``resume_clear``:
        per pair, clear with margin at ``resume_velocity`` (given while avoiding); ``cooperative``: the tick's
        cooperation (cooperative/): against a peer with a committed plan its role is flown instead of the law,
        the peer taken to fly its own; against one still negotiating, the course is held meanwhile."""
        now = snap.t_s
        own_v = snap.own_velocity_mps
        ranked = RankedThreats(snap, a)
        conflict = a.levels >= a.avoid_level
        in_conflict = bool(conflict.any())
        if not self.avoiding:
            # an equipped peer is left to the negotiation, which starts at the avoid level: two early take-overs
            # chose the same side independently and flew together (the cooperative overtake, 6 m apart)
            peers = np.array([cooperative is not None and icao in cooperative.states and i not in cooperative.fallback
                              for i, icao in enumerate(snap.icaos)], dtype=bool)
            closing = not in_conflict and self._escape_closing(snap, a, peers)
            turning = None if in_conflict or closing or not self._res.early_takeover else \
                self._turning_conflict(snap, a, snap.own_velocity_mps, peers)
            trigger = "corrective" if in_conflict else "early" if closing else \
                "turning" if turning is not None else "cooperative"
            closing = closing or turning is not None
            # a committed cooperative plan is a promise to the peer: flown from the commit
            agreed = self._agreed(len(snap.keys), cooperative.advice if cooperative and not in_conflict
                                  and not closing else None)
            if not in_conflict and not closing and not agreed.any():
                return Decision(now, ranked, None, False, "clear")
            conflict = conflict | closing | agreed
            self._resume_velocity = own_v.copy()
            self._origin_alt_m = snap.ownship.alt_rel_m
            self._clear_since = None
            self.law.reset()
            if self._mdp is not None:
                self._mdp.reset()
            top = ranked[0]
            reason = f"{top.key} predicted inside the {a.volume} in {top.time_to_volume_s:.1f} s " \
                     f"(closest approach {top.horizontal_miss_m:.0f} m in {top.time_to_cpa_s:.1f} s)"
            self.trigger = trigger
            if turning is not None:
                rate = math.degrees(float(snap.turn_rate_radps[turning]))
                reason = f"{snap.keys[turning]} turning at {abs(rate):.1f}°/s {'right' if rate > 0 else 'left'}: " \
                         f"flown on along its turn it comes inside the {a.volume} within its alerting time " \
                         f"(straight, it would not)"
            elif closing:
                reason += ": waiting for the corrective alert would leave no conflict-free velocity, avoiding before it"
            elif agreed.any():
                reason += ": a cooperative manoeuvre agreed with it, flown from the agreement"
        else:
            if resume_clear is None:
                raise ValueError("avoiding: the step needs the pairs' clearance at the resume velocity")
            if in_conflict or not resume_clear.all():
                self._clear_since = None
                reason = "avoiding"
            elif self._turning_conflict(snap, a, self.resume_velocity) is not None:
                self._clear_since = None  # the straight-line alert is clear, but the turn seen is not
                reason = "avoiding a turning intruder"
            else:
                back = self._back_to_altitude(snap) if len(ranked) else None
                if back is not None:
                    # Clear, but well off the altitude we took it from: ArduPilot resumes a waypoint along the
                    # straight line to it, kilometres at the floor after a descent to it. Fly the way back with
                    # the climb (or descent) back first; the hold starts once there.
                    self._clear_since = None
                    off = snap.ownship.alt_rel_m - self._origin_alt_m
                    reason = f"clear, back to the mission's altitude ({off:+.0f} m)"
                    top = ranked.avoiding(self._active_key) if self._active_key in snap.keys else ranked[0]
                    self._last_advisory = Advisory(self.law.name, back, top, reason, self.trigger)
                    return Decision(now, ranked, self._last_advisory, True, reason)
                self._clear_since = now if self._clear_since is None else self._clear_since
                if now - self._clear_since >= self._res.clear_hold_s:
                    self.reset()
                    self._handed_back = frozenset(snap.keys)
                    return Decision(now, ranked, None, False, f"clear of conflict for {self._res.clear_hold_s:g} s")
                reason = "clear, holding"
        if not ranked:  # every track gone mid-manoeuvre: hold the last escape through the hold, nothing to resolve
            last = self._last_advisory
            if last is None:
                self.reset()
                return Decision(now, ranked, None, False, "no traffic left")
            return Decision(now, ranked, Advisory(last.law, last.setpoint, last.threat, reason + " (no traffic)",
                                                  last.trigger),
                            True, reason + " (no traffic)", False)
        # Resolve the most urgent threat. With none at the avoid level, resolve what keeps us from handing back:
        # the one we started with while its resume is still not clear, else the first whose resume is not clear
        # (else a law keeps escaping from a threat that is past while another blocks the way back).
        index = {k: i for i, k in enumerate(snap.keys)}
        top = ranked[0]
        if ranked[0].alert_level < a.avoid_level and resume_clear is not None:
            active = index.get(self._active_key)
            blocking = [t for t in ranked if not resume_clear[index[t.key]]]
            if active is not None and (not resume_clear[active] or not blocking):
                top = next(t for t in ranked if t.key == self._active_key)
            elif blocking:
                top = blocking[0]
        if top.key != self._active_key and self._active_key is not None:
            self.law.reset()  # a different threat: the law's side, observer and κu were for the other one
            self._aim_m = self._aim_v_m = 0.0
            self._held = None
        self._active_key = top.key
        i = index[top.key]
        enc = Encounter(snap.rel_position_m[i], snap.velocity_mps[i], own_v, snap.ownship.alt_rel_m,
                        self._aim(snap, i, top.time_to_cpa_s))
        advice = self.advice_used = cooperative.advice.get(i) if cooperative else None
        if advice is not None:
            self._flown_plan = advice.plan
        arbitrate = self._bands if self._res.arbiter == "bands" else self._arbitrate
        if advice is not None:
            setpoint, note = self._cooperative(snap, i, advice, a.avoid_level, top.time_to_cpa_s)
        elif cooperative and i in cooperative.pending and self._res.arbiter == "bands":
            v = self._resume_velocity  # a second of negotiation: no manoeuvre the plan would undo
            hold = Setpoint(float(v[0]), float(v[1]), 0.0, math.atan2(v[1], v[0]))
            setpoint, note = self._bands(snap, i, hold, a.avoid_level, cooperative=True, ignore=i)
            note = " (cooperative: negotiating, holding course)" + note
        elif self.law.name == "mdp":  # vertical only: every threat at once, on the course AUTO would fly
            setpoint, note = self._vertical_only(snap)
        else:
            if self._cooperating:  # back from a cooperative plan: the law starts this threat afresh
                self._cooperating = False
                self.law.reset()
            setpoint, note = arbitrate(snap, i, self.law.resolve(now, enc), a.avoid_level)
        self._last_advisory = Advisory(self.law.name, setpoint, ranked.avoiding(top.key), reason + note,
                                       self.trigger)
        return Decision(now, ranked, self._last_advisory, True, reason + note, bool(conflict.any()))

    def _cooperative(self, snap: Snapshot, i: int, advice: Advice, avoid_level: int,
                     t_cpa_s: float) -> tuple[Setpoint, str]:
        """A committed cooperative role against peer ``i``: hold the course (the peer resolves: only the other
        traffic is judged), fly the sector manoeuvre (the peer taken to fly its own), or resolve with the law
        against the peer holding. Each through the arbiter, for the other traffic."""
        self._cooperating = True
        vel = snap.velocity_mps.copy()
        vel[i] = advice.peer_velocity
        turn = snap.turn_rate_radps.copy() if snap.turn_rate_radps is not None else None
        if turn is not None:
            turn[i] = 0.0  # the peer flies the plan's velocity
        seen = dataclasses.replace(snap, velocity_mps=vel, turn_rate_radps=turn)
        v = advice.velocity
        if advice.role.kind == RESOLVE:
            enc = Encounter(snap.rel_position_m[i], vel[i], snap.own_velocity_mps, snap.ownship.alt_rel_m,
                            self._aim(snap, i, t_cpa_s))
            request = self.law.resolve(snap.t_s, enc)
            if self._res.arbiter == "bands":
                setpoint, note = self._bands(seen, i, request, avoid_level)
            else:
                setpoint, note = self._arbitrate(seen, i, request, avoid_level)
            return setpoint, advice.note + note
        request = Setpoint(float(v[0]), float(v[1]), float(v[2]), math.atan2(v[1], v[0]))
        if self._res.arbiter != "bands":
            setpoint, note = self._arbitrate(seen, i, request, avoid_level)
            return setpoint, advice.note + note
        # judged at the separation the pair agreed on (their positions are each one's GPS, not a track's)
        saved = self._aim_m, self._aim_v_m
        self._aim_m, self._aim_v_m = advice.separation_m, self.detector.volume_vertical_m
        try:
            setpoint, note = self._bands(seen, i, request, avoid_level, cooperative=True,
                                         ignore=i if advice.role.kind == HOLD else None)
        finally:
            self._aim_m, self._aim_v_m = saved
        return setpoint, advice.note + note

    def _agreed(self, n: int, cooperative: Mapping[int, Advice] | None) -> np.ndarray:
        """Per pair: a committed cooperative plan gives us a manoeuvre to fly, once (holding a course needs no
        take-over before the conflict does)."""
        out = np.zeros(n, dtype=bool)
        for i, advice in (cooperative or {}).items():
            out[i] = advice.role.kind != HOLD and advice.plan != self._flown_plan
        return out

    def _back_to_altitude(self, snap: Snapshot) -> Setpoint | None:
        """While clear and more than ``_ALT_TOLERANCE_M`` off the take-over altitude: the resume velocity's
        horizontal with a climb or descent back to it (slowing as it nears, within the limits); else None."""
        error = self._origin_alt_m - snap.ownship.alt_rel_m  # positive: below it, climb
        if abs(error) <= _ALT_TOLERANCE_M or self._resume_velocity is None:
            return None
        res, rv = self._res, self.resume_velocity
        up, down = guidance.vertical_room(snap.ownship.alt_rel_m, res)
        vd = float(np.clip(-error / max(res.clear_hold_s, 1.0), -up, down))
        return Setpoint(float(rv[0]), float(rv[1]), vd, math.atan2(rv[1], rv[0]))

    def _turning_conflict(self, snap: Snapshot, a: Assessment, velocity: np.ndarray,
                          peers: np.ndarray | None = None) -> int | None:
        """The first intruder seen turning that, flown on along its turn as the bands fly it (``intruder_paths``),
        comes inside the avoid level's volume within that level's alerting time if we fly ``velocity`` (None if
        none does). The alerter projects straight lines (as DAIDALUS does) and sees a turn only once it has
        pointed the intruder at us: against GA turns that came 4–5 s after the turn was tracked, with nothing
        conflict-free left by then. Asked before a take-over (at the current velocity) and before a hand-back (at
        the resume velocity). ``peers``: equipped peers, left out. Bands arbiter only."""
        turn, alerter = snap.turn_rate_radps, getattr(self.detector, "alerter", None)
        if self._res.arbiter != "bands" or turn is None or alerter is None or a.avoid_level < 1 or not np.any(turn):
            return None
        alerting_s = alerter.levels[a.avoid_level - 1].alerting_time_s
        v = np.asarray(velocity, dtype=float)[None, :]
        rel, vel = snap.rel_position_m, snap.velocity_mps
        # only those that could reach the volume in time at all, whatever either flies
        own_speed = max(float(np.hypot(*snap.own_velocity_mps[:2])), float(np.hypot(*v[0, :2])))
        reach = (np.hypot(vel[:, 0], vel[:, 1]) + own_speed) * (alerting_s + self._kin.response_s)
        which = (turn != 0) & (np.hypot(rel[:, 0], rel[:, 1]) - reach < self.detector.volume_horizontal_m)
        if peers is not None:
            which &= ~peers

        def meets(sel: np.ndarray) -> bool:
            b = velocity_bands.bands(rel[sel], vel[sel], snap.own_velocity_mps, v, self._kin,
                                     self.detector.volume_horizontal_m, self.detector.volume_vertical_m, alerting_s,
                                     rank=False, turn_radps=turn[sel])
            return bool(b.entry_s[0] <= alerting_s)

        if not which.any() or not meets(which):  # all at once first: in busy airspace most ticks end here
            return None
        return next((int(i) for i in np.flatnonzero(which) if meets(np.array([i]))), None)

    def _escape_closing(self, snap: Snapshot, a: Assessment, peers: np.ndarray | None = None) -> bool:
        """One level below the avoid level (the preventive alert), or not yet alerted but within the preventive
        level's early alerting time of the avoid level's volume, and no velocity the bands could fly keeps the
        most urgent of those intruders out of the avoid level's volume grown to the aim any more — or none
        would with the bands' room (``_ROOM``) if the vehicle waited for the corrective alert (flew on at its
        velocity until that intruder is within the corrective level's alerting time of its volume, and only
        then manoeuvred, aiming as it would then: the track's margin grown to the closest approach from there).
        Against fast traffic the corrective alert comes when a slow vehicle has nothing left to fly (measured:
        docs/EVALUATION.md). ``peers``: equipped peers, left out (cooperation resolves them);
        so are the intruders of the last hand-back (``_handed_back``). Bands arbiter only."""
        res = self._res
        if not res.early_takeover or res.arbiter != "bands" or a.avoid_level < 2 or not len(a.levels):
            return False
        # at the preventive alert, or within its early alerting time of the avoid level's volume (the alert's
        # own hold: against 60–80 m/s traffic a slow drone's last escape came before the alert itself) — not for
        # the vertical-only law, which does not fly the bands: the MDP's choices that far out are its weakest
        # (from 50 s: 20 NMAC on the generator's set, against 17 from the alert)
        coming = a.levels == a.avoid_level - 1
        if self.law.name != "mdp":
            early = self.detector.alerter.levels[a.avoid_level - 2].early_alerting_time_s
            coming = coming | (a.levels < a.avoid_level - 1) & (a.time_to_volume_s <= early)
        if self._handed_back:  # asked once an intruder (while it is tracked): then its corrective alert says when
            self._handed_back = self._handed_back & frozenset(snap.keys)
            coming &= np.array([k not in self._handed_back for k in snap.keys], dtype=bool)
        warned = np.flatnonzero(coming & (~peers if peers is not None else True))
        if not len(warned):
            return False
        i = int(warned[np.argmin(a.time_to_volume_s[warned])])
        own, v0 = snap.ownship, snap.own_velocity_mps
        speed = float(np.hypot(v0[0], v0[1]))
        pos_cov = snap.position_cov[i] if snap.position_cov is not None else None
        vel_cov = snap.velocity_cov[i] if snap.velocity_cov is not None else None
        aim = aim_miss_m(res, self.detector.volume_horizontal_m, speed, float(a.cpa.time_s[i]), pos_cov, vel_cov)
        top = max(res.max_speed_mps, speed)
        vertical = res.vertical != "off"
        up, down = guidance.vertical_room(own.alt_rel_m, res) if vertical else (0.0, 0.0)
        cands = velocity_bands.candidates(v0, top, up, down, up > 0.1, down > 0.1)
        room_up, room_down = self._room(own.alt_rel_m)
        wait = float(a.time_to_volume_s[i]) - self.detector.alerter.levels[a.avoid_level - 1].alerting_time_s

        def free(grow: float, wait_s: float) -> bool:
            kin = dataclasses.replace(self._kin, response_s=self._kin.response_s + wait_s) if wait_s else self._kin
            then = aim if not wait_s else aim_miss_m(res, self.detector.volume_horizontal_m, speed,
                                                     float(a.cpa.time_s[i]) - wait_s, pos_cov, vel_cov)
            return velocity_bands.any_free(
                snap.rel_position_m[warned], snap.velocity_mps[warned], v0, cands, kin, self._grown(grow, then),
                grow * self.detector.volume_vertical_m, self.detector.lookahead_s, room_up_m=room_up,
                room_down_m=room_down, turn_radps=_turns(snap, warned))

        if not free(1.0, 0.0):
            return True  # nothing free even now
        # Nothing with room once the corrective alert has come. (Asking also that something with room be free
        # now — else waiting would lose nothing — was measured: 85 losses against 81.)
        return bool(np.isfinite(wait) and wait > 0.0 and not free(_ROOM, wait))

    def separation_m(self, own_velocity_mps: np.ndarray) -> float:
        """The separation we keep from a peer whose position we know from its own GPS: the volume plus the
        vehicle's margin (resolution/aim.py without a track's uncertainty); twice our protection radius."""
        speed = float(np.hypot(own_velocity_mps[0], own_velocity_mps[1]))
        return aim_miss_m(self._res, self.detector.volume_horizontal_m, speed, 0.0)

    def top_speed_mps(self, snap: Snapshot) -> float:
        v = self._resume_velocity if self._resume_velocity is not None else snap.own_velocity_mps
        return max(self._res.max_speed_mps, float(np.hypot(v[0], v[1])))

    def can_resolve(self, rel_m: np.ndarray, other_velocity: np.ndarray, v0: np.ndarray, top_speed_mps: float) -> bool:
        """Has a vehicle like ours at ``v0`` a level conflict-free velocity (the bands, the volume grown to the
        separation kept from a peer) against one at ``rel_m`` flying ``other_velocity``?"""
        cands = velocity_bands.candidates(v0, top_speed_mps, 0.0, 0.0, False, False)
        return velocity_bands.any_free(rel_m[None, :], other_velocity[None, :], v0, cands, self._kin,
                                       self.separation_m(v0), self.detector.volume_vertical_m,
                                       self.detector.lookahead_s)

    def free_of_others(self, snap: Snapshot, i: int, velocity: np.ndarray) -> bool:
        """Velocity ``velocity`` keeps every intruder but ``i`` out of the volume grown to the aim (the bands)."""
        others = np.arange(len(snap.keys)) != i
        if not others.any():
            return True
        room_up, room_down = self._room(snap.ownship.alt_rel_m)
        aim = max(self._aim_m, self.separation_m(snap.own_velocity_mps))
        b = velocity_bands.bands(snap.rel_position_m[others], snap.velocity_mps[others], snap.own_velocity_mps,
                                 velocity[None, :], self._kin, aim, self.detector.volume_vertical_m,
                                 self.detector.lookahead_s, room_up_m=room_up, room_down_m=room_down, rank=False,
                                 turn_radps=_turns(snap, others), first_entry=False)
        return bool(b.free[0])

    def _grown(self, grow: float, aim_m: float) -> float:
        """The aim grown for the bands' room: by (grow − 1) of the volume's radius (the aim's own margins are
        not grown again)."""
        return aim_m + (grow - 1.0) * self.detector.volume_horizontal_m

    def _room(self, alt_rel_m: float) -> tuple[float, float]:
        """Metres to the ceiling and to the floor."""
        return self._res.max_alt_rel_m - alt_rel_m, alt_rel_m - self._res.min_alt_rel_m

    def _aim(self, snap: Snapshot, i: int, t_cpa_s: float) -> float:
        """The miss the law aims for against pair ``i`` this tick: the volume plus the track's and the vehicle's
        margins (resolution/aim.py). It only grows during one manoeuvre: the margin shrinks as the CPA nears, and a
        law that relaxed with it would give back the distance it had opened."""
        pos_cov = snap.position_cov[i] if snap.position_cov is not None else None
        vel_cov = snap.velocity_cov[i] if snap.velocity_cov is not None else None
        speed = float(np.hypot(*snap.own_velocity_mps[:2]))
        aim = aim_miss_m(self._res, self.detector.volume_horizontal_m, speed, t_cpa_s, pos_cov, vel_cov)
        self._aim_m = max(self._aim_m, aim)
        aim_v = aim_vertical_m(self._res, self.detector.volume_vertical_m, float(snap.own_velocity_mps[2]), t_cpa_s,
                               pos_cov, vel_cov)
        self._aim_v_m = max(self._aim_v_m, aim_v)
        return self._aim_m

    @property
    def _vertical_name(self) -> str:
        return "MDP vertical" if self._mdp is not None else "vertical escape"

    def _vertical_only(self, snap: Snapshot) -> tuple[Setpoint, str]:
        """The ``mdp`` law: hold the horizontal velocity AUTO will resume with, climb or descend as the MDP says
        against every threat (the MDP keeps within the climb and descent limits and the altitude floor and
        ceiling)."""
        own = snap.ownship
        course = self.resume_velocity[:2]
        choice = self._mdp.choose(snap.t_s, snap.rel_position_m, snap.velocity_mps, snap.own_velocity_mps,
                                  own.alt_rel_m)
        vn, ve = float(course[0]), float(course[1])
        note = f" (MDP: {choice.accel_mps2:+.2f} m/s², {choice.threats} in its grid)"
        return Setpoint(vn, ve, choice.vd_mps, math.atan2(ve, vn)), note

    def _with_vertical(self, snap: Snapshot, i: int, request: Setpoint) -> Setpoint | None:
        """The law's horizontal request with the configured vertical: the escape from threat ``i`` or the MDP's
        against every threat (None: no climb or descent is possible or wanted)."""
        if self._mdp is not None:
            c = self._mdp.choose(snap.t_s, snap.rel_position_m, snap.velocity_mps, snap.own_velocity_mps,
                                 snap.ownship.alt_rel_m)
            return Setpoint(request.vn_mps, request.ve_mps, c.vd_mps, request.yaw_rad)
        return guidance.vertical_escape(request, snap.rel_position_m[i], snap.ownship.alt_rel_m, self._res)

    def _bands(self, snap: Snapshot, i: int, request: Setpoint, avoid_level: int,
               cooperative: bool = False, ignore: int | None = None) -> tuple[Setpoint, str]:
        """The law says where it would go (with the vertical escape when configured); the velocity bands say
        which velocities keep every intruder out of the avoid level's volume (grown to the aim) over the
        lookahead, flown as this vehicle changes velocity. Fly the law's if it is free, else the free velocity
        nearest it, else the one that enters least deep. A ``cooperative`` request (a role the peer counts on)
        is flown as it is when free: no vertical added, no route preference before it; ``ignore``: a peer that
        resolves the conflict with us itself, left out."""
        res, own = self._res, snap.ownship
        if not cooperative and res.vertical != "off" and abs(request.vd_mps) < 1e-6:
            request = self._with_vertical(snap, i, request) or request
        cruise = float(np.hypot(*self._resume_velocity[:2]))
        wanted = guidance.limit(request, snap.own_velocity_mps, own.alt_rel_m, res, cruise,
                                0.0 if cooperative else None)
        want = np.array([wanted.vn_mps, wanted.ve_mps, wanted.vd_mps])
        top = max(res.max_speed_mps, cruise)
        vertical = res.vertical != "off"  # without it the bands stay level, as the laws do
        up, down = guidance.vertical_room(own.alt_rel_m, res) if vertical else (0.0, 0.0)
        room_up, room_down = self._room(own.alt_rel_m)
        can_climb, can_descend = up > 0.1, down > 0.1
        course = snap.own_velocity_mps[:2]
        away = ((-up, can_climb), (down, can_descend))  # climb first: from below
        if snap.rel_position_m[i][2] <= 0.0:  # NED: the threat is above, descend first
            away = away[::-1]
        on_course = np.array([[*course, vz] for vz, ok in away if ok] if res.preference == "vertical"
                             and not cooperative else [], dtype=float).reshape(-1, 3)
        if res.preference == "route" and not cooperative:  # along the way back: slower, stopped, backing up; vertical
            rv = self.resume_velocity[:2]
            u = rv / max(float(np.hypot(*rv)), 1e-6)
            verticals = [0.0] + [vz for vz, ok in away if ok]
            along = np.repeat(np.array(_ROUTE_SPEEDS) * cruise, len(verticals))  # each speed with each vertical
            on_course = np.column_stack([along[:, None] * u, np.tile(verticals, len(_ROUTE_SPEEDS))])
        held = self._held
        # the held velocity, and (when it climbs or descends) the same flown level: a climb the bands chose is
        # held only while level flight would not do (held to the ceiling it cost a minute back to the mission)
        keep = [] if held is None else [held] if abs(held[2]) < 1e-6 else [np.array([held[0], held[1], 0.0]), held]
        extra = (on_course, *keep, want)  # the law's last, the bands' before it
        cands = velocity_bands.candidates(snap.own_velocity_mps, top, up, down, can_climb, can_descend, extra=extra)
        first_extra = len(cands) - len(on_course) - len(keep) - 1  # where the extra rows begin
        # Only the traffic that could reach the grown volume within the lookahead, whatever we fly.
        look, rel, vel = self.detector.lookahead_s, snap.rel_position_m, snap.velocity_mps
        aim_v = max(self._aim_v_m, self.detector.volume_vertical_m)  # the height aimed for (resolution/aim.py)
        reach_h = (np.hypot(vel[:, 0], vel[:, 1]) + top) * look
        reach_v = (np.abs(vel[:, 2]) + max(res.climb_speed_mps, res.descent_speed_mps)) * look
        near = (np.hypot(rel[:, 0], rel[:, 1]) - reach_h < self._grown(_ROOM, self._aim_m)) & \
            (np.abs(rel[:, 2]) - reach_v < _ROOM * aim_v)
        if ignore is not None:
            near[ignore] = False
        rel, vel, turn = rel[near], vel[near], _turns(snap, near)

        paths = velocity_bands.paths(rel, vel, snap.own_velocity_mps, cands, self._kin, look, room_up, room_down, turn)

        def banded(grow: float, rank: bool = True, only: np.ndarray | None = None) -> velocity_bands.Bands:
            return velocity_bands.bands_of(paths, self._grown(grow, self._aim_m),  # with room, without: one path set
                                           max(grow * self.detector.volume_vertical_m, aim_v), rank=rank,
                                           first_entry=False, only=only)

        def fly(k: int, note: str) -> tuple[Setpoint, str]:
            vn, ve, vd = (float(x) for x in cands[k])
            yaw = math.atan2(ve, vn) if math.hypot(vn, ve) > 0.5 else wanted.yaw_rad
            return Setpoint(vn, ve, vd, yaw), note

        # Free with room to spare first: the nearest velocity that only just clears leaves the tracking error,
        # the vehicle's lag and a late manoeuvre of the intruder nothing.
        # A cooperative role carries its own margin (the plan's): it needs to be free, not free with room.
        if paths.crowded:
            # The aim's volume lies inside the roomy one, so what is not free of it is not free with room
            # either: in a crowd the aim's bands first, then room asked only of what they leave free — with
            # nothing free, one pass over the pairs instead of two. (Against a few intruders, room first: it is
            # mostly free, and then the aim's bands are not needed.)
            tight = banded(1.0)
            roomy = banded(_ROOM, rank=False, only=tight.free)
            b = roomy if roomy.free.any() and not cooperative else tight
        else:
            roomy = banded(_ROOM, rank=False)
            b = roomy if roomy.free.any() and not cooperative else banded(1.0)
        if len(on_course) and roomy.free.any():
            # On the mission's track, when that keeps clear with room: "vertical" the first free climb or descent
            # in the order away from the threat; "route" the free one that changes least (a m/s of climb as 4).
            free = roomy.free[first_extra:first_extra + len(on_course)]
            if free.any():
                if res.preference == "route":
                    gap = (on_course - on_course[0]) * np.array([1.0, 1.0, 4.0]) / max(top, 1.0)
                    k, note = int(np.argmin(np.where(free, np.einsum("ij,ij->i", gap, gap), np.inf))), \
                        " (bands: on the route's line)"
                else:
                    k, note = int(np.argmax(free)), " (bands: climb or descend on course)"
                self._held = None
                return fly(first_extra + k, note)
        # Once the bands have overridden the law they keep their choice while it stays free, and give it back to
        # the law only when the law's velocity is free with room: re-choosing each tick from a law that swings
        # with the geometry flew the vehicle to and fro between opposite escapes and cleared neither.
        if held is not None and b.free[-2] and not (b is roomy and b.free[-1]):
            if len(keep) == 2 and roomy.free[-3]:  # level keeps clear with room (without: 88 losses, not 81)
                self._held = cands[-3].copy()
                return fly(len(cands) - 3, " (bands: holding the conflict-free velocity, level)")
            return fly(len(cands) - 2, " (bands: holding the conflict-free velocity)")
        if b.free[-1]:
            self._held = None
            return Setpoint(wanted.vn_mps, wanted.ve_mps, float(cands[-1][2]), wanted.yaw_rad), ""
        if b.free.any():
            # Nearest the law's velocity, and soon past: a velocity that runs ahead of the intruder along its
            # track is free for minutes and holds the vehicle off its mission as long.
            allowed, target, note = b.free, want, " (bands: nearest conflict-free velocity)"
            kind = seed002_kind(snap.rel_position_m[i]) if res.preference == "seed002" else None
            if kind is not None:
                climbing = np.abs(cands[:, 2]) > 0.1
                mine = b.free & (climbing if kind == "vertical" else ~climbing)
                if mine.any():
                    allowed = mine
                    note = f" (bands, seed 002: {'climb or descend' if kind == 'vertical' else 'turn'})"
                    if kind == "vertical":  # on course: the mission's horizontal velocity, the climb the bands allow
                        target = np.column_stack([np.broadcast_to(snap.own_velocity_mps[:2], (len(cands), 2)),
                                                  cands[:, 2]])
            gap = (cands - target) * np.array([1.0, 1.0, 4.0]) / max(top, 1.0)  # a m/s of climb weighs as 4
            cost = np.einsum("ij,ij->i", gap, gap) + (b.diverging_s / self.detector.lookahead_s) ** 2
            k = int(np.argmin(np.where(allowed, cost, np.inf)))
        else:
            # The shallowest entry — the volume shrunk least to free it, as DAIDALUS's recovery shrinks it in
            # steps —; among those within a step of it, the one that stays farthest, then the latest entry.
            k = int(np.lexsort((-b.entry_s, -b.spread))[0])  # spread: −inf outside the shallowest
            note = " (bands: none conflict-free, least penetrating)"
        self._held = cands[k].copy()
        return fly(k, note)

    def _arbitrate(self, snap: Snapshot, i: int, request: Setpoint, avoid_level: int) -> tuple[Setpoint, str]:
        """The law resolves the most urgent threat ``i`` (over time: its first step need not clear it yet). Accept
        its manoeuvre only if it keeps every *other* intruder below the avoid level over the lookahead; otherwise
        try it with a vertical escape, then the vertical escape alone, and fly the one that leaves the others the
        least conflict. With ``vertical`` configured ("escape", "mdp"), a horizontal law's request comes with that
        vertical from the start. All within the vehicle's limits (guidance.limit)."""
        own = snap.ownship
        candidates = [("", request)]
        vertical = self._with_vertical(snap, i, request)
        if vertical is not None:
            if self._res.vertical != "off" and abs(request.vd_mps) < 1e-6:
                candidates.insert(0, (f" + {self._vertical_name}", vertical))  # configured: climb/descend as well
            else:
                candidates.append((f" + {self._vertical_name}", vertical))
            level = Setpoint(own.vn_mps, own.ve_mps, vertical.vd_mps, request.yaw_rad)
            candidates.append((f" → {self._vertical_name} only", level))
        best, best_score = None, None
        cruise = float(np.hypot(*self._resume_velocity[:2]))  # the speed the mission flies: not slowed to escape
        for note, cand in candidates:
            sp = guidance.limit(cand, snap.own_velocity_mps, own.alt_rel_m, self._res, cruise)
            v = np.array([sp.vn_mps, sp.ve_mps, sp.vd_mps])
            others = np.arange(len(snap.keys)) != i
            levels = self.detector.geometry(snap.rel_position_m[others], snap.velocity_mps[others] - v).levels \
                if others.any() else np.zeros(0, dtype=int)
            worst = int(levels.max()) if len(levels) else 0
            if worst < avoid_level:
                return sp, note
            score = (worst, int((levels >= avoid_level).sum()))
            if best_score is None or score < best_score:
                best, best_score = (sp, note + " (no candidate clears every intruder)"), score
        return best
