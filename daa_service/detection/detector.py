"""Detectors for the decision tick: the straight-line cylinder baseline, or an alerter from a preset.

Both turn a snapshot's relative states into alert levels per intruder, the time to the volume that makes us
avoid, and a "clear" test for handing back. Pure: state is only the alert filters' memory, advanced with ``now``.
"""

from __future__ import annotations

import functools

from dataclasses import dataclass, fields, is_dataclass
from importlib import resources
from pathlib import Path
from typing import Protocol

import numpy as np

from .. import geo
from ..config import ConfigError, DetectionConfig
from .alerting import AlertFilterBank, AlertingConfig, assess, inflate, load_conf
from .cpa import Cpa, cylinder_conflict, horizontal_cpa

PRESETS = ("sUAS", "DO_365A", "DO_365B")


@dataclass(frozen=True, slots=True)
class Assessment:
    levels: np.ndarray  # filtered alert level per intruder (0 none)
    time_to_volume_s: np.ndarray  # time to the avoid level's volume, +inf when not predicted
    cpa: Cpa  # straight-line closest approach, for reports
    avoid_level: int
    volume: str  # name of the avoid level's volume, for reasons


class Detector(Protocol):
    """``raw`` is the pure, memoryless part of ``assess`` and ``clear``: it may be computed once for many pairs
    (fast-time evaluation batches encounters) and handed in, sliced with ``take``."""

    name: str
    avoid_level: int
    lookahead_s: float  # nothing beyond this can raise an alert
    reach_m: float  # nor a pair whose horizontal closest approach within the lookahead is farther than this

    def raw(self, rel_pos: np.ndarray, rel_vel: np.ndarray, pos_cov: np.ndarray | None = None,
            vel_cov: np.ndarray | None = None) -> object:
        """Unfiltered levels (and what else the detector derives from geometry alone) for (N, 3) pairs;
        ``*_cov``: each track's (N, 3, 3) position and velocity covariance, for sensor-uncertainty mitigation."""

    def assess(self, now_s: float, keys: tuple[str, ...], rel_pos: np.ndarray, rel_vel: np.ndarray,
               raw: object | None = None, levels: np.ndarray | None = None) -> Assessment:
        """``rel_*``: intruder − ownship, NED, (N, 3); ``raw`` precomputed for exactly these pairs, if given;
        ``levels``: these keys' levels already filtered (by ``filters``, batched over many detectors)."""

    def clear(self, rel_pos: np.ndarray, rel_vel: np.ndarray, raw: object | None = None) -> np.ndarray:
        """True where the pair is clear with margin (used on the resume velocity before handing back)."""

    def raw_levels(self, rel_pos: np.ndarray, rel_vel: np.ndarray) -> np.ndarray:
        """Unfiltered levels for hypothetical relative states (the arbiter's what-if); no memory touched."""

    def forget(self, keys) -> None:
        """Drop the memory of intruders that are gone."""


_FIELDS: dict[type, tuple[tuple[str, bool], ...]] = {}


def take(raw, rows: slice):
    """Rows of a ``raw`` result (a dataclass of per-pair arrays, possibly nested)."""
    cls = type(raw)
    layout = _FIELDS.get(cls)
    if layout is None:  # which fields nest, found once per class
        layout = _FIELDS[cls] = tuple((f.name, is_dataclass(getattr(raw, f.name))) for f in fields(raw))
    return cls(*[take(getattr(raw, n), rows) if nested else getattr(raw, n)[rows] for n, nested in layout])


_RELEASE_MARGIN = 1.5


class CylinderDetector:
    """Baseline: conflict when the straight-line closest approach within the lookahead enters the
    (horizontal, vertical) protection cylinder. Level 1 = conflict, 2 = conflict within half the lookahead."""

    name = "cylinder"
    avoid_level = 1

    def __init__(self, cfg: DetectionConfig) -> None:
        self._cfg = cfg

    @property
    def lookahead_s(self) -> float:
        return self._cfg.lookahead_s

    @property
    def reach_m(self) -> float:
        return self._cfg.horizontal_protection_m

    def raw(self, rel_pos, rel_vel, pos_cov=None, vel_cov=None) -> Cpa:
        return horizontal_cpa(rel_pos, rel_vel, self._cfg.lookahead_s)

    filters = None  # the cylinder keeps no memory

    def assess(self, now_s, keys, rel_pos, rel_vel, raw: Cpa | None = None, levels=None) -> Assessment:
        c = self._cfg
        cpa = raw if raw is not None else self.raw(rel_pos, rel_vel)
        conflict = cylinder_conflict(cpa, rel_pos, c.horizontal_protection_m, c.vertical_protection_m)
        levels = np.where(conflict, np.where(cpa.time_s <= c.lookahead_s / 2, 2, 1), 0)
        ttv = np.where(conflict, cpa.time_s, np.inf)
        return Assessment(levels, ttv, cpa, self.avoid_level,
                          f"{c.horizontal_protection_m:g} m / {c.vertical_protection_m:g} m cylinder")

    def forget(self, keys) -> None:
        """Nothing to forget: the cylinder keeps no memory."""

    def raw_levels(self, rel_pos, rel_vel) -> np.ndarray:
        return self.assess(0.0, (), rel_pos, rel_vel).levels

    def clear(self, rel_pos, rel_vel, raw: Cpa | None = None) -> np.ndarray:
        c = self._cfg
        cpa = raw if raw is not None else self.raw(rel_pos, rel_vel)
        conflict = cylinder_conflict(cpa, rel_pos, c.horizontal_protection_m, c.vertical_protection_m)
        converging = (cpa.time_s > 0) & (cpa.horizontal_m < _RELEASE_MARGIN * c.horizontal_protection_m) & \
            (cpa.vertical_m < _RELEASE_MARGIN * c.vertical_protection_m)
        return ~(conflict | converging)


