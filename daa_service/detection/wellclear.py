"""Well clear: DO-365 WCV_TAUMOD with its violation interval, NMAC, small-UAS well clear, nested cylinders.

All functions are vectorised over intruders: ``s`` and ``v`` are (N, 3) arrays of relative position and
velocity, **ownship minus intruder** as in DAIDALUS (s = s_o − s_i), in metres and m/s, z up. The time interval
logic follows DO-365 Appendix C / DAIDALUS's WCV_tvar: a vertical window from the TCOA test, then the horizontal
modified-tau test inside it. The interval tests are compiled row loops (``daa_service/compiled.py``): the
bands ask them of hundreds of manoeuvre points at a time, tens of times a time step, where numpy's per-call cost
was most of the work; the same arithmetic as the vectorised code they replaced, float for float
(tests/test_compiled.py).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import types

from ..compiled import A1, A2, C1, f8, kernel, writable
from .cpa import nan_max, nan_min

FT = 0.3048
NMI = 1852.0

_TINY = 1e-12


@kernel(f8(f8, f8, f8, f8, f8), inline=True)
def _delta_at(s0: float, s1: float, v0: float, v1: float, d: float) -> float:
    """``delta`` of one pair."""
    det = s0 * v1 - s1 * v0
    return d * d * (v0 * v0 + v1 * v1) - det * det


@kernel(f8(f8, f8, f8, f8, f8, f8), inline=True)
def _theta_d_at(s0: float, s1: float, v0: float, v1: float, eps: float, d: float) -> float:
    """``theta_d`` of one pair."""
    vv = v0 * v0 + v1 * v1
    sv = s0 * v0 + s1 * v1
    return (-sv + eps * np.sqrt(nan_max(_delta_at(s0, s1, v0, v1, d), 0.0))) / (vv if vv > 0 else 1.0)


@kernel(f8(f8, f8, f8, f8), inline=True)
def _dcpa_at(s0: float, s1: float, v0: float, v1: float) -> float:
    """``dcpa_m`` of one pair."""
    vv = v0 * v0 + v1 * v1
    t = -(s0 * v0 + s1 * v1) / vv if vv > _TINY else 0.0
    return np.hypot(s0 + v0 * t, s1 + v1 * t)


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
        s2, v2 = np.atleast_2d(s2), np.atleast_2d(v2)
        return _horizontal_violations(writable(s2), writable(v2), *self._horizontal_thresholds())

    def _horizontal_thresholds(self) -> tuple[float, float, float, bool]:
        """DTHR, DTHR² (Python's square, as the vectorised code had it), TTHR, and whether modified tau counts."""
        return float(self.dthr_m), float(self.dthr_m ** 2), float(self.tthr_s), True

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
        sz, vz = np.atleast_1d(np.asarray(sz, float)), np.atleast_1d(np.asarray(vz, float))
        sz, vz, b, t = _rows(sz, vz, b, t)
        return _vertical_intervals(sz, vz, b, t, float(self.zthr_m), float(self.tcoa_s))

    def horizontal_interval(self, horizon: np.ndarray, s2: np.ndarray, v2: np.ndarray):
        """[time_in, time_out] of the horizontal condition within [0, horizon] (per row)."""
        s2, v2 = np.atleast_2d(np.asarray(s2, float)), np.atleast_2d(np.asarray(v2, float))
        horizon = writable(np.broadcast_to(np.asarray(horizon, float), (len(s2),)))
        dthr, sq_d, tthr, _ = self._horizontal_thresholds()
        return _horizontal_intervals(horizon, writable(s2), writable(v2), dthr, sq_d, tthr)

    def interval(self, s: np.ndarray, v: np.ndarray, b: float, t: float) -> tuple[np.ndarray, np.ndarray]:
        """Violation interval (time_in, time_out) within [b, t]; a conflict iff time_in < time_out. ``b``, ``t``
        scalars or one per row."""
        s, v = np.atleast_2d(np.asarray(s, float)), np.atleast_2d(np.asarray(v, float))
        _, _, b, t = _rows(s[:, 2], v[:, 2], b, t)
        return _intervals(writable(s), writable(v), b, t, float(self.zthr_m), float(self.tcoa_s),
                          *self._horizontal_thresholds())


def _rows(sz: np.ndarray, vz: np.ndarray, b, t) -> tuple[np.ndarray, ...]:
    """Every argument one value per row, as the kernels take them."""
    n = len(sz)
    return tuple(writable(np.broadcast_to(np.asarray(x, float), (n,))) for x in (sz, vz, b, t))


@kernel(types.UniTuple(f8, 2)(f8, f8, f8, f8, f8, f8), inline=True)
def _vertical_at(sz: float, vz: float, b: float, t: float, zthr: float, tcoa: float) -> tuple[float, float]:
    if vz == 0:  # level
        return (b, t) if abs(sz) <= zthr else (t, b)
    act_h = nan_max(zthr, abs(vz) * tcoa)
    sign = np.sign(vz)
    entry = (-sign * act_h - sz) / vz  # Theta_H(sz, vz, −1, H); a near-zero vz puts it at ±infinity, rightly
    exit_ = (sign * zthr - sz) / vz  # Theta_H(sz, vz, +1, ZTHR)
    if t < entry or exit_ < b:
        return t, b
    return nan_max(b, entry), nan_min(t, exit_)


@kernel(types.UniTuple(C1, 2)(A1, A1, A1, A1, f8, f8))
def _vertical_intervals(sz: np.ndarray, vz: np.ndarray, b: np.ndarray, t: np.ndarray, zthr: float,
                        tcoa: float) -> tuple[np.ndarray, np.ndarray]:
    n = sz.shape[0]
    lo, hi = np.empty(n), np.empty(n)
    for k in range(n):
        lo[k], hi[k] = _vertical_at(sz[k], vz[k], b[k], t[k], zthr, tcoa)
    return lo, hi


@kernel(types.UniTuple(f8, 2)(f8, f8, f8, f8, f8, f8, f8, f8), inline=True)
def _horizontal_at(horizon: float, s0: float, s1: float, v0: float, v1: float, dthr: float, sq_d: float,
                   tthr: float) -> tuple[float, float]:
    sqs = s0 * s0 + s1 * s1
    sdotv = s0 * v0 + s1 * v1
    a = v0 * v0 + v1 * v1
    if a <= _TINY and sqs <= sq_d:  # not moving relative to each other, inside
        return 0.0, horizon
    if sqs <= sq_d:  # inside: until the exit
        return 0.0, nan_min(horizon, _theta_d_at(s0, s1, v0, v1, 1.0, dthr))
    bq = 2 * sdotv + tthr * a
    c = sqs + tthr * sdotv - sq_d
    discr = bq * bq - 4 * a * c
    # (a pair not moving relative to each other, outside, never enters: not a root of a vanishing quadratic)
    if a > _TINY and sdotv < 0 and discr >= 0:
        t_entry = (-bq - np.sqrt(nan_max(discr, 0.0))) / (2 * a)
        if _delta_at(s0, s1, v0, v1, dthr) >= 0 and t_entry <= horizon:
            return nan_max(0.0, t_entry), nan_min(horizon, _theta_d_at(s0, s1, v0, v1, 1.0, dthr))
    return horizon, 0.0


@kernel(types.UniTuple(C1, 2)(A1, A2, A2, f8, f8, f8))
def _horizontal_intervals(horizon: np.ndarray, s2: np.ndarray, v2: np.ndarray, dthr: float, sq_d: float,
                          tthr: float) -> tuple[np.ndarray, np.ndarray]:
    n = s2.shape[0]
    t_in, t_out = np.empty(n), np.empty(n)
    for k in range(n):
        t_in[k], t_out[k] = _horizontal_at(horizon[k], s2[k, 0], s2[k, 1], v2[k, 0], v2[k, 1], dthr, sq_d, tthr)
    return t_in, t_out


@kernel(types.boolean(f8, f8, f8, f8, f8, f8, f8, types.boolean), inline=True)
def _horizontal_violation_at(s0: float, s1: float, v0: float, v1: float, dthr: float, sq_d: float, tthr: float,
                             modified_tau: bool) -> bool:
    if np.hypot(s0, s1) <= dthr:
        return True
    if not modified_tau:  # CD3D: no modified tau
        return False
    sdotv = s0 * v0 + s1 * v1
    if not sdotv < 0:  # τmod −1: diverging
        return False
    tau = (sq_d - (s0 * s0 + s1 * s1)) / sdotv
    return _dcpa_at(s0, s1, v0, v1) <= dthr and tau >= 0 and tau <= tthr


@kernel(types.Array(types.boolean, 1, "C")(A2, A2, f8, f8, f8, types.boolean))
def _horizontal_violations(s2: np.ndarray, v2: np.ndarray, dthr: float, sq_d: float, tthr: float,
                           modified_tau: bool) -> np.ndarray:
    n = s2.shape[0]
    out = np.empty(n, dtype=np.bool_)
    for k in range(n):
        out[k] = _horizontal_violation_at(s2[k, 0], s2[k, 1], v2[k, 0], v2[k, 1], dthr, sq_d, tthr, modified_tau)
    return out


@kernel(types.UniTuple(C1, 2)(A2, A2, A1, A1, f8, f8, f8, f8, f8, types.boolean))
def _intervals(s: np.ndarray, v: np.ndarray, b: np.ndarray, t: np.ndarray, zthr: float, tcoa: float, dthr: float,
               sq_d: float, tthr: float, modified_tau: bool) -> tuple[np.ndarray, np.ndarray]:
    """``WcvTaumod.interval`` row by row: the vertical window, then the horizontal test inside it."""
    n = s.shape[0]
    t_in, t_out = np.empty(n), np.empty(n)
    for k in range(n):
        lo, hi = _vertical_at(s[k, 2], v[k, 2], b[k], t[k], zthr, tcoa)
        if lo > hi:  # empty
            t_in[k], t_out[k] = t[k], b[k]
            continue
        x, y = s[k, 0] + v[k, 0] * lo, s[k, 1] + v[k, 1] * lo
        if abs(lo - hi) <= 2.2e-14 * abs(hi):  # a vertical window of one instant
            if _horizontal_violation_at(x, y, v[k, 0], v[k, 1], dthr, sq_d, tthr, modified_tau):
                t_in[k], t_out[k] = lo, hi
            else:
                t_in[k], t_out[k] = t[k], b[k]
            continue
        h_in, h_out = _horizontal_at(hi - lo, x, y, v[k, 0], v[k, 1], dthr, sq_d, tthr)
        t_in[k], t_out[k] = h_in + lo, h_out + lo
    return t_in, t_out


@dataclass(frozen=True, slots=True)
class CdCylinder(WcvTaumod):
    """DAIDALUS's CD3D (``CDCylinder``): inside D horizontally and H vertically — the well-clear tests without
    their time thresholds (TTHR = TCOA = 0), and no modified tau (DAIDALUS prints it blank)."""

    tthr_s: float = 0.0
    tcoa_s: float = 0.0

    def taumod_s(self, s2: np.ndarray, v2: np.ndarray) -> np.ndarray:
        return np.full(len(s2), -1.0)

    def _horizontal_thresholds(self) -> tuple[float, float, float, bool]:
        return float(self.dthr_m), float(self.dthr_m ** 2), float(self.tthr_s), False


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
