"""Straight-line closest point of approach (seed 002, eqs 5–8), vectorised over intruders.

Inputs are intruder positions and velocities relative to the ownship (``d = p_i − p_o``, ``v = v_i − v_o``),
arrays of shape (N, 3) in NED metres and m/s. Nothing here reads a clock or keeps state.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import types

from ..compiled import A2, C1, f8, kernel, writable

_EPS = 1e-18  # below a nanometre per second the relative velocity is zero


@dataclass(frozen=True, slots=True)
class Cpa:
    time_s: np.ndarray  # time of horizontal closest approach, clamped to [0, horizon]
    horizontal_m: np.ndarray  # horizontal separation at that time
    vertical_m: np.ndarray  # |vertical separation| at that time
    range_m: np.ndarray  # current 3-D range


def time_of_closest_approach(d: np.ndarray, v: np.ndarray) -> np.ndarray:
    """τ = −(d·v)/(v·v) (eq. 8); 0 where the relative velocity vanishes. Rows of d and v are vectors."""
    vv = np.einsum("ij,ij->i", v, v)
    dv = np.einsum("ij,ij->i", d, v)
    return np.where(vv > _EPS, -dv / np.maximum(vv, _EPS), 0.0)


def miss_vector(d: np.ndarray, v: np.ndarray, tau: np.ndarray) -> np.ndarray:
    """d_m = d + v·τ (eq. 7)."""
    return d + v * tau[:, None]


def horizontal_cpa(d: np.ndarray, v: np.ndarray, horizon_s: float) -> Cpa:
    """Closest horizontal approach within [0, horizon_s], with the vertical separation at that moment."""
    d = np.atleast_2d(np.asarray(d, dtype=float))
    v = np.atleast_2d(np.asarray(v, dtype=float))
    tau = np.clip(time_of_closest_approach(d[:, :2], v[:, :2]), 0.0, horizon_s)
    at_cpa = miss_vector(d, v, tau)
    return Cpa(
        time_s=tau,
        horizontal_m=np.hypot(at_cpa[:, 0], at_cpa[:, 1]),
        vertical_m=np.abs(at_cpa[:, 2]),
        range_m=np.linalg.norm(d, axis=1),
    )


def cylinder_conflict(cpa: Cpa, d: np.ndarray, horizontal_m: float, vertical_m: float) -> np.ndarray:
    """Inside a (horizontal_m, vertical_m) cylinder now or at the closest horizontal approach."""
    d = np.atleast_2d(d)
    inside_now = (np.hypot(d[:, 0], d[:, 1]) < horizontal_m) & (np.abs(d[:, 2]) < vertical_m)
    return inside_now | ((cpa.horizontal_m < horizontal_m) & (cpa.vertical_m < vertical_m))


def closest_approach_3d(d: np.ndarray, v: np.ndarray, horizon_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Time (clamped to [0, horizon]) and 3-D miss distance |d + v·τ| (seed 002, eqs 7–8 in three dimensions)."""
    d = np.atleast_2d(np.asarray(d, dtype=float))
    v = np.atleast_2d(np.asarray(v, dtype=float))
    tau = np.clip(time_of_closest_approach(d, v), 0.0, horizon_s)
    return tau, np.linalg.norm(miss_vector(d, v, tau), axis=1)


def vertical_closest_approach(dz: np.ndarray, vz: np.ndarray, horizon_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Time to co-altitude (clamped to [0, horizon]) and the vertical separation then."""
    dz, vz = np.asarray(dz, dtype=float), np.asarray(vz, dtype=float)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(np.abs(vz) > _EPS, -dz / np.where(np.abs(vz) > _EPS, vz, 1.0), 0.0)
    t = np.clip(t, 0.0, horizon_s)
    return t, np.abs(dz + vz * t)


def cylinder_interval(p: np.ndarray, v: np.ndarray, radius_m: float, half_height_m: float) -> tuple[np.ndarray,
                                                                                                    np.ndarray]:
    """The times (lo, hi) during which p + v·t is strictly inside the cylinder (radius, half-height) centred on
    the origin (``cylinder_times`` for each pair): lo ≥ hi when never. Broadcast over leading axes; the last is
    (north, east, down)."""
    p, v = np.broadcast_arrays(np.asarray(p, dtype=float), np.asarray(v, dtype=float))
    shape = p.shape[:-1]
    lo, hi = _cylinder_intervals(writable(p.reshape(-1, 3)), writable(v.reshape(-1, 3)), float(radius_m),
                                 float(half_height_m))
    return lo.reshape(shape), hi.reshape(shape)


@kernel(f8(f8, f8), inline=True)
def nan_max(a: float, b: float) -> float:
    """max(a, b), NaN if either is (np.maximum's rule, which the builtin does not keep)."""
    return a if a >= b or a != a else b


@kernel(f8(f8, f8), inline=True)
def nan_min(a: float, b: float) -> float:
    """min(a, b), NaN if either is (np.minimum's rule)."""
    return a if a <= b or a != a else b


@kernel(types.UniTuple(f8, 2)(f8, f8, f8, f8, f8, f8, f8, f8), inline=True)
def cylinder_times(px: float, py: float, pz: float, vx: float, vy: float, vz: float, radius_m: float,
                   half_height_m: float) -> tuple[float, float]:
    """The times (lo, hi) during which p + v·t is strictly inside the cylinder: the horizontal quadratic's roots
    intersected with the vertical slab; lo ≥ hi when never. One pair, compiled: the bands test it for every
    piece of every candidate against every intruder, thousands a tick, where numpy's per-call cost was most
    of the work."""
    qa = vx * vx + vy * vy
    qb = 2.0 * (px * vx + py * vy)
    qc = px * px + py * py - radius_m * radius_m
    disc = qb * qb - 4.0 * qa * qc
    if qa < 1e-12:  # no horizontal motion: inside for ever or never
        h_lo, h_hi = (-np.inf, np.inf) if qc < 0 else (np.inf, -np.inf)
    else:
        root = np.sqrt(disc) if disc > 0.0 else 0.0
        h_lo = (-qb - root) / (2.0 * qa) if not disc <= 0.0 else np.inf
        h_hi = (-qb + root) / (2.0 * qa)
    if abs(vz) < 1e-12:
        v_lo, v_hi = (-np.inf, np.inf) if abs(pz) < half_height_m else (np.inf, -np.inf)
    else:
        e1, e2 = (-half_height_m - pz) / vz, (half_height_m - pz) / vz
        v_lo, v_hi = nan_min(e1, e2), nan_max(e1, e2)
    return nan_max(h_lo, v_lo), nan_min(h_hi, v_hi)


@kernel(types.UniTuple(C1, 2)(A2, A2, f8, f8))
def _cylinder_intervals(p: np.ndarray, v: np.ndarray, radius_m: float, half_height_m: float) -> tuple[np.ndarray,
                                                                                                     np.ndarray]:
    n = p.shape[0]
    lo, hi = np.empty(n), np.empty(n)
    for i in range(n):
        lo[i], hi[i] = cylinder_times(p[i, 0], p[i, 1], p[i, 2], v[i, 0], v[i, 1], v[i, 2], radius_m, half_height_m)
    return lo, hi
