"""DAIDALUS's WCV_TAUMOD_SUM: the well-clear violation interval under sensor uncertainty (SUM), as ACCoRD's
WCV_TAUMOD_SUM computes it (NASA DAIDALUS 2.0.x, read for this; the geometry restated here).

The relative position and velocity are each known within a disc (radius ``s_err``, ``v_err``; vertically
``sz_err``, ``vz_err``): the violation interval is where *some* position and velocity in those discs violates
well clear — horizontally from the tangent lines of the two discs (the worst-case pair), vertically from the
interval's extremes. The errors come from the two aircraft's standard deviations (a scenario's ``*_std``
columns, or a track's covariance in the service) times the configuration's z-scores; the horizontal velocity's
z-score falls from max to min with range. Vectorised over pairs: the alerting command and the service's
detector use this one implementation.
"""

from __future__ import annotations

import math

import numpy as np

from .wellclear import WcvTaumod

MIN_ERROR = 0.001  # ACCoRD's floor on each error once any is non-zero


def _hat(v: np.ndarray) -> np.ndarray:
    n = np.hypot(v[:, 0], v[:, 1])[:, None]
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(n == 0.0, 0.0, v / n)


def _det(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]


def _dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return a[:, 0] * b[:, 0] + a[:, 1] * b[:, 1]


def _tangent_line(s: np.ndarray, d: np.ndarray, eps: int) -> np.ndarray:
    """ACCoRD TangentLine: the direction from ``s`` to the tangent point of the disc of radius ``d``."""
    sq_s, sq_d = _dot(s, s), d * d
    on = (sq_s == sq_d) | (np.abs(sq_s - sq_d) <= 2.2e-14 * np.maximum(np.abs(sq_s), np.abs(sq_d)))
    delta = sq_s - sq_d
    with np.errstate(divide="ignore", invalid="ignore"):
        alpha, beta = sq_d / sq_s, d * np.sqrt(np.maximum(delta, 0.0)) / sq_s
    q = np.column_stack([alpha * s[:, 0] + eps * beta * s[:, 1], alpha * s[:, 1] - eps * beta * s[:, 0]])
    q = np.where((q != 0).any(axis=1)[:, None], q - s, q)
    q = np.where((delta < 0)[:, None], 0.0, q)
    return np.where(on[:, None], np.column_stack([eps * s[:, 1], -eps * s[:, 0]]), q)


def _sumof(v1: np.ndarray, v2: np.ndarray, w: np.ndarray) -> np.ndarray:
    d21 = _det(v2, v1)
    return (_det(w, v1) * d21 >= 0) & (_det(w, v2) * d21 <= 0)


def _optimal_pair(v1, v2, w1, w2) -> tuple[np.ndarray, np.ndarray]:
    """ACCoRD's optimal pair of the cones (v1, v2) and (w1, w2): a shared direction where one lies in the other,
    else the closest pair of edges (the first of equal maxima, as ACCoRD's >= chain)."""
    pairs = ((v1, w1), (v1, w2), (v2, w1), (v2, w2))
    dots = np.stack([_dot(a, b) for a, b in pairs], axis=1)
    k = np.argmax(dots, axis=1)
    first = np.choose(k[:, None], [a for a, _ in pairs])
    second = np.choose(k[:, None], [b for _, b in pairs])
    in_v1, in_v2 = _sumof(w1, w2, v1), _sumof(w1, w2, v2)  # v1 / v2 within the cone (w1, w2), and vice versa
    in_w1, in_w2 = _sumof(v1, v2, w1), _sumof(v1, v2, w2)
    cases = ((in_w1 & in_w2, w1, w2), (in_v1 & in_v2, v1, v2), (in_v1 & in_w1, v1, w1), (in_v1 & in_w2, v1, w2),
             (in_v2 & in_w1, v2, w1), (in_v2 & in_w2, v2, w2))
    for ok, a, b in reversed(cases):  # the first case that holds wins: applied last
        if ok.any():
            avg = _hat(a + b)
            first, second = np.where(ok[:, None], avg, first), np.where(ok[:, None], avg, second)
    return first, second


