"""WCV_TAUMOD's violation interval (``wellclear.WcvTaumod.interval``, CD3D's as ``CdCylinder``) row by row,
compiled: the DAIDALUS bands ask it of hundreds of manoeuvre points tens of times a time step, where the
vectorised one's per-call cost was most of the work. The same arithmetic in the same order, float for float
(tests/test_compiled.py compares the two on every branch). ``wellclear`` itself stays numpy: the ``alerting``
command asks it of whole files at once, and importing numba would take its start-up from 0.3 to 1.2 s and its
memory from 32 to 160 MB.
"""

from __future__ import annotations

import numpy as np
from numba import types

from ..compiled import A1, A2, C1, f8, kernel, writable
from .cpa import nan_max, nan_min
from .wellclear import _TINY, CdCylinder, WcvTaumod


def interval(det: WcvTaumod, s: np.ndarray, v: np.ndarray, b, t) -> tuple[np.ndarray, np.ndarray]:
    """``det.interval(s, v, b, t)``: (time_in, time_out) within [b, t] per row (s, v (N, 3) z up; b, t scalars
    or one per row); a conflict iff time_in < time_out."""
    s, v = np.atleast_2d(np.asarray(s, float)), np.atleast_2d(np.asarray(v, float))
    n = len(s)
    b, t = (writable(np.broadcast_to(np.asarray(x, float), (n,))) for x in (b, t))
    return _intervals(writable(s), writable(v), b, t, float(det.zthr_m), float(det.tcoa_s), float(det.dthr_m),
                      float(det.dthr_m ** 2), float(det.tthr_s), not isinstance(det, CdCylinder))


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


@kernel(types.UniTuple(f8, 2)(f8, f8, f8, f8, f8, f8, f8, f8, f8, f8, f8, f8, f8, types.boolean), inline=True)
def interval_at(s0: float, s1: float, s2: float, v0: float, v1: float, v2: float, b: float, t: float, zthr: float,
                tcoa: float, dthr: float, sq_d: float, tthr: float, modified_tau: bool) -> tuple[float, float]:
    """``WcvTaumod.interval`` of one pair: the vertical window, then the horizontal test inside it."""
    lo, hi = _vertical_at(s2, v2, b, t, zthr, tcoa)
    if lo > hi:  # empty
        return t, b
    x, y = s0 + v0 * lo, s1 + v1 * lo
    if abs(lo - hi) <= 2.2e-14 * abs(hi):  # a vertical window of one instant
        if _horizontal_violation_at(x, y, v0, v1, dthr, sq_d, tthr, modified_tau):
            return lo, hi
        return t, b
    h_in, h_out = _horizontal_at(hi - lo, x, y, v0, v1, dthr, sq_d, tthr)
    return h_in + lo, h_out + lo


@kernel(types.UniTuple(C1, 2)(A2, A2, A1, A1, f8, f8, f8, f8, f8, types.boolean))
def _intervals(s: np.ndarray, v: np.ndarray, b: np.ndarray, t: np.ndarray, zthr: float, tcoa: float, dthr: float,
               sq_d: float, tthr: float, modified_tau: bool) -> tuple[np.ndarray, np.ndarray]:
    """``WcvTaumod.interval`` row by row."""
    n = s.shape[0]
    t_in, t_out = np.empty(n), np.empty(n)
    for k in range(n):
        t_in[k], t_out[k] = interval_at(s[k, 0], s[k, 1], s[k, 2], v[k, 0], v[k, 1], v[k, 2], b[k], t[k], zthr, tcoa,
                                        dthr, sq_d, tthr, modified_tau)
    return t_in, t_out
