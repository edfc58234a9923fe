"""The collision-cone error model shared by the NDI and ADRC laws (seed 001, eqs 1–5; the digest's section B).

e = ψrel − μ, with μ = λ ± γc the cone boundary the relative velocity should reach (side from eq. 5).
With lateral acceleration a normal to V (ψ̇ = a/V, a > 0 turning clockwise) and constant speeds,
ė = b(t)·a + d(t), b = cos(ψ − ψrel)/|Vrel| known, d the total disturbance (obstacle acceleration, −μ̇, wind,
model error). Headings are clockwise from north; vectors (north, east).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..angles import heading_of, wrap
from ..detection import cone

B_MIN = 0.02  # |b| floor (1/(m/s)): b → 0 when Vrel ⟂ V, where the model gives no authority


@dataclass(frozen=True, slots=True)
class ConeError:
    e: float  # ψrel − μ, wrapped
    b: float  # control gain of the error dynamics
    d_model: float  # the disturbance a non-accelerating obstacle would cause: −μ̇
    mu: float
    side: int  # +1: aim at λ + γc (turn right), −1: λ − γc
    inside_safety: bool  # range already below the safety distance
    in_cone: bool  # the relative velocity points inside the cone (collision predicted)


def reachable(direction: float, v_ob: np.ndarray, speed: float) -> bool:
    """Can a UAV at ``speed`` make its relative velocity point along ``direction``? (|Vob + s·u| = V, s > 0)."""
    u = np.array([math.cos(direction), math.sin(direction)])
    p = float(v_ob @ u)
    disc = p * p - float(v_ob @ v_ob) + speed * speed
    return disc >= 0 and (-p + math.sqrt(disc)) > 0


def cone_error(d: np.ndarray, v_own: np.ndarray, v_ob: np.ndarray, safety_m: float, side: int | None = None) -> ConeError:
    """``d``: obstacle − UAV (north, east); velocities (north, east)."""
    d, v_own, v_ob = (np.asarray(x, dtype=float)[:2] for x in (d, v_own, v_ob))
    v_rel = v_own - v_ob
    r = float(np.hypot(*d))
    psi, psi_ob, psi_rel, lam = heading_of(v_own), heading_of(v_ob), heading_of(v_rel), heading_of(d)
    gamma_c = float(cone.half_angle(r, safety_m))
    if side is None:
        side = int(cone.avoidance_side(psi, psi_ob)) if np.hypot(*v_ob) > 0.5 else 1
        # Eq. 5's side may be out of reach for a UAV slower than the obstacle: take the other if only it is.
        if not reachable(lam + side * gamma_c, v_ob, float(np.hypot(*v_own))) and \
                reachable(lam - side * gamma_c, v_ob, float(np.hypot(*v_own))):
            side = -side
    mu = wrap(lam + side * gamma_c)
    speed_rel = max(float(np.hypot(*v_rel)), 1e-6)
    b = math.cos(psi - psi_rel) / speed_rel
    if abs(b) < B_MIN:
        b = math.copysign(B_MIN, b if b != 0 else 1.0)
    # μ̇ for a non-accelerating obstacle: λ̇ from the sightline rotation, γ̇c from the range rate.
    d_dot = v_ob - v_own
    lam_dot = (d[0] * d_dot[1] - d[1] * d_dot[0]) / max(r * r, 1e-6)
    r_dot = float(d @ d_dot) / max(r, 1e-6)
    gamma_dot = 0.0 if r <= safety_m else -safety_m * r_dot / (r * r * math.cos(gamma_c))
    mu_dot = lam_dot + side * gamma_dot
    in_cone = bool(cone.collision_predicted(d[None], v_own[None], v_ob[None], safety_m)[0])
    return ConeError(float(wrap(psi_rel - mu)), b, -mu_dot, mu, side, r <= safety_m, in_cone)
