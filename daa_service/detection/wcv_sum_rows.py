"""WCV_TAUMOD_SUM's violation interval (``wcv_sum.WcvTaumodSum.intervals``) pair by pair, compiled: the service's
detector asks it of each level of its alerter every tick, for a handful of tracks, where the vectorised one's
few hundred numpy calls were more than half of a tick with one intruder (1 ms a level). The same arithmetic in
the same order, float for float (tests/test_compiled.py compares the two on every branch); a branch numpy
computes and discards is not computed here. ``wcv_sum`` stays numpy for the ``alerting`` command, which asks it
of whole files at once (and whose start-up numba's import would triple: ``wellclear_rows``).
"""

from __future__ import annotations

import math

import numpy as np
from numba import types

from ..compiled import A2, C1, f8, kernel, writable
from .cpa import nan_max, nan_min
from .wcv_sum import MIN_ERROR
from .wellclear import CdCylinder, WcvTaumod
from .wellclear_rows import _horizontal_at, _horizontal_violation_at, _vertical_at, interval_at

_INF = math.inf
F2 = types.UniTuple(f8, 2)
# Every helper here is compiled once and called, not inlined where it is used: inlined (numba's "always") the
# vertical test alone would be compiled six times over, and the module took a minute to compile cold.


@kernel(F2(f8, f8, f8, f8, f8, f8))
def _v_at(sz: float, vz: float, b: float, t: float, zthr: float, tcoa: float) -> tuple[float, float]:
    return _vertical_at(sz, vz, b, t, zthr, tcoa)


@kernel(F2(f8, f8, f8, f8, f8, f8, f8, f8))
def _h_at(horizon: float, s0: float, s1: float, v0: float, v1: float, dthr: float, sq_d: float,
          tthr: float) -> tuple[float, float]:
    return _horizontal_at(horizon, s0, s1, v0, v1, dthr, sq_d, tthr)


@kernel(types.boolean(f8, f8, f8, f8, f8, f8, f8, types.boolean))
def _hv_at(s0: float, s1: float, v0: float, v1: float, dthr: float, sq_d: float, tthr: float,
           modified_tau: bool) -> bool:
    return _horizontal_violation_at(s0, s1, v0, v1, dthr, sq_d, tthr, modified_tau)


@kernel(F2(f8, f8, f8, f8, f8, f8, f8, f8, f8, f8, f8, f8, f8, types.boolean))
def _exact_at(s0, s1, s2, v0, v1, v2, b, t, zthr, tcoa, dthr, sq_d, tthr, modified_tau) -> tuple[float, float]:
    return interval_at(s0, s1, s2, v0, v1, v2, b, t, zthr, tcoa, dthr, sq_d, tthr, modified_tau)


def intervals(det: WcvTaumod, s: np.ndarray, v: np.ndarray, b: float, t: float, errors: np.ndarray,
              memo: dict | None = None) -> tuple[np.ndarray, np.ndarray]:
    """``WcvTaumodSum(det).intervals(s, v, b, t, errors, memo)`` (``memo`` unused: a level's horizontal interval
    costs little here)."""
    s, v = np.atleast_2d(np.asarray(s, float)), np.atleast_2d(np.asarray(v, float))
    errors = np.atleast_2d(np.asarray(errors, float))
    return _intervals(writable(s), writable(v), float(b), float(t), writable(errors), float(det.zthr_m),
                      float(det.tcoa_s), float(det.dthr_m), float(det.dthr_m ** 2), float(det.tthr_s),
                      not isinstance(det, CdCylinder))


# -- horizontal --------------------------------------------------------------------------------------------------
@kernel(F2(f8, f8))
def _hat(x: float, y: float) -> tuple[float, float]:
    n = np.hypot(x, y)
    return (0.0, 0.0) if n == 0.0 else (x / n, y / n)


@kernel(F2(f8, f8, f8, f8))
def _tangent_line(x: float, y: float, d: float, eps: float) -> tuple[float, float]:
    """ACCoRD TangentLine: the direction from (x, y) to the tangent point of the disc of radius ``d``."""
    sq_s, sq_d = x * x + y * y, d * d
    if sq_s == sq_d or abs(sq_s - sq_d) <= 2.2e-14 * nan_max(abs(sq_s), abs(sq_d)):
        return eps * y, -eps * x
    delta = sq_s - sq_d
    if delta < 0:
        return 0.0, 0.0
    alpha, beta = sq_d / sq_s, d * np.sqrt(nan_max(delta, 0.0)) / sq_s
    qx, qy = alpha * x + eps * beta * y, alpha * y - eps * beta * x
    if qx != 0 or qy != 0:
        return qx - x, qy - y
    return qx, qy


@kernel(types.boolean(f8, f8, f8, f8, f8, f8))
def _sumof(v1x: float, v1y: float, v2x: float, v2y: float, wx: float, wy: float) -> bool:
    d21 = v2x * v1y - v2y * v1x
    return (wx * v1y - wy * v1x) * d21 >= 0 and (wx * v2y - wy * v2x) * d21 <= 0


