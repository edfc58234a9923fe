"""Seed 002's cooperative manoeuvres, chosen by the sector of the relative collision angle. Pure.

The relative collision angle is the peer's course seen from ours, turned so that 0° is head-on:
θ = (ψ_own − ψ_peer + 180°) mod 360° (headings clockwise from north) — 0° head-on, 180° the same course (one
overtakes the other), 90° the peer crosses from our left, 270° from our right. Seen from the peer it is 360° − θ.

- **A** course collision (335°–25°) and **D** rear collision (155°–205°): the computing aircraft offsets to its
  right by the sum of both protection radii, the other holds its course and speed. In D the rear one computes.
  Where the other would pass clearly on our right already (by more than a tenth of the separation), the offset
  is to the left, the shorter way; where it passes the separation away already, both hold.
- **B** left (25°–155°): the computing aircraft speeds up and the other slows, so it passes first.
- **C** right (205°–335°): the reverse, the computing aircraft slows and the other speeds up.

B seen from the other aircraft is C, so whichever of the two computes, the one with the other on its left speeds
up: the roles do not depend on who computes. Where the seed says "the aircraft that detects the conflict" (both
do), the lower ICAO address computes. The seed's offset is from the original flight path, which in a course
collision is the other's track; here it is from where the other would pass (its straight-line closest approach),
so an encounter that is not exactly head-on still gets the seed's separation. Speed changes are the smallest
that give the separation within both aircraft's speed limits; an offset the smallest intercept angle (30°–90°)
that reaches it before the separation is lost. No such manoeuvre: no sector plan.

Then (our extension, ``resolve_plan``) the seed's rule for A and D serves every sector: one aircraft resolves
the conflict alone with its own law, the other holds its course — the lower address resolves when it has a
conflict-free velocity against the other holding, else the other. When neither has one, there is no plan (both
resolve non-cooperatively).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

HOLD, OFFSET, SPEED, RESOLVE = "hold", "offset", "speed", "resolve"
KINDS = (HOLD, OFFSET, SPEED, RESOLVE)
_INTERCEPTS_DEG = (30.0, 45.0, 60.0, 75.0, 90.0)
_SPEED_STEP_MPS = 0.25
_HORIZON_S = 240.0  # an offset's check runs to the closest approach of the offset track, at most this far


def collision_angle_deg(own_course_rad: float, peer_course_rad: float) -> float:
    """θ in [0, 360): 0 head-on, 180 the same course, 90 the peer crosses from our left."""
    return (math.degrees(own_course_rad - peer_course_rad) + 180.0) % 360.0


def sector(angle_deg: float) -> str:
    a = angle_deg % 360.0
    if 25.0 <= a < 155.0:
        return "B"
    if 155.0 <= a <= 205.0:
        return "D"
    if 205.0 < a <= 335.0:
        return "C"
    return "A"


@dataclass(frozen=True, slots=True)
class Role:
    """What one aircraft flies: ``hold`` its course and speed; ``offset`` by ``offset_m`` (positive: right) from its
    course line at the commit, at its speed; ``speed`` its course at ``speed_mps``; ``resolve`` its own law
    against the other holding."""

    kind: str
    course_rad: float
    speed_mps: float
    offset_m: float = 0.0  # right of the course line (negative: left)

    def velocity(self, cross_track_m: float = 0.0, intercept_rad: float = math.radians(45.0),
                 gain_per_s: float = 0.1) -> np.ndarray:
        """The horizontal velocity (north, east) flying the role, ``cross_track_m`` right of the course line
        (offset: toward ``offset_m`` at most at ``intercept_rad``, easing in over the last 1/gain seconds)."""
        u = np.array([math.cos(self.course_rad), math.sin(self.course_rad)])
        if self.kind != OFFSET:
            return u * self.speed_mps
        n = np.array([-u[1], u[0]])
        lateral = float(np.clip(gain_per_s * (self.offset_m - cross_track_m), -1.0, 1.0)) * math.sin(intercept_rad)
        return self.speed_mps * (math.sqrt(max(0.0, 1.0 - lateral * lateral)) * u + lateral * n)


@dataclass(frozen=True, slots=True)
class Plan:
    """The pair's agreed manoeuvres: the sector (as the computing aircraft sees it), who computes, each role."""

    sector: str
    computing: int  # ICAO address
    roles: tuple[tuple[int, Role], ...]
    intercept_rad: float = math.radians(45.0)  # an offset's intercept angle

    def role(self, icao: int) -> Role | None:
        return next((r for a, r in self.roles if a == icao), None)

    def same_manoeuvres(self, other: Plan, speed_tolerance_mps: float = 0.5) -> bool:
        """The same roles for the same aircraft (courses within 10°, speeds within the tolerance)."""
        if {a for a, _ in self.roles} != {a for a, _ in other.roles}:
            return False
        for icao, mine in self.roles:
            theirs = other.role(icao)
            if theirs.kind != mine.kind or abs(math.remainder(theirs.course_rad - mine.course_rad, math.tau)) > 0.18:
                return False
            if mine.kind == SPEED and abs(theirs.speed_mps - mine.speed_mps) > speed_tolerance_mps:
                return False
        return True


