"""The scalar WCV_TAUMOD_SUM this project validated against NASA DAIDALUS 2.0.4 (tests/daidalus goldens, until
the vectorised daa_service/detection/wcv_sum.py replaced it): ACCoRD's branches as written, one pair at a time.
Kept only as the vectorised code's oracle (tests/test_wcv_sum.py)."""

from __future__ import annotations

import math

import numpy as np

from daa_service.detection.wellclear import WcvTaumod, almost_equals

MIN_ERROR = 0.001  # ACCoRD's floor on each error once any is non-zero


def _hat(v: np.ndarray) -> np.ndarray:
    n = math.hypot(v[0], v[1])
    return np.zeros(2) if n == 0.0 else v / n


def _det(a: np.ndarray, b: np.ndarray) -> float:
    return float(a[0] * b[1] - a[1] * b[0])


def _tangent_line(s: np.ndarray, d: float, eps: int) -> np.ndarray:
    """ACCoRD TangentLine: the direction from ``s`` to the tangent point of the disc of radius ``d``."""
    sq_s, sq_d = float(s @ s), d * d
    if almost_equals(sq_s, sq_d):
        return np.array([eps * s[1], -eps * s[0]])
    delta = sq_s - sq_d
    if delta < 0:
        return np.zeros(2)
    alpha, beta = sq_d / sq_s, d * math.sqrt(delta) / sq_s
    q = np.array([alpha * s[0] + eps * beta * s[1], alpha * s[1] - eps * beta * s[0]])
    return q - s if q.any() else q


def _sumof(v1: np.ndarray, v2: np.ndarray, w: np.ndarray) -> bool:
    d21 = _det(v2, v1)
    return _det(w, v1) * d21 >= 0 and _det(w, v2) * d21 <= 0


def _optimal_pair(v1, v2, w1, w2) -> tuple[np.ndarray, np.ndarray]:
    """ACCoRD's optimal pair of the cones (v1, v2) and (w1, w2): a shared direction where one lies in the other,
    else the closest pair of edges."""
    for ok, a, b in ((_sumof(v1, v2, w1) and _sumof(v1, v2, w2), w1, w2),
                     (_sumof(w1, w2, v1) and _sumof(w1, w2, v2), v1, v2),
                     (_sumof(w1, w2, v1) and _sumof(v1, v2, w1), v1, w1),
                     (_sumof(w1, w2, v1) and _sumof(v1, v2, w2), v1, w2),
                     (_sumof(w1, w2, v2) and _sumof(v1, v2, w1), v2, w1),
                     (_sumof(w1, w2, v2) and _sumof(v1, v2, w2), v2, w2)):
        if ok:
            avg = _hat(a + b)
            return avg, avg
    pairs = ((v1, w1), (v1, w2), (v2, w1), (v2, w2))
    dots = [float(a @ b) for a, b in pairs]
    return pairs[max(range(4), key=lambda k: (dots[k], -k))]  # the first of equal maxima, as ACCoRD's >= chain


