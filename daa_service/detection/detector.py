"""Detectors for the decision tick: the straight-line cylinder baseline, or an alerter from a preset.

Both turn a snapshot's relative states into alert levels per intruder, the time to the volume that makes us
avoid, and a "clear" test for handing back. Pure: state is only the alert filters' memory, advanced with ``now``.
"""

from __future__ import annotations

import functools

import dataclasses
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Protocol

import numpy as np

from .. import geo
from ..config import ConfigError, DetectionConfig
from . import alerting, wcv_sum, wcv_sum_rows
from .alerting import AlertFilterBank, AlertingConfig, load_conf
from .cpa import Cpa, cylinder_conflict, horizontal_cpa
from .wellclear import WcvTaumod

PRESETS = ("sUAS", "DO_365A", "DO_365B")


@dataclass(frozen=True, slots=True)
class Assessment:
    levels: np.ndarray  # filtered alert level per intruder (0 none)
    time_to_volume_s: np.ndarray  # time to the avoid level's volume, +inf when not predicted
    cpa: Cpa  # straight-line closest approach, for reports
    avoid_level: int
    volume: str  # name of the avoid level's volume, for reasons


@dataclass(frozen=True, slots=True)
class Geometry:
    """What a detector derives from relative states alone, per pair: no memory, so it may be computed for many
    vehicles' pairs at once (the evaluation does) and cut back into each vehicle's rows."""

    levels: np.ndarray  # (N,) unfiltered alert level
    time_to_volume_s: np.ndarray  # (N,) time to the avoid level's volume, +inf when not predicted
    cpa: Cpa
    clear: np.ndarray  # (N,) clear with margin: what a hand-back asks of the velocity the vehicle will resume
    early: np.ndarray | None = None  # (N, L) each level's conflict within its early alerting time (alerters)

    def rows(self, rows: slice) -> "Geometry":
        c = self.cpa
        return Geometry(self.levels[rows], self.time_to_volume_s[rows],
                        Cpa(c.time_s[rows], c.horizontal_m[rows], c.vertical_m[rows], c.range_m[rows]),
                        self.clear[rows], None if self.early is None else self.early[rows])


class AlertFilters(Protocol):
    """An alerter's memory per intruder key (hysteresis, persistence, M-of-N)."""

    def update(self, keys, levels: np.ndarray, now_s: float, early: np.ndarray | None = None) -> np.ndarray: ...

    def forget(self, keys) -> None: ...


class Detector(Protocol):
    """Three roles the tick composes (``assess``): ``geometry`` (pure, for any pairs), ``filters`` (the memory,
    ``None`` for a memoryless detector) and ``assessment`` (pure: geometry + filtered levels)."""

    name: str
    avoid_level: int
    lookahead_s: float  # nothing beyond this can raise an alert
    reach_m: float  # nor a pair whose horizontal closest approach within the lookahead is farther than this
    screen_m: float  # reach plus the screen margin: pairs passing farther are not assessed (level 0, clear)
    volume_horizontal_m: float  # horizontal size of the avoid level's volume: what a resolution must keep outside
    volume_vertical_m: float  # and its vertical half-height
    filters: AlertFilters | None

    def geometry(self, rel_pos: np.ndarray, rel_vel: np.ndarray, pos_cov: np.ndarray | None = None,
                 vel_cov: np.ndarray | None = None) -> Geometry:
        """``rel_*``: intruder − ownship, NED, (N, 3); ``*_cov``: each track's (N, 3, 3) position and velocity
        covariance, for sensor-uncertainty mitigation (alerters)."""

    def assessment(self, geometry: Geometry, levels: np.ndarray) -> Assessment:
        """The assessment of pairs whose filtered levels are ``levels``."""


def assess(detector: Detector, now_s: float, keys, rel_pos: np.ndarray, rel_vel: np.ndarray,
           pos_cov: np.ndarray | None = None, vel_cov: np.ndarray | None = None) -> Assessment:
    """One vehicle's assessment at ``now_s``: geometry, then the alert filters advanced with it."""
    g = detector.geometry(rel_pos, rel_vel, pos_cov, vel_cov)
    return detector.assessment(g, filtered(detector, keys, g.levels, now_s, g.early))


def within_screen(detector: Detector, rel_pos: np.ndarray, rel_vel: np.ndarray) -> np.ndarray:
    """Per pair: does its straight-line horizontal closest approach within the lookahead come inside the
    detector's screen? The others cannot alert (the margin covers tracking error, sensor-uncertainty growth and
    the ownship's own manoeuvres)."""
    return horizontal_cpa(rel_pos, rel_vel, detector.lookahead_s).horizontal_m < detector.screen_m


def filtered(detector: Detector, keys, levels: np.ndarray, now_s: float, early: np.ndarray | None = None
             ) -> np.ndarray:
    f = detector.filters
    return f.update(keys, levels, now_s, early) if f is not None and len(keys) else levels


