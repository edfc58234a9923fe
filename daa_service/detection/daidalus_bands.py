"""DAIDALUS guidance bands: for each of horizontal direction, horizontal speed, vertical speed and altitude, the
ownship values that stay clear of each alert level's volume, coloured NONE/FAR/MID/NEAR/RECOVERY.

The semantics are DAIDALUS v2.0.4's (DaidalusRealBands, DaidalusIntegerBands and the Dir/Hs/Vs/Alt bands, read
from NASA's public source; this is our own code): each dimension is a grid of ``step`` values either side of the
ownship's; the ownship flies a kinematic manoeuvre toward each (a 3°/s turn, a horizontal or vertical
acceleration, a climb/descent at the vertical rate that levels off at the target altitude), and a value is
conflict-free against an intruder when no loss of the level's volume is predicted from any point of that
manoeuvre (its linear projection) within the lookahead. The search along a manoeuvre stops at the first loss on
the manoeuvre itself. Conflict bands use the aircraft predicted to lose a level's volume within its alerting time
(over the whole lookahead); peripheral aircraft (a manoeuvre would bring them in within the alerting time) over
the alerting time. When every value is in conflict at or above the corrective region, recovery bands: the
values that avoid the NMAC cylinder, then a cylinder shrunk from (min_horizontal_recovery,
min_vertical_recovery) by ``ca_factor`` until some values keep clear of it after the earliest recovery time
(bisection, plus the recovery stability time).

Everything is vectorised over the steps of a manoeuvre; intruders and dimensions are few per time step. The
interval tests under it (CD3D's here, WCV_TAUMOD's in ``wellclear_rows``) are compiled row loops: asked of
hundreds of points tens of times a time step, numpy's per-call cost was most of the work.
Implicit-coordination criteria (``conflict_crit``/``recovery_crit``) and instantaneous bands are not supported
and are refused by :func:`load_bands_conf`. Hysteresis (M of N on band colours, persistence of the conflict
region, resolutions and preferred direction) is :class:`Hysteresis`, one per dimension, stepped in time order.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
from numba import types

from ..compiled import A1, A2, C1, f8, kernel, writable
from ..geo import G
from . import wellclear_rows
from .cpa import nan_max, nan_min
from .alerting import Alerter, AlertingConfig, load_conf
from .daidalus import DaidalusFormatError, read_conf
from .wellclear import FT, NMI, WcvTaumod

DIMENSIONS = ("hdir", "hs", "vs", "alt")
CONFLICT_REGIONS = ("NEAR", "MID", "FAR")  # DAIDALUS's conflict-region index 0, 1, 2
_ORDER = {"UNKNOWN": -1, "NONE": 0, "FAR": 1, "MID": 2, "NEAR": 3, "RECOVERY": 4}
TWO_PI = 2 * math.pi


# -- DAIDALUS's "almost" comparisons ---------------------------------------------------------------------------
# Bands use Util.PRECISION5 (2^40 ulps, ≈ 2.4e-4 relative; 1e-5 absolute at zero); detection uses the default.
_REL5 = 2.0 ** -12


def aeq(a: float, b: float) -> bool:
    if a == b:
        return True
    if (a == 0.0 or b == 0.0) and abs(a) < 1e-5 and abs(b) < 1e-5:
        return True
    if math.isnan(a) or math.isnan(b) or math.isinf(a) or math.isinf(b):
        return False
    return abs(a - b) <= _REL5 * max(abs(a), abs(b))


def aless(a: float, b: float) -> bool:
    return not aeq(a, b) and a < b


def aleq(a: float, b: float) -> bool:
    return aeq(a, b) or a < b


def _ranks(counts: np.ndarray) -> np.ndarray:
    """0, 1, …, c−1 for each count c, concatenated."""
    total = int(counts.sum())
    if total == 0:
        return np.zeros(0, int)
    starts = np.repeat(np.cumsum(counts) - counts, counts)
    return np.arange(total) - starts


def safe_modulo(x: float, mod: float) -> float:
    return x % mod if mod > 0 else x


# -- detectors: conflict in [B, T] as DAIDALUS's Detection3D.conflictWithTrafficState ------------------------
@dataclass(frozen=True, slots=True)
class Cylinder:
    """CDCylinder / CD3D: a loss is being closer than ``d_m`` horizontally and ``h_m`` vertically."""

    d_m: float
    h_m: float

    def interval(self, s: np.ndarray, vo: np.ndarray, vi: np.ndarray, b: np.ndarray, t: np.ndarray):
        """CD3D.detection: (t_in, t_out) of the loss within [b, t]; a conflict iff t_in almost < t_out."""
        n = len(s)
        b = np.broadcast_to(np.asarray(b, float), (n,))
        t = np.broadcast_to(np.asarray(t, float), (n,))
        return _cd3d_intervals(writable(s), writable(vo), writable(vi), writable(b), writable(t), float(self.d_m),
                               float(self.h_m))


@kernel(types.boolean(f8, f8), inline=True)
def _aeq(a: float, b: float) -> bool:
    """Util.almost_equals at the default precision (1e-13 absolute next to zero), for detection intervals."""
    diff = abs(a - b)
    return diff <= 3.6e-12 * nan_max(abs(a), abs(b)) or diff < 1e-13 and (a == 0 or b == 0)


@kernel(types.UniTuple(C1, 2)(A2, A2, A2, A1, A1, f8, f8))
def _cd3d_intervals(s: np.ndarray, vo: np.ndarray, vi: np.ndarray, b: np.ndarray, t: np.ndarray, d: float,
                    h: float) -> tuple[np.ndarray, np.ndarray]:
    """``Cylinder.interval`` row by row: the same arithmetic as the vectorised CD3D.detection it replaced (every
    row's branches worked out, the chosen one kept), compiled (the altitude bands ask it of ~600 manoeuvre points
    at a time, ~50 times a time step)."""
    n = s.shape[0]
    t_in, t_out = np.empty(n), np.empty(n)
    for k in range(n):
        bk, tk = b[k], t[k]
        if not (bk >= 0 and bk < tk):
            t_in[k], t_out[k] = tk + 1.0, bk
            continue
        s0, s1, s2 = s[k, 0], s[k, 1], s[k, 2]
        v0, v1, vz = vo[k, 0] - vi[k, 0], vo[k, 1] - vi[k, 1], vo[k, 2] - vi[k, 2]
        same_h = _aeq(vo[k, 0], vi[k, 0]) and _aeq(vo[k, 1], vi[k, 1])
        sq = s0 * s0 + s1 * s1
        h_los = not _aeq(sq, d * d) and sq < d * d
        level = _aeq(vo[k, 2], vi[k, 2])
        az = abs(s2)
        v_los = not _aeq(az, h) and az < h
        safe_vz = 1.0 if level else vz
        sign = np.sign(safe_vz)
        th_in = (-sign * h - s2) / safe_vz
        th_out = (sign * h - s2) / safe_vz
        lo, hi = tk + 1.0, bk
        if same_h and h_los:  # parallel horizontal motion inside the circle: the vertical window alone
            if level:
                lo, hi = (bk, tk) if v_los else (tk + 1.0, bk)
            else:
                lo, hi = nan_min(nan_max(th_in, bk), tk), nan_max(nan_min(th_out, tk), bk)
        vv = v0 * v0 + v1 * v1
        cross = s0 * v1 - s1 * v0
        disc = d * d * vv - cross * cross
        if not same_h and disc > 0:  # moving horizontally: the circle crossing times, cut by the vertical window
            sv = s0 * v0 + s1 * v1
            root = np.sqrt(nan_max(disc, 0.0))
            safe_vv = vv if vv > 0 else 1.0
            td1, td2 = (-sv - root) / safe_vv, (-sv + root) / safe_vv
            if level:
                lo = nan_min(nan_max(td1, bk), tk) if v_los else tk + 1.0
                hi = nan_max(nan_min(td2, tk), bk) if v_los else bk
            else:
                lo = nan_min(nan_max(nan_max(td1, th_in), bk), tk)
                hi = nan_max(nan_min(nan_min(td2, th_out), tk), bk)
        t_in[k], t_out[k] = lo, hi
    return t_in, t_out


class Detector:
    """A WCV_TAUMOD or cylinder detector with DAIDALUS's conflict(B, T) and violation-at semantics."""

    __slots__ = ("core",)

    def __init__(self, core: WcvTaumod | Cylinder):
        self.core = core

    def _interval(self, s, vo, vi, b, t):
        if isinstance(self.core, Cylinder):
            return self.core.interval(s, vo, vi, b, t)
        return wellclear_rows.interval(self.core, s, vo - vi, b, t)  # self.core.interval's, compiled

    def conflict(self, s: np.ndarray, vo: np.ndarray, vi: np.ndarray, b: np.ndarray, t: np.ndarray) -> np.ndarray:
        """Loss predicted within [b, t] (per row); b = t means a loss at that instant; b > t means none."""
        n = len(s)
        b = writable(np.broadcast_to(np.asarray(b, float), (n,)))
        t = writable(np.broadcast_to(np.asarray(t, float), (n,)))
        t_in, t_out = self._interval(s, vo, vi, b, _window_ends(b, t))
        return _conflicts(t_in, t_out, b, t)

    def interval(self, s, vo, vi, b: float, t: float):
        n = len(s)
        return self._interval(s, vo, vi, np.full(n, b), np.full(n, t))