@dataclass(frozen=True, slots=True)
class AlerterRaw:
    levels: np.ndarray  # (N,) unfiltered alert level
    time_to_volume_s: np.ndarray  # (N, L)
    cpa: Cpa


class AlerterDetector:
    """An alerter (DO-365A/B, sUAS or any DAIDALUS .conf): levels with hysteresis, persistence and M-of-N."""

    def __init__(self, alerting: AlertingConfig, avoid_at_level: int = 0, name: str = "",
                 sensor_uncertainty: bool = True) -> None:
        self.cfg = alerting
        self.sensor_uncertainty = sensor_uncertainty
        self.alerter = alerting.alerters[0]
        self.avoid_level = avoid_at_level or self.alerter.corrective_level(alerting.corrective_region)
        self.name = name or self.alerter.name
        self.filters = AlertFilterBank(alerting)

    @property
    def lookahead_s(self) -> float:
        return self.cfg.lookahead_s

    @property
    def reach_m(self) -> float:
        return max(lvl.detector.dthr_m for lvl in self.alerter.levels)

    def raw(self, rel_pos, rel_vel, pos_cov=None, vel_cov=None) -> AlerterRaw:
        s, v = geo.ned_to_daidalus_relative(rel_pos, rel_vel)
        detectors = None
        if self.sensor_uncertainty and pos_cov is not None and vel_cov is not None and len(rel_pos):
            detectors = self._inflated(rel_pos, pos_cov, vel_cov)
        lv = assess(self.alerter, s, v, self.cfg.lookahead_s, detectors)
        return AlerterRaw(lv.levels, lv.time_to_volume_s, horizontal_cpa(rel_pos, rel_vel, self.cfg.lookahead_s))

    def assess(self, now_s, keys, rel_pos, rel_vel, raw: AlerterRaw | None = None,
               levels: np.ndarray | None = None) -> Assessment:
        raw = raw if raw is not None else self.raw(rel_pos, rel_vel)
        if levels is None:
            levels = self.filters.update(keys, raw.levels, now_s) if len(keys) else raw.levels
        lvl = self.alerter.levels[self.avoid_level - 1]
        return Assessment(levels, raw.time_to_volume_s[:, self.avoid_level - 1], raw.cpa, self.avoid_level,
                          f"{self.name} level {self.avoid_level} ({lvl.region}, {lvl.alerting_time_s:g} s)")

    def _inflated(self, rel_pos: np.ndarray, pos_cov: np.ndarray, vel_cov: np.ndarray) -> tuple:
        """Each level's detector with per-intruder thresholds grown by the tracks' uncertainty: horizontal σ is
        the covariance ellipse's semi-major axis, vertical σ the down variance's root."""
        rng = np.hypot(rel_pos[:, 0], rel_pos[:, 1])
        pos_h, vel_h = (np.sqrt(np.linalg.eigvalsh(c[:, :2, :2])[:, -1]) for c in (pos_cov, vel_cov))
        pos_v, vel_v = np.sqrt(pos_cov[:, 2, 2]), np.sqrt(vel_cov[:, 2, 2])
        return tuple(inflate(lvl.detector, self.cfg.sum, rng, pos_h, pos_v, vel_h, vel_v)
                     for lvl in self.alerter.levels)

    def clear(self, rel_pos, rel_vel, raw: AlerterRaw | None = None) -> np.ndarray:
        raw = raw if raw is not None else self.raw(rel_pos, rel_vel)
        return raw.levels == 0  # not even the least severe level

    def raw_levels(self, rel_pos, rel_vel) -> np.ndarray:
        s, v = geo.ned_to_daidalus_relative(rel_pos, rel_vel)
        return assess(self.alerter, s, v, self.cfg.lookahead_s).levels

    def forget(self, keys) -> None:
        self.filters.forget(keys)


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


def make_detector(cfg: DetectionConfig) -> Detector:
    if cfg.alerter == "cylinder":
        return CylinderDetector(cfg)
    path = alerter_path(cfg.alerter)
    if not path.is_file():
        raise ConfigError(f"key 'detection.alerter': got {cfg.alerter!r}, expected 'cylinder', one of "
                          f"{', '.join(PRESETS)} or a DAIDALUS .conf file")
    alerting = _load_conf_cached(str(path.resolve()), path.stat().st_mtime_ns)
    if cfg.avoid_at_level > alerting.alerters[0].most_severe:
        raise ConfigError(f"key 'detection.avoid_at_level': got {cfg.avoid_at_level}, expected at most "
                          f"{alerting.alerters[0].most_severe} for alerter {cfg.alerter}")
    return AlerterDetector(alerting, cfg.avoid_at_level, Path(path).stem, cfg.sensor_uncertainty)