_RELEASE_MARGIN = 1.5


class CylinderDetector:
    """Baseline: conflict when the straight-line closest approach within the lookahead enters the
    (horizontal, vertical) protection cylinder. Level 1 = conflict, 2 = conflict within half the lookahead."""

    name = "cylinder"
    avoid_level = 1
    filters = None  # the cylinder keeps no memory

    def __init__(self, cfg: DetectionConfig) -> None:
        self._cfg = cfg
        self.volume = f"{cfg.horizontal_protection_m:g} m / {cfg.vertical_protection_m:g} m cylinder"
        self.screen_m = cfg.horizontal_protection_m + cfg.screen_margin_m

    @property
    def lookahead_s(self) -> float:
        return self._cfg.lookahead_s

    @property
    def reach_m(self) -> float:
        return self._cfg.horizontal_protection_m

    @property
    def volume_horizontal_m(self) -> float:
        return self._cfg.horizontal_protection_m

    @property
    def volume_vertical_m(self) -> float:
        return self._cfg.vertical_protection_m

    def geometry(self, rel_pos, rel_vel, pos_cov=None, vel_cov=None) -> Geometry:
        c = self._cfg
        cpa = horizontal_cpa(rel_pos, rel_vel, c.lookahead_s)
        conflict = cylinder_conflict(cpa, rel_pos, c.horizontal_protection_m, c.vertical_protection_m)
        levels = np.where(conflict, np.where(cpa.time_s <= c.lookahead_s / 2, 2, 1), 0)
        converging = (cpa.time_s > 0) & (cpa.horizontal_m < _RELEASE_MARGIN * c.horizontal_protection_m) & \
            (cpa.vertical_m < _RELEASE_MARGIN * c.vertical_protection_m)
        return Geometry(levels, np.where(conflict, cpa.time_s, np.inf), cpa, ~(conflict | converging))

    def assessment(self, geometry: Geometry, levels: np.ndarray) -> Assessment:
        return Assessment(levels, geometry.time_to_volume_s, geometry.cpa, self.avoid_level, self.volume)

    def forget(self, keys) -> None:
        """Nothing to forget: the cylinder keeps no memory."""


class AlerterDetector:
    """An alerter (DO-365A/B, sUAS or any DAIDALUS .conf): levels with hysteresis, persistence and M-of-N."""

    def __init__(self, alerting: AlertingConfig, avoid_at_level: int = 0, name: str = "",
                 sensor_uncertainty: bool = True, filters: AlertFilters | None = None,
                 screen_margin_m: float | None = None, alert_sample_s: float = 0.0) -> None:
        """``screen_margin_m``: screen pairs beyond the reach plus this (None: assess every pair);
        ``alert_sample_s``: the alert filters' sampling period (``AlertFilterBank``), for filters made here."""
        self.cfg = alerting
        self.sensor_uncertainty = sensor_uncertainty
        self.alerter = alerting.alerters[0]
        # With sensor uncertainty, every well-clear level judged by DAIDALUS's WCV_TAUMOD_SUM geometry (the
        # alerting command's code), whatever the .conf's detector names: the tracks always carry a covariance.
        self._sum_alerter = dataclasses.replace(self.alerter, levels=tuple(
            dataclasses.replace(lvl, sum=True) if type(lvl.detector) is WcvTaumod else lvl
            for lvl in self.alerter.levels))
        self.avoid_level = avoid_at_level or self.alerter.corrective_level(alerting.corrective_region)
        self.name = name or self.alerter.name
        self.filters = filters if filters is not None else AlertFilterBank(alerting, sample_s=alert_sample_s)
        self._reach_m = max(lvl.detector.dthr_m for lvl in self.alerter.levels)
        self.screen_m = self._reach_m + screen_margin_m if screen_margin_m is not None else np.inf
        lvl = self.alerter.levels[self.avoid_level - 1]
        self.volume = f"{self.name} level {self.avoid_level} ({lvl.region}, {lvl.alerting_time_s:g} s)"
        self.volume_horizontal_m, self.volume_vertical_m = lvl.detector.dthr_m, lvl.detector.zthr_m

    @property
    def lookahead_s(self) -> float:
        return self.cfg.lookahead_s

    @property
    def reach_m(self) -> float:
        return self._reach_m

    def geometry(self, rel_pos, rel_vel, pos_cov=None, vel_cov=None) -> Geometry:
        cpa = horizontal_cpa(rel_pos, rel_vel, self.cfg.lookahead_s)
        n = len(cpa.time_s)
        levels, ttv = np.zeros(n, dtype=int), np.full(n, np.inf)
        early = np.zeros((n, self.alerter.most_severe), dtype=bool)
        near = cpa.horizontal_m < self.screen_m  # the traffic screen, pair by pair (beyond: level 0, clear)
        if near.any():
            p, w = np.asarray(rel_pos, dtype=float)[near], np.asarray(rel_vel, dtype=float)[near]
            s, v = geo.ned_to_daidalus_relative(p, w)
            if self.sensor_uncertainty and pos_cov is not None and vel_cov is not None:
                lv = alerting.assess(self._sum_alerter, s, v, self.cfg.lookahead_s,
                                     sum_errors=self._sum_errors(p, pos_cov[near], vel_cov[near]),
                                     sum_intervals=wcv_sum_rows.intervals)
            else:
                lv = alerting.assess(self.alerter, s, v, self.cfg.lookahead_s)
            levels[near], ttv[near], early[near] = lv.levels, lv.time_to_volume_s[:, self.avoid_level - 1], lv.early
        # clear: not even the least severe level, within even its early alerting time — the margin DAIDALUS's
        # early alerting times give a level it holds (handed back just outside the preventive alerting time, the
        # early take-over took the vehicle again a few ticks later: two take-overs for one encounter)
        return Geometry(levels, ttv, cpa, (levels == 0) & ~early.any(axis=1), early)

    def assessment(self, geometry: Geometry, levels: np.ndarray) -> Assessment:
        return Assessment(levels, geometry.time_to_volume_s, geometry.cpa, self.avoid_level, self.volume)

    def _sum_errors(self, rel_pos: np.ndarray, pos_cov: np.ndarray, vel_cov: np.ndarray) -> np.ndarray:
        """DAIDALUS's SUM errors from the tracks' covariances (the ownship's own error taken as 0): horizontal σ
        the covariance ellipse's semi-major axis, vertical σ the down variance's root, times the z-scores."""
        rng = np.hypot(rel_pos[:, 0], rel_pos[:, 1])
        pos_h, vel_h = (np.sqrt(np.linalg.eigvalsh(c[:, :2, :2])[:, -1]) for c in (pos_cov, vel_cov))
        return wcv_sum.z_scored(self.cfg.sum, rng, pos_h, np.sqrt(pos_cov[:, 2, 2]), vel_h, np.sqrt(vel_cov[:, 2, 2]))

    def forget(self, keys) -> None:
        self.filters.forget(keys)


