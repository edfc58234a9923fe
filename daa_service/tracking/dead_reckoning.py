"""The tracker role without filters (``[tracking] enabled = false``): each intruder's latest report,
dead-reckoned to now at its reported velocity, dropped after ``traffic_timeout_s`` of silence."""

from __future__ import annotations

import numpy as np

from .. import geo
from ..model import OwnshipState, TrafficReport
from .manager import TrackView


class DeadReckoning:
    def __init__(self, timeout_s: float) -> None:
        self._timeout_s = timeout_s
        self.latest: dict[str, TrafficReport] = {}

    def step(self, now_s: float, reports: list[TrafficReport], ownship: OwnshipState | None = None) -> list[str]:
        """Keep the newest report per key; returns the keys silent for longer than the timeout (dropped)."""
        for r in reports:
            old = self.latest.get(r.key)
            if old is None or r.t_s >= old.t_s:
                self.latest[r.key] = r
        gone = [k for k, r in self.latest.items() if now_s - r.t_s > self._timeout_s]
        for key in gone:
            del self.latest[key]
        return gone

    def predict_all(self, now_s: float, ownship: OwnshipState) -> TrackView:
        traffic = list(self.latest.values())
        anchor = geo.Anchor(ownship.lat_deg, ownship.lon_deg, ownship.alt_msl_m)
        n = len(traffic)
        vel = np.zeros((n, 3))
        pos = np.zeros((n, 3))
        if n:
            pos = np.column_stack(geo.to_ned(anchor, np.array([r.lat_deg for r in traffic]),
                                             np.array([r.lon_deg for r in traffic]),
                                             np.array([r.alt_m for r in traffic])))
            vel = np.array([[r.vn_mps, r.ve_mps, r.vd_mps] if r.has_velocity else [0.0, 0.0, 0.0]
                            for r in traffic])
            age = np.array([now_s - r.t_s for r in traffic])
            own_v = np.array([ownship.vn_mps, ownship.ve_mps, ownship.vd_mps])
            pos = pos + vel * age[:, None] - own_v * (now_s - ownship.t_s)
        return TrackView(now_s, tuple(r.key for r in traffic), tuple(r.icao for r in traffic), pos, vel, None, None,
                         np.zeros(n, dtype=bool))

    def summary(self) -> dict:
        return {"dead_reckoned": len(self.latest)}