@dataclass(frozen=True, slots=True)
class Party:
    """One aircraft of the pair, in one horizontal frame (north, east metres and m/s)."""

    icao: int
    pos_m: np.ndarray  # (2,)
    vel_mps: np.ndarray  # (2,)
    min_speed_mps: float
    max_speed_mps: float
    response_s: float = 0.57  # the vehicle's lag: dead time and velocity time constant (resolution config)
    accel_mps2: float = 2.4

    def lag_s(self, velocity: np.ndarray) -> np.ndarray:
        """When a change to ``velocity`` (…, 2) takes effect, as one step: the response time and half the ramp."""
        dv = np.linalg.norm(np.asarray(velocity) - self.vel_mps, axis=-1)
        return self.response_s + 0.5 * dv / self.accel_mps2

    @property
    def course_rad(self) -> float:
        return math.atan2(float(self.vel_mps[1]), float(self.vel_mps[0]))

    @property
    def speed_mps(self) -> float:
        return float(np.hypot(*self.vel_mps))


def plan(a: Party, b: Party, separation_m: float, lookahead_s: float) -> Plan | str:
    """The sector manoeuvres for ``a`` and ``b`` keeping them ``separation_m`` apart (the sum of their protection
    radii), or why there are none. ``a`` is the aircraft that plans; the computing one is chosen as the seed says."""
    if a.speed_mps < 0.5 or b.speed_mps < 0.5:
        return "a hovering aircraft has no course to fly a sector manoeuvre on"
    s = sector(collision_angle_deg(a.course_rad, b.course_rad))
    if s in "AD":
        if s == "D":  # the rear one computes: the one that has the other ahead
            computing = a if float(np.dot(b.pos_m - a.pos_m, a.vel_mps)) > 0.0 else b
        else:
            computing = a if a.icao < b.icao else b
        other = b if computing is a else a
        return _offset_plan(s, computing, other, separation_m, lookahead_s)
    computing = a if a.icao < b.icao else b
    other = b if computing is a else a
    # The one with the other on its left (its sector B) speeds up.
    left = sector(collision_angle_deg(computing.course_rad, other.course_rad))
    fast, slow = (computing, other) if left == "B" else (other, computing)
    return _speed_plan(left, computing.icao, fast, slow, separation_m, lookahead_s)


def resolve_plan(a: Party, b: Party, sector_name: str, can_resolve) -> Plan | str:
    """One resolves alone, the other holds (see the module's docstring); ``can_resolve(x, y)``: has ``x`` a
    conflict-free velocity against ``y`` holding."""
    first, second = (a, b) if a.icao < b.icao else (b, a)
    for c, o in ((first, second), (second, first)):
        if can_resolve(c, o):
            return Plan(sector_name, c.icao, ((c.icao, Role(RESOLVE, c.course_rad, c.speed_mps)),
                                              (o.icao, Role(HOLD, o.course_rad, o.speed_mps))))
    return "neither aircraft can resolve it alone"


def _path(role: Role, party: Party, intercept_rad: float, t: np.ndarray) -> np.ndarray:
    """Where ``party`` is at times ``t`` flying ``role`` from now (north, east): its present velocity until the
    change takes effect (``Party.lag_s``), then the role — an offset along the intercept angle until it is
    reached, then parallel to the course."""
    u = np.array([math.cos(role.course_rad), math.sin(role.course_rad)])
    if role.kind != OFFSET or role.offset_m == 0.0:
        v = u * role.speed_mps
        lag = float(party.lag_s(v))
        return party.pos_m + np.minimum(t, lag)[:, None] * party.vel_mps + np.maximum(t - lag, 0.0)[:, None] * v
    n = np.array([-u[1], u[0]]) * math.copysign(1.0, role.offset_m)  # toward the offset
    lateral_speed = role.speed_mps * math.sin(intercept_rad)
    lag = float(party.lag_s(role.speed_mps * (math.cos(intercept_rad) * u + math.sin(intercept_rad) * n)))
    t_off = abs(role.offset_m) / max(lateral_speed, 1e-9)
    tm = np.maximum(t - lag, 0.0)
    along = role.speed_mps * (math.cos(intercept_rad) * np.minimum(tm, t_off) + np.maximum(tm - t_off, 0.0))
    start = party.pos_m + np.minimum(t, lag)[:, None] * party.vel_mps
    return start + along[:, None] * u + (np.minimum(tm, t_off) * lateral_speed)[:, None] * n


