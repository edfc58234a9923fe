"""Straight-line closest point of approach (seed 002, eqs 5–8), vectorised over intruders.

Inputs are intruder positions and velocities relative to the ownship (``d = p_i − p_o``, ``v = v_i − v_o``),
arrays of shape (N, 3) in NED metres and m/s. Nothing here reads a clock or keeps state.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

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
    the origin: the horizontal quadratic's roots intersected with the vertical slab; lo ≥ hi when never.
    Broadcast over leading axes; the last is (north, east, down)."""
    qa = v[..., 0] ** 2 + v[..., 1] ** 2
    qb = 2 * (p[..., 0] * v[..., 0] + p[..., 1] * v[..., 1])
    qc = p[..., 0] ** 2 + p[..., 1] ** 2 - radius_m * radius_m
    disc = qb * qb - 4 * qa * qc
    still = qa < 1e-12
    root = np.sqrt(np.maximum(disc, 0.0))
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):  # still pairs: the np.where picks inf
        h_lo = np.where(still, np.where(qc < 0, -np.inf, np.inf), (-qb - root) / (2 * qa))
        h_hi = np.where(still, np.where(qc < 0, np.inf, -np.inf), (-qb + root) / (2 * qa))
        h_lo = np.where(~still & (disc <= 0), np.inf, h_lo)
        z0, dz = p[..., 2], v[..., 2]
        flat = np.abs(dz) < 1e-12
        e1, e2 = (-half_height_m - z0) / dz, (half_height_m - z0) / dz
    inside_slab = np.abs(z0) < half_height_m
    v_lo = np.where(flat, np.where(inside_slab, -np.inf, np.inf), np.minimum(e1, e2))
    v_hi = np.where(flat, np.where(inside_slab, np.inf, -np.inf), np.maximum(e1, e2))
    return np.maximum(h_lo, v_lo), np.minimum(h_hi, v_hi)
