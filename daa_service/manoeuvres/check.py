"""Would flying a plan bring traffic inside a volume? The plan flown at its legs' speeds (climbing or
descending at the vehicle's limits), each intruder on its straight line, sampled each second over a horizon.
What a vehicle asks before it accepts a clearance (atc/), and what a planner can ask of its own plan."""

from __future__ import annotations

import math

import numpy as np

from .plan import Plan, Point


def path(plan: Plan, start_m: Point, horizon_s: float, climb_mps: float, descent_mps: float,
         dt_s: float = 1.0) -> np.ndarray:
    """(n, 3) positions (north, east, altitude) at 0, dt, 2·dt … ``horizon_s`` flying ``plan`` from
    ``start_m``; held at the last leg's end once it is flown."""
    pos = np.array(start_m, float)
    out = [pos.copy()]
    legs = list(plan.legs)
    t = 0.0
    while t < horizon_s - 1e-9:
        step = dt_s
        while step > 0 and legs:
            to = np.array(legs[0].to_m, float)
            d = math.hypot(*(to[:2] - pos[:2]))
            reach = legs[0].speed_mps * step
            if reach >= d:
                used = d / legs[0].speed_mps if legs[0].speed_mps > 0 else step
                pos[:2] = to[:2]
                pos[2] = _toward(pos[2], to[2], used, climb_mps, descent_mps)
                step -= used
                legs.pop(0)
            else:
                pos[:2] += (to[:2] - pos[:2]) / d * reach
                pos[2] = _toward(pos[2], to[2], step, climb_mps, descent_mps)
                step = 0.0
        t += dt_s
        out.append(pos.copy())
    return np.array(out)


def _toward(alt: float, target: float, dt: float, climb: float, descent: float) -> float:
    return min(target, alt + climb * dt) if target >= alt else max(target, alt - descent * dt)


def first_conflict(plan: Plan, start_m: Point, traffic_m: np.ndarray, traffic_v_mps: np.ndarray,
                   horizontal_m: float, vertical_m: float, horizon_s: float, climb_mps: float,
                   descent_mps: float) -> tuple[int, float, float] | None:
    """(intruder index, time s, horizontal distance m) of the first sample inside the volume, or None.
    ``traffic_*``: (k, 3) positions (north, east, altitude) and velocities (north, east, up) now."""
    traffic_m, traffic_v_mps = np.atleast_2d(traffic_m), np.atleast_2d(traffic_v_mps)
    if traffic_m.size == 0:
        return None
    own = path(plan, start_m, horizon_s, climb_mps, descent_mps)
    t = np.arange(len(own), dtype=float)[:, None, None]
    them = traffic_m[None, :, :] + t * traffic_v_mps[None, :, :]
    d = them - own[:, None, :]
    h = np.hypot(d[..., 0], d[..., 1])
    inside = (h < horizontal_m) & (np.abs(d[..., 2]) < vertical_m)
    if not inside.any():
        return None
    ti, k = np.argwhere(inside)[0]
    return int(k), float(ti), float(h[ti, k])
