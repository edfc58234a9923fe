"""A fleet of fake vehicles from one scenario, so a fleet can be flown on one machine (``daa-service
fake-vehicle --fleet N``): each vehicle the scenario's, its home moved onto a circle round the scenario's home
(the fleet's pad, say), its mission kept as offsets from its own home, without the scripted intruders (the
others are each one's traffic)."""

from __future__ import annotations

import dataclasses
import math

from .. import geo
from .scenario import Scenario

FLEET_ICAO = 0xA7C000  # vehicle k is heard by the others as FLEET_ICAO + k


def fleet_scenarios(scenario: Scenario, n: int, radius_m: float = 900.0) -> list[Scenario]:
    if n < 1:
        raise ValueError(f"a fleet of {n}: at least one vehicle")
    v = scenario.vehicle
    home = geo.Anchor(v.home_lat_deg, v.home_lon_deg, v.home_alt_msl_m)
    out = []
    for k in range(n):
        b = math.radians(45.0 + 360.0 * k / n)
        lat, lon, _ = geo.from_ned(home, radius_m * math.cos(b), radius_m * math.sin(b), 0.0)
        spec = dataclasses.replace(v, home_lat_deg=float(lat), home_lon_deg=float(lon), seed=v.seed + k)
        out.append(Scenario(f"{scenario.name}-{k + 1}", scenario.duration_s, spec, ()))
    return out


def fleet_endpoints(listen: str, n: int) -> list[str]:
    """``tcpin:host:port`` → the same host on ports port … port + n − 1."""
    kind, host, port = listen.rsplit(":", 2)
    return [f"{kind}:{host}:{int(port) + k}" for k in range(n)]