@kernel(types.UniTuple(f8, 4)(f8, f8, f8, f8, f8, f8, f8, f8))
def _optimal_pair(v1x, v1y, v2x, v2y, w1x, w1y, w2x, w2y) -> tuple[float, float, float, float]:
    """``wcv_sum._optimal_pair`` of one pair of cones: (first, second) as four floats."""
    in_v1, in_v2 = _sumof(w1x, w1y, w2x, w2y, v1x, v1y), _sumof(w1x, w1y, w2x, w2y, v2x, v2y)
    in_w1, in_w2 = _sumof(v1x, v1y, v2x, v2y, w1x, w1y), _sumof(v1x, v1y, v2x, v2y, w2x, w2y)
    ax, ay, bx, by, shared = 0.0, 0.0, 0.0, 0.0, True
    if in_w1 and in_w2:  # the first case that holds
        ax, ay, bx, by = w1x, w1y, w2x, w2y
    elif in_v1 and in_v2:
        ax, ay, bx, by = v1x, v1y, v2x, v2y
    elif in_v1 and in_w1:
        ax, ay, bx, by = v1x, v1y, w1x, w1y
    elif in_v1 and in_w2:
        ax, ay, bx, by = v1x, v1y, w2x, w2y
    elif in_v2 and in_w1:
        ax, ay, bx, by = v2x, v2y, w1x, w1y
    elif in_v2 and in_w2:
        ax, ay, bx, by = v2x, v2y, w2x, w2y
    else:
        shared = False
    if shared:
        hx, hy = _hat(ax + bx, ay + by)
        return hx, hy, hx, hy
    # the closest pair of edges: the first of equal maxima (np.argmax)
    best = v1x * w1x + v1y * w1y
    fx, fy, sx, sy = v1x, v1y, w1x, w1y
    d = v1x * w2x + v1y * w2y
    if d > best:
        best, fx, fy, sx, sy = d, v1x, v1y, w2x, w2y
    d = v2x * w1x + v2y * w1y
    if d > best:
        best, fx, fy, sx, sy = d, v2x, v2y, w1x, w1y
    d = v2x * w2x + v2y * w2y
    if d > best:
        best, fx, fy, sx, sy = d, v2x, v2y, w2x, w2y
    return fx, fy, sx, sy


@kernel(F2(f8, f8, f8, f8, f8, f8, f8, f8, f8, f8, types.boolean))
def _horizontal(x: float, y: float, vx: float, vy: float, s_err: float, v_err: float, horizon: float, dthr: float,
                sq_d: float, tthr: float, modified_tau: bool) -> tuple[float, float]:
    """``WcvTaumodSum._horizontal_interval`` of one pair."""
    vv, ss = vx * vx + vy * vy, x * x + y * y
    slow = vv <= v_err * v_err
    inside = ss <= (dthr + s_err) * (dthr + s_err)
    # _slow_interval: the relative velocity's disc holds zero, the worst case flies straight at the ownship
    hx, hy = _hat(x, y)
    ns, nv = np.hypot(x, y), np.hypot(vx, vy)
    slow_lo, slow_hi = _h_at(horizon, hx * (ns - s_err), hy * (ns - s_err), hx * -(nv + v_err), hy * -(nv + v_err),
                             dthr, sq_d, tthr)
    # _entry
    if _hv_at(x, y, vx, vy, dthr, sq_d, tthr, modified_tau) or inside:
        entry = 0.0
    elif slow:
        entry = horizon + 1 if slow_hi < slow_lo else slow_lo
    else:
        t1x, t1y = _tangent_line(x, y, s_err, -1.0)
        t2x, t2y = _tangent_line(x, y, s_err, 1.0)
        v1x, v1y = _hat(t1x, t1y)
        v2x, v2y = _hat(t2x, t2y)
        u1x, u1y = _tangent_line(-vx, -vy, v_err, -1.0)
        u2x, u2y = _tangent_line(-vx, -vy, v_err, 1.0)
        w1x, w1y = _hat(u1x, u1y)
        w2x, w2y = _hat(u2x, u2y)
        fx, fy, sx, sy = _optimal_pair(v1x, v1y, v2x, v2y, w1x, w1y, w2x, w2y)
        psx, psy = -fx * (ns - s_err), -fy * (ns - s_err)
        pvx, pvy = sx * (nv + v_err), sy * (nv + v_err)
        if psx * pvx + psy * pvy < 0:
            entry = nan_min(_h_at(horizon, x, y, vx, vy, dthr, sq_d, tthr)[0],
                            _h_at(horizon, psx, psy, pvx, pvy, dthr, sq_d, tthr)[0])
        else:
            entry = horizon + 1
    # _exit
    if slow:
        exit_ = horizon if inside else (-1.0 if slow_hi < slow_lo else horizon)
    else:  # _theta_d_uncertain, the exit root
        d = dthr + s_err
        a, bb, c = vv - v_err * v_err, 2 * ((x * vx + y * vy) - v_err * d), ss - d * d
        disc = bb * bb - 4 * a * c
        exit_ = -1.0 if a == 0 or disc < 0 else (-bb + np.sqrt(nan_max(disc, 0.0))) / (2 * a)
    if entry > horizon or exit_ < 0 or entry > exit_:
        return _INF, -_INF
    return nan_max(0.0, entry), nan_min(horizon, exit_)


