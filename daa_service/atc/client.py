"""A vehicle's side of the traffic agent: its landing request, the clearances it is given — checked, then
accepted (a plan for the commander) or refused with the reason — and the stage it reports. Pure: the service
feeds it the clearance, the wall clock, the pad in its local frame and a conflict check against its tracks."""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from .. import angles
from ..manoeuvres import path_stretch, speed
from ..manoeuvres.plan import Leg, Plan, Point, Route
from .clearance import Ack, Clearance
from .landing import Pad

log = logging.getLogger(__name__)
AVOID_RUN_M = 250.0  # an avoid clearance's offset leg
AVOID_TURN_RAD = math.radians(60.0)
AVOID_HEIGHT_M = 20.0
CLOCK_SKEW_S = 5.0  # a clearance issued this far in our future is still taken (the agent's clock runs ahead)


@dataclass(frozen=True, slots=True)
class Fly:
    """What an accepted clearance asks: fly ``plan`` (None: stop the one flown and go back to the route)."""

    plan: Plan | None


class LandingClient:
    def __init__(self, vehicle_id: str) -> None:
        self.vehicle_id = vehicle_id
        self.priority = -1  # no request
        self.phase = ""  # "", "requested", "holding", "cleared", "landing", "landed"
        self.last_seq = 0
        self.hold_slot = 0  # the holding fix of the last enter-holding accepted
        self.rejected: dict[str, int] = {}  # malformed, stale, not ours… by reason
        self.refused = 0  # valid clearances refused (unsafe or out of order)

    def request(self, priority: int) -> None:
        if not 0 <= priority <= 4:
            raise ValueError(f"landing priority {priority}: 0 (normal) … 4 (emergency)")
        self.priority = priority
        if self.phase in ("", "landed"):
            self.phase = "requested"
        log.info("landing requested, priority %d", priority)

    def cancel(self) -> None:
        """Withdraw the landing request: the agent takes us out of its queue (and out of holding, with a
        leave-holding clearance); once cleared to land it is too late (the approach is flown)."""
        if self.phase in ("cleared", "landing", "landed"):
            raise ValueError(f"landing request not withdrawn: already {self.phase}")
        self.priority = -1
        if self.phase == "requested":
            self.phase = ""
        log.info("landing request withdrawn")

    def reject(self, reason: str) -> None:
        self.rejected[reason] = self.rejected.get(reason, 0) + 1

    def handle(self, c: Clearance, wall_s: float, pad: Pad | None, here_m: Point, heading_rad: float,
               remaining: tuple[Leg, ...], conflict: Callable[[Plan], str], route_m: Point | None = None,
               speed_mps: float = 0.0, then_mode: str = "") -> tuple[Ack | None, Fly | None]:
        """The answer to a clearance (None for one not to be answered: not ours, a repeat) and what to fly.
        ``remaining``: the legs still to fly of the plan being flown (an avoid returns to them);
        ``conflict(plan)``: why flying it would lose well clear of tracked traffic, or ""; ``route_m`` and
        ``speed_mps``: the route's waypoint AUTO flies to and our speed now (an absorb-delay plans to them);
        ``then_mode``: the mode the plan being flown hands over to at its end (an avoid that returns to an approach
        still ends in LAND)."""
        if c.vehicle_id != self.vehicle_id:
            self.reject("for another vehicle")
            return None, None
        if c.seq <= self.last_seq:
            return (Ack(self.vehicle_id, c.seq, True, "already accepted"), None) if c.seq == self.last_seq \
                else (None, None)  # a repeat of the last is answered again; an older one is superseded
        age = wall_s - c.issued_wall_s
        if age > c.valid_s or age < -CLOCK_SKEW_S:
            self.reject("expired")
            return Ack(self.vehicle_id, c.seq, False, f"expired: issued {age:.0f} s ago, valid {c.valid_s:.0f} s"), None
        why, plan = self._plan(c, pad, here_m, heading_rad, remaining, route_m, speed_mps, then_mode)
        if not why and plan is not None:
            why = conflict(plan)
        if why:
            self.refused += 1
            log.warning("clearance %s #%d refused: %s", c.kind, c.seq, why)
            self.last_seq = c.seq
            return Ack(self.vehicle_id, c.seq, False, why), None
        self.last_seq = c.seq
        if c.kind == "enter_holding":
            self.hold_slot = c.hold_slot
        self.phase = {"clear_to_land": "cleared", "enter_holding": "holding",
                      "leave_holding": "requested" if self.priority >= 0 else ""}.get(c.kind, self.phase)
        log.info("clearance %s #%d accepted: %s", c.kind + (f" {c.avoid}" if c.avoid else ""), c.seq, c.reason)
        return Ack(self.vehicle_id, c.seq, True, ""), Fly(plan)

    def replan(self, pad: Pad | None, here_m: Point) -> Plan | None:
        """The plan the clearance in force asks for, from ``here_m``: the approach while cleared to land, the way
        to the fix and round it while holding; None for any other phase (an avoid or a delay answers the traffic
        of its moment and is not flown again). For a plan given up on the way (a gap in the position): the
        clearance still stands, and the agent counts on it being flown."""
        if pad is None:
            return None
        if self.phase == "cleared":
            return pad.approach(here_m)
        if self.phase == "holding":
            return pad.holding(self.hold_slot, here_m)
        return None

    def _plan(self, c: Clearance, pad: Pad | None, here_m: Point, heading_rad: float, remaining: tuple[Leg, ...],
              route_m: Point | None, speed_mps: float, then_mode: str = "") -> tuple[str, Plan | None]:
        if c.kind in ("clear_to_land", "enter_holding") and pad is None:
            return "no pad configured ([atc] pad_*)", None
        if c.kind == "clear_to_land":
            if self.phase not in ("requested", "holding"):
                return f"no landing requested (phase {self.phase or 'none'})", None
            return "", pad.approach(here_m)
        if c.kind == "enter_holding":  # (a vehicle cleared may be re-sequenced behind an emergency)
            if self.phase not in ("requested", "holding", "cleared"):
                return f"no landing requested (phase {self.phase or 'none'})", None
            return "", pad.holding(c.hold_slot, here_m)
        if c.kind == "leave_holding":
            if self.phase != "holding":
                return "not holding", None
            return "", None
        if self.phase in ("landing", "landed"):
            return "landing: not to be moved", None
        if c.kind == "absorb_delay":
            if route_m is None or speed_mps < 1.0:
                return "no route being flown to absorb a delay on", None
            try:
                return "", absorb_delay_plan(here_m, route_m, speed_mps, c.delay_s)
            except ValueError as exc:
                return str(exc), None
        return "", avoid_plan(c.avoid, here_m, heading_rad, remaining, then_mode=then_mode)