def check(cfg: DetectionConfig, source: str) -> None:
    """The detection section's registry key: the cylinder, a preset or a DAIDALUS .conf that exists."""
    if cfg.alerter != "cylinder" and not alerter_path(cfg.alerter).is_file():
        raise ConfigError(f"{source}: key 'detection.alerter': got {cfg.alerter!r}, expected "
                          f"'cylinder', one of {', '.join(PRESETS)} or the path of a DAIDALUS .conf file")


def alerter_path(name_or_path: str) -> Path:
    if name_or_path in PRESETS:
        with resources.as_file(resources.files("daa_service.presets").joinpath(f"alerting/{name_or_path}.conf")) as p:
            return Path(p)
    return Path(name_or_path)


@functools.lru_cache(maxsize=16)
def _load_conf_cached(path: str, mtime_ns: int) -> AlertingConfig:
    """An alerter read once per file version: fast-time evaluation makes a detector per encounter, and the
    config is frozen data, safe to share."""
    return load_conf(path)


def make_detector(cfg: DetectionConfig, filters: AlertFilters | None = None) -> Detector:
    """``filters``: the alert filters' memory, when it is kept elsewhere (a bank shared by many vehicles)."""
    if cfg.alerter == "cylinder":
        return CylinderDetector(cfg)
    path = alerter_path(cfg.alerter)
    if not path.is_file():
        raise ConfigError(f"key 'detection.alerter': got {cfg.alerter!r}, expected 'cylinder', one of "
                          f"{', '.join(PRESETS)} or a DAIDALUS .conf file")
    alerting = _load_conf_cached(str(path.resolve()), path.stat().st_mtime_ns)
    if any(getattr(lvl.detector, "needs_own", False) for lvl in alerting.alerters[0].levels):
        raise ConfigError(f"key 'detection.alerter': got {cfg.alerter!r}, a TCAS3D alerter: its thresholds follow "
                          "the ownship's altitude, which the avoidance's detector does not take; expected a "
                          "WCV_TAUMOD or CD3D alerter (TCAS3D is for `daa-service alerting`)")
    if cfg.avoid_at_level > alerting.alerters[0].most_severe:
        raise ConfigError(f"key 'detection.avoid_at_level': got {cfg.avoid_at_level}, expected at most "
                          f"{alerting.alerters[0].most_severe} for alerter {cfg.alerter}")
    return AlerterDetector(alerting, cfg.avoid_at_level, Path(path).stem, cfg.sensor_uncertainty, filters,
                           cfg.screen_margin_m, cfg.alert_sample_s)
