"""DAIDALUS's TCAS3D detector: TCAS II resolution- (or traffic-) advisory thresholds as a DAIDALUS detector.

The thresholds (TAU, TCOA, DMOD, ZTHR, HMD) come from a table indexed by the ownship's sensitivity level, which
its altitude selects (``levels_m``: the upper bound of each level but the last). Horizontally the modified tau
(DMOD² − s·s)/(s·v) against TAU, or inside DMOD; vertically inside ZTHR or co-altitude within TCOA; optionally
the HMD filter (the horizontal miss distance must be within HMD). Along a climbing or descending ownship the
level changes, and the interval is the union over the stretches of each level — as ACCoRD's TCAS3D.RA3D and
TCAS2D.RA2D_interval compute it (NASA DAIDALUS 2.0.x, read for this; the arithmetic restated here). Scalar
per pair: the alerting command is its only user, on a few hundred rows.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from .wellclear import almost_equals


def _almost_less(a: float, b: float) -> bool:  # scalar, as wellclear.almost_less for arrays
    return a < b and not almost_equals(a, b)


def _root(a: float, b: float, c: float, eps: int) -> float:
    """A root of a·x² + b·x + c (ACCoRD Util.root): NaN without one."""
    if a == 0 and b == 0:
        return math.nan
    if a == 0:
        return -c / b
    d = b * b - 4 * a * c
    if d < 0:
        return math.nan
    return (-b + eps * math.sqrt(d)) / (2 * a)


def _root2b(a: float, b: float, c: float, eps: int) -> float:
    """A root of a·x² + 2b·x + c."""
    if a == 0:
        return math.nan
    d = b * b - a * c
    if d < 0:
        return math.nan
    return (-b + eps * math.sqrt(d)) / a


def _delta(s: np.ndarray, v: np.ndarray, d: float) -> float:
    """Horizontal.Delta: D²·|v|² − (s × v)²; ≥ 0 iff the straight line comes within D."""
    det = s[0] * v[1] - s[1] * v[0]
    return d * d * float(v @ v) - det * det


def _theta_d(s: np.ndarray, v: np.ndarray, eps: int, d: float) -> float:
    a = float(v @ v)
    if a == 0 or _delta(s, v, d) < 0:
        return math.nan
    return _root2b(a, float(s @ v), float(s @ s) - d * d, eps)


def _theta_h(sz: float, vz: float, eps: int, h: float) -> float:
    return (eps * math.copysign(1.0, vz) * h - sz) / vz


def _time_of_min_tau(dmod: float, b: float, t: float, s: np.ndarray, v: np.ndarray) -> float:
    if float((s + b * v) @ v) >= 0:
        return b
    d = _delta(s, v, dmod)
    rr = 0.0
    if d < 0:
        rr = 2 * math.sqrt(-d) / float(v @ v)
    elif float((s + t * v) @ v) < 0:
        return t
    if not v.any():
        return b
    return max(b, min(t, -float(s @ v) / float(v @ v) - rr / 2))


def _tau_mod(dmod: float, s: np.ndarray, v: np.ndarray) -> float:
    sdotv = float(s @ v)
    return 0.0 if almost_equals(sdotv, 0.0) else (dmod * dmod - float(s @ s)) / sdotv


def _horizontal_ra(dmod: float, tau: float, s: np.ndarray, v: np.ndarray) -> bool:
    inside = math.hypot(s[0], s[1]) <= dmod
    return inside if float(s @ v) >= 0 else inside or _tau_mod(dmod, s, v) <= tau


def _vertical_ra(sz: float, vz: float, zthr: float, tcoa: float) -> bool:
    if abs(sz) <= zthr:
        return True
    if almost_equals(vz, 0.0):
        return False
    tcoa_s = -sz / vz
    return 0 <= tcoa_s <= tcoa


def _hmd_within_after(hmd: float, s: np.ndarray, v: np.ndarray, t: float) -> bool:
    """The horizontal miss within HMD, its exit from HMD at t or later (TCAS3D.cd2d_TCAS_after)."""
    if _vec_almost_zero(v):
        return float(s @ s) <= hmd * hmd
    return float(v @ v) > 0 and _delta(s, v, hmd) >= 0 and _theta_d(s, v, 1, hmd) >= t


def _vec_almost_zero(v: np.ndarray) -> bool:
    return almost_equals(float(v[0]), 0.0) and almost_equals(float(v[1]), 0.0)


def _ra2d_interval(dmod: float, tau: float, b: float, t: float, s: np.ndarray, v: np.ndarray) -> tuple[float, float]:
    """TCAS2D.RA2D_interval: the horizontal RA's [time_in, time_out], from ``s`` (at time 0) and ``v``."""
    sqs, sdotv, sqd = float(s @ s), float(s @ v), dmod * dmod
    if _vec_almost_zero(v) and sqs <= sqd:
        return b, t
    sqv = float(v @ v)
    if sqs <= sqd:
        return b, _root2b(sqv, sdotv, sqs - sqd, 1)
    bb = 2 * sdotv + tau * sqv
    c = sqs + tau * sdotv - sqd
    if sdotv >= 0 or bb * bb - 4 * sqv * c < 0:
        return t + 1, 0.0
    time_in = _root(sqv, bb, c, -1)
    time_out = _theta_d(s, v, 1, dmod) if _delta(s, v, dmod) >= 0 else _root(sqv, bb, c, 1)
    return time_in, time_out


