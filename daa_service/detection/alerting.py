"""Alerting as data: alerters are ordered levels of (detector, alerting time, early alerting time, region).

An intruder's raw alert level is the most severe level whose detector is violated now or predicts a violation
within that level's alerting time (DO-365 / DAIDALUS). Hysteresis, persistence and M-of-N then filter it per
intruder over time (:class:`AlertHysteresis`), escalating at once and de-escalating only after a hold. Levels are
vectorised over intruders; only the per-intruder filter is sequential.

Sensor uncertainty: levels marked ``sum`` are judged by DAIDALUS's WCV_TAUMOD_SUM geometry (wcv_sum.py) on
the rows given errors — a scenario's std columns, or the service's track covariances. Also here: the seed's
threat levels 1–4 with a fractional priority (seed 002), and most-urgent ordering.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from .daidalus import DaidalusFormatError, read_conf
from .tcas3d import Tcas3d
from .wellclear import FT, NMI, CdCylinder, WcvTaumod, almost_less

REGIONS = ("NONE", "FAR", "MID", "NEAR")  # least to most severe bands region


@dataclass(frozen=True, slots=True)
class AlertLevel:
    detector: WcvTaumod
    alerting_time_s: float
    early_alerting_time_s: float
    region: str = "NONE"
    name: str = ""
    sum: bool = False  # WCV_TAUMOD_SUM: sensor uncertainty from the aircraft's standard deviations, where given


@dataclass(frozen=True, slots=True)
class Alerter:
    name: str
    levels: tuple[AlertLevel, ...]  # levels[0] is alert level 1

    @property
    def most_severe(self) -> int:
        return len(self.levels)

    def corrective_level(self, corrective_region: str = "MID") -> int:
        """First level whose region is at least the corrective region (DAIDALUS correctiveAlertLevel)."""
        need = REGIONS.index(corrective_region)
        for i, lvl in enumerate(self.levels, 1):
            if lvl.region in REGIONS and REGIONS.index(lvl.region) >= need:
                return i
        return self.most_severe


@dataclass(frozen=True, slots=True)
class SensorUncertainty:
    """DAIDALUS SUM z-scores. Velocity z-score falls from max to min over h_vel_z_distance_m."""

    h_pos_z_score: float = 1.5
    h_vel_z_score_min: float = 0.5
    h_vel_z_score_max: float = 1.0
    h_vel_z_distance_m: float = 5 * NMI
    v_pos_z_score: float = 0.75
    v_vel_z_score: float = 1.5


@dataclass(frozen=True, slots=True)
class Dta:
    """DAIDALUS's DTA (``dta_logic`` ≠ 0): an aircraft within ``radius_m`` of the centre and at most
    ``height_m`` high — that test through the alerting hysteresis — is alerted with alerter ``alerter``."""

    logic: int
    lat_deg: float
    lon_deg: float
    radius_m: float
    height_m: float
    alerter: int


@dataclass(frozen=True, slots=True)
class AlertingConfig:
    alerters: tuple[Alerter, ...]
    lookahead_s: float = 180.0
    hysteresis_time_s: float = 5.0
    persistence_time_s: float = 4.0
    alerting_m: int = 2
    alerting_n: int = 4
    corrective_region: str = "MID"
    nmac_horizontal_m: float = 500 * FT
    nmac_vertical_m: float = 100 * FT
    sum: SensorUncertainty = field(default_factory=SensorUncertainty)
    ownship_centric: bool = False
    dta: "Dta | None" = None  # DAIDALUS's terminal area: inside it, an aircraft's alerter is its own
    source: str = ""
    units: dict[str, str] = field(default_factory=dict)  # display units DAIDALUS's output uses

    @property
    def dta_areas(self) -> bool:
        """A DTA that can change an alerter: an area and an alerter (DAIDALUS prints its columns whenever
        ``dta_logic`` ≠ 0, and changes nothing without these)."""
        d = self.dta
        return d is not None and d.alerter != 0 and d.radius_m > 0 and d.height_m > 0

    def without_hysteresis(self) -> "AlertingConfig":
        """``--nohys``: hysteresis, persistence and M-of-N off."""
        return replace(self, hysteresis_time_s=0.0, persistence_time_s=0.0, alerting_m=0, alerting_n=0)

    @property
    def max_alert_level(self) -> int:
        return max(a.most_severe for a in self.alerters)


# -- loading ---------------------------------------------------------------------------------------------------
_DETECTORS = {"gov.nasa.larcfm.accord.wcv_taumod", "gov.nasa.larcfm.accord.wcv_taumod_sum",
              "gov.nasa.larcfm.accord.cdcylinder", "gov.nasa.larcfm.accord.tcas3d"}


def load_conf(path: str | Path) -> AlertingConfig:
    """Read a DAIDALUS .conf (alerters, WCV_TAUMOD thresholds, lookahead, hysteresis, persistence, M-of-N, NMAC)."""
    conf = read_conf(path)
    p = str(path)

    def entry(key: str, default):
        v = conf.get(key.lower())
        if v is None and default is None:
            raise DaidalusFormatError(f"{p}: missing key {key}")
        return v

    def num(key: str, default: float | None = None) -> float:
        v = entry(key, default)
        if v is None:
            return default
        if v.value is None or not math.isfinite(v.value):
            raise DaidalusFormatError(f"{p}:{v.line}: {key}: {v.raw!r} is not a finite number")
        return v.value

    def text(key: str, default: str | None = None) -> str:
        v = entry(key, default)
        return default if v is None else v.raw

    names = [n.strip() for n in text("alerters").split(",") if n.strip()]
    if not names:
        raise DaidalusFormatError(f"{p}:{conf['alerters'].line}: no alerters listed")
    alerters = []
    for name in names:
        levels = []
        k = 1
        while f"{name}_alert_{k}_detector".lower() in conf:
            pre = f"{name}_alert_{k}_"
            det = text(pre + "detector")
            dpre = f"{name}_{det}_"
            kind_key = f"{name}_load_core_detection_{det}".lower()
            kind = conf.get(kind_key)
            if kind is None or kind.raw.lower() not in _DETECTORS:
                where = f"{p}:{kind.line}" if kind else p
                raise DaidalusFormatError(f"{where}: detector {det} of {name}: only WCV_TAUMOD, CD3D "
                                          "(CDCylinder) and TCAS3D are supported"
                                          + (f", got {kind.raw}" if kind else ", none given"))
            if kind.raw.lower() == "gov.nasa.larcfm.accord.tcas3d":
                levels.append(AlertLevel(_tcas_table(conf, p, dpre, num, text), num(pre + "alerting_time"),
                                         num(pre + "early_alerting_time", num(pre + "alerting_time")),
                                         _region(conf, p, pre, text), det))
                k += 1
                continue
            cylinder = kind.raw.lower() == "gov.nasa.larcfm.accord.cdcylinder"
            names4 = ("D", "H") if cylinder else ("WCV_DTHR", "WCV_ZTHR", "WCV_TTHR", "WCV_TCOA")
            thresholds = [num(dpre + name4, 0.0 if name4 == "WCV_TCOA" else None) for name4 in names4]
            for name4, value in zip(names4, thresholds):
                if value < 0:
                    raise DaidalusFormatError(f"{p}:{conf[(dpre + name4).lower()].line}: {dpre}{name4}: "
                                              f"{value:g} is negative")
            detector = CdCylinder(*thresholds) if cylinder else WcvTaumod(*thresholds)
            levels.append(AlertLevel(detector, num(pre + "alerting_time"), num(pre + "early_alerting_time",
                                                                               num(pre + "alerting_time")),
                                     _region(conf, p, pre, text), det,
                                     kind.raw.lower() == "gov.nasa.larcfm.accord.wcv_taumod_sum"))
            k += 1
        if not levels:
            raise DaidalusFormatError(f"{p}: alerter {name} has no levels ({name}_alert_1_detector missing)")
        alerters.append(Alerter(name, tuple(levels)))
    units = {key: conf[key].unit for key in ("min_horizontal_recovery", "min_vertical_recovery", "step_hs",
                                              "step_vs") if key in conf}
    return AlertingConfig(
        alerters=tuple(alerters), lookahead_s=num("lookahead_time", 180.0),
        hysteresis_time_s=num("hysteresis_time", 0.0), persistence_time_s=num("persistence_time", 0.0),
        alerting_m=int(num("alerting_m", 0)), alerting_n=int(num("alerting_n", 0)),
        corrective_region=text("corrective_region", "MID").upper(),
        nmac_horizontal_m=num("horizontal_nmac", 500 * FT), nmac_vertical_m=num("vertical_nmac", 100 * FT),
        sum=SensorUncertainty(num("h_pos_z_score", 1.5), num("h_vel_z_score_min", 0.5),
                              num("h_vel_z_score_max", 1.0), num("h_vel_z_distance", 5 * NMI),
                              num("v_pos_z_score", 0.75), num("v_vel_z_score", 1.5)),
        ownship_centric=text("ownship_centric_alerting", "false").lower() == "true",
        dta=_dta(conf, p, num, len(alerters)), source=p, units=units)


def _dta(conf, p: str, num, n_alerters: int) -> Dta | None:
    """The DTA keys; None when its logic is off (with no area or alerter it changes nothing, but DAIDALUS
    still prints its columns: ``AlertingConfig.dta_areas``)."""
    logic, alerter = int(num("dta_logic", 0.0)), int(num("dta_alerter", 0.0))
    dta = Dta(logic, num("dta_latitude", 0.0), num("dta_longitude", 0.0), num("dta_radius", 0.0),
              num("dta_height", 0.0), alerter)
    if logic == 0:
        return None
    if alerter != 0 and not 1 <= alerter <= n_alerters:
        raise DaidalusFormatError(f"{p}:{conf['dta_alerter'].line}: dta_alerter = {alerter}: there are "
                                  f"{n_alerters} alerter(s)")
    return dta


def _region(conf, p: str, pre: str, text) -> str:
    region = text(pre + "region", "NONE").upper()
    if region not in REGIONS:
        raise DaidalusFormatError(f"{p}:{conf[(pre + 'region').lower()].line}: unknown region {region}")
    return region


def _tcas_table(conf, p: str, dpre: str, num, text) -> Tcas3d:
    """A TCAS3D detector's table: TCAS_level_1…n (upper bounds of the sensitivity levels), and for levels
    1…n+1 TCAS_TAU, TCAS_TCOA, TCAS_DMOD, TCAS_ZTHR, TCAS_HMD; TCAS_HMDFilter."""
    n = 0
    while f"{dpre}TCAS_level_{n + 1}".lower() in conf:
        n += 1
    if n == 0:
        raise DaidalusFormatError(f"{p}: TCAS3D detector {dpre.rstrip('_')}: no {dpre}TCAS_level_1")
    levels = tuple(num(f"{dpre}TCAS_level_{k}") for k in range(1, n + 1))
    cols = {c: tuple(num(f"{dpre}TCAS_{c}_{k}") for k in range(1, n + 2)) for c in ("TAU", "TCOA", "DMOD", "ZTHR",
                                                                                   "HMD")}
    for c, values in cols.items():
        if min(values) < 0:
            raise DaidalusFormatError(f"{p}: {dpre}TCAS_{c}: a negative threshold")
    return Tcas3d(levels, cols["TAU"], cols["TCOA"], cols["DMOD"], cols["ZTHR"], cols["HMD"],
                  text(f"{dpre}TCAS_HMDFilter", "false").lower() == "true")


# -- raw alert levels ------------------------------------------------------------------------------------------
@dataclass(frozen=True, slots=True)
class LevelAssessment:
    levels: np.ndarray  # (N,) raw alert level, 0 = none
    time_to_volume_s: np.ndarray  # (N, L) time to each level's volume within the lookahead, +inf if none
    early: np.ndarray  # (N, L) bool: each level's conflict within its early alerting time (``raise_held``)
    hits: np.ndarray  # (N, L) bool: each level's conflict within its alerting time (levels: the most severe)


def assess(alerter: Alerter, s: np.ndarray, v: np.ndarray, lookahead_s: float,
           detectors: tuple[WcvTaumod, ...] | None = None,
           own: tuple[np.ndarray, np.ndarray] | None = None,
           sum_errors: np.ndarray | None = None, sum_intervals=None) -> LevelAssessment:
    """Raw levels for N intruders against one alerter. ``s``, ``v``: ownship − intruder, (N, 3), z up.

    ``detectors`` overrides each level's detector (per-intruder thresholds);
    ``own``: the ownship's own (position, velocity), for detectors whose thresholds depend on it (TCAS3D);
    ``sum_errors``: (N, 4) relative errors (s, sz, v, vz) for WCV_TAUMOD_SUM levels (DAIDALUS's SUM geometry on
    the rows that have any); ``sum_intervals``: what computes their intervals, ``wcv_sum``'s (numpy, for whole
    files) unless given (the service's detector gives the compiled ``wcv_sum_rows.intervals``: the same floats).
    """
    s, v = np.atleast_2d(s), np.atleast_2d(v)
    n = len(s)
    levels = np.zeros(n, dtype=int)
    ttv = np.full((n, alerter.most_severe), np.inf)
    early = np.zeros((n, alerter.most_severe), dtype=bool)
    hits = np.zeros((n, alerter.most_severe), dtype=bool)
    memo: dict = {}  # the SUM levels' shared horizontal intervals (same pairs, same errors)
    # rows with sensor uncertainty: a SUM level judges them by DAIDALUS's SUM geometry, and its rule as written
    # (the plain interval is not worked out for them: in the service every track has a covariance)
    uncertain = (sum_errors != 0).any(axis=1) if sum_errors is not None else np.zeros(n, dtype=bool)
    for i, lvl in enumerate(alerter.levels):
        det = detectors[i] if detectors is not None else lvl.detector
        times = (lvl.alerting_time_s, lvl.early_alerting_time_s)
        if getattr(det, "needs_own", False):  # TCAS3D: DAIDALUS's rule as written
            t_in, t_out = det.interval(s, v, 0.0, lookahead_s, own)
            ttv[:, i], hit = _conflict_before(t_in, t_out, times[0])
            early[:, i] = _conflict_before(t_in, t_out, times[1])[1]
        else:
            by_sum = uncertain if lvl.sum else np.zeros(n, dtype=bool)
            hit = np.zeros(n, dtype=bool)
            plain = ~by_sum
            if plain.any():
                ps, pv = (s, v) if plain.all() else (s[plain], v[plain])
                t_in, t_out = det.interval(ps, pv, 0.0, lookahead_s)
                ttv[plain, i] = np.where(almost_less(t_in, t_out), t_in, np.inf)
                # Within the alerting time: the lookahead's violation interval clipped to it. Relative motion is
                # straight, so the violation times form one interval and clipping equals detecting over [0,
                # alerting time].
                now_in = det.violation(ps, pv)
                hit[plain], early[plain, i] = (almost_less(t_in, np.minimum(t_out, min(lookahead_s, t))) | now_in
                                               for t in times)
            if by_sum.any():
                sum_in, sum_out = (sum_intervals or _sum_intervals)(det, s[by_sum], v[by_sum], 0.0, lookahead_s,
                                                                    sum_errors[by_sum], memo)
                ttv[by_sum, i], hit[by_sum] = _conflict_before(sum_in, sum_out, times[0])
                early[by_sum, i] = _conflict_before(sum_in, sum_out, times[1])[1]
        hits[:, i] = hit
        levels = np.where(hit, i + 1, levels)  # later (more severe) levels overwrite
    return LevelAssessment(levels, ttv, early, hits)


def _conflict_before(t_in: np.ndarray, t_out: np.ndarray, alerting_time_s: float) -> tuple[np.ndarray, np.ndarray]:
    """DAIDALUS's rule as written (ConflictData.conflictBefore): time to volume, and a conflict within the
    alerting time (a conflict now counts, since intervals are cut at 0)."""
    conflict = almost_less(t_in, t_out)
    hit = conflict & ((t_in == 0) | almost_less(t_in, np.full(len(t_in), alerting_time_s)))
    return np.where(conflict, t_in, np.inf), hit


def _sum_intervals(det: WcvTaumod, s, v, b: float, t: float, errors: np.ndarray,
                   memo: dict) -> tuple[np.ndarray, np.ndarray]:
    from .wcv_sum import WcvTaumodSum

    return WcvTaumodSum(det).intervals(s, v, b, t, errors, memo)


# -- hysteresis, persistence, M-of-N ---------------------------------------------------------------------------
class AlertFilterBank:
    """Alert filtering for many intruders at once (DAIDALUS AlertingHysteresis + MofN), one slot per key.

    * M-of-N: the filtered level is the highest level reached by at least M of the last N raw levels (a level
      counts for every level below it) — i.e. the M-th largest of the last N;
    * persistence: a filtered level that drops is held until ``persistence_time_s`` after it was raised;
    * a key not updated for more than ``hysteresis_time_s`` (or time going back) starts over, seeded with its
      current level so a fresh alert shows at once;
    * early alerting time: a level the key is at stays raised while its conflict comes within the level's early
      alerting time (``early``, DaidalusCore.check_alerting_thresholds), not only its alerting time;
    * ``sample_s`` > 0: a key takes a sample at most that often; between samples its filtered level is held.
      M-of-N counts samples, so fed every tick its window shrinks with the tick's period (DAIDALUS's runs: 0,
      every call).
    """

    def __init__(self, cfg: AlertingConfig, capacity: int = 64, sample_s: float = 0.0) -> None:
        self.m, self.n = cfg.alerting_m, cfg.alerting_n
        self._mofn = 0 < self.m <= self.n
        self._hyst = cfg.hysteresis_time_s
        self._persist = cfg.persistence_time_s
        self._sample_s = sample_s
        self._slots: dict[str, int] = {}
        self._free: list[int] = []
        self._alloc(capacity)

    def _alloc(self, capacity: int) -> None:
        old = getattr(self, "_queue", None)
        width = max(self.n, 1)
        queue = np.full((capacity, width), -1, dtype=np.int64)
        vmax = np.full(capacity, -1, dtype=np.int64)
        init_t, last_t = np.full(capacity, np.nan), np.full(capacity, np.nan)
        last = np.full(capacity, -1, dtype=np.int64)
        sample_t = np.full(capacity, np.nan)
        if old is not None:
            k = len(old)
            queue[:k], vmax[:k], init_t[:k], last_t[:k], last[:k], sample_t[:k] = (
                old, self._max, self._init_t, self._last_t, self._last, self._sample_t)
        self._queue, self._max, self._init_t, self._last_t, self._last = queue, vmax, init_t, last_t, last
        self._sample_t = sample_t

    def slots(self, keys) -> np.ndarray:
        out = np.empty(len(keys), dtype=np.int64)
        for i, key in enumerate(keys):
            slot = self._slots.get(key)
            if slot is None:
                if self._free:
                    slot = self._free.pop()
                else:
                    slot = len(self._slots)
                    if slot >= len(self._last):
                        self._alloc(2 * len(self._last))
                self._slots[key] = slot
            out[i] = slot
        return out

    def copy(self, pairs) -> None:
        """For each (known key, new key): the new key starts with the known key's filter state (unknown keys are
        skipped)."""
        pairs = [(self._slots[a], b) for a, b in pairs if a in self._slots]
        if not pairs:
            return
        src = np.array([a for a, _ in pairs])
        dst = self.slots([b for _, b in pairs])
        for a in (self._queue, self._max, self._init_t, self._last_t, self._last, self._sample_t):
            a[dst] = a[src]

    def update(self, keys, levels: np.ndarray, now_s: float, early: np.ndarray | None = None) -> np.ndarray:
        """Filtered levels for ``keys`` (distinct) whose raw levels at ``now_s`` are ``levels``; ``early``:
        (N, L) each level's conflict within its early alerting time (``LevelAssessment.early``)."""
        return self.update_slots(self.slots(keys), levels, now_s, early)

    def update_slots(self, idx: np.ndarray, levels: np.ndarray, now_s, early: np.ndarray | None = None
                     ) -> np.ndarray:
        """``update`` for keys already given their slots (``slots(keys)``, once for a whole file)."""
        lv = np.array(levels, dtype=np.int64)
        if self._sample_s > 0.0 and len(lv):
            now = np.broadcast_to(np.asarray(now_s, dtype=float), lv.shape)  # a batch: each key its own time
            between = ~self._restarts(self._last_t[idx], now) & (lv >= 0) & \
                (now - self._sample_t[idx] < self._sample_s - 1e-6)
            if between.any():
                out = self._last[idx].copy()  # held since the key's last sample
                self._last_t[idx[between]] = now[between]
                take = np.flatnonzero(~between)
                if len(take):
                    out[take] = self._sampled(idx[take], lv[take], now[take], None if early is None else early[take])
                return out
        return self._sampled(idx, lv, now_s, early)

    def _restarts(self, last_t: np.ndarray, now_s) -> np.ndarray:
        """Keys that start over: never updated, time gone back, or a gap past the hysteresis time."""
        return np.isnan(last_t) | (now_s <= last_t) | (now_s - last_t > self._hyst)

    def _sampled(self, idx: np.ndarray, lv: np.ndarray, now_s, early: np.ndarray | None) -> np.ndarray:
        self._sample_t[idx] = now_s
        last_t = self._last_t[idx]
        if early is not None and len(lv):
            # DAIDALUS judges the level a key was last at against that level's early alerting time
            prev = self._last[idx]
            at = np.flatnonzero(~np.isnan(last_t) & (last_t < now_s) & (prev >= 1) & (prev <= early.shape[1])
                                & (lv >= 0))
            held = at[early[at, prev[at] - 1]]
            lv[held] = np.maximum(lv[held], prev[held])
        reset = self._restarts(last_t, now_s)
        q = self._queue[idx]
        vmax = self._max[idx]
        init_t = self._init_t[idx]
        last = self._last[idx]
        if reset.any():
            seeded = np.where(np.arange(q.shape[1]) < self.m, lv[:, None], -1)
            q = np.where(reset[:, None], seeded, q)
            vmax = np.where(reset, lv, vmax)
            init_t = np.where(reset, np.nan, init_t)
            last = np.where(reset, -1, last)
        if self._mofn:
            vmax = np.maximum(vmax, lv)
            q = np.concatenate([q[:, 1:], lv[:, None]], axis=1)
            mth = np.sort(q, axis=1)[:, self.n - self.m]
            filtered = np.where(vmax < 0, vmax, mth)
        else:
            filtered = lv
        negative = lv < 0
        hold = ~negative & ~np.isnan(init_t) & (last > 0) & (filtered < last) & (now_s >= init_t) & \
            (now_s - init_t < self._persist)
        raised = ~negative & ~hold & (filtered > 0) & (filtered > last)
        init_t = np.where(negative, np.nan, np.where(raised, now_s, init_t))
        last = np.where(negative, lv, np.where(hold, last, np.maximum(0, filtered)))
        self._queue[idx], self._max[idx], self._init_t[idx], self._last[idx] = q, vmax, init_t, last
        self._last_t[idx] = now_s
        return last

    def scope(self, owner: object) -> "FilterScope":
        """One vehicle's filters in this bank (its keys become ``(owner, key)``), for a bank shared by many
        vehicles: their updates can then be one vectorised call."""
        return FilterScope(self, owner)

    def state(self, idx: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(last filtered level, time it was raised, last update) of slots ``idx``, copies."""
        return self._last[idx].copy(), self._init_t[idx].copy(), self._last_t[idx].copy()

    def clear(self) -> None:
        """Every key starts over at its next update (DAIDALUS clears all hysteresis when the ownship's time goes
        back or jumps by more than the hysteresis time)."""
        self._last_t[:] = np.nan

    def forget(self, keys) -> None:
        """Drop keys (deleted tracks); their slots are reused from scratch."""
        for key in keys:
            slot = self._slots.pop(key, None)
            if slot is not None:
                self._last_t[slot] = np.nan  # its next user starts over
                self._free.append(slot)


class FilterScope:
    """A vehicle's alert filters kept in a shared bank (see ``AlertFilterBank.scope``)."""

    __slots__ = ("bank", "owner")

    def __init__(self, bank: AlertFilterBank, owner: object) -> None:
        self.bank, self.owner = bank, owner

    def keys(self, keys) -> list[tuple]:
        return [(self.owner, k) for k in keys]

    def update(self, keys, levels: np.ndarray, now_s: float, early: np.ndarray | None = None) -> np.ndarray:
        return self.bank.update(self.keys(keys), levels, now_s, early)

    def forget(self, keys) -> None:
        self.bank.forget(self.keys(keys))

    def copy_to(self, other: "FilterScope", keys) -> None:
        """``other`` (same bank) starts these keys with this scope's filter state."""
        self.bank.copy([((self.owner, k), (other.owner, k)) for k in keys])


# -- the seed's threat levels (seed 002) -----------------------------------------------------------------------
MILE = 1609.344
# Level n: horizontal and vertical limits (en route). Level 1 is the watch range.
SEED_LEVELS_EN_ROUTE = ((2 * MILE, 1000 * FT), (1 * MILE, 500 * FT), (0.75 * MILE, 400 * FT), (0.5 * MILE, 300 * FT))
SEED_LEVELS_TERMINAL = ((1 * MILE, 500 * FT), (0.75 * MILE, 400 * FT), (0.5 * MILE, 300 * FT), (0.25 * MILE, 200 * FT))


def _fractional(distance: np.ndarray, limits: tuple[float, ...]) -> np.ndarray:
    """0 outside the first limit, n at the n-th limit, linear in between, 4 inside the last."""
    xs = np.array(limits[::-1])  # increasing distance
    ys = np.arange(len(limits), 0, -1, dtype=float)
    out = np.interp(distance, xs, ys)
    return np.where(distance > limits[0], 0.0, out)


def seed_threat_levels(horizontal_m: np.ndarray, vertical_m: np.ndarray, closing: np.ndarray,
                       levels=SEED_LEVELS_EN_ROUTE) -> tuple[np.ndarray, np.ndarray]:
    """Integer threat level 0–4 (both limits of a level must hold) and the fractional priority.

    The priority averages the horizontal and vertical fractional levels and adds one when closing: our
    reading of the seed's example, where 1.32 mi / 950 ft closing gives 2.4.
    """
    h = np.asarray(horizontal_m, dtype=float)
    v = np.abs(np.asarray(vertical_m, dtype=float))
    level = np.zeros(h.shape, dtype=int)
    for n, (lh, lv) in enumerate(levels, 1):
        level = np.where((h <= lh) & (v <= lv), n, level)
    fh = _fractional(h, tuple(lh for lh, _ in levels))
    fv = _fractional(v, tuple(lv for _, lv in levels))
    priority = np.where((fh > 0) & (fv > 0), np.minimum(4.0, (fh + fv) / 2 + np.where(closing, 1.0, 0.0)), 0.0)
    return level, priority


def most_urgent_order(levels: np.ndarray, time_to_volume_s: np.ndarray, range_m: np.ndarray) -> np.ndarray:
    """Indices most urgent first: higher level, then sooner into the volume, then nearer."""
    return np.lexsort((range_m, time_to_volume_s, -levels))