class WcvTaumodSum:
    """The SUM interval for one WCV_TAUMOD level's thresholds and a configuration's z-scores, vectorised over
    pairs (each row as ACCoRD's scalar code computes it: its branches become masks)."""

    def __init__(self, det: WcvTaumod) -> None:
        self.det = det

    def intervals(self, s: np.ndarray, v: np.ndarray, b: float, t: float, errors: np.ndarray,
                  memo: dict | None = None) -> tuple[np.ndarray, np.ndarray]:
        """The violation intervals within [b, t] of N pairs, s and v (N, 3) z up, errors (N, 4) (s_err, sz_err,
        v_err, vz_err) (time_in ≥ time_out: none). ``memo``: shared by the levels of one alerter judging the same
        pairs, so levels with the same horizontal thresholds (the sUAS levels differ only in height) compute
        the horizontal interval, three quarters of the cost, once."""
        s, v = np.atleast_2d(np.asarray(s, float)), np.atleast_2d(np.asarray(v, float))
        errors = np.atleast_2d(np.asarray(errors, float))
        n = len(s)
        lo, hi = np.full(n, math.inf), np.full(n, -math.inf)
        exact = ~(errors != 0).any(axis=1)
        if exact.any():
            lo[exact], hi[exact] = self.det.interval(s[exact], v[exact], b, t)
        k = ~exact
        if not k.any():
            return lo, hi
        sk, vk = s[k], v[k]
        s_err, sz_err, v_err, vz_err = np.maximum(errors[k], MIN_ERROR).T
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):  # every branch is computed, one kept
            vlo, vhi = self._vertical_interval(b, t, sk[:, 2], vk[:, 2], sz_err, vz_err)
            key = (type(self.det), self.det.dthr_m, self.det.tthr_s, t)
            if memo is not None and key in memo:
                hlo, hhi = memo[key]
            else:
                hlo, hhi = self._horizontal_interval(sk[:, :2], vk[:, :2], s_err, v_err, t)
                if memo is not None:
                    memo[key] = hlo, hhi
        v_none, h_none = vlo > vhi, hlo > hhi
        out_lo = np.where(v_none, vlo, np.where(h_none, hlo, np.where(hhi < b, math.inf, np.maximum(vlo, hlo))))
        out_hi = np.where(v_none, vhi, np.where(h_none, hhi, np.where(hhi < b, -math.inf, np.minimum(vhi, hhi))))
        lo[k], hi[k] = out_lo, out_hi
        return lo, hi

    # -- horizontal -----------------------------------------------------------------------------------------
    def _h_interval(self, horizon: float, s: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return self.det.horizontal_interval(np.full(len(s), horizon), s, v)

    def _optimal_wcv_pair(self, s, v, s_err, v_err) -> tuple[np.ndarray, np.ndarray]:
        v1, v2 = _hat(_tangent_line(s, s_err, -1)), _hat(_tangent_line(s, s_err, 1))
        w = -v
        w1, w2 = _hat(_tangent_line(w, v_err, -1)), _hat(_tangent_line(w, v_err, 1))
        first, second = _optimal_pair(v1, v2, w1, w2)
        norm_s, norm_v = np.hypot(s[:, 0], s[:, 1]), np.hypot(v[:, 0], v[:, 1])
        return -first * (norm_s - s_err)[:, None], second * (norm_v + v_err)[:, None]

    def _slow_interval(self, s, v, s_err, v_err, horizon) -> tuple[np.ndarray, np.ndarray]:
        """The relative velocity's disc holds zero: the worst case flies straight at the ownship."""
        s_hat = _hat(s)
        return self._h_interval(horizon, s_hat * (np.hypot(s[:, 0], s[:, 1]) - s_err)[:, None],
                                s_hat * -(np.hypot(v[:, 0], v[:, 1]) + v_err)[:, None])

    def _entry(self, s, v, s_err, v_err, horizon, slow, slow_lo, slow_hi) -> np.ndarray:
        now = self.det.horizontal_violation(s, v) | (_dot(s, s) <= (self.det.dthr_m + s_err) ** 2)
        ps, pv = self._optimal_wcv_pair(s, v, s_err, v_err)
        towards = np.minimum(self._h_interval(horizon, s, v)[0], self._h_interval(horizon, ps, pv)[0])
        moving = np.where(_dot(ps, pv) < 0, towards, horizon + 1)
        return np.where(now, 0.0, np.where(slow, np.where(slow_hi < slow_lo, horizon + 1, slow_lo), moving))

    def _theta_d_uncertain(self, s, v, s_err, v_err, eps: int) -> np.ndarray:
        d = self.det.dthr_m + s_err
        a, bb, c = _dot(v, v) - v_err * v_err, 2 * (_dot(s, v) - v_err * d), _dot(s, s) - d * d
        disc = bb * bb - 4 * a * c
        with np.errstate(divide="ignore", invalid="ignore"):
            root = (-bb + eps * np.sqrt(np.maximum(disc, 0.0))) / (2 * a)
        return np.where((_dot(v, v) <= v_err * v_err) | (a == 0) | (disc < 0), -1.0, root)

    def _exit(self, s, v, s_err, v_err, horizon, slow, slow_lo, slow_hi) -> np.ndarray:
        inside = _dot(s, s) <= (self.det.dthr_m + s_err) ** 2
        slow_exit = np.where(inside, horizon, np.where(slow_hi < slow_lo, -1.0, horizon))
        return np.where(slow, slow_exit, self._theta_d_uncertain(s, v, s_err, v_err, 1))

    def _horizontal_interval(self, s, v, s_err, v_err, horizon) -> tuple[np.ndarray, np.ndarray]:
        slow = _dot(v, v) <= v_err * v_err
        slow_lo, slow_hi = self._slow_interval(s, v, s_err, v_err, horizon)
        entry = self._entry(s, v, s_err, v_err, horizon, slow, slow_lo, slow_hi)
        exit_ = self._exit(s, v, s_err, v_err, horizon, slow, slow_lo, slow_hi)
        none = (entry > horizon) | (exit_ < 0) | (entry > exit_)
        return np.where(none, math.inf, np.maximum(0.0, entry)), np.where(none, -math.inf, np.minimum(horizon, exit_))

    # -- vertical -------------------------------------------------------------------------------------------
    def _v_interval(self, t: float, sz: np.ndarray, vz: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return self.det.vertical_interval(sz, vz, 0.0, t)

    def _szpos_vzneg(self, t, minsz, maxsz, minvz, maxvz):
        e_lo, e_hi = self._v_interval(t, minsz, minvz)
        x_lo, x_hi = self._v_interval(t, maxsz, maxvz)
        none = e_lo > e_hi
        return np.where(none, math.inf, e_lo), np.where(none, -math.inf, np.where(x_lo > x_hi, t, x_hi))

    @staticmethod
    def _union(only_pos, only_neg, intp, intn):
        """ACCoRD's join of the two signs' intervals: one alone when the other is excluded or empty."""
        p_none, n_none = intp[0] > intp[1], intn[0] > intn[1]
        use_p, use_n = only_pos | n_none, ~(only_pos | n_none) & (only_neg | p_none)
        lo = np.where(use_p, intp[0], np.where(use_n, intn[0], np.minimum(intp[0], intn[0])))
        hi = np.where(use_p, intp[1], np.where(use_n, intn[1], np.maximum(intp[1], intn[1])))
        return lo, hi

    def _szpos(self, t, minsz, maxsz, minvz, maxvz):
        only_pos = minvz >= 0
        only_neg = ~only_pos & (maxvz <= 0)
        intp = self._v_interval(t, minsz, np.maximum(minvz, 0.0))
        intp = np.where(only_neg, math.inf, intp[0]), np.where(only_neg, -math.inf, intp[1])
        intn = self._szpos_vzneg(t, minsz, maxsz, minvz, np.minimum(maxvz, 0.0))
        intn = np.where(only_pos, math.inf, intn[0]), np.where(only_pos, -math.inf, intn[1])
        return self._union(only_pos, only_neg, intp, intn)

    def _vertical_interval(self, b, t, sz, vz, sz_err, vz_err) -> tuple[np.ndarray, np.ndarray]:
        minsz, maxsz, minvz, maxvz = sz - sz_err, sz + sz_err, vz - vz_err, vz + vz_err
        only_pos = minsz >= 0
        only_neg = ~only_pos & (maxsz <= 0)
        intp = self._szpos(t, np.maximum(minsz, 0.0), maxsz, minvz, maxvz)
        intp = np.where(only_neg, math.inf, intp[0]), np.where(only_neg, -math.inf, intp[1])
        intn = self._szpos(t, -np.minimum(maxsz, 0.0), -minsz, -maxvz, -minvz)
        intn = np.where(only_pos, math.inf, intn[0]), np.where(only_pos, -math.inf, intn[1])
        lo, hi = self._union(only_pos, only_neg, intp, intn)
        none = (lo > hi) | (hi < b)
        return np.where(none, math.inf, np.maximum(b, lo)), np.where(none, -math.inf, np.minimum(t, hi))


def horizontal_uncertainty(x_std, y_std, xy_std):
    """ACCoRD SUMData.horizontal_uncertainty: the covariance ellipse's semi-major axis (xy given as a signed
    standard deviation: its square, signed, is the covariance). Arrays or floats."""
    var1, var2 = np.square(x_std), np.square(y_std)
    cov = np.where(np.asarray(xy_std) >= 0, 1.0, -1.0) * np.square(xy_std)
    ave = (var1 + var2) / 2.0
    det = var1 * var2 - cov * cov
    return np.sqrt(np.maximum(ave + np.sqrt(np.maximum(ave * ave - det, 0.0)), 0.0))


def errors(z, own_std: dict, ac_std: dict, range_m: np.ndarray) -> np.ndarray:
    """(N, 4) relative errors (s_err, sz_err, v_err, vz_err) from the two aircraft's standard deviations (SI
    arrays under the .daa column names, s_EW_std …; missing ones are 0) and the configuration's z-scores ``z``,
    as WCV_TAUMOD_SUM.conflictDetectionWithTrafficState computes them."""
    n = len(range_m)

    def col(std: dict, key: str) -> np.ndarray:  # the reader keeps column names lower-cased
        return np.asarray(std.get(key.lower(), np.zeros(n)), dtype=float)

    def h(std: dict, p: str) -> np.ndarray:
        return horizontal_uncertainty(col(std, f"{p}_EW_std"), col(std, f"{p}_NS_std"), col(std, f"{p}_EN_std"))
    return z_scored(z, range_m, h(own_std, "s") + h(ac_std, "s"), col(own_std, "sz_std") + col(ac_std, "sz_std"),
                    h(own_std, "v") + h(ac_std, "v"), col(own_std, "vz_std") + col(ac_std, "vz_std"))


def z_scored(z, range_m: np.ndarray, pos_h: np.ndarray, pos_v: np.ndarray, vel_h: np.ndarray,
             vel_v: np.ndarray) -> np.ndarray:
    """(N, 4) errors from the pair's summed standard deviations (horizontal: semi-major axes) and the z-scores;
    the horizontal velocity's z-score falls from max to min as the range beyond the position error grows."""
    s_err = z.h_pos_z_score * pos_h
    r = np.maximum(range_m - s_err, 0.0)
    perc = r / z.h_vel_z_distance_m if z.h_vel_z_distance_m > 0 else np.ones(len(r))
    zv = np.where(r >= z.h_vel_z_distance_m, z.h_vel_z_score_min,
                  (1 - perc) * z.h_vel_z_score_max + perc * z.h_vel_z_score_min)
    return np.stack([s_err, z.v_pos_z_score * pos_v, zv * vel_h, z.v_vel_z_score * vel_v], axis=1)