@dataclass(frozen=True, slots=True)
class Tcas3d:
    """One TCAS table: ``levels_m`` (upper bounds of sensitivity levels 1…n, altitudes in m), and per level
    1…n+1 ``tau_s``, ``tcoa_s``, ``dmod_m``, ``zthr_table_m``, ``hmd_m``; ``hmd_filter``."""

    levels_m: tuple[float, ...]
    tau_s: tuple[float, ...]
    tcoa_table_s: tuple[float, ...]
    dmod_m: tuple[float, ...]
    zthr_table_m: tuple[float, ...]
    hmd_m: tuple[float, ...]
    hmd_filter: bool = False

    needs_own: ClassVar[bool] = True  # the thresholds depend on the ownship's altitude, not only on s and v

    # what code written for one threshold set reads: the largest volume of the table
    @property
    def dthr_m(self) -> float:
        return max(self.dmod_m)

    @property
    def zthr_m(self) -> float:
        return max(self.zthr_table_m)

    @property
    def tthr_s(self) -> float:
        return max(self.tau_s)

    @property
    def tcoa_s(self) -> float:
        return max(self.tcoa_table_s)

    def taumod_s(self, s2: np.ndarray, v2: np.ndarray) -> np.ndarray:
        return np.full(len(s2), -1.0)  # DAIDALUS prints no TAUMOD for TCAS3D

    # -- the table -----------------------------------------------------------------------------------------
    def level(self, alt_m: float) -> int:
        for i, upper in enumerate(self.levels_m):
            if alt_m <= upper:
                return i + 1
        return len(self.levels_m) + 1

    def _valid(self, sl: int) -> bool:
        return 1 <= sl <= len(self.levels_m) + 1 and (sl > len(self.levels_m) or len(self.levels_m) != 0)

    def _upper(self, sl: int) -> float:
        return math.inf if sl == len(self.levels_m) + 1 else self.levels_m[sl - 1]

    def _lower(self, sl: int) -> float:
        sl -= 1
        while sl > 0 and self.levels_m[sl - 1] == 0.0:
            sl -= 1
        return self.levels_m[sl - 1] if sl > 0 else 0.0

    def _thresholds(self, sl: int) -> tuple[float, float, float, float, float]:
        k = sl - 1
        return self.tau_s[k], self.tcoa_table_s[k], self.dmod_m[k], self.zthr_table_m[k], self.hmd_m[k]

    # -- detection ---------------------------------------------------------------------------------------------
    def violation(self, s: np.ndarray, v: np.ndarray, own: tuple[np.ndarray, np.ndarray] | None = None) -> np.ndarray:
        """The RA (or TA) condition now, per row; ``own``: the ownship's (position, velocity), z up."""
        s, v = np.atleast_2d(s), np.atleast_2d(v)
        so = _own(own, len(s))[0]
        out = np.zeros(len(s), dtype=bool)
        with np.errstate(over="ignore", divide="ignore", invalid="ignore"):
            return self._violations(s, v, so, out)

    def _violations(self, s: np.ndarray, v: np.ndarray, so: np.ndarray, out: np.ndarray) -> np.ndarray:
        for i in range(len(s)):
            tau, tcoa, dmod, zthr, hmd = self._thresholds(self.level(float(so[i, 2])))
            s2, v2 = s[i, :2], v[i, :2]
            out[i] = (not self.hmd_filter or _hmd_within_after(hmd, s2, v2, 0.0)) and \
                _horizontal_ra(dmod, tau, s2, v2) and _vertical_ra(float(s[i, 2]), float(v[i, 2]), zthr, tcoa)
        return out

    def interval(self, s: np.ndarray, v: np.ndarray, b: float, t: float,
                 own: tuple[np.ndarray, np.ndarray] | None = None) -> tuple[np.ndarray, np.ndarray]:
        """[time_in, time_out] within [b, t] per row (a conflict iff time_in < time_out)."""
        s, v = np.atleast_2d(s), np.atleast_2d(v)
        so, vo = _own(own, len(s))
        t_in, t_out = np.full(len(s), math.inf), np.full(len(s), -math.inf)
        with np.errstate(over="ignore", divide="ignore", invalid="ignore"):  # a near-zero rate: ±inf is right
            for i in range(len(s)):
                t_in[i], t_out[i] = self._ra3d(s[i], v[i], float(so[i, 2]), float(vo[i, 2]), b, t)
        return t_in, t_out

    def _ra3d(self, s: np.ndarray, v: np.ndarray, soz: float, voz: float, b: float, t: float) -> tuple[float, float]:
        sl_first, sl_last = self.level(soz + b * voz), self.level(soz + t * voz)
        if sl_first == sl_last or almost_equals(voz, 0.0):
            return self._ra3d_interval(sl_first, s, v, b, t)
        tin, tout = math.inf, -math.inf
        sl, t_b = sl_first, b
        while t_b < t:
            if self._valid(sl):
                bound = self._upper(sl) if sl_first < sl_last else self._lower(sl)
                t_level = math.inf if math.isinf(bound) else (bound - soz) / voz
                lo, hi = self._ra3d_interval(sl, s, v, t_b, min(t_level, t))
                if _almost_less(lo, hi):
                    tin, tout = min(tin, lo), max(tout, hi)
                t_b = t_level
                if sl == sl_last:
                    break
            sl = sl + 1 if sl_first < sl_last else sl - 1
        return tin, tout

    def _ra3d_interval(self, sl: int, s: np.ndarray, v: np.ndarray, b: float, t: float) -> tuple[float, float]:
        tau, tcoa, dmod, zthr, hmd = self._thresholds(sl)
        s2, v2, sz, vz = s[:2], v[:2], float(s[2]), float(v[2])
        none = (t, b)
        if self.hmd_filter and not _hmd_within_after(hmd, s2, v2, b):
            return none
        if almost_equals(vz, 0.0) and abs(sz) > zthr:
            return none
        tentry, texit = b, t
        if not almost_equals(vz, 0.0):
            tentry = _theta_h(sz, vz, -1, max(zthr, abs(vz) * tcoa))
            texit = _theta_h(sz, vz, 1, zthr)
        at_entry = s2 + tentry * v2
        exit_at_entry = float(at_entry @ v2) >= 0
        los_at_entry = float(at_entry @ at_entry) <= hmd * hmd
        if texit < b or t < tentry:
            return none
        lo, hi = max(b, tentry), min(t, texit)
        ra_in, ra_out = _ra2d_interval(dmod, tau, lo, hi, s2, v2)
        in_la, out_la = max(lo, min(hi, ra_in)), max(lo, min(hi, ra_out))
        if ra_in > ra_out or ra_out < lo or ra_in > hi or \
                (self.hmd_filter and hmd < dmod and exit_at_entry and not los_at_entry):
            return none
        if self.hmd_filter and hmd < dmod:
            exit_theta = t
            if float(v2 @ v2) > 0:
                exit_theta = max(b, min(_theta_d(s2, v2, 1, hmd), t))
            return in_la, min(out_la, exit_theta)
        return in_la, out_la


def _own(own, n: int) -> tuple[np.ndarray, np.ndarray]:
    if own is None:
        raise ValueError("TCAS3D needs the ownship's altitude and vertical speed (its sensitivity level)")
    so, vo = (np.broadcast_to(np.atleast_2d(x), (n, 3)) for x in own)
    return so, vo