def avoid_plan(kind: str, here_m: Point, heading_rad: float, remaining: tuple[Leg, ...],
               speed_mps: float = 8.0, then_mode: str = "") -> Plan:
    """The agent's avoid: 60° right for a turn (the seed's "turn left/right"), a climb or descent on course,
    then on to the rest of what was being flown, and to the mode it ends in (``then_mode``: LAND after an
    approach); nothing being flown: the plan ends and the route resumes."""
    here = np.array(here_m, float)
    if kind in ("turn_right", "turn_left"):
        sign = 1.0 if kind == "turn_right" else -1.0
        ne = here[:2] + AVOID_RUN_M * angles.direction(heading_rad + sign * AVOID_TURN_RAD)
        alt = here[2]
    else:
        ne = here[:2] + AVOID_RUN_M * angles.direction(heading_rad)
        alt = here[2] + (AVOID_HEIGHT_M if kind == "climb" else -AVOID_HEIGHT_M)
    speed = remaining[0].speed_mps if remaining else speed_mps
    legs = (Leg((float(ne[0]), float(ne[1]), float(alt)), speed), *remaining)
    return Plan(f"avoid_{kind}", legs, 0, 0.0, f"{kind.replace('_', ' ')} on the traffic agent's clearance",
                then_mode=then_mode if remaining else "")


def absorb_delay_plan(here_m: Point, route_m: Point, speed_mps: float, delay_s: float,
                      min_speed_fraction: float = 0.5) -> Plan:
    """Seed 002's preference for sequencing: a speed reduction to the route's waypoint first; what it cannot
    absorb, a symmetric path stretch flown at the reduced speed (as its trombone and path stretch do)."""
    route = Route((route_m,), speed_mps)
    slow = speed.speed_reduction(here_m, route, 0, 0, delay_s, min_speed_fraction * speed_mps)
    rest = delay_s - slow.delay_s
    if rest <= 0.5:
        return slow
    v = slow.legs[0].speed_mps
    stretch = path_stretch.symmetric_for_delay(here_m, route_m, 0, v, rest)
    return Plan("speed_reduction+symmetric_path_stretch", stretch.legs, 0, slow.delay_s + stretch.delay_s,
                f"{slow.note}; {stretch.note}")
