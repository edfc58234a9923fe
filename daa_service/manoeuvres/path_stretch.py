"""Path stretch (seed 002, manoeuvre D): one auxiliary waypoint between the vehicle and its return waypoint.

Symmetric: the auxiliary waypoint on the perpendicular bisector of the line to the return waypoint, a
one-parameter family by the turn angle off that line (or solved for a delay). Elliptic, constant delay: every
auxiliary waypoint P with |AP| + |PB| = S lies on the ellipse with foci A (the vehicle) and B (the return
waypoint); the turn angle picks one, so different turns give the same time to the return waypoint.
"""

from __future__ import annotations

import math

from .. import angles
from .plan import Leg, Plan, Point, distance, horizontal

_MAX_TURN_RAD = math.radians(80.0)  # beyond this the "stretch" flies away from the return waypoint


def _side(side: str) -> float:
    if side not in ("right", "left"):
        raise ValueError(f"side must be 'right' or 'left', got {side!r}")
    return 1.0 if side == "right" else -1.0


def symmetric(start_m: Point, return_m: Point, return_item: int, speed_mps: float, turn_rad: float,
              side: str = "right") -> Plan:
    """The auxiliary waypoint where a turn of ``turn_rad`` off the line to the return waypoint meets its
    perpendicular bisector."""
    if not 0 < turn_rad <= _MAX_TURN_RAD:
        raise ValueError(f"turn angle must be in (0, {math.degrees(_MAX_TURN_RAD):.0f}°]")
    a, b = horizontal(start_m), horizontal(return_m)
    half = 0.5 * distance(a, b)
    if half == 0:
        raise ValueError("the return waypoint is where the vehicle is")
    u = (b - a) / (2 * half)
    normal = angles.rotate(u, _side(side) * math.pi / 2)
    aux = a + half * u + half * math.tan(turn_rad) * normal
    alt = 0.5 * (start_m[2] + return_m[2])
    legs = (Leg((float(aux[0]), float(aux[1]), alt), speed_mps), Leg(return_m, speed_mps))
    extra = 2 * half / math.cos(turn_rad) - 2 * half
    return Plan("symmetric_path_stretch", legs, return_item, extra / speed_mps,
                f"{math.degrees(turn_rad):.0f}° {side}, {extra:.0f} m longer")


def symmetric_for_delay(start_m: Point, return_m: Point, return_item: int, speed_mps: float, delay_s: float,
                        side: str = "right") -> Plan:
    """The symmetric stretch that arrives ``delay_s`` later at ``speed_mps``."""
    if not delay_s > 0:
        raise ValueError("a path stretch absorbs a positive delay")
    length = distance(start_m, return_m)
    stretched = length + delay_s * speed_mps
    turn = math.acos(length / stretched) if stretched > 0 else 0.0
    if turn > _MAX_TURN_RAD:
        raise ValueError(f"a {delay_s:.0f} s delay needs a {math.degrees(turn):.0f}° stretch: too wide")
    return symmetric(start_m, return_m, return_item, speed_mps, turn, side)


def elliptic(start_m: Point, heading_rad: float, return_m: Point, return_item: int, speed_mps: float,
             delay_s: float, turn_rad: float) -> Plan:
    """Constant delay: the auxiliary waypoint on the ellipse |AP| + |PB| = |AB| + delay·speed, reached by
    turning ``turn_rad`` (signed, right positive) off the current heading."""
    if not delay_s > 0:
        raise ValueError("a path stretch absorbs a positive delay")
    a, b = horizontal(start_m), horizontal(return_m)
    length = distance(a, b)
    s = length + delay_s * speed_mps
    u = angles.direction(heading_rad + turn_rad)
    # P = A + r·u on the ellipse: r + |B − A − r·u| = S  ⇒  r = (S² − L²) / (2·(S − u·(B − A)))
    r = (s * s - length * length) / (2.0 * (s - float(u @ (b - a))))
    aux = a + r * u
    alt = 0.5 * (start_m[2] + return_m[2])
    legs = (Leg((float(aux[0]), float(aux[1]), alt), speed_mps), Leg(return_m, speed_mps))
    return Plan("elliptic_path_stretch", legs, return_item, delay_s,
                f"{math.degrees(turn_rad):+.0f}° off the heading, {r:.0f} m out, {s - length:.0f} m longer")

