"""The fake vehicle's scripted intruders: flown in its physics steps, reported as ADS-B at each one's own rate
with noise, dropouts and latency (what an ADSB_VEHICLE message then carries)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .. import geo
from . import scenario as sc


@dataclass(frozen=True, slots=True)
class AdsbReport:
    spec: sc.IntruderSpec
    lat_deg: float
    lon_deg: float
    alt_msl_m: float
    heading_deg: float
    ground_speed_mps: float
    climb_mps: float


class ScriptedTraffic:
    def __init__(self, scenario: sc.Scenario, seed: int) -> None:
        v = scenario.vehicle
        self.intruders = [(spec, sc.initial_state(spec, v)) for spec in scenario.intruders]
        self._next_report = [spec.appears_s for spec in scenario.intruders]
        self.rng = np.random.default_rng(seed)

    def step(self, t: float, dt: float) -> None:
        for spec, st in self.intruders:
            sc.step_intruder(st, spec, t, dt)

    def positions(self) -> list[np.ndarray]:
        return [st.pos.copy() for _, st in self.intruders]

    def reports(self, t: float, home: geo.Anchor) -> list[AdsbReport]:
        """The reports due at ``t`` (each intruder at its own rate; dropped ones are skipped)."""
        out = []
        for i, (spec, st) in enumerate(self.intruders):
            if t < self._next_report[i]:
                continue
            self._next_report[i] = t + 1.0 / spec.report_hz
            if spec.dropout_probability and self.rng.random() < spec.dropout_probability:
                continue
            pos = st.pos - sc.velocity(st) * spec.latency_s  # the report describes where it was
            vel = sc.velocity(st)
            if spec.position_noise_m:
                pos = pos + self.rng.normal(0.0, spec.position_noise_m, 3) * np.array([1.0, 1.0, 0.5])
            if spec.velocity_noise_mps:
                vel = vel + self.rng.normal(0.0, spec.velocity_noise_mps, 3)
            lat, lon, alt = geo.from_ned(home, *pos)
            out.append(AdsbReport(spec, float(lat), float(lon), float(alt),
                                  math.degrees(math.atan2(vel[1], vel[0])) % 360.0, float(np.hypot(vel[0], vel[1])),
                                  float(-vel[2])))
        return out
