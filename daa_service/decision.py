"""The decision tick's pure core: snapshot → threats → advisory, with asymmetric hysteresis.

Escalate at once (the first tick a conflict is predicted), de-escalate only after every threat has stayed clear
for ``clear_hold_s`` — judged against the velocity the vehicle will fly once we hand back (the one it had when
we took over), not the escape velocity, or the conflict would look solved the moment we turn away. That is the
AUTO ↔ AVOID_ADSB flip-flop seen in ArduPilot SITL that this avoids.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import geo
from .config import DetectionConfig, ResolutionConfig
from .detection.cpa import Cpa, cylinder_conflict, horizontal_cpa
from .model import Advisory, OwnshipState, Threat, ThreatLevel, TrafficReport
from .resolution import Encounter, Law, make_law

# Beyond this horizontal miss on the resume velocity a converging intruder no longer holds our control.
_RELEASE_MARGIN = 1.5


@dataclass(frozen=True, slots=True)
class Snapshot:
    """Every intruder predicted to ``t_s`` relative to the ownship, as arrays for vectorised detection."""

    t_s: float
    ownship: OwnshipState
    keys: tuple[str, ...]
    icaos: tuple[int | None, ...]
    rel_position_m: np.ndarray  # (N, 3) NED
    velocity_mps: np.ndarray  # (N, 3) NED, absolute

    @property
    def own_velocity_mps(self) -> np.ndarray:
        o = self.ownship
        return np.array([o.vn_mps, o.ve_mps, o.vd_mps])


def snapshot(now_s: float, ownship: OwnshipState, traffic: list[TrafficReport]) -> Snapshot:
    """Dead-reckon each intruder's latest report to ``now_s`` (the tracking issue replaces this with filters)."""
    anchor = geo.Anchor(ownship.lat_deg, ownship.lon_deg, ownship.alt_msl_m)
    n = len(traffic)
    vel = np.zeros((n, 3))
    pos = np.zeros((n, 3))
    if n:
        lat = np.array([r.lat_deg for r in traffic])
        lon = np.array([r.lon_deg for r in traffic])
        alt = np.array([r.alt_m for r in traffic])
        pos = np.column_stack(geo.to_ned(anchor, lat, lon, alt))
        vel = np.array([[r.vn_mps, r.ve_mps, r.vd_mps] if r.has_velocity else [0.0, 0.0, 0.0] for r in traffic])
        age = np.array([now_s - r.t_s for r in traffic])
        own_age = now_s - ownship.t_s
        own_v = np.array([ownship.vn_mps, ownship.ve_mps, ownship.vd_mps])
        pos = pos + vel * age[:, None] - own_v * own_age
    return Snapshot(now_s, ownship, tuple(r.key for r in traffic), tuple(r.icao for r in traffic), pos, vel)


def assess(snap: Snapshot, own_velocity: np.ndarray, cfg: DetectionConfig) -> tuple[Cpa, np.ndarray]:
    rel_v = snap.velocity_mps - own_velocity
    cpa = horizontal_cpa(snap.rel_position_m, rel_v, cfg.lookahead_s)
    conflict = cylinder_conflict(cpa, snap.rel_position_m, cfg.horizontal_protection_m,
                                 cfg.vertical_protection_m)
    return cpa, conflict


def threats(snap: Snapshot, cpa: Cpa, conflict: np.ndarray, lookahead_s: float) -> list[Threat]:
    """Most urgent first: conflicts by time to closest approach, then the rest by range."""
    out = []
    for i, key in enumerate(snap.keys):
        level = ThreatLevel.NONE
        if conflict[i]:
            level = ThreatLevel.HIGH if cpa.time_s[i] <= lookahead_s / 2 else ThreatLevel.LOW
        out.append(Threat(key, snap.icaos[i], level, float(cpa.range_m[i]), float(cpa.time_s[i]),
                          float(cpa.horizontal_m[i]), float(cpa.vertical_m[i])))
    out.sort(key=lambda t: (-t.level, t.time_to_cpa_s if t.level else t.range_m))
    return out


@dataclass(frozen=True, slots=True)
class Decision:
    t_s: float
    threats: list[Threat]
    advisory: Advisory | None
    avoiding: bool
    reason: str


class Decider:
    """Owns when avoidance starts and ends; the law says how to fly meanwhile."""

    def __init__(self, detection: DetectionConfig, resolution: ResolutionConfig, law: Law | None = None) -> None:
        self._det = detection
        self._res = resolution
        self.law = law or make_law(resolution)
        self._resume_velocity: np.ndarray | None = None
        self._clear_since: float | None = None
        self._active_key: str | None = None

    @property
    def avoiding(self) -> bool:
        return self._resume_velocity is not None

    def reset(self) -> None:
        """Forget the encounter (the commander lost or gave up control)."""
        self._resume_velocity = None
        self._clear_since = None
        self._active_key = None

    def step(self, snap: Snapshot) -> Decision:
        now = snap.t_s
        own_v = snap.own_velocity_mps
        cpa, conflict = assess(snap, own_v, self._det)
        ranked = threats(snap, cpa, conflict, self._det.lookahead_s)
        if not self.avoiding:
            if not conflict.any():
                return Decision(now, ranked, None, False, "clear")
            self._resume_velocity = own_v.copy()
            self._clear_since = None
            reason = f"conflict with {ranked[0].key}: horizontal miss {ranked[0].horizontal_miss_m:.0f} m " \
                     f"in {ranked[0].time_to_cpa_s:.1f} s"
        else:
            still = conflict.copy()
            r_cpa, r_conflict = assess(snap, self._resume_velocity, self._det)
            converging = (r_cpa.time_s > 0) & (r_cpa.horizontal_m < _RELEASE_MARGIN * self._det.horizontal_protection_m) \
                & (r_cpa.vertical_m < _RELEASE_MARGIN * self._det.vertical_protection_m)
            still |= r_conflict | converging
            if still.any():
                self._clear_since = None
                reason = "avoiding"
            else:
                self._clear_since = now if self._clear_since is None else self._clear_since
                if now - self._clear_since >= self._res.clear_hold_s:
                    self.reset()
                    return Decision(now, ranked, None, False, f"clear of conflict for {self._res.clear_hold_s:g} s")
                reason = "clear, holding"
        # Resolve the most urgent threat among those that hold us (the arbiter of the resolution issue refines this).
        index = {k: i for i, k in enumerate(snap.keys)}
        top = ranked[0]
        if self._active_key in index and ranked[0].level == ThreatLevel.NONE:
            top = next(t for t in ranked if t.key == self._active_key)
        self._active_key = top.key
        i = index[top.key]
        enc = Encounter(snap.rel_position_m[i], snap.velocity_mps[i], own_v, snap.ownship.alt_rel_m)
        setpoint = self.law.resolve(now, enc)
        return Decision(now, ranked, Advisory(self.law.name, setpoint, top, reason), True, reason)
