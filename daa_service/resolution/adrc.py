"""Collision-cone ADRC (seed 001, as reconstructed in the digest, section B).

Error model ė = b·a + d (resolution/cone_error.py). A Han extended state observer estimates e (z1) and the
total disturbance d (z2):  ε = z1 − e;  ż1 = z2 − β1·ε + b·a;  ż2 = −β2·fal(ε, α, δ).
Nonlinear feedback:  a = (−k·fal(z1, α0, δ0) − z2)/b, saturated at a_max = g·tan φmax.

Model-assisted: the part of d a non-accelerating obstacle causes (−μ̇, the same d̂ the NDI baseline uses) is fed
forward in both the observer and the control, so z2 estimates only what the model does not know (obstacle
acceleration, wind, the vehicle's velocity-loop lag). Without it the ESO chases the ramp of μ̇ in a closing
head-on and lags into the cone (seen in the end-to-end encounters).

Gain design. fal(x, α, δ) is odd, continuous and sector-bounded: for |x| ≤ X it lies between the lines of
slopes δ^(α−1)·min(1, (X/δ)^(α−1))… i.e. in [c_min·x, c_max·x] with c_max = δ^(α−1) (its slope inside |x| ≤ δ)
and c_min = X^(α−1) at the largest error X of interest. With the disturbance estimated exactly, the loop is
ė = −k·fal(e) (+ the observer error), a sector nonlinearity [k·c_min, k·c_max] in feedback with an integrator;
the circle criterion then gives absolute stability for any positive sector, and the observer must be faster than
the closed loop: β1 = 2ω0, β2 = ω0² (a critically damped observer on the linear part) with ω0 = 3–5 × the
closed-loop rate k·c_max. ``check_gains`` verifies these numerically for a configuration.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from ..angles import wrap
from ..config import ResolutionConfig
from ..model import Setpoint
from .base import Encounter
from .cone_error import cone_error
from .ndi import G, lateral_to_setpoint


def fal(x: float, alpha: float, delta: float) -> float:
    """Han's fal: |x|^α·sign(x) outside ±δ, linear (x/δ^(1−α)) inside — continuous at ±δ."""
    if abs(x) > delta:
        return math.copysign(abs(x) ** alpha, x)
    return x / delta ** (1 - alpha)


@dataclass(frozen=True, slots=True)
class AdrcGains:
    k: float = 1.5  # feedback gain (1/s)
    omega0: float = 6.0  # observer bandwidth (rad/s)
    alpha: float = 0.5  # observer fal exponent
    delta: float = 0.05  # observer linear zone (rad)
    alpha0: float = 0.75  # feedback fal exponent
    delta0: float = 0.05  # feedback linear zone (rad)

    @property
    def beta1(self) -> float:
        return 2 * self.omega0

    @property
    def beta2(self) -> float:
        return self.omega0 ** 2


def check_gains(g: AdrcGains, max_error_rad: float = math.pi) -> dict:
    """The sector of k·fal over |e| ≤ max_error and the observer/closed-loop bandwidth ratio."""
    c_max = g.delta0 ** (g.alpha0 - 1)
    c_min = max_error_rad ** (g.alpha0 - 1)
    closed_loop = g.k * c_max
    return {"sector": (g.k * c_min, g.k * c_max), "closed_loop_rate": closed_loop,
            "observer_ratio": g.omega0 / closed_loop, "ok": g.k * c_min > 0 and g.omega0 / closed_loop >= 1.0}


class ExtendedStateObserver:
    """Han's ESO for ė = b·a + d, integrated with the step between calls."""

    def __init__(self, gains: AdrcGains) -> None:
        self.g = gains
        self.z1: float | None = None
        self.z2 = 0.0
        self._t: float | None = None

    def update(self, t_s: float, e: float, b: float, a_prev: float, known: float = 0.0) -> tuple[float, float]:
        """``known``: the modelled part of the disturbance (fed forward, so z2 estimates only the rest)."""
        if self.z1 is None or self._t is None:
            self.z1, self._t = e, t_s
            return self.z1, self.z2
        dt = min(max(t_s - self._t, 0.0), 0.5)
        self._t = t_s
        steps = max(1, int(math.ceil(dt / 0.005)))  # sub-steps keep the fast observer stable
        h = dt / steps
        beta1, beta2, alpha, delta = self.g.beta1, self.g.beta2, self.g.alpha, self.g.delta  # loop-invariant
        z1, z2 = self.z1, self.z2
        for _ in range(steps):
            eps = wrap(z1 - e)
            dz1 = z2 + known - beta1 * eps + b * a_prev
            dz2 = -beta2 * fal(eps, alpha, delta)
            z1 += h * dz1
            z2 += h * dz2
        self.z1, self.z2 = z1, z2
        return z1, z2


class AdrcCone:
    name = "adrc"
    collision_action = "MOVE_HORIZONTALLY"

    def __init__(self, cfg: ResolutionConfig, gains: AdrcGains | None = None) -> None:
        self._cfg = cfg
        self.gains = gains or AdrcGains(k=cfg.cone_gain_per_s)
        self.eso = ExtendedStateObserver(self.gains)
        self._side: int | None = None
        self._a = 0.0

    def reset(self) -> None:
        self.eso = ExtendedStateObserver(self.gains)
        self._side, self._a = None, 0.0

    def lateral_accel(self, t_s: float, d, v_own, v_ob, safety_m: float) -> float:
        """``safety_m``: the cone's radius (the encounter's aim)."""
        cfg, g = self._cfg, self.gains
        ce = cone_error(d, v_own, v_ob, safety_m, self._side)
        self._side = ce.side
        a_max = G * math.tan(math.radians(cfg.max_bank_deg))
        z1, z2 = self.eso.update(t_s, ce.e, ce.b, self._a, ce.d_model)
        if ce.inside_safety:
            a = ce.side * a_max
        else:
            a = (-g.k * fal(z1, g.alpha0, g.delta0) - z2 - ce.d_model) / ce.b
        self._a = max(-a_max, min(a_max, a))
        return self._a

    def resolve(self, now_s: float, enc: Encounter) -> Setpoint:
        a = self.lateral_accel(now_s, enc.rel_position_m, enc.own_velocity_mps, enc.intruder_velocity_mps,
                               enc.miss_m)
        return lateral_to_setpoint(enc.own_velocity_mps, a, self._cfg.avoid_speed_mps)
