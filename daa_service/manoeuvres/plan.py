"""A manoeuvre's plan: legs to fly from where the vehicle is, each to a point at a speed, the last one ending
where the route is rejoined. Plain data; every planner in this package returns one.

Points are local (north, east, altitude up) in metres, the frame of :mod:`daa_service.angles` with height up.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

Point = tuple[float, float, float]  # north m, east m, altitude m (up)


@dataclass(frozen=True, slots=True)
class Leg:
    to_m: Point
    speed_mps: float  # horizontal; the altitude changes at the vehicle's climb/descent limit on the way


@dataclass(frozen=True, slots=True)
class Plan:
    kind: str  # the catalogue's name: "speed_reduction", "trombone", "vector_turn", …
    legs: tuple[Leg, ...]
    rejoin_item: int  # the route's waypoint flown to after the last leg (AUTO resumes there)
    delay_s: float  # time to the rejoin point against the route flown as planned (negative: earlier)
    note: str = ""
    then_mode: str = ""  # the mode handed to at the end instead of the one taken from ("LAND" after an approach)

    def points(self, start_m: Point) -> np.ndarray:
        return np.array([start_m, *(leg.to_m for leg in self.legs)], dtype=float)

    def length_m(self, start_m: Point) -> float:
        """Horizontal path length from ``start_m`` through every leg."""
        p = self.points(start_m)
        return float(np.hypot(*np.diff(p[:, :2], axis=0).T).sum())

    def duration_s(self, start_m: Point) -> float:
        p = self.points(start_m)
        d = np.hypot(*np.diff(p[:, :2], axis=0).T)
        return float(sum(di / leg.speed_mps for di, leg in zip(d, self.legs)))


@dataclass(frozen=True, slots=True)
class Route:
    """The mission the manoeuvre leaves and rejoins: waypoints and the speed each leg is flown at."""

    waypoints_m: tuple[Point, ...]
    speed_mps: float

    def __post_init__(self) -> None:
        if len(self.waypoints_m) == 0:
            raise ValueError("a route needs at least one waypoint")
        if not self.speed_mps > 0:
            raise ValueError(f"route speed must be positive, got {self.speed_mps}")

    def length_m(self, start_m: Point, from_item: int, to_item: int) -> float:
        """Horizontal distance from ``start_m`` along the route through items ``from_item`` … ``to_item``."""
        pts = np.array([start_m, *self.waypoints_m[from_item:to_item + 1]], dtype=float)
        return float(np.hypot(*np.diff(pts[:, :2], axis=0).T).sum())


def horizontal(p) -> np.ndarray:
    return np.array([float(p[0]), float(p[1])])


def distance(a, b) -> float:
    return math.hypot(float(b[0]) - float(a[0]), float(b[1]) - float(a[1]))


def point(ne, alt: float) -> Point:
    return (float(ne[0]), float(ne[1]), float(alt))
