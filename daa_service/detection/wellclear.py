"""Well clear: DO-365 WCV_TAUMOD with its violation interval, NMAC, small-UAS well clear, nested cylinders.

All functions are vectorised over intruders: ``s`` and ``v`` are (N, 3) arrays of relative position and
velocity, **ownship minus intruder** as in DAIDALUS (s = s_o − s_i), in metres and m/s, z up. The time interval
logic follows DO-365 Appendix C / DAIDALUS's WCV_tvar: a vertical window from the TCOA test, then the horizontal
modified-tau test inside it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

FT = 0.3048
NMI = 1852.0

_TINY = 1e-12


def almost_equals(a: float, b: float) -> bool:
    """a = b to rounding, for scalars (DAIDALUS's Util.almost_equals: 100 ulps, relative)."""
    return a == b or abs(a - b) <= 2.2e-14 * max(abs(a), abs(b))


def almost_less(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a < b by more than rounding (DAIDALUS's Util.almost_less: 100 ulps)."""
    return (a < b) & (b - a > 2.2e-14 * np.abs(b))  # ¬isclose(a, b, rtol, atol=0), without its overhead


@dataclass(frozen=True, slots=True)
class WcvTaumod:
    """DO-365 well-clear thresholds: DTHR and ZTHR in metres, TTHR (modified tau) and TCOA in seconds."""

    dthr_m: float = 0.66 * NMI
    zthr_m: float = 450 * FT
    tthr_s: float = 35.0
    tcoa_s: float = 0.0

    # -- instantaneous tests -------------------------------------------------------------------------------
    def taumod_s(self, s2: np.ndarray, v2: np.ndarray) -> np.ndarray:
        """Modified tau (DO-365 eq. for τmod): (DTHR² − s·s)/(s·v) when closing, else −1."""
        sdotv = np.einsum("ij,ij->i", s2, v2)
        sqs = np.einsum("ij,ij->i", s2, s2)
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            return np.where(sdotv < 0, (self.dthr_m ** 2 - sqs) / np.where(sdotv < 0, sdotv, -1.0), -1.0)

    def horizontal_violation(self, s2: np.ndarray, v2: np.ndarray) -> np.ndarray:
        dist = np.hypot(s2[:, 0], s2[:, 1])
        tau = self.taumod_s(s2, v2)
        return (dist <= self.dthr_m) | ((dcpa_m(s2, v2) <= self.dthr_m) & (tau >= 0) & (tau <= self.tthr_s))

    def vertical_violation(self, sz: np.ndarray, vz: np.ndarray) -> np.ndarray:
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            tcoa = np.where(sz * vz < 0, -sz / np.where(vz == 0, 1.0, vz), -1.0)
        return (np.abs(sz) <= self.zthr_m) | ((tcoa >= 0) & (tcoa <= self.tcoa_s))

    def violation(self, s: np.ndarray, v: np.ndarray) -> np.ndarray:
        """Well clear violated now."""
        s, v = np.atleast_2d(s), np.atleast_2d(v)
        return self.horizontal_violation(s[:, :2], v[:, :2]) & self.vertical_violation(s[:, 2], v[:, 2])

    # -- violation interval --------------------------------------------------------------------------------
    def vertical_interval(self, sz: np.ndarray, vz: np.ndarray, b: float, t: float) -> tuple[np.ndarray, np.ndarray]:
        """[entry, exit] of the vertical condition within [b, t]; entry > exit when there is none."""
        level = vz == 0
        inside = np.abs(sz) <= self.zthr_m
        safe_vz = np.where(level, 1.0, vz)
        act_h = np.maximum(self.zthr_m, np.abs(vz) * self.tcoa_s)
        sign = np.sign(safe_vz)
        with np.errstate(over="ignore"):  # a near-zero vz puts the window at ±infinity, which is right
            entry = (-sign * act_h - sz) / safe_vz  # Theta_H(sz, vz, −1, H)
            exit_ = (sign * self.zthr_m - sz) / safe_vz  # Theta_H(sz, vz, +1, ZTHR)
        none = (t < entry) | (exit_ < b)
        lo = np.where(none, t, np.maximum(b, entry))
        hi = np.where(none, b, np.minimum(t, exit_))
        lo = np.where(level, np.where(inside, b, t), lo)
        hi = np.where(level, np.where(inside, t, b), hi)
        return lo, hi

    def horizontal_interval(self, horizon: np.ndarray, s2: np.ndarray, v2: np.ndarray):
        """[time_in, time_out] of the horizontal condition within [0, horizon] (per row)."""
        sqs = np.einsum("ij,ij->i", s2, s2)
        sdotv = np.einsum("ij,ij->i", s2, v2)
        a = np.einsum("ij,ij->i", v2, v2)
        sq_d = self.dthr_m ** 2
        b = 2 * sdotv + self.tthr_s * a
        c = sqs + self.tthr_s * sdotv - sq_d
        theta_out = theta_d(s2, v2, +1, self.dthr_m)
        t_in = np.array(horizon, dtype=float, copy=True)
        t_out = np.zeros_like(t_in)
        static_inside = (a <= _TINY) & (sqs <= sq_d)
        inside = ~static_inside & (sqs <= sq_d)
        discr = b * b - 4 * a * c
        # (a pair not moving relative to each other, outside, never enters: not a root of a vanishing quadratic)
        approaching = ~static_inside & ~inside & (a > _TINY) & (sdotv < 0) & (discr >= 0)
        with np.errstate(divide="ignore", invalid="ignore"):
            t_entry = (-b - np.sqrt(np.maximum(discr, 0.0))) / (2 * np.where(a > 0, a, 1.0))
        enters = approaching & (delta(s2, v2, self.dthr_m) >= 0) & (t_entry <= horizon)
        t_in = np.where(static_inside | inside, 0.0, np.where(enters, np.maximum(0.0, t_entry), t_in))
        t_out = np.where(static_inside, horizon, np.where(inside | enters, np.minimum(horizon, theta_out), t_out))
        return t_in, t_out

    def interval(self, s: np.ndarray, v: np.ndarray, b: float, t: float) -> tuple[np.ndarray, np.ndarray]:
        """Violation interval (time_in, time_out) within [b, t]; a conflict iff time_in < time_out."""
        s, v = np.atleast_2d(s), np.atleast_2d(v)
        lo, hi = self.vertical_interval(s[:, 2], v[:, 2], b, t)
        s2, v2 = s[:, :2], v[:, :2]
        step = s2 + v2 * lo[:, None]
        h_in, h_out = self.horizontal_interval(hi - lo, step, v2)
        t_in = h_in + lo
        t_out = h_out + lo
        point = np.abs(lo - hi) <= 2.2e-14 * np.abs(hi)  # a vertical window of one instant (isclose, cheaper)
        point_hit = point & self.horizontal_violation(step, v2)
        t_in = np.where(point, np.where(point_hit, lo, t), t_in)
        t_out = np.where(point, np.where(point_hit, hi, b), t_out)
        empty = lo > hi
        return np.where(empty, t, t_in), np.where(empty, b, t_out)


@dataclass(frozen=True, slots=True)
class CdCylinder(WcvTaumod):
    """DAIDALUS's CD3D (``CDCylinder``): inside D horizontally and H vertically — the well-clear tests without
    their time thresholds (TTHR = TCOA = 0), and no modified tau (DAIDALUS prints it blank)."""

    tthr_s: float = 0.0
    tcoa_s: float = 0.0

    def taumod_s(self, s2: np.ndarray, v2: np.ndarray) -> np.ndarray:
        return np.full(len(s2), -1.0)


def time_to_violation(det: WcvTaumod, s: np.ndarray, v: np.ndarray, lookahead_s: float) -> np.ndarray:
    """Time to enter the volume within the lookahead, +inf when no conflict (DAIDALUS's getTimeIn)."""
    t_in, t_out = det.interval(s, v, 0.0, lookahead_s)
    return np.where(almost_less(t_in, t_out), t_in, np.inf)


# -- horizontal helpers (DAIDALUS Horizontal.*) ----------------------------------------------------------------
def tcpa_s(s2: np.ndarray, v2: np.ndarray) -> np.ndarray:
    vv = np.einsum("ij,ij->i", v2, v2)
    sv = np.einsum("ij,ij->i", s2, v2)
    return np.where(vv > _TINY, -sv / np.where(vv > _TINY, vv, 1.0), 0.0)


def dcpa_m(s2: np.ndarray, v2: np.ndarray) -> np.ndarray:
    at = s2 + v2 * tcpa_s(s2, v2)[:, None]
    return np.hypot(at[:, 0], at[:, 1])


def delta(s2: np.ndarray, v2: np.ndarray, d: float) -> np.ndarray:
    """D²·|v|² − (s × v)²: ≥ 0 iff the relative track comes within D."""
    det = s2[:, 0] * v2[:, 1] - s2[:, 1] * v2[:, 0]
    return d * d * np.einsum("ij,ij->i", v2, v2) - det * det


def theta_d(s2: np.ndarray, v2: np.ndarray, eps: int, d: float) -> np.ndarray:
    """Time the relative track crosses the circle of radius d (eps −1 entry, +1 exit)."""
    vv = np.einsum("ij,ij->i", v2, v2)
    sv = np.einsum("ij,ij->i", s2, v2)
    with np.errstate(divide="ignore", invalid="ignore"):
        return (-sv + eps * np.sqrt(np.maximum(delta(s2, v2, d), 0.0))) / np.where(vv > 0, vv, 1.0)


# -- cylinders: NMAC, small-UAS well clear, F3442-style nested volumes -----------------------------------------
@dataclass(frozen=True, slots=True)
class Cylinder:
    name: str
    horizontal_m: float
    vertical_m: float

    def inside(self, s: np.ndarray) -> np.ndarray:
        s = np.atleast_2d(s)
        return (np.hypot(s[:, 0], s[:, 1]) < self.horizontal_m) & (np.abs(s[:, 2]) < self.vertical_m)


NMAC = Cylinder("NMAC", 500 * FT, 100 * FT)
SUAS_WELL_CLEAR = Cylinder("sUAS well clear", 2000 * FT, 250 * FT)
# ASTM F3442-style nested volumes for small UAS, innermost first: collision, near-mid-air, well clear.
NESTED_SUAS = (Cylinder("collision", 50 * FT, 20 * FT), NMAC, SUAS_WELL_CLEAR)


def innermost_violated(s: np.ndarray, volumes: tuple[Cylinder, ...] = NESTED_SUAS) -> np.ndarray:
    """Index of the innermost volume each intruder is inside, −1 when outside all of them."""
    s = np.atleast_2d(s)
    out = np.full(len(s), -1)
    for i in reversed(range(len(volumes))):
        out = np.where(volumes[i].inside(s), i, out)
    return out