@kernel(types.boolean(f8, f8), inline=True)
def _aless(a: float, b: float) -> bool:
    """Util.almost_less at the default precision."""
    return a < b and b - a > 3.6e-12 * nan_max(abs(a), abs(b))


@kernel(C1(A1, A1))
def _window_ends(b: np.ndarray, t: np.ndarray) -> np.ndarray:
    """``Detector.conflict``'s window: [b, t], or [b, b + 1] for a point (b almost t), tested at b."""
    out = np.empty(b.shape[0])
    for k in range(b.shape[0]):
        out[k] = b[k] + 1.0 if _aeq(b[k], t[k]) else t[k]
    return out


@kernel(types.Array(types.boolean, 1, "C")(A1, A1, A1, A1))
def _conflicts(t_in: np.ndarray, t_out: np.ndarray, b: np.ndarray, t: np.ndarray) -> np.ndarray:
    """A loss in the window (entry almost before exit), for a point window one that starts at it; none for b > t."""
    out = np.empty(b.shape[0], dtype=np.bool_)
    for k in range(b.shape[0]):
        point = _aeq(b[k], t[k])
        hit = _aless(t_in[k], t_out[k])
        if point:
            hit = hit and _aeq(t_in[k], b[k])
        out[k] = hit and (point or not b[k] > t[k])
    return out


# -- configuration ---------------------------------------------------------------------------------------------
@dataclass(frozen=True, slots=True)
class BandsConfig:
    """The bands keys of a DAIDALUS .conf, SI units (angles in radians)."""

    alerting: AlertingConfig
    lookahead_s: float = 180.0
    left_hdir_rad: float = math.pi
    right_hdir_rad: float = math.pi
    min_hs_mps: float = 10 * 1852 / 3600
    max_hs_mps: float = 700 * 1852 / 3600
    min_vs_mps: float = -6000 * FT / 60
    max_vs_mps: float = 6000 * FT / 60
    min_alt_m: float = 100 * FT
    max_alt_m: float = 50000 * FT
    below_relative_hs_mps: float = 0.0
    above_relative_hs_mps: float = 0.0
    below_relative_vs_mps: float = 0.0
    above_relative_vs_mps: float = 0.0
    below_relative_alt_m: float = 0.0
    above_relative_alt_m: float = 0.0
    min_airspeed_mps: float = 10 * 1852 / 3600
    step_hdir_rad: float = math.radians(1.0)
    step_hs_mps: float = 5 * 1852 / 3600
    step_vs_mps: float = 100 * FT / 60
    step_alt_m: float = 100 * FT
    horizontal_accel_mps2: float = 2.0
    vertical_accel_mps2: float = 0.25 * G
    turn_rate_rad_s: float = math.radians(3.0)
    bank_angle_rad: float = 0.0
    vertical_rate_mps: float = 500 * FT / 60
    min_horizontal_recovery_m: float = 0.66 * NMI
    min_vertical_recovery_m: float = 450 * FT
    recovery: dict[str, bool] = field(default_factory=lambda: dict.fromkeys(DIMENSIONS, True))
    ca_bands: bool = True
    ca_factor: float = 0.1
    horizontal_nmac_m: float = 500 * FT
    vertical_nmac_m: float = 100 * FT
    recovery_stability_time_s: float = 3.0
    hysteresis_time_s: float = 5.0
    persistence_time_s: float = 4.0
    bands_persistence: bool = True
    persistence_preferred: dict[str, float] = field(default_factory=lambda: {
        "hdir": math.radians(15.0), "hs": 100 * 1852 / 3600, "vs": 250 * FT / 60, "alt": 250 * FT})
    alerting_m: int = 2
    alerting_n: int = 4
    bands_add_time_to_maneuver: bool = False

    def without_hysteresis(self) -> "BandsConfig":
        return replace(self, alerting=self.alerting.without_hysteresis(), hysteresis_time_s=0.0,
                       persistence_time_s=0.0, bands_persistence=False, alerting_m=0, alerting_n=0)

    def bands_for(self, conflict_region: int) -> bool:
        """Some alerter has a level coloured this region (DaidalusCore.bands_for)."""
        name = CONFLICT_REGIONS[conflict_region]
        return any(lvl.region == name for a in self.alerting.alerters for lvl in a.levels)


def level_for_region(alerter: Alerter, region: str) -> int:
    """Alerter.alertLevelForRegion: the first level coloured ``region``, 0 if none."""
    for i, lvl in enumerate(alerter.levels, 1):
        if lvl.region == region:
            return i
    return 0


def load_bands_conf(path: str | Path) -> BandsConfig:
    """Read the bands keys of a DAIDALUS .conf (the alerters via :func:`alerting.load_conf`)."""
    alerting = load_conf(path)
    for alerter in alerting.alerters:
        for k, lvl in enumerate(alerter.levels, 1):
            if getattr(lvl.detector, "needs_own", False):
                raise DaidalusFormatError(f"{path}: {alerter.name} level {k} ({lvl.name}): TCAS3D bands "
                                          "are not computed (alerting only: `daa-service alerting`)")
    conf = read_conf(path)
    p = str(path)

    def num(key: str, default: float, scale: float = 1.0) -> float:
        v = conf.get(key)
        if v is None:
            return default
        if v.value is None or not math.isfinite(v.value):
            raise DaidalusFormatError(f"{p}:{v.line}: {key}: {v.raw!r} is not a finite number")
        return v.value * scale

    def flag(key: str, default: bool) -> bool:
        v = conf.get(key)
        if v is None:
            return default
        raw = v.raw.strip().lower()
        if raw not in ("true", "false"):
            raise DaidalusFormatError(f"{p}:{v.line}: {key}: expected true or false, got {v.raw!r}")
        return raw == "true"

    rad = math.pi / 180.0
    d = BandsConfig(alerting)
    for key, v in conf.items():  # SUM changes the bands; computing them without it would be silently wrong
        if "load_core_detection" in key:
            if v.raw.strip().lower().endswith("wcv_taumod_sum"):
                raise DaidalusFormatError(f"{p}:{v.line}: {key} = {v.raw}: sensor-uncertainty mitigation is not "
                                          "applied to bands yet (issue 15); use a configuration without SUM")
    for key in ("conflict_crit", "recovery_crit"):
        if flag(key, False):
            raise DaidalusFormatError(f"{p}:{conf[key].line}: {key} = true: implicit-coordination criteria "
                                      "are not supported by daa-service bands")
    cfg = BandsConfig(
        alerting=alerting,
        lookahead_s=num("lookahead_time", d.lookahead_s),
        left_hdir_rad=num("left_hdir", 180.0, rad), right_hdir_rad=num("right_hdir", 180.0, rad),
        min_hs_mps=num("min_hs", d.min_hs_mps), max_hs_mps=num("max_hs", d.max_hs_mps),
        min_vs_mps=num("min_vs", d.min_vs_mps), max_vs_mps=num("max_vs", d.max_vs_mps),
        min_alt_m=num("min_alt", d.min_alt_m), max_alt_m=num("max_alt", d.max_alt_m),
        below_relative_hs_mps=num("below_relative_hs", 0.0), above_relative_hs_mps=num("above_relative_hs", 0.0),
        below_relative_vs_mps=num("below_relative_vs", 0.0), above_relative_vs_mps=num("above_relative_vs", 0.0),
        below_relative_alt_m=num("below_relative_alt", 0.0), above_relative_alt_m=num("above_relative_alt", 0.0),
        min_airspeed_mps=num("min_airspeed", d.min_airspeed_mps),
        step_hdir_rad=num("step_hdir", 1.0, rad), step_hs_mps=num("step_hs", d.step_hs_mps),
        step_vs_mps=num("step_vs", d.step_vs_mps), step_alt_m=num("step_alt", d.step_alt_m),
        horizontal_accel_mps2=num("horizontal_accel", d.horizontal_accel_mps2),
        vertical_accel_mps2=num("vertical_accel", d.vertical_accel_mps2),
        turn_rate_rad_s=num("turn_rate", 3.0, rad), bank_angle_rad=num("bank_angle", 0.0, rad),
        vertical_rate_mps=num("vertical_rate", d.vertical_rate_mps),
        min_horizontal_recovery_m=num("min_horizontal_recovery", d.min_horizontal_recovery_m),
        min_vertical_recovery_m=num("min_vertical_recovery", d.min_vertical_recovery_m),
        recovery={dim: flag(f"recovery_{dim}", True) for dim in DIMENSIONS},
        ca_bands=flag("ca_bands", True), ca_factor=num("ca_factor", 0.1),
        horizontal_nmac_m=num("horizontal_nmac", d.horizontal_nmac_m),
        vertical_nmac_m=num("vertical_nmac", d.vertical_nmac_m),
        recovery_stability_time_s=num("recovery_stability_time", 3.0),
        hysteresis_time_s=num("hysteresis_time", 5.0), persistence_time_s=num("persistence_time", 4.0),
        bands_persistence=flag("bands_persistence", True),
        persistence_preferred={"hdir": num("persistence_preferred_hdir", 15.0, rad),
                               "hs": num("persistence_preferred_hs", d.persistence_preferred["hs"]),
                               "vs": num("persistence_preferred_vs", d.persistence_preferred["vs"]),
                               "alt": num("persistence_preferred_alt", d.persistence_preferred["alt"])},
        alerting_m=int(num("alerting_m", 2)), alerting_n=int(num("alerting_n", 4)),
        bands_add_time_to_maneuver=flag("bands_add_time_to_maneuver", False),
    )
    for key, value in (("step_hdir", cfg.step_hdir_rad), ("step_hs", cfg.step_hs_mps),
                       ("step_vs", cfg.step_vs_mps), ("step_alt", cfg.step_alt_m)):
        if value <= 0:
            raise DaidalusFormatError(f"{p}:{conf[key].line}: {key} must be > 0")
    for key, value in (("turn_rate", cfg.turn_rate_rad_s + cfg.bank_angle_rad),
                       ("horizontal_accel", cfg.horizontal_accel_mps2), ("vertical_accel", cfg.vertical_accel_mps2),
                       ("vertical_rate", cfg.vertical_rate_mps)):
        if value <= 0:
            line = conf[key].line if key in conf else "?"
            raise DaidalusFormatError(f"{p}:{line}: {key} = 0 asks for instantaneous bands, which daa-service "
                                      "bands does not compute (kinematic bands only)")
    return cfg