class WcvTaumodSum:
    """The SUM interval for one WCV_TAUMOD level's thresholds and a configuration's z-scores."""

    def __init__(self, det: WcvTaumod) -> None:
        self.det = det

    def interval(self, s: np.ndarray, v: np.ndarray, b: float, t: float,
                 errors: tuple[float, float, float, float]) -> tuple[float, float]:
        """The violation interval within [b, t] of one pair (time_in ≥ time_out: none)."""
        if not any(errors):
            lo, hi = self.det.interval(s[None, :], v[None, :], b, t)
            return float(lo[0]), float(hi[0])
        s_err, sz_err, v_err, vz_err = (max(e, MIN_ERROR) for e in errors)
        vlo, vhi = self._vertical_interval(b, t, float(s[2]), float(v[2]), sz_err, vz_err)
        if vlo > vhi:
            return vlo, vhi
        hlo, hhi = self._horizontal_interval(s[:2], v[:2], s_err, v_err, t)
        if hlo > hhi:
            return hlo, hhi
        if hhi < b:
            return math.inf, -math.inf
        return max(vlo, hlo), min(vhi, hhi)

    # -- horizontal -----------------------------------------------------------------------------------------
    def _h_wcv(self, s: np.ndarray, v: np.ndarray) -> bool:
        return bool(self.det.horizontal_violation(s[None, :], v[None, :])[0])

    def _h_interval(self, horizon: float, s: np.ndarray, v: np.ndarray) -> tuple[float, float]:
        lo, hi = self.det.horizontal_interval(np.array([horizon]), s[None, :], v[None, :])
        return float(lo[0]), float(hi[0])

    def _optimal_wcv_pair(self, s, v, s_err, v_err) -> tuple[np.ndarray, np.ndarray]:
        v1, v2 = _hat(_tangent_line(s, s_err, -1)), _hat(_tangent_line(s, s_err, 1))
        w = -v
        w1, w2 = _hat(_tangent_line(w, v_err, -1)), _hat(_tangent_line(w, v_err, 1))
        first, second = _optimal_pair(v1, v2, w1, w2)
        norm_s, norm_v = math.hypot(*s), math.hypot(*v)
        return -first * (norm_s - s_err), second * (norm_v + v_err)

    def _entry(self, s, v, s_err, v_err, horizon) -> float:
        dthr = self.det.dthr_m
        if self._h_wcv(s, v) or float(s @ s) <= (dthr + s_err) ** 2:
            return 0.0
        if float(v @ v) <= v_err * v_err:
            s_hat = _hat(s)
            lo, hi = self._h_interval(horizon, s_hat * (math.hypot(*s) - s_err), s_hat * -(math.hypot(*v) + v_err))
            return horizon + 1 if hi < lo else lo
        ps, pv = self._optimal_wcv_pair(s, v, s_err, v_err)
        if float(ps @ pv) < 0:
            return min(self._h_interval(horizon, s, v)[0], self._h_interval(horizon, ps, pv)[0])
        return horizon + 1

    def _theta_d_uncertain(self, s, v, s_err, v_err, eps: int) -> float:
        if float(v @ v) <= v_err * v_err:
            return -1.0
        d = self.det.dthr_m + s_err
        a, bb, c = float(v @ v) - v_err * v_err, 2 * (float(s @ v) - v_err * d), float(s @ s) - d * d
        disc = bb * bb - 4 * a * c
        if a == 0 or disc < 0:
            return -1.0
        return (-bb + eps * math.sqrt(disc)) / (2 * a)

    def _exit(self, s, v, s_err, v_err, horizon) -> float:
        dthr = self.det.dthr_m
        slow = float(v @ v) <= v_err * v_err
        if slow and float(s @ s) <= (dthr + s_err) ** 2:
            return horizon
        if slow:
            s_hat = _hat(s)
            lo, hi = self._h_interval(horizon, s_hat * (math.hypot(*s) - s_err), s_hat * -(math.hypot(*v) + v_err))
            return -1.0 if hi < lo else horizon
        return self._theta_d_uncertain(s, v, s_err, v_err, 1)

    def _horizontal_interval(self, s, v, s_err, v_err, horizon) -> tuple[float, float]:
        entry, exit_ = self._entry(s, v, s_err, v_err, horizon), self._exit(s, v, s_err, v_err, horizon)
        if entry > horizon or exit_ < 0 or entry > exit_:
            return math.inf, -math.inf
        return max(0.0, entry), min(horizon, exit_)

    # -- vertical -------------------------------------------------------------------------------------------
    def _v_interval(self, b: float, t: float, sz: float, vz: float) -> tuple[float, float]:
        lo, hi = self.det.vertical_interval(np.array([sz]), np.array([vz]), b, t)
        return float(lo[0]), float(hi[0])

    def _szpos_vzpos(self, t, minsz, minvz):
        return self._v_interval(0.0, t, minsz, minvz)

    def _szpos_vzneg(self, t, minsz, maxsz, minvz, maxvz):
        entry = self._v_interval(0.0, t, minsz, minvz)
        exit_ = self._v_interval(0.0, t, maxsz, maxvz)
        if entry[0] > entry[1]:
            return math.inf, -math.inf
        if exit_[0] > exit_[1]:
            return entry[0], t
        return entry[0], exit_[1]

    def _szpos(self, t, minsz, maxsz, minvz, maxvz):
        only_pos = minvz >= 0
        only_neg = not only_pos and maxvz <= 0
        intp = (math.inf, -math.inf) if only_neg else self._szpos_vzpos(t, minsz, max(minvz, 0.0))
        intn = (math.inf, -math.inf) if only_pos else self._szpos_vzneg(t, minsz, maxsz, minvz, min(maxvz, 0.0))
        if only_pos or intn[0] > intn[1]:
            return intp
        if only_neg or intp[0] > intp[1]:
            return intn
        return min(intp[0], intn[0]), max(intp[1], intn[1])

    def _split(self, t, minsz, maxsz, minvz, maxvz):
        only_pos = minsz >= 0
        only_neg = not only_pos and maxsz <= 0
        intp = (math.inf, -math.inf) if only_neg else self._szpos(t, max(minsz, 0.0), maxsz, minvz, maxvz)
        intn = (math.inf, -math.inf) if only_pos else self._szpos(t, -min(maxsz, 0.0), -minsz, -maxvz, -minvz)
        if only_pos or intn[0] > intn[1]:
            return intp
        if only_neg or intp[0] > intp[1]:
            return intn
        return min(intp[0], intn[0]), max(intp[1], intn[1])

    def _vertical_interval(self, b, t, sz, vz, sz_err, vz_err) -> tuple[float, float]:
        lo, hi = self._split(t, sz - sz_err, sz + sz_err, vz - vz_err, vz + vz_err)
        if lo > hi or hi < b:
            return math.inf, -math.inf
        return max(b, lo), min(t, hi)