# -- vertical ----------------------------------------------------------------------------------------------------
@kernel(F2(types.boolean, types.boolean, f8, f8, f8, f8))
def _union(only_pos: bool, only_neg: bool, p_lo: float, p_hi: float, n_lo: float, n_hi: float) -> tuple[float, float]:
    """ACCoRD's join of the two signs' intervals: one alone when the other is excluded or empty."""
    use_p = only_pos or n_lo > n_hi
    if use_p:
        return p_lo, p_hi
    if only_neg or p_lo > p_hi:
        return n_lo, n_hi
    return nan_min(p_lo, n_lo), nan_max(p_hi, n_hi)


@kernel(F2(f8, f8, f8, f8, f8, f8, f8))
def _szpos(t: float, minsz: float, maxsz: float, minvz: float, maxvz: float, zthr: float,
           tcoa: float) -> tuple[float, float]:
    only_pos = minvz >= 0
    only_neg = not only_pos and maxvz <= 0
    p_lo, p_hi = (_INF, -_INF) if only_neg else _v_at(minsz, nan_max(minvz, 0.0), 0.0, t, zthr, tcoa)
    if only_pos:
        n_lo, n_hi = _INF, -_INF
    else:  # _szpos_vzneg
        e_lo, e_hi = _v_at(minsz, minvz, 0.0, t, zthr, tcoa)
        x_lo, x_hi = _v_at(maxsz, nan_min(maxvz, 0.0), 0.0, t, zthr, tcoa)
        if e_lo > e_hi:
            n_lo, n_hi = _INF, -_INF
        else:
            n_lo, n_hi = e_lo, (t if x_lo > x_hi else x_hi)
    return _union(only_pos, only_neg, p_lo, p_hi, n_lo, n_hi)


@kernel(F2(f8, f8, f8, f8, f8, f8, f8, f8))
def _vertical(b: float, t: float, sz: float, vz: float, sz_err: float, vz_err: float, zthr: float,
              tcoa: float) -> tuple[float, float]:
    """``WcvTaumodSum._vertical_interval`` of one pair."""
    minsz, maxsz, minvz, maxvz = sz - sz_err, sz + sz_err, vz - vz_err, vz + vz_err
    only_pos = minsz >= 0
    only_neg = not only_pos and maxsz <= 0
    p_lo, p_hi = (_INF, -_INF) if only_neg else _szpos(t, nan_max(minsz, 0.0), maxsz, minvz, maxvz, zthr, tcoa)
    n_lo, n_hi = (_INF, -_INF) if only_pos else _szpos(t, -nan_min(maxsz, 0.0), -minsz, -maxvz, -minvz, zthr, tcoa)
    lo, hi = _union(only_pos, only_neg, p_lo, p_hi, n_lo, n_hi)
    if lo > hi or hi < b:
        return _INF, -_INF
    return nan_max(b, lo), nan_min(t, hi)


@kernel(types.UniTuple(C1, 2)(A2, A2, f8, f8, A2, f8, f8, f8, f8, f8, types.boolean))
def _intervals(s: np.ndarray, v: np.ndarray, b: float, t: float, errors: np.ndarray, zthr: float, tcoa: float,
               dthr: float, sq_d: float, tthr: float, modified_tau: bool) -> tuple[np.ndarray, np.ndarray]:
    n = s.shape[0]
    lo, hi = np.empty(n), np.empty(n)
    for k in range(n):
        e = errors[k]
        if e[0] == 0 and e[1] == 0 and e[2] == 0 and e[3] == 0:  # exact: the plain interval
            lo[k], hi[k] = _exact_at(s[k, 0], s[k, 1], s[k, 2], v[k, 0], v[k, 1], v[k, 2], b, t, zthr, tcoa,
                                       dthr, sq_d, tthr, modified_tau)
            continue
        s_err, sz_err = nan_max(e[0], MIN_ERROR), nan_max(e[1], MIN_ERROR)
        v_err, vz_err = nan_max(e[2], MIN_ERROR), nan_max(e[3], MIN_ERROR)
        vlo, vhi = _vertical(b, t, s[k, 2], v[k, 2], sz_err, vz_err, zthr, tcoa)
        hlo, hhi = _horizontal(s[k, 0], s[k, 1], v[k, 0], v[k, 1], s_err, v_err, t, dthr, sq_d, tthr,
                               modified_tau)
        if vlo > vhi:
            lo[k], hi[k] = vlo, vhi
        elif hlo > hhi:
            lo[k], hi[k] = hlo, hhi
        elif hhi < b:
            lo[k], hi[k] = _INF, -_INF
        else:
            lo[k], hi[k] = nan_max(vlo, hlo), nan_min(vhi, hhi)
    return lo, hi