# -- the ownship's manoeuvres (DaidalusDir/Hs/Vs/AltBands.trajectory), ownship at the frame's origin -------
@dataclass(frozen=True, slots=True)
class Ownship:
    s: np.ndarray  # (3,) east, north, up (m) in the step's frame
    v: np.ndarray  # (3,) air velocity (m/s)

    @property
    def gs(self) -> float:
        return math.hypot(self.v[0], self.v[1])

    @property
    def trk(self) -> float:
        trk = math.atan2(self.v[0], self.v[1]) % TWO_PI
        return 0.0 if aeq(trk, TWO_PI) else trk  # a due-north track projected with rounding is 0, not 2π


def _dir_speed(cfg: BandsConfig, own: Ownship) -> float:
    return max(cfg.step_hs_mps, max(cfg.min_airspeed_mps, own.gs))


def trajectory(dim: str, cfg: BandsConfig, own: Ownship, t: np.ndarray, right: bool,
               target_alt: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Ownship position and velocity (K, 3) at times ``t`` along ``dim``'s manoeuvre (right/up when ``right``)."""
    t = np.asarray(t, float)
    s0, v0 = own.s, own.v
    sign = 1.0 if right else -1.0
    if dim == "hdir":
        gso = _dir_speed(cfg, own)
        omega = cfg.turn_rate_rad_s if cfg.turn_rate_rad_s > 0 else G * math.tan(cfg.bank_angle_rad) / gso
        w = sign * omega
        trk0 = own.trk
        trk = trk0 + w * t
        pos = np.stack([s0[0] + gso / w * (math.cos(trk0) - np.cos(trk)),
                        s0[1] + gso / w * (np.sin(trk) - math.sin(trk0)), s0[2] + v0[2] * t], axis=-1)
        vel = np.stack([gso * np.sin(trk), gso * np.cos(trk), np.full_like(t, v0[2])], axis=-1)
        return pos, vel
    if dim == "hs":
        a = sign * cfg.horizontal_accel_mps2
        gs = own.gs
        ux, uy = (v0[0] / gs, v0[1] / gs) if gs > 0 else (math.sin(0.0), math.cos(0.0))
        dist = gs * t + 0.5 * a * t * t
        ngs = gs + a * t
        pos = np.stack([s0[0] + ux * dist, s0[1] + uy * dist, s0[2] + v0[2] * t], axis=-1)
        vel = np.stack([ux * ngs, uy * ngs, np.full_like(t, v0[2])], axis=-1)
        return pos, vel
    if dim == "vs":
        a = sign * cfg.vertical_accel_mps2
        pos = np.stack([s0[0] + v0[0] * t, s0[1] + v0[1] * t, s0[2] + v0[2] * t + 0.5 * a * t * t], axis=-1)
        vel = np.stack([np.full_like(t, v0[0]), np.full_like(t, v0[1]), v0[2] + a * t], axis=-1)
        return pos, vel
    if dim == "alt":
        return level_out(cfg, own, t, target_alt)
    raise ValueError(dim)


def level_out_times(z0: float, vz0: float, climb_rate: float, target: np.ndarray,
                    accel: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Kinematics.vsLevelOutTimes for each target altitude: the end of the acceleration toward ±climb_rate, of
    the constant-rate leg, and of the deceleration that levels off at the target (a triangle, t1 = t2, when the
    target is too close for the full rate)."""
    target = np.asarray(target, float)
    s = target - z0
    direction = np.where((s > 0) | ((s == 0) & (vz0 < 0)), 1.0, -1.0)
    rate = direction * abs(climb_rate)
    a1 = np.where(rate >= vz0, accel, -accel)
    t1 = (rate - vz0) / a1
    a3 = -direction * accel
    t3 = -rate / a3
    dist = (vz0 * t1 + 0.5 * a1 * t1 * t1) + (rate * t3 + 0.5 * a3 * t3 * t3)
    fits = direction * (s - dist) >= 0
    t2 = (s - dist) / rate
    vp = direction * np.sqrt(np.maximum((s + vz0 * vz0 / (2 * a1)) / (1.0 / (2 * a1) - 1.0 / (2 * a3)), 0.0))
    b1 = np.where(vp >= vz0, accel, -accel)
    u1 = np.maximum((vp - vz0) / b1, 0.0)
    u3 = u1 + np.maximum(-vp / a3, 0.0)
    e1 = np.where(fits, t1, u1)
    e2 = np.where(fits, t1 + t2, u1)
    e3 = np.where(fits, t1 + t2 + t3, u3)
    still = (s == 0) & (vz0 == 0)
    return np.where(still, 0.0, e1), np.where(still, 0.0, e2), np.where(still, 0.0, e3)


def level_out(cfg: BandsConfig, own: Ownship, t: np.ndarray, target: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Climb/descend at the vertical rate (vertical acceleration) to each target altitude, then level: the
    position and velocity at times ``t`` (one time per target)."""
    t = np.asarray(t, float)
    goal = np.broadcast_to(np.asarray(target, float), t.shape)
    z0, vz0 = float(own.s[2]), float(own.v[2])
    acc, rate_abs = cfg.vertical_accel_mps2, cfg.vertical_rate_mps
    t1, t2, t3 = level_out_times(z0, vz0, rate_abs, goal, acc)
    direction = np.where((goal - z0 > 0) | ((goal == z0) & (vz0 < 0)), 1.0, -1.0)
    a3 = -direction * acc
    toward = np.where(direction * rate_abs >= vz0, acc, -acc)
    vmax = np.where(t2 > t1, direction * rate_abs, vz0 + toward * t1)
    with np.errstate(divide="ignore", invalid="ignore"):
        a1 = np.where(t1 > 0, (vmax - vz0) / np.where(t1 > 0, t1, 1.0), 0.0)
    z1 = z0 + vz0 * t1 + 0.5 * a1 * t1 * t1
    z2 = z1 + vmax * (t2 - t1)
    dt = t - t2
    z = np.where(t <= t1, z0 + vz0 * t + 0.5 * a1 * t * t,
                 np.where(t <= t2, z1 + vmax * (t - t1),
                          np.where(t <= t3, z2 + vmax * dt + 0.5 * a3 * dt * dt, goal)))
    vz = np.where(t <= t1, vz0 + a1 * t, np.where(t <= t2, vmax, np.where(t <= t3, vmax + a3 * dt, 0.0)))
    still = (t1 == 0) & (t2 == 0) & (t3 == 0)
    z = np.where(still, np.where(vz0 == 0, z0 + vz0 * t, goal), z)
    vz = np.where(still, 0.0, vz)
    pos = np.stack([own.s[0] + own.v[0] * t, own.s[1] + own.v[1] * t, z], axis=-1)
    vel = np.stack([np.full_like(t, own.v[0]), np.full_like(t, own.v[1]), vz], axis=-1)
    return pos, vel


# -- integer bands along one manoeuvre (DaidalusIntegerBands, kinematic) -------------------------------------
@dataclass(frozen=True, slots=True)
class Traffic:
    s: np.ndarray  # (3,)
    v: np.ndarray  # (3,)


def _linear_states(pos: np.ndarray, vel: np.ndarray, tsk: np.ndarray, intruder: Traffic):
    """The linear projection at each manoeuvre point, as relative states at time 0 (CD_future_traj's sat)."""
    sat = pos - tsk[:, None] * vel
    return sat - intruder.s, vel, np.broadcast_to(intruder.v, vel.shape)


def _cd_future(det: Detector, b: float, t_h: np.ndarray, tsk: np.ndarray, lookahead: float, s, vo, vi) -> np.ndarray:
    """CD_future_traj for every manoeuvre point: a loss within [max(B, tsk), min(lookahead, T)]."""
    t_end = np.minimum(lookahead, t_h)
    skip = (tsk > t_end) | (b > t_end)
    hit = det.conflict(s, vo, vi, np.maximum(b, tsk), t_end)
    return hit & ~skip


def _runs(free: np.ndarray, last: int) -> list[list[int]]:
    """kinematic_traj_conflict_only_bands: maximal runs of conflict-free steps 0..last; DAIDALUS drops a final
    run that starts at ``last`` itself."""
    out, d = [], -1
    for k in range(last + 1):
        if free[k]:
            if d < 0:
                d = k
        elif d >= 0:
            out.append([d, k - 1])
            d = -1
    if d >= 0 and d != last:
        out.append([d, last])
    return out


def kinematic_sides(dim: str, cfg: BandsConfig, legs: tuple, intruder: Traffic, det: Detector,
                    rec: Detector | None, tstep: float, b: float, t: float) -> tuple[list[list[int]], list[list[int]]]:
    """Conflict-free step indices along the left and the right manoeuvre (kinematic_bands, both sides at once).

    ``legs``: for each side, (step indices k, times k·tstep, positions, velocities) of the manoeuvre."""
    look = cfg.lookahead_s
    k = np.concatenate([leg[0] for leg in legs])
    tsk = np.concatenate([leg[1] for leg in legs])
    s, vo, vi = _linear_states(np.concatenate([leg[2] for leg in legs]), np.concatenate([leg[3] for leg in legs]),
                               tsk, intruder)
    n = len(k)
    s2, vo2, vi2 = np.concatenate([s, s]), np.concatenate([vo, vo]), np.concatenate([vi, vi])
    # one call per detector: rows 0..n−1 a loss on the manoeuvre within the step (LOS_at_coast), rows n..2n−1 a
    # loss from the manoeuvre point's linear projection (CD_future_traj)
    t_h = np.full(n, t) if cfg.bands_add_time_to_maneuver else t + tsk
    t_end = np.minimum(look, t_h)
    hit = det.conflict(s2, vo2, vi2, np.concatenate([tsk, np.maximum(b, tsk)]), np.concatenate([tsk + tstep, t_end]))
    los = hit[:n] & (tsk < look) & (k >= math.ceil(b / tstep)) & (k <= math.floor(look / tstep))
    blocked = hit[n:] & ~((tsk > t_end) | (b > t_end))
    if rec is not None:
        r_end = min(look, b)
        rhit = rec.conflict(s2, vo2, vi2, np.concatenate([tsk, tsk]), np.concatenate([tsk + tstep, np.full(n, r_end)]))
        los |= rhit[:n] & (tsk < look) & (k <= math.floor(b / tstep))
        blocked |= rhit[n:] & ~((tsk > r_end) | (0 > r_end))
    out, start = [], 0
    for leg in legs:
        m = len(leg[0])
        side_los, side_free = los[start:start + m], ~blocked[start:start + m]
        first = int(np.argmax(side_los)) if side_los.any() else m
        out.append(_runs(side_free, first - 1) if first > 0 else [])
        start += m
    return out[0], out[1]


def any_red(cfg: BandsConfig, legs: tuple, intruder: Traffic, det: Detector, b: float, t: float) -> bool:
    """kinematic_red_band_exist without criteria or recovery: a loss from some manoeuvre point, either side."""
    tsk = np.concatenate([leg[1] for leg in legs])
    s, vo, vi = _linear_states(np.concatenate([leg[2] for leg in legs]), np.concatenate([leg[3] for leg in legs]),
                               tsk, intruder)
    t_h = np.full(len(tsk), t) if cfg.bands_add_time_to_maneuver else t + tsk
    return bool(_cd_future(det, b, t_h, tsk, cfg.lookahead_s, s, vo, vi).any())


def _neg(bands: list[list[int]]) -> list[list[int]]:
    return [[-hi, -lo] for lo, hi in reversed(bands)]


def _append(left: list[list[int]], right: list[list[int]]) -> list[list[int]]:
    left = [list(x) for x in left]
    right = [list(x) for x in right]
    if left and right and right[0][0] - left[-1][1] <= 1:
        left[-1][1] = right[0][1]
        right = right[1:]
    return left + right


# -- interval sets with DAIDALUS's tolerance -------------------------------------------------------------------
def iset_add(iv: list[list[float]], lo: float, hi: float) -> list[list[float]]:
    """IntervalSet.almost_add: insert [lo, hi], merging touching intervals."""
    if not aless(lo, hi):
        return iv
    out, done = [], False
    for a, b in iv:
        if done:
            out.append([a, b])
        elif (aleq(a, lo) and aleq(lo, b)) or (aleq(lo, a) and aleq(a, hi)):
            lo, hi = min(a, lo), max(b, hi)
        elif aless(hi, a):
            out.append([lo, hi])
            out.append([a, b])
            done = True
        else:
            out.append([a, b])
    if not done:
        out.append([lo, hi])
    return _merge(out)


def _merge(iv: list[list[float]]) -> list[list[float]]:
    iv = sorted(iv)
    out: list[list[float]] = []
    for a, b in iv:
        if out and aleq(a, out[-1][1]):
            out[-1][1] = max(out[-1][1], b)
        else:
            out.append([a, b])
    return out


def iset_intersect(m: list[list[float]], n: list[list[float]]) -> list[list[float]]:
    """IntervalSet.almost_intersect."""
    out: list[list[float]] = []
    i = j = 0
    while i < len(m) and j < len(n):
        (ilo, ihi), (jlo, jhi) = m[i], n[j]
        if aleq(jlo, ilo) and aless(ilo, jhi):
            if aleq(ihi, jhi):
                out.append([ilo, ihi])
                i += 1
            else:
                out.append([ilo, jhi])
                j += 1
        elif aleq(ilo, jlo) and aless(jlo, ihi):
            if aleq(jhi, ihi):
                out.append([jlo, jhi])
                j += 1
            else:
                out.append([jlo, ihi])
                i += 1
        elif aleq(ihi, jlo):
            i += 1
        elif aleq(jhi, ilo):
            j += 1
        else:  # pragma: no cover - unreachable for sorted disjoint sets
            i += 1
    return _merge(out) if out else out


# -- one dimension's real-valued bands (DaidalusRealBands) ---------------------------------------------------
@dataclass(frozen=True, slots=True)
class Aircraft:
    """An intruder contributing to a region's bands: its state, alerter, alert level and time horizon."""

    index: int
    traffic: Traffic
    alerter: Alerter
    level: int
    time_horizon_s: float


class Dimension:
    """The value grid of one dimension at one time step: limits, steps, the manoeuvre's time step."""

    def __init__(self, dim: str, cfg: BandsConfig, own: Ownship):
        self.dim, self.cfg, self.own = dim, cfg, own
        self.mod = TWO_PI if dim == "hdir" else 0.0
        if dim == "hdir":
            self.step, self.val = cfg.step_hdir_rad, own.trk
            lo, hi, rel_lo, rel_hi = 0.0, TWO_PI, cfg.left_hdir_rad, cfg.right_hdir_rad
            omega = cfg.turn_rate_rad_s if cfg.turn_rate_rad_s > 0 else G * math.tan(cfg.bank_angle_rad) / _dir_speed(cfg, own)
            self.tstep = self.step / omega
        elif dim == "hs":
            self.step, self.val = cfg.step_hs_mps, own.gs
            lo, hi, rel_lo, rel_hi = cfg.min_hs_mps, cfg.max_hs_mps, cfg.below_relative_hs_mps, cfg.above_relative_hs_mps
            self.tstep = self.step / cfg.horizontal_accel_mps2
        elif dim == "vs":
            self.step, self.val = cfg.step_vs_mps, float(own.v[2])
            lo, hi, rel_lo, rel_hi = cfg.min_vs_mps, cfg.max_vs_mps, cfg.below_relative_vs_mps, cfg.above_relative_vs_mps
            self.tstep = self.step / cfg.vertical_accel_mps2
        else:
            self.step, self.val = cfg.step_alt_m, float(own.s[2])
            lo, hi, rel_lo, rel_hi = cfg.min_alt_m, cfg.max_alt_m, cfg.below_relative_alt_m, cfg.above_relative_alt_m
            self.tstep = 1.0
        self.min, self.max = lo, hi
        val, mod = self.val, self.mod
        if rel_lo == 0 and rel_hi == 0:
            self.min_val, self.max_val = lo, hi
        else:
            self.min_val = safe_modulo(val - rel_lo, mod) if rel_lo >= 0 else lo
            self.max_val = safe_modulo(val + rel_hi, mod) if rel_hi >= 0 else hi
            if mod == 0:
                self.min_val, self.max_val = max(self.min_val, lo), min(self.max_val, hi)
        self.circular = mod > 0 and abs(self.min_val - self.max_val) <= self.step * 0.25
        if self.circular:
            self.min_relative = self.max_relative = mod / 2
        else:
            self.min_relative = rel_lo if rel_lo > 0 else safe_modulo(val - self.min_val, mod)
            self.max_relative = rel_hi if rel_hi > 0 else safe_modulo(self.max_val - val, mod)
        self._legs = None
        self._alt = None
        self.valid = ((self.min_val <= val <= self.max_val and self.min_val != self.max_val)
                      or (mod > 0 and (self.circular or 0 <= val <= self.max_val or self.min_val <= val <= mod)))

    # -- grid ---------------------------------------------------------------------------------------------
    def _max_steps(self, relative: float) -> int:
        n = math.ceil(relative / self.step - 1e-12)
        if self.mod > 0 and aless(self.mod / 2, n * self.step):
            n -= 1
        return n

    @property
    def maxdown(self) -> int:
        return self._max_steps(self.min_relative)

    @property
    def maxup(self) -> int:
        return self._max_steps(self.max_relative)

    def saturated(self) -> list[list[float]]:
        if self.mod == 0:
            return iset_add([], self.min_val, self.max_val)
        if self.circular:
            return iset_add([], 0.0, self.mod)
        if self.min_val < self.max_val:
            return iset_add([], self.min_val, self.max_val)
        return iset_add(iset_add([], self.min_val, self.mod), 0.0, self.max_val)

    def _add_noneset(self, iv: list[list[float]], lo: float, hi: float) -> list[list[float]]:
        if aeq(lo, hi):
            return iv
        if self.mod == 0:
            lo, hi = max(self.min_val, lo), min(self.max_val, hi)
            return iset_add(iv, lo, hi) if aless(lo, hi) else iv
        mod = self.mod
        lo, hi = safe_modulo(lo, mod), safe_modulo(hi, mod)
        minmax: list[list[float]] = []
        if not self.circular:
            minmax = (iset_add([], self.min_val, self.max_val) if self.min_val < self.max_val
                      else iset_add(iset_add([], 0.0, self.max_val), self.min_val, mod))
        lohi: list[list[float]] = []
        if not aeq(lo, hi):
            lohi = iset_add([], lo, hi) if lo < hi else iset_add(iset_add([], 0.0, hi), lo, mod)
        if not minmax and not lohi:
            return iset_add(iv, 0.0, mod)
        if not lohi:
            add = minmax
        else:
            add = iset_intersect(lohi, minmax) if minmax else lohi
        for a, b in add:
            iv = iset_add(iv, a, b)
        return iv

    def _to_set(self, ints: list[list[int]], base: float) -> list[list[float]]:
        iv: list[list[float]] = []
        for lo, hi in ints:
            if lo != hi:
                iv = self._add_noneset(iv, self.step * lo + base, self.step * hi + base)
        return iv

    # -- per intruder ---------------------------------------------------------------------------------------
    def legs(self) -> tuple:
        """The left and right manoeuvres, sampled at the grid's time steps (cached for the time step)."""
        if self._legs is None:
            legs = []
            for right, kmax in ((False, self.maxdown), (True, self.maxup)):
                k = np.arange(kmax + 1)
                tsk = k * self.tstep
                pos, vel = trajectory(self.dim, self.cfg, self.own, tsk, right)
                legs.append((k, tsk, pos, vel))
            self._legs = tuple(legs)
        return self._legs

    def none_bands(self, det: Detector, rec: Detector | None, b: float, t: float, ac: Traffic) -> list[list[float]]:
        if self.dim == "alt":
            return self._alt_none_bands(det, rec, b, t, ac)
        left, right = kinematic_sides(self.dim, self.cfg, self.legs(), ac, det, rec, self.tstep, b, t)
        return self._to_set(_append(_neg(left), right), self.val)

    def any_red(self, det: Detector, t: float, ac: Traffic) -> bool:
        if self.dim == "alt":
            return self._alt_any_red(det, t, ac)
        return any_red(self.cfg, self.legs(), ac, det, 0.0, t)

    # -- altitude (DaidalusAltBands): a level-off manoeuvre to each target altitude -------------------------
    def _alt_targets(self) -> np.ndarray:
        n = math.floor((self.max_val - self.min_val) / self.step) + 1
        return self.min_val + np.arange(n + 1) * self.step

    def _alt_manoeuvres(self, targets: np.ndarray) -> dict:
        """The level-off manoeuvre to every target altitude, sampled where conflict_free_traj_step looks
        (cached for the time step: it does not depend on the intruder)."""
        if self._alt is not None:
            return self._alt
        cfg, own, tstep = self.cfg, self.own, self.tstep
        t1, t2, t3 = level_out_times(float(own.s[2]), float(own.v[2]), cfg.vertical_rate_mps, targets,
                                     cfg.vertical_accel_mps2)
        t3 = t3 + tstep
        n = len(targets)
        # losses on the manoeuvre itself: at each time step of the acceleration and of the level-off
        n1 = np.maximum(np.floor(t1 / tstep).astype(int) + 1, 0)  # steps 0 .. floor(t1/ts)
        lo2 = np.ceil(t2 / tstep).astype(int)
        n2 = np.maximum(np.floor(t3 / tstep).astype(int) - lo2 + 1, 0)  # steps ceil(t2/ts) .. floor(t3/ts)
        which = np.concatenate([np.repeat(np.arange(n), n1), np.repeat(np.arange(n), n2)])
        pts = np.concatenate([_ranks(n1), _ranks(n2) + np.repeat(lo2, n2)]).astype(float) * tstep
        keep = pts < cfg.lookahead_s
        which, pts = which[keep], pts[keep]
        tsk1, tsk3 = np.maximum(t1, 0.0), np.maximum(t3, 0.0)
        self._alt = {"t2": t2, "which": which, "pts": pts, "at_pts": level_out(cfg, own, pts, targets[which]),
                     "tsk1": tsk1, "at_1": level_out(cfg, own, tsk1, targets),
                     "tsk3": tsk3, "at_3": level_out(cfg, own, tsk3, targets)}
        return self._alt

    def _alt_free(self, det: Detector, rec: Detector | None, b: float, t: float, ac: Traffic,
                  targets: np.ndarray) -> np.ndarray:
        """conflict_free_traj_step for every target altitude at once."""
        cfg = self.cfg
        look = cfg.lookahead_s
        add_time = cfg.bands_add_time_to_maneuver
        m = self._alt_manoeuvres(targets)
        n, t2, which, pts = len(targets), m["t2"], m["which"], m["pts"]
        free = np.ones(n, bool)
        if len(pts):
            s, vo, vi = _linear_states(*m["at_pts"], pts, ac)
            los = (pts >= b) & det.conflict(s, vo, vi, pts, pts)
            if rec is not None:
                los |= (pts <= b) & rec.conflict(s, vo, vi, pts, pts)
            free[np.unique(which[los])] = False
        # the constant-rate leg from its start, then level flight after the manoeuvre
        tsk1 = m["tsk1"]
        s, vo, vi = _linear_states(*m["at_1"], tsk1, ac)
        t_h1 = np.full(n, t) if add_time else t + tsk1
        hit = (t2 >= b) & _cd_future(det, b, np.minimum(t_h1, t2), tsk1, look, s, vo, vi)
        if rec is not None:
            hit |= (t2 >= 0) & _cd_future(rec, 0.0, np.minimum(b, t2), tsk1, look, s, vo, vi)
        tsk3 = m["tsk3"]
        s, vo, vi = _linear_states(*m["at_3"], tsk3, ac)
        t_h3 = np.full(n, t) if add_time else t + tsk3
        hit |= _cd_future(det, b, t_h3, tsk3, look, s, vo, vi)
        if rec is not None:
            hit |= _cd_future(rec, 0.0, np.full(n, b), tsk3, look, s, vo, vi)
        return free & ~hit

    def _alt_none_bands(self, det, rec, b, t, ac) -> list[list[float]]:
        targets = self._alt_targets()
        free = self._alt_free(det, rec, b, t, ac, targets)
        ints, d = [], -1
        for k, ok in enumerate(free):
            if ok and d < 0:
                d = k
            elif not ok and d >= 0:
                ints.append([d, k - 1])
                d = -1
        if d >= 0:
            ints.append([d, len(free) - 1])
        return self._to_set(ints, self.min_val)

    def _alt_any_red(self, det, t, ac) -> bool:
        if not (self.min_val <= self.val <= self.max_val):
            return False
        return not self._alt_free(det, None, 0.0, t, ac, self._alt_targets()).all()


# -- colouring: ColorValue lists and BandsRange ----------------------------------------------------------------
def _cv_init(d: Dimension) -> list[list]:
    """ColorValue.init / init_with_mod: NONE over [min_val, max_val], UNKNOWN outside."""
    if d.mod == 0:
        out = []
        if aless(d.min, d.min_val):
            out.append(["UNKNOWN", d.min, "UNKNOWN"])
        out += [["UNKNOWN", d.min_val, "NONE"], ["NONE", d.max_val, "UNKNOWN"]]
        if aless(d.max_val, d.max):
            out.append(["UNKNOWN", d.max, "UNKNOWN"])
        return out
    mod, lo, hi = d.mod, d.min_val, d.max_val
    if aeq((hi - lo) % mod, 0.0) or aeq((hi - lo) % mod, mod):
        return [["NONE", 0.0, "NONE"], ["NONE", mod, "NONE"]]
    if lo < hi:
        out = [] if aeq(0.0, lo) else [["UNKNOWN", 0.0, "UNKNOWN"]]
        out += [["UNKNOWN", lo, "NONE"], ["NONE", hi, "UNKNOWN"]]
        if not aeq(hi, mod):
            out.append(["UNKNOWN", mod, "UNKNOWN"])
        return out
    return [["NONE", 0.0, "NONE"], ["NONE", hi, "UNKNOWN"], ["UNKNOWN", lo, "NONE"], ["NONE", mod, "NONE"]]


def _cv_insert(cv: list[list], lb: float, ub: float, color: str) -> None:
    """ColorValue.insert: paint [lb, ub] with ``color`` wherever the current colour is less severe."""
    if not cv or not aless(lb, ub) or aleq(ub, cv[0][1]) or not aless(lb, cv[-1][1]):
        return
    lb, ub = max(lb, cv[0][1]), min(ub, cv[-1][1])
    order = _ORDER[color]
    lo, hi = 0, len(cv) - 1
    while lo + 1 < hi:
        mid = (lo + hi) // 2
        if aless(lb, cv[mid][1]):
            hi = mid
        elif aless(cv[mid][1], lb):
            lo = mid
        else:
            lo, hi = mid, mid + 1
    i = lo
    if (i < len(cv) - 1 and not aeq(cv[i][1], lb) and cv[i][2] != "UNKNOWN"
            and _ORDER[cv[i][2]] < order):
        ext = cv[i][2]
        cv.insert(i + 1, [ext, lb, ext])
        i += 1
    while i < len(cv) - 1 and aleq(cv[i + 1][1], ub):
        if cv[i][2] != "UNKNOWN" and _ORDER[cv[i][2]] < order:
            cv[i][2] = color
            cv[i + 1][0] = color
        i += 1
    if (i < len(cv) - 1 and not aeq(cv[i][1], ub) and cv[i][2] != "UNKNOWN"
            and _ORDER[cv[i][2]] < order):
        ext = cv[i][2]
        cv[i][2] = color
        cv.insert(i + 1, [color, ub, ext])
    if cv[0][0] != "UNKNOWN":
        cv[0][0] = cv[-1][0]
    if cv[-1][2] != "UNKNOWN":
        cv[-1][2] = cv[0][2]


def _cv_insert_none_set(cv: list[list], none_set: list[list[float]], color: str) -> None:
    lo, hi = cv[0][1], cv[-1][1]
    for a, b in none_set:
        _cv_insert(cv, lo, a, color)
        lo = b
    _cv_insert(cv, lo, hi, color)


def _is_resolution(region: str) -> bool:
    return region in ("NONE", "RECOVERY")


def _is_valid(region: str) -> bool:
    return region != "UNKNOWN"


def _is_conflict(region: str) -> bool:
    return region in ("FAR", "MID", "NEAR")


def _conflict_order(region: str) -> int:
    return _ORDER[region] if _is_conflict(region) else (0 if _is_resolution(region) else -1)


def _cv_region_of(cv: list[list], val: float) -> str:
    i = 0
    while i < len(cv) and aless(cv[i][1], val):
        i += 1
    if i < len(cv):
        left, v, right = cv[i]
        if aeq(v, val):
            if _is_resolution(right) or not _is_valid(left):
                return right
            if _is_resolution(left) or not _is_valid(right) or _conflict_order(left) < _conflict_order(right):
                return left
            return right
        return left
    return "UNKNOWN"


@dataclass(frozen=True, slots=True)
class Band:
    low: float
    high: float
    region: str


def ranges_from(cv: list[list], recovery: bool) -> list[Band]:
    """BandsRange.makeRangesFromColorValues: NONE becomes RECOVERY when the bands are recovery bands."""
    def res(region):
        return ("RECOVERY" if recovery else "NONE") if _is_resolution(region) else region

    out, nxt = [], 0
    for i in range(1, len(cv)):
        left, right = res(cv[i][0]), res(cv[i][2])
        if left != right or i == len(cv) - 1:
            out.append(Band(cv[nxt][1], cv[i][1], left))
            nxt = i
    return out


def _in(band: Band, val: float) -> bool:
    return aleq(band.low, val) and aleq(val, band.high)


def index_of(ranges: list[Band], val: float, mod: float) -> int:
    """BandsRange.index_of: the band the value is in, preferring the resolution or less severe side at edges."""
    val = safe_modulo(val, mod)
    last = len(ranges) - 1
    for i, band in enumerate(ranges):
        if _in(band, val) or (i == last and aeq(safe_modulo(band.high - val, mod), 0.0)):
            if _is_resolution(band.region):
                return i
            if aeq(val, band.low):
                prev = i - 1 if i > 0 else (last if mod > 0 else -1)
                if prev > 0 and _is_valid(band.region):
                    return i if (not _is_valid(ranges[prev].region)
                                 or _conflict_order(band.region) <= _conflict_order(ranges[prev].region)) else prev
                return prev
            if aless(val, band.high):
                return i
            nxt = i + 1 if i < last else (0 if mod > 0 else -1)
            if nxt > 0 and _is_valid(band.region):
                return i if (not _is_valid(ranges[nxt].region)
                             or _conflict_order(band.region) <= _conflict_order(ranges[nxt].region)) else nxt
            return nxt
    return -1


# -- resolutions and preferred direction (BandsHysteresis) -----------------------------------------------------
class Hysteresis:
    """Per-dimension state DAIDALUS keeps between time steps: M of N on band colours, persistence of the
    ownship's conflict region, and hysteresis of the resolutions and the preferred direction."""

    def __init__(self, mod: float, cfg: BandsConfig, dim: str):
        self.mod, self.mod2 = mod, mod / 2
        self.hysteresis_time = cfg.hysteresis_time_s
        self.persistence_time = cfg.persistence_time_s
        self.bands_persistence = cfg.bands_persistence
        self.m, self.n = cfg.alerting_m, cfg.alerting_n
        self.delta = cfg.persistence_preferred[dim]
        self.last_time = math.nan
        self.reset()

    def reset(self) -> None:
        self.mofn: list[list] = []  # [val, MofN left, MofN right]
        self.last_time = math.nan
        self.preferred = False
        self.time_of_dir = math.nan
        self.conflict_region = "UNKNOWN"
        self.conflict_low = self.conflict_up = math.nan
        self.time_of_conflict_region = math.nan
        self.resolution_up = self.resolution_low = math.nan
        self.raw_up = self.raw_low = math.nan
        self.nfactor_up = self.nfactor_low = 0

    def reset_if(self, now: float) -> None:
        if math.isnan(self.last_time) or now <= self.last_time or now - self.last_time > self.hysteresis_time:
            self.reset()
        self.last_time = now

    # M of N on each colour boundary
    def m_of_n(self, cv: list[list]) -> None:
        if not (self.hysteresis_time > 0 and 0 < self.m <= self.n):
            return
        if not self.mofn:
            self.mofn = [[c[1], _MofN(self.m, self.n, _ORDER[c[0]]), _MofN(self.m, self.n, _ORDER[c[2]])] for c in cv]
        i = j = 0
        while i < len(self.mofn) and j < len(cv):
            if aeq(self.mofn[i][0], cv[j][1]):
                cv[j][0] = _REGION_OF[self.mofn[i][1].step(_ORDER[cv[j][0]])]
                cv[j][2] = _REGION_OF[self.mofn[i][2].step(_ORDER[cv[j][2]])]
                i += 1
                j += 1
            elif aless(self.mofn[i][0], cv[j][1]):
                cv.insert(j, [cv[j][0], self.mofn[i][0], cv[j][0]])
            else:
                left = self.mofn[i][1]
                self.mofn.insert(i, [cv[j][1], left.copy(), left.copy()])
        i = 1
        while i < len(self.mofn) - 1:
            if self.mofn[i][1].queue == self.mofn[i][2].queue and self.mofn[i][1].max == self.mofn[i][2].max:
                del self.mofn[i]
            else:
                i += 1

    def persistence(self, cv: list[list], recovery: bool, val: float) -> tuple[list[Band], int]:
        if self.hysteresis_time > 0 and self.persistence_time > 0 and self.bands_persistence:
            if math.isfinite(self.conflict_low) and math.isfinite(self.conflict_up):
                current = _cv_region_of(cv, val)
                if _is_valid(current) and _is_conflict(self.conflict_region):
                    if (not math.isnan(self.time_of_conflict_region)
                            and _ORDER[current] < _ORDER[self.conflict_region]
                            and self.last_time >= self.time_of_conflict_region
                            and self.last_time - self.time_of_conflict_region < self.persistence_time):
                        lo, hi = self.conflict_low, self.conflict_up
                        if lo < hi:
                            _cv_insert(cv, lo, hi, self.conflict_region)
                        elif self.mod > 0:
                            _cv_insert(cv, 0.0, hi, self.conflict_region)
                            _cv_insert(cv, lo, self.mod, self.conflict_region)
                    elif _is_conflict(current) and _ORDER[current] > _ORDER[self.conflict_region]:
                        self.time_of_conflict_region = self.last_time
            else:
                self.time_of_conflict_region = self.last_time
        ranges = ranges_from(cv, recovery)
        idx = index_of(ranges, val, self.mod)
        if not math.isnan(self.time_of_conflict_region):
            self._conflict_region_persistence(ranges, idx)
        return ranges, idx

    def _conflict_region_persistence(self, ranges: list[Band], idx: int) -> None:
        if 0 <= idx < len(ranges) and _is_conflict(ranges[idx].region):
            self.conflict_region = ranges[idx].region
            if self.mod == 0 or 0 < idx < len(ranges) - 1:
                self.conflict_low, self.conflict_up = ranges[idx].low, ranges[idx].high
            elif idx == 0:
                self.conflict_up = ranges[0].high
                same = ranges[0].region == ranges[-1].region
                self.conflict_low = ranges[-1].low if same else ranges[0].low
            else:
                self.conflict_low = ranges[idx].low
                same = ranges[0].region == ranges[idx].region
                self.conflict_up = ranges[0].high if same else ranges[idx].high
        else:
            self.time_of_conflict_region = math.nan
            self.conflict_region = "UNKNOWN"
            self.conflict_low = self.conflict_up = math.nan

    # resolutions
    def _left_of(self, a: float, b: float) -> bool:
        if aeq(a, b):
            return True
        if self.mod == 0:
            return aless(a, b)
        return aless((b - a) % self.mod, self.mod2)

    def _contiguous(self, ranges, corrective: str, up: bool, i_from: int, i_to: int) -> bool:
        idx = i_from
        below = lambda r: _is_valid(r) and _conflict_order(r) < _conflict_order(corrective)  # noqa: E731
        while idx != i_to and 0 <= idx < len(ranges) and below(ranges[idx].region):
            idx += 1 if up else -1
            if self.mod > 0 and idx == len(ranges):
                idx = 0
            if self.mod > 0 and idx == -1:
                idx = len(ranges) - 1
        return 0 <= idx < len(ranges) and below(ranges[idx].region)

    def resolutions(self, ranges: list[Band], corrective: str, nfactor: int, val: float, idx: int) -> None:
        self.raw_low = self.raw_up = math.nan
        i_l = i_u = idx
        up_from = lambda r: _is_conflict(r) and _conflict_order(r) >= _conflict_order(corrective)  # noqa: E731
        if 0 <= idx < len(ranges) and up_from(ranges[idx].region):
            last = len(ranges) - 1
            self.raw_low = -math.inf
            while i_l >= 0 and up_from(ranges[i_l].region):
                if self._left_of(ranges[i_l].low, val):
                    i_l = last if (i_l == 0 and self.mod > 0) else i_l - 1
                else:
                    i_l = -1
                if i_l == idx:
                    i_l = -1
            if i_l >= 0 and _is_valid(ranges[i_l].region):
                self.raw_low = 0.0 if (i_l == last and self.mod > 0) else ranges[i_l].high
            self.raw_up = math.inf
            while i_u <= last and up_from(ranges[i_u].region):
                if self._left_of(val, ranges[i_u].high):
                    i_u = 0 if (i_u == last and self.mod > 0) else i_u + 1
                else:
                    i_u = last + 1
                if i_u == idx:
                    i_u = last + 1
            if i_u <= last and _is_valid(ranges[i_u].region):
                self.raw_up = ranges[i_u].low
        self._resolutions_hysteresis(ranges, corrective, nfactor, val, i_l, i_u)
        self._preferred_hysteresis(nfactor, val)

    def _resolutions_hysteresis(self, ranges, corrective, nfactor, val, i_l, i_u) -> None:
        delta = self.delta
        if self.hysteresis_time <= 0 or math.isnan(self.time_of_dir) or self.last_time <= self.time_of_dir or delta <= 0:
            self.resolution_low, self.nfactor_low = self.raw_low, nfactor
            self.resolution_up, self.nfactor_up = self.raw_up, nfactor
            self.time_of_dir = math.nan
            return
        mod = self.mod
        idx = -1
        if (math.isfinite(self.raw_up) and math.isfinite(self.resolution_up) and self._left_of(val, self.resolution_up)
                and (self.last_time - self.time_of_dir < self.persistence_time or self.nfactor_up < nfactor
                     or aless(safe_modulo(self.resolution_up - self.raw_up, mod), delta))):
            idx = index_of(ranges, self.resolution_up, mod)
        if not (0 <= idx < len(ranges) and self._contiguous(ranges, corrective, self.preferred, i_u, idx)):
            self.resolution_up, self.nfactor_up = self.raw_up, nfactor
        idx = -1
        if (math.isfinite(self.raw_low) and math.isfinite(self.resolution_low) and self._left_of(self.resolution_low, val)
                and (self.last_time - self.time_of_dir < self.persistence_time or self.nfactor_low < nfactor
                     or aless(safe_modulo(self.raw_low - self.resolution_low, mod), delta))):
            idx = index_of(ranges, self.resolution_low, mod)
        if not (0 <= idx < len(ranges) and self._contiguous(ranges, corrective, self.preferred, i_l, idx)):
            self.resolution_low, self.nfactor_low = self.raw_low, nfactor

    def _switch(self, up: bool, nfactor: int) -> None:
        self.preferred = up
        self.time_of_dir = self.last_time
        if nfactor <= self.nfactor_low:
            self.resolution_low = self.raw_low
        if nfactor <= self.nfactor_up:
            self.resolution_up = self.raw_up

    def _preferred_hysteresis(self, nfactor: int, val: float) -> None:
        up_ok, low_ok = math.isfinite(self.raw_up), math.isfinite(self.raw_low)
        if not up_ok and not low_ok:
            self.time_of_dir = math.nan
            self.preferred = False
        elif not up_ok:
            if self.preferred:
                self._switch(False, nfactor)
        elif not low_ok:
            if not self.preferred:
                self._switch(True, nfactor)
        else:
            mod_up = safe_modulo(self.raw_up - val, self.mod)
            mod_down = safe_modulo(val - self.raw_low, self.mod)
            actual = aleq(mod_up, mod_down)
            if self.hysteresis_time <= 0 or math.isnan(self.time_of_dir) or self.last_time < self.time_of_dir \
                    or self.delta <= 0:
                self.preferred = actual
                self.time_of_dir = self.last_time
            elif self.last_time - self.time_of_dir < self.persistence_time or abs(mod_up - mod_down) < self.delta:
                pass
            elif (self.preferred and self.nfactor_low > self.nfactor_up) or \
                    (not self.preferred and self.nfactor_up > self.nfactor_low):
                pass
            elif self.preferred != actual:
                self._switch(actual, nfactor)


_REGION_OF = {-1: "UNKNOWN", 0: "NONE", 1: "FAR", 2: "MID", 3: "NEAR", 4: "RECOVERY"}


class _MofN:
    """MofN: the highest value reached by at least M of the last N inputs."""

    __slots__ = ("m", "n", "max", "queue")

    def __init__(self, m: int, n: int, val: int):
        self.m, self.n, self.max = m, n, val
        self.queue = [val if i < m else -1 for i in range(n)]

    def copy(self) -> "_MofN":
        c = _MofN.__new__(_MofN)
        c.m, c.n, c.max, c.queue = self.m, self.n, self.max, list(self.queue)
        return c

    def step(self, value: int) -> int:
        if value > self.max:
            self.max = value
        self.queue = self.queue[1:] + [value]
        if self.max < 0:
            return self.max
        for level in range(self.max, -1, -1):
            if sum(1 for v in self.queue if v >= level) >= self.m:
                return level
        return -1


# -- one dimension at one time step (DaidalusRealBands.compute) ----------------------------------------------
@dataclass(frozen=True, slots=True)
class Recovery:
    time_s: float = math.nan
    horizontal_m: float = math.nan
    vertical_m: float = math.nan
    nfactor: int = -1


@dataclass(frozen=True, slots=True)
class DimensionBands:
    """What DAIDALUS reports for one dimension: the ownship's value, its region, the bands, the resolutions
    (up/right, down/left; ±inf when none exists that way, NaN when not in conflict), the preferred direction
    and the recovery information. Values are SI (radians for directions, clockwise from north)."""

    value: float
    region: str
    bands: tuple[Band, ...]
    resolution_up: float
    resolution_down: float
    preferred_up: bool
    recovery: Recovery


def _none_set(d: Dimension, acs: list[Aircraft], det: Detector | None, rec: Detector | None, b: float) -> list:
    """compute_none_bands: the values conflict-free against every aircraft of a region."""
    out = d.saturated()
    for ac in acs:
        detector = det if det is not None else Detector(ac.alerter.levels[ac.level - 1].detector)
        t = ac.time_horizon_s
        if b > t:
            mine = d.none_bands(rec, None, 0.0, t, ac.traffic) if rec is not None else d.saturated()
        else:
            mine = d.none_bands(detector, rec, b, t, ac.traffic)
        out = iset_intersect(out, mine)
        if not out:
            break
    return out


def _recovery_set(d: Dimension, acs: list[Aircraft]) -> tuple[list, Recovery, bool]:
    """compute_recovery_bands: avoid NMAC, then the largest shrunk recovery cylinder some values keep clear of
    after the earliest time they can (bisection on that time, plus the stability time)."""
    cfg = d.cfg
    look = cfg.lookahead_s
    info = Recovery(-math.inf, -math.inf, -math.inf, 0)
    nmac_h, nmac_v = cfg.horizontal_nmac_m, cfg.vertical_nmac_m
    out = _none_set(d, acs, Detector(Cylinder(nmac_h, nmac_v)), None, 0.0)
    if not out:
        return out, info, False
    h, v = cfg.min_horizontal_recovery_m, cfg.min_vertical_recovery_m
    factor = 1 - cfg.ca_factor
    nfactor = 0
    while h > nmac_h or v > nmac_v:
        cyl = Detector(Cylinder(h, v))
        out = _none_set(d, acs, cyl, None, 0.0)
        solid = not out
        if solid and not cfg.ca_bands:
            return out, Recovery(info.time_s, info.horizontal_m, info.vertical_m, nfactor), False
        if not solid:
            red, green = 0.0, look + 1
            pivot = green - 1
            while green - red > 0.5:
                if _none_set(d, acs, None, cyl, pivot):
                    green = pivot
                else:
                    red = pivot
                pivot = (red + green) / 2
            t_rec = min(look, green + cfg.recovery_stability_time_s) if green <= look else red
            out = _none_set(d, acs, None, cyl, t_rec)
            if out:
                return out, Recovery(t_rec, h, v, nfactor), True
            if not cfg.ca_bands:
                return out, Recovery(info.time_s, info.horizontal_m, info.vertical_m, nfactor), False
        nfactor += 1
        h, v = max(nmac_h, h * factor), max(nmac_v, v * factor)
    return out, Recovery(info.time_s, info.horizontal_m, info.vertical_m, nfactor), False


def dimension_bands(d: Dimension, acs_by_region: list[list[Aircraft]], hyst: Hysteresis, now: float) -> DimensionBands:
    cfg = d.cfg
    if not d.valid:
        return DimensionBands(d.val, "UNKNOWN", (), math.nan, math.nan, False, Recovery())
    corrective = CONFLICT_REGIONS.index(cfg.alerting.corrective_region) if cfg.alerting.corrective_region in \
        CONFLICT_REGIONS else 1
    none_sets: list[list] = [[], [], []]
    recovery, saturated, region = False, False, 0
    info = Recovery()
    while region < len(CONFLICT_REGIONS) and not saturated:
        if cfg.bands_for(region):
            none_sets[region] = _none_set(d, acs_by_region[region], None, None, 0.0)
            if cfg.recovery[d.dim] and region <= corrective and not none_sets[region]:
                none_sets[corrective], info, _ = _recovery_set(d, acs_by_region[corrective])
                recovery = True
            saturated = recovery or not none_sets[region]
        region += 1
    last = corrective if recovery else region - 1
    cv = _cv_init(d)
    for r in range(last + 1):
        if cfg.bands_for(r):
            _cv_insert_none_set(cv, none_sets[r], CONFLICT_REGIONS[r])
            if not none_sets[r]:
                break
    if recovery:
        for a, b in none_sets[last]:
            _cv_insert(cv, a, b, "RECOVERY")
    hyst.reset_if(now)
    hyst.m_of_n(cv)
    ranges, idx = hyst.persistence(cv, recovery, d.val)
    hyst.resolutions(ranges, cfg.alerting.corrective_region, info.nfactor if recovery else -1, d.val, idx)
    region_now = ranges[idx].region if 0 <= idx < len(ranges) else "UNKNOWN"
    return DimensionBands(d.val, region_now, tuple(ranges), hyst.resolution_up, hyst.resolution_low,
                          hyst.preferred, info)


# -- a time step and a file ----------------------------------------------------------------------------------
@dataclass(frozen=True, slots=True)
class StepBands:
    time_s: float
    ownship: str
    dims: dict[str, DimensionBands]


def _conflict_before(t_in: float, t_out: float, t: float) -> bool:
    return (t_in == 0 or aless_default(t_in, t)) and aless_default(t_in, t_out)


def aless_default(a: float, b: float) -> bool:
    return bool(_aless(float(a), float(b)))


class BandsEngine:
    """Bands for a sequence of time steps of one ownship (the hysteresis is carried from step to step)."""

    def __init__(self, cfg: BandsConfig, dims: tuple[str, ...] = DIMENSIONS):
        self.cfg, self.dims = cfg, dims
        self.hyst = {dim: Hysteresis(TWO_PI if dim == "hdir" else 0.0, cfg, dim) for dim in dims}

    def step(self, now: float, own: Ownship, traffic: list[tuple[Traffic, int, int]]) -> dict[str, DimensionBands]:
        """``traffic``: (state, alerter index 1.., the intruder's alert level at the previous step)."""
        cfg = self.cfg
        look = cfg.lookahead_s
        conflict: list[list[Aircraft]] = [[], [], []]
        candidates: list[list[tuple[Aircraft, float, float]]] = [[], [], []]
        for i, (tr, a_idx, prev_level) in enumerate(traffic):
            if not 1 <= a_idx <= len(cfg.alerting.alerters):
                continue
            alerter = cfg.alerting.alerters[a_idx - 1]
            s, vo, vi = (own.s - tr.s)[None, :], own.v[None, :], tr.v[None, :]
            for r, name in enumerate(CONFLICT_REGIONS):
                level = level_for_region(alerter, name)
                if level == 0:
                    continue
                lvl = alerter.levels[level - 1]
                det = Detector(lvl.detector)
                t_in, t_out = (float(x[0]) for x in det.interval(s, vo, vi, 0.0, look))
                alerting = lvl.early_alerting_time_s if prev_level == level else lvl.alerting_time_s
                if aless_default(t_in, t_out) and _conflict_before(t_in, t_out, alerting):
                    conflict[r].append(Aircraft(i, tr, alerter, level, look))
                if cfg.bands_for(r):
                    horizon = min(look, lvl.alerting_time_s)
                    if not _conflict_before(t_in, t_out, horizon):
                        candidates[r].append((Aircraft(i, tr, alerter, level, horizon), t_in, t_out))
        out = {}
        for dim in self.dims:
            d = Dimension(dim, cfg, own)
            acs = [list(conflict[r]) for r in range(3)]
            if d.valid:
                for r in range(3):
                    for ac, _, _ in candidates[r]:
                        det = Detector(ac.alerter.levels[ac.level - 1].detector)
                        if d.any_red(det, ac.time_horizon_s, ac.traffic):
                            acs[r].append(ac)
            out[dim] = dimension_bands(d, acs, self.hyst[dim], now)
        return out


def run(enc, cfg: BandsConfig, ownship: str | None = None, dims: tuple[str, ...] = DIMENSIONS):
    """Bands at every time step of a .daa encounter (``daidalus.read_daa``), in file order."""
    from . import daidalus_alerting

    alert = daidalus_alerting.run(enc, cfg.alerting, ownship)
    prev: dict[str, int] = {}
    level_at: dict[tuple[float, str], int] = {(float(t), str(n)): int(lv)
                                             for t, n, lv in zip(alert.time_s, alert.traffic, alert.level)}
    engine = BandsEngine(cfg, dims)
    last_t = None
    for t, own_row, rows in enc.steps(ownship):
        if last_t is not None and not 0 <= t - last_t <= cfg.alerting.hysteresis_time_s:
            prev.clear()  # DAIDALUS clears every aircraft's hysteresis on such a jump: no early alerting times
        last_t = t
        rows = np.asarray(rows, int)
        own_rows = np.full(max(len(rows), 1), own_row)
        so, vo, si, vi = daidalus_alerting.states(enc, own_rows, rows if len(rows) else own_rows[:1])
        own = Ownship(so[0], vo[0])
        traffic = []
        for j, row in enumerate(rows):
            name = str(enc.names[row])
            traffic.append((Traffic(si[j], vi[j]), int(enc.alerter[row]), prev.get(name, -1)))
        yield StepBands(t, str(enc.names[own_row]), engine.step(t, own, traffic))
        for row in rows:
            name = str(enc.names[row])
            prev[name] = level_at.get((t, name), -1)


# -- output: one JSON line per time step and dimension -------------------------------------------------------
UNITS = {"hdir": ("deg", 180.0 / math.pi), "hs": ("knot", 3600.0 / 1852.0), "vs": ("fpm", 60.0 / FT),
         "alt": ("ft", 1.0 / FT)}
_PREFERRED = {"hdir": ("left", "right")}


def _num(x: float, scale: float, digits: int = 6):
    """A JSON-safe number: NaN → null (no resolution needed), ±inf → "inf"/"-inf" (none exists that way)."""
    if math.isnan(x):
        return None
    if math.isinf(x):
        return "inf" if x > 0 else "-inf"
    return round(x * scale, digits)


def row(step: StepBands, dim: str) -> dict:
    """The documented JSON object of one dimension at one time step (docs/BANDS.md)."""
    b = step.dims[dim]
    unit, k = UNITS[dim]
    names = _PREFERRED.get(dim, ("down", "up"))
    rec = b.recovery
    return {
        "time_s": step.time_s, "ownship": step.ownship, "dimension": dim, "unit": unit,
        "value": _num(b.value, k), "region": b.region,
        "bands": [[_num(x.low, k), _num(x.high, k), x.region] for x in b.bands],
        "resolution_up": _num(b.resolution_up, k), "resolution_down": _num(b.resolution_down, k),
        "preferred": names[1] if b.preferred_up else names[0],
        "recovery": {"time_s": _num(rec.time_s, 1.0), "horizontal_nmi": _num(rec.horizontal_m, 1 / NMI),
                     "vertical_ft": _num(rec.vertical_m, 1 / FT), "nfactor": rec.nfactor},
    }


def bands_command(conf: str, daa: str, out: str | None, nohys: bool, ownship: str | None,
                  dims: tuple[str, ...] = DIMENSIONS) -> int:
    """``daa-service bands``: DaidalusBatch's bands for every time step of ``daa``, as JSON lines."""
    import json

    from .daidalus import read_daa

    cfg = load_bands_conf(conf)
    if nohys:
        cfg = cfg.without_hysteresis()
    enc = read_daa(daa)
    n = 0
    with open(out, "w", encoding="utf-8") as f:
        for step in run(enc, cfg, ownship, dims):
            for dim in dims:
                f.write(json.dumps(row(step, dim), separators=(",", ":")) + "\n")
            n += 1
    return n
