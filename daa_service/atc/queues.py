"""Seed 002's traffic-agent queues: landing requests, collision threats and holding aircraft, merged into one
priority queue that the agent serves from the top, re-evaluated every second. Pure: plain data and ``now``.

Collision threat levels (the seed's, "B. Collision queue"): 1 at 2 mi and ~1000 ft, 2 at 1 mi and ~500 ft,
3 at ¾ mi and ~400 ft, 4 at ½ mi and ~300 ft; watched within 2 mi / 1000 ft en route, 1 mi / 500 ft when
either aircraft is landing or holding. The seed gives levels as fractional numbers (1.32 mi and 950 ft,
closing: 2.4) without the formula; ours, documented: each of the horizontal and vertical separation is
interpolated linearly between the thresholds, the pair's level is the lower of the two (both must be close),
and a closing pair is rated at the level it reaches within ``LOOKAHEAD_S`` on its current rates (the seed's
"rises when closing"). Landing priorities are 0 (normal) … 4 (emergency) on the same scale.

The seed's distances are for manned aircraft; drones around one pad fly at a quarter of them (``DRONE_SCALE``:
level 1 at ½ mi and 250 ft — the small-UAS well clear's height — level 4 at ⅛ mi and 75 ft).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

MILE_M, FOOT_M = 1609.344, 0.3048
# (level, horizontal m, vertical m): the seed's thresholds, and its watch ranges (en route; landing or holding)
SEED_LEVELS = ((1, 2.0 * MILE_M, 1000 * FOOT_M), (2, 1.0 * MILE_M, 500 * FOOT_M), (3, 0.75 * MILE_M, 400 * FOOT_M),
               (4, 0.5 * MILE_M, 300 * FOOT_M))
SEED_WATCH = ((2.0 * MILE_M, 1000 * FOOT_M), (1.0 * MILE_M, 500 * FOOT_M))
DRONE_SCALE = 0.25
LOOKAHEAD_S = 30.0
# within 1 mi and 500 ft: climb or descend; closer still (¾ mi and 400 ft, level 3): turn
TURN_LEVEL, VERTICAL_LEVEL = 3.0, 2.0


def _interp(x: float, edges: list[tuple[int, float]]) -> float:
    """The fractional level of a separation ``x`` against thresholds [(level, threshold)] decreasing."""
    if x > edges[0][1]:
        return 0.0  # beyond level 1 (the watch range's edge): not a threat
    for (l0, x0), (l1, x1) in zip(edges, edges[1:]):
        if x >= x1:
            return l0 + (x0 - x) / (x0 - x1) * (l1 - l0)
    return float(edges[-1][0])


def level_now(horizontal_m: float, vertical_m: float, scale: float = DRONE_SCALE) -> float:
    """0 (outside level 1) … 4: the lower of the horizontal and the vertical level."""
    h = _interp(horizontal_m / scale, [(lv, hm) for lv, hm, _ in SEED_LEVELS])
    v = _interp(abs(vertical_m) / scale, [(lv, vm) for lv, _, vm in SEED_LEVELS])
    return min(h, v)


def threat_level(rel_ne_m, rel_vel_ne_mps, vertical_m: float, vertical_rate_mps: float, landing: bool,
                 scale: float = DRONE_SCALE) -> float:
    """A pair's collision priority (0: not watched): ``rel_*`` the other relative to one, ``vertical_*`` its
    height difference and rate; ``landing``: either is landing or holding (the narrower watch range)."""
    h = math.hypot(rel_ne_m[0], rel_ne_m[1])
    watch_h, watch_v = (scale * x for x in SEED_WATCH[1 if landing else 0])
    level = level_now(h, vertical_m, scale) if h <= watch_h and abs(vertical_m) <= watch_v else 0.0
    closing = rel_ne_m[0] * rel_vel_ne_mps[0] + rel_ne_m[1] * rel_vel_ne_mps[1] < 0
    if closing or vertical_m * vertical_rate_mps < 0:
        t = LOOKAHEAD_S
        if h > 0 and closing:  # no further than the closest approach
            t = min(t, -(rel_ne_m[0] * rel_vel_ne_mps[0] + rel_ne_m[1] * rel_vel_ne_mps[1]) /
                    max(rel_vel_ne_mps[0] ** 2 + rel_vel_ne_mps[1] ** 2, 1e-9))
        hn = math.hypot(rel_ne_m[0] + t * rel_vel_ne_mps[0], rel_ne_m[1] + t * rel_vel_ne_mps[1])
        vn = vertical_m + t * vertical_rate_mps
        if vertical_m * vn < 0:
            vn = 0.0  # crossing levels within the lookahead: co-altitude on the way
        ahead = level_now(hn, vn, scale)
        if ahead > level and (level > 0 or (hn <= watch_h and abs(vn) <= watch_v)):
            level = ahead
    return level


@dataclass(frozen=True, slots=True)
class LandingRequest:
    vehicle_id: str
    priority: int  # 0 normal … 4 emergency
    t_s: float  # when asked: first come, first served within a priority


@dataclass(frozen=True, slots=True)
class CollisionThreat:
    pair: tuple[str, str]  # sorted vehicle ids
    level: float
    t_s: float


@dataclass(frozen=True, slots=True)
class Entry:
    """One line of the merged queue, highest ``priority`` first."""

    kind: str  # "collision" | "landing" | "holding"
    priority: float
    vehicles: tuple[str, ...]
    t_s: float


class Queues:
    """The three queues of the seed and their merge."""

    def __init__(self) -> None:
        self.landing: dict[str, LandingRequest] = {}
        self.collisions: dict[tuple[str, str], CollisionThreat] = {}
        self.holding: list[str] = []  # in the order they entered

    def request_landing(self, vehicle_id: str, priority: int, now: float) -> None:
        """A new request, or a changed priority (an emergency declared); the time of the first kept."""
        if not 0 <= priority <= 4:
            raise ValueError(f"landing priority {priority}: 0 (normal) … 4 (emergency)")
        old = self.landing.get(vehicle_id)
        self.landing[vehicle_id] = LandingRequest(vehicle_id, priority, old.t_s if old else now)

    def set_collisions(self, threats: list[CollisionThreat]) -> None:
        """This second's pairwise picture replaces the last one's."""
        self.collisions = {t.pair: t for t in threats if t.level > 0}

    def hold(self, vehicle_id: str) -> None:
        if vehicle_id not in self.holding:
            self.holding.append(vehicle_id)

    def release(self, vehicle_id: str) -> None:
        if vehicle_id in self.holding:
            self.holding.remove(vehicle_id)

    def drop(self, vehicle_id: str) -> None:
        """A vehicle gone (landed, silent past its timeout): out of every queue."""
        self.landing.pop(vehicle_id, None)
        self.release(vehicle_id)
        self.collisions = {p: t for p, t in self.collisions.items() if vehicle_id not in p}

    def landing_order(self) -> list[LandingRequest]:
        """Highest priority first, then first asked, then by id (a deterministic tie-break)."""
        return sorted(self.landing.values(), key=lambda r: (-r.priority, r.t_s, r.vehicle_id))

    def merged(self) -> list[Entry]:
        """Collisions, landing requests and holding aircraft in one queue, highest priority first; at equal
        priority a collision before a landing before a holding aircraft, then the older first."""
        rank = {"collision": 0, "landing": 1, "holding": 2}
        held = set(self.holding)
        out = [Entry("collision", t.level, t.pair, t.t_s) for t in self.collisions.values()]
        out += [Entry("holding" if r.vehicle_id in held else "landing", float(r.priority), (r.vehicle_id,), r.t_s)
                for r in self.landing.values()]
        return sorted(out, key=lambda e: (-e.priority, rank[e.kind], e.t_s, e.vehicles))
