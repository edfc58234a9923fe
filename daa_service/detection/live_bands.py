"""DAIDALUS direction bands around the ownship from the tracker's picture: what the status bus shows an operator
(which headings stay clear of each alert level's volume), the same engine as ``daa-service bands``. Pure.

The engine works in DAIDALUS's frame (east, north, up; the ownship at the origin at its altitude); the picture
is NED relative to the ownship, so the conversion is a swap and a sign. Its hysteresis is carried from call to
call, as DAIDALUS carries it from step to step. Only the ``max_traffic`` nearest tracks count: the bands are for
a person to read, and the engine's cost grows with every intruder.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .daidalus_bands import BandsEngine, Ownship, Traffic, load_bands_conf
from .detector import alerter_path


@dataclass(frozen=True, slots=True)
class DirectionBands:
    t_s: float
    track_deg: float  # the ownship's ground track, clockwise from north
    region: str  # the region its track is in
    bands: tuple[tuple[float, float, str], ...]  # (from, to, region), degrees clockwise from north
    preferred: str  # "left" or "right"
    traffic: int  # tracks the bands were computed against


class LiveBands:
    def __init__(self, alerter: str, max_traffic: int = 10) -> None:
        self.engine = BandsEngine(load_bands_conf(alerter_path(alerter)), ("hdir",))
        self.max_traffic = max_traffic
        self._levels: dict[str, int] = {}

    def step(self, t_s: float, keys: tuple[str, ...], rel_ned: np.ndarray, vel_ned: np.ndarray,
             own_vel_ned: np.ndarray, own_alt_m: float, levels: dict[str, int]) -> DirectionBands:
        """``levels``: each track's alert level this tick (DAIDALUS's early alerting time applies to the level
        an intruder already had at the previous call)."""
        rel_ned, vel_ned = np.atleast_2d(rel_ned), np.atleast_2d(vel_ned)
        order = np.argsort(np.hypot(rel_ned[:, 0], rel_ned[:, 1]))[:self.max_traffic] if len(keys) else []
        enu = np.array([1, 0, 2])  # (north, east, down) → (east, north, up) after the sign of down
        sign = np.array([1.0, 1.0, -1.0])
        own = Ownship(np.array([0.0, 0.0, own_alt_m]), np.asarray(own_vel_ned, float)[enu] * sign)
        traffic = []
        for i in order:
            s = rel_ned[i][enu] * sign + np.array([0.0, 0.0, own_alt_m])
            traffic.append((Traffic(s, vel_ned[i][enu] * sign), 1, self._levels.get(keys[i], -1)))
        b = self.engine.step(t_s, own, traffic)["hdir"]
        self._levels = {keys[i]: int(levels.get(keys[i], 0)) for i in order}
        deg = 180.0 / math.pi
        return DirectionBands(t_s, round(b.value * deg, 1), b.region,
                              tuple((round(x.low * deg, 1), round(x.high * deg, 1), x.region) for x in b.bands),
                              "right" if b.preferred_up else "left", len(traffic))
