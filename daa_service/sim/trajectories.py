"""Synthetic aircraft trajectories and an ADS-B-like sensor, for the tracking benchmark and encounter sets.

A trajectory is a sequence of legs (straight, coordinated turn, climb/descent) flown with a small white-noise
acceleration, integrated finely; the sensor samples it at a rate with position/velocity noise, dropouts and
latency. Seeded and pure: the same seed gives the same data.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True, slots=True)
class Truth:
    t_s: np.ndarray  # (K,)
    pos: np.ndarray  # (K, 3) NED
    vel: np.ndarray  # (K, 3)
    kind: str
    emitter_type: int


@dataclass(frozen=True, slots=True)
class SensorSpec:
    rate_hz: float = 1.0
    pos_sigma_m: float = 15.0
    alt_sigma_m: float = 10.0
    vel_sigma_mps: float = 1.5
    vs_sigma_mps: float = 1.0
    dropout: float = 0.05
    latency_s: float = 0.5  # reports arrive late (their timestamps are the true sample times)


def fly_legs(legs: list[tuple[str, float, float]], speed: float, start: np.ndarray, heading: float,
             rng: np.random.Generator, accel_density: float, dt: float = 0.05) -> tuple[np.ndarray, ...]:
    """``legs``: (kind, duration_s, value): "straight" (value unused), "turn" (deg/s), "climb" (m/s up)."""
    pos, vs = start.astype(float).copy(), 0.0
    ts, ps, vels = [], [], []
    t = 0.0
    sigma = math.sqrt(accel_density / dt)  # discrete white acceleration of the given spectral density
    v_h = np.array([speed * math.cos(heading), speed * math.sin(heading)])
    for kind, duration, value in legs:
        steps = int(round(duration / dt))
        for _ in range(steps):
            if kind == "turn":
                w = math.radians(value) * dt
                c, s = math.cos(w), math.sin(w)
                v_h = np.array([c * v_h[0] - s * v_h[1], s * v_h[0] + c * v_h[1]])
            target_vs = value if kind == "climb" else 0.0
            vs += float(np.clip(target_vs - vs, -1.0 * dt, 1.0 * dt))  # 1 m/s² to change vertical speed
            noise = rng.normal(0.0, sigma, 3) * np.array([1.0, 1.0, 0.3])
            v_h = v_h + noise[:2] * dt
            vs += noise[2] * dt
            vel = np.array([v_h[0], v_h[1], -vs])
            pos = pos + vel * dt
            t += dt
            ts.append(t)
            ps.append(pos.copy())
            vels.append(vel)
    return np.array(ts), np.array(ps), np.array(vels)


def random_truth(rng: np.random.Generator, kind: str, duration_s: float = 120.0, accel_density: float = 0.05) -> Truth:
    """A general-aviation (40–80 m/s) or drone (10–30 m/s) trajectory: straight, turning or climbing."""
    ga = kind.startswith("ga")
    speed = rng.uniform(40, 80) if ga else rng.uniform(10, 30)
    start = np.array([rng.uniform(-5000, 5000), rng.uniform(-5000, 5000), -rng.uniform(150, 1500)])
    heading = rng.uniform(0, 2 * math.pi)
    third = duration_s / 3
    if kind.endswith("turn"):
        rate = rng.choice([-1, 1]) * rng.uniform(1.5, 3.0)
        legs = [("straight", third, 0.0), ("turn", third, rate), ("straight", third, 0.0)]
    elif kind.endswith("climb"):
        legs = [("straight", third, 0.0), ("climb", third, rng.choice([-1, 1]) * rng.uniform(2, 5)),
                ("straight", third, 0.0)]
    else:
        legs = [("straight", duration_s, 0.0)]
    t, p, v = fly_legs(legs, speed, start, heading, rng, accel_density)
    return Truth(t, p, v, kind, 1 if ga else 14)


def observe(times: np.ndarray, truth_at, spec: SensorSpec, rng: np.random.Generator):
    """The sensor at ``times``: dropouts, then position/velocity noise on ``truth_at(t) -> (pos, vel)``, then
    latency. Returns (arrival time, sample time, position, velocity) arrays."""
    t = times[rng.random(len(times)) >= spec.dropout]
    pos, vel = truth_at(t)
    pos = pos + rng.normal(0, 1, (len(t), 3)) * np.array([spec.pos_sigma_m, spec.pos_sigma_m, spec.alt_sigma_m])
    vel = vel + rng.normal(0, 1, (len(t), 3)) * np.array([spec.vel_sigma_mps, spec.vel_sigma_mps, spec.vs_sigma_mps])
    arrival = t + spec.latency_s * rng.uniform(0.5, 1.5, len(t))
    return arrival, t, pos, vel


def sense(truth: Truth, spec: SensorSpec, rng: np.random.Generator):
    """ADS-B-like samples of a finely integrated truth, at its nearest steps: (arrival, sample time, position,
    velocity, truth index), noisy, with dropouts."""
    period = 1.0 / spec.rate_hz
    idx = np.clip(np.searchsorted(truth.t_s, np.arange(truth.t_s[0], truth.t_s[-1], period)), 0, len(truth.t_s) - 1)

    def at(t):  # t are truth times: their own indices
        k = np.searchsorted(truth.t_s, t)
        return truth.pos[k], truth.vel[k]

    arrival, t, pos, vel = observe(truth.t_s[idx], at, spec, rng)
    return arrival, t, pos, vel, np.searchsorted(truth.t_s, t)