def separation_flown(p: Plan, a: Party, b: Party, horizon_s: float) -> float:
    """The least horizontal distance between ``a`` and ``b`` flying ``p`` from now, over ``horizon_s``."""
    ra, rb = p.role(a.icao), p.role(b.icao)
    if ra is None or rb is None:
        return 0.0
    if RESOLVE in (ra.kind, rb.kind):
        raise ValueError("a resolve plan's separation is its law's, not a fixed path's")
    t = np.arange(0.0, horizon_s + 0.5, 0.5)
    return float(np.min(np.linalg.norm(_path(ra, a, p.intercept_rad, t) - _path(rb, b, p.intercept_rad, t),
                                       axis=1)))


def _offset_plan(s: str, c: Party, o: Party, separation_m: float, lookahead_s: float) -> Plan | str:
    u = c.vel_mps / c.speed_mps
    n = np.array([-u[1], u[0]])  # to the right of the course
    rel, w = o.pos_m - c.pos_m, o.vel_mps - c.vel_mps
    t_cpa = float(np.clip(-np.dot(rel, w) / max(float(np.dot(w, w)), 1e-12), 0.0, _HORIZON_S))
    passing = float(np.dot(rel + w * t_cpa, n))  # where the other passes: right of us (+) or left (−)
    hold = Role(HOLD, o.course_rad, o.speed_mps)
    if abs(passing) >= separation_m:
        return Plan(s, c.icao, ((c.icao, Role(HOLD, c.course_rad, c.speed_mps)), (o.icao, hold)))
    # right (the seed's), so that the other passes on our left; the other way when it passes well on our right
    offset = passing + separation_m if passing <= 0.1 * separation_m else passing - separation_m
    horizon = horizon_for(lookahead_s, t_cpa)
    role = Role(OFFSET, c.course_rad, c.speed_mps, offset)
    need = required_m(separation_m, c, o)
    for deg in _INTERCEPTS_DEG:  # the gentlest intercept that keeps the separation all the way
        p = Plan(s, c.icao, ((c.icao, role), (o.icao, hold)), math.radians(deg))
        if separation_flown(p, c, o, horizon) >= need:
            return p
    side = "right" if offset > 0 else "left"
    return f"sector {s}: an offset of {abs(offset):.0f} m to the {side} cannot be reached in time"


def required_m(separation_m: float, a: Party, b: Party) -> float:
    """The separation a plan must keep: ``separation_m``, or — already closer — not much closer than now (5 %:
    what the vehicles' lag costs before any manoeuvre takes effect)."""
    return min(separation_m, 0.95 * float(np.hypot(*(b.pos_m - a.pos_m))))


def horizon_for(lookahead_s: float, t_cpa_s: float) -> float:
    """How far ahead a plan is checked: past the closest approach by a lookahead, within ``_HORIZON_S``."""
    return min(_HORIZON_S, max(lookahead_s, t_cpa_s + lookahead_s))


def _speed_plan(s: str, computing: int, fast: Party, slow: Party, separation_m: float,
                lookahead_s: float) -> Plan | str:
    top = max(fast.max_speed_mps - fast.speed_mps, 0.0)
    bottom = max(slow.speed_mps - slow.min_speed_mps, 0.0)
    steps = np.arange(0.0, max(top, bottom) + _SPEED_STEP_MPS, _SPEED_STEP_MPS)
    s_fast = np.minimum(fast.speed_mps + steps, fast.max_speed_mps)
    s_slow = np.maximum(slow.speed_mps - steps, slow.min_speed_mps)
    t = np.arange(0.0, _HORIZON_S + 0.5, 0.5)

    def flown(party: Party, speeds: np.ndarray) -> np.ndarray:  # (steps, T, 2), as _path flies a speed role
        v = speeds[:, None] * (party.vel_mps / party.speed_mps)
        lag = party.lag_s(v)[:, None, None]
        tt = t[None, :, None]
        return party.pos_m + np.minimum(tt, lag) * party.vel_mps + np.maximum(tt - lag, 0.0) * v[:, None, :]

    gap = np.linalg.norm(flown(slow, s_slow) - flown(fast, s_fast), axis=-1).min(axis=1)
    ok = np.flatnonzero(gap >= required_m(separation_m, fast, slow))
    if not len(ok):
        return f"sector {s}: no speed change within the limits gives {separation_m:.0f} m"
    k = int(ok[0])
    roles = ((fast.icao, Role(SPEED, fast.course_rad, float(s_fast[k]))),
             (slow.icao, Role(SPEED, slow.course_rad, float(s_slow[k]))))
    return Plan(s, computing, roles)
