"""Intruder tracking: small roles (initiator, associator, gate, deleter) behind a short ``TrackManager.step``.

Tracks live in one local NED tangent plane anchored near the ownship; when the ownship moves more than
``reanchor_distance_m`` from the anchor, every track is moved to a new anchor without losing it. All
conversions go through geo.py. Nothing here reads a clock: ``now`` comes in.
"""

from __future__ import annotations

import enum
import heapq
import math
from collections import Counter, deque
from dataclasses import dataclass, field

import numpy as np
from scipy.stats import chi2

from .. import geo
from ..config import TrackingConfig
from ..model import OwnshipState, TrafficReport, TrafficSource
from .consistency import GROUPS, VelocityCheck
from .models import (DIM, TrackFilter, cv_gated_updates, imm_gated_updates, mahalanobis2, measurement,
                     noise_sigmas, process_noise)
from .turn import TurnEstimate


class Status(enum.Enum):
    TENTATIVE = "tentative"
    CONFIRMED = "confirmed"
    COASTING = "coasting"


@dataclass(slots=True)
class Track:
    key: str
    filter: TrackFilter
    icao: int | None
    callsign: str
    emitter_type: int
    last_report_t_s: float
    hits: int = 1
    status: Status = Status.TENTATIVE
    outliers: list = field(default_factory=list)  # consecutive gate failures: (t, z, H, R) in the local frame
    velocity_check: VelocityCheck | None = None  # reported velocity against the positions (made on first use)
    turn: TurnEstimate = field(default_factory=TurnEstimate)  # the filtered heading's recent rate


@dataclass(frozen=True, slots=True)
class TrackView:
    """Confirmed (and coasting) tracks predicted to ``t_s``, relative to the ownship, as arrays."""

    t_s: float
    keys: tuple[str, ...]
    icaos: tuple[int | None, ...]
    rel_position_m: np.ndarray  # (N, 3) NED, intruder − ownship
    velocity_mps: np.ndarray  # (N, 3) NED, absolute
    position_cov: np.ndarray | None  # (N, 3, 3); None without filters (dead reckoning)
    velocity_cov: np.ndarray | None
    coasting: np.ndarray  # (N,) bool
    turn_rate_radps: np.ndarray | None = None  # (N,) tracking/turn.py's, clockwise positive; None: not estimated


# -- roles -----------------------------------------------------------------------------------------------------
class Initiator:
    """A new tentative track from one report; velocity from the report, or unknown (large variance)."""

    def __init__(self, cfg: TrackingConfig) -> None:
        self._cfg = cfg

    def initiate(self, key: str, report: TrafficReport, z: np.ndarray, r: np.ndarray) -> Track:
        x0 = np.zeros(DIM)
        p0 = np.diag([0.0] * 3 + [self._cfg.unknown_speed_sigma_mps ** 2] * 3)
        x0[:len(z)] = z
        p0[:len(z), :len(z)] = r
        imm = report.emitter_type in self._cfg.imm_emitter_types
        return Track(key, TrackFilter(x0, p0, report.t_s, self._cfg, imm), report.icao, report.callsign,
                     report.emitter_type, report.t_s)


class Associator:
    """By key (ICAO address, MAVLink system); reports without one go to the nearest track inside the gate."""

    def associate(self, report: TrafficReport, tracks: dict[str, Track], gate: "Gate", z, h, r) -> Track | None:
        if report.key:
            return tracks.get(report.key)
        best, best_d2 = None, math.inf
        for track in tracks.values():
            d2 = gate.distance2(track, report.t_s, z, h, r)
            if d2 < best_d2:
                best, best_d2 = track, d2
        return best if best is not None and gate.accepts(best_d2, len(z)) else None


class Gate:
    """Mahalanobis χ² gate on the innovation of the track predicted to the report's time."""

    def __init__(self, probability: float) -> None:
        self._thresholds = {n: float(chi2.ppf(probability, n)) for n in range(1, 7)}

    def distance2(self, track: Track, t_s: float, z, h, r) -> float:
        x, p = track.filter.predicted(t_s)
        return mahalanobis2(z - h @ x, h @ p @ h.T + r)

    def threshold(self, dim: int) -> float:
        return self._thresholds[dim]

    def accepts(self, d2: float, dim: int) -> bool:
        return d2 <= self._thresholds[dim]


class Deleter:
    """Coast after ``coast_after_s`` without reports, delete after ``delete_after_s``."""

    def __init__(self, cfg: TrackingConfig) -> None:
        self._cfg = cfg

    def sweep(self, tracks: dict[str, Track], now_s: float) -> list[str]:
        gone = []
        for key, t in tracks.items():
            silent = now_s - t.last_report_t_s
            if silent > self._cfg.delete_after_s or (t.status is Status.TENTATIVE and silent > self._cfg.coast_after_s):
                gone.append(key)
            elif silent > self._cfg.coast_after_s and t.status is Status.CONFIRMED:
                t.status = Status.COASTING
        for key in gone:
            del tracks[key]
        return gone


# -- the manager -----------------------------------------------------------------------------------------------
class TrackManager:
    def __init__(self, cfg: TrackingConfig) -> None:
        self.cfg = cfg
        self.initiator = Initiator(cfg)
        self.associator = Associator()
        self.gate = Gate(cfg.gate_probability)
        self.deleter = Deleter(cfg)
        self.tracks: dict[str, Track] = {}
        self.anchor: geo.Anchor | None = None
        self.rejected = Counter()
        self.counts = Counter()
        self.deleted: deque[str] = deque(maxlen=100)
        # No track can coast or be deleted before this time (a lower bound: updates only push it later), so a
        # sweep before it has nothing to do.
        self._quiet_until_s = math.inf
        self._own_local: tuple[OwnshipState, geo.Anchor, np.ndarray] | None = None

    # The whole loop: place, associate, gate, update (or start a track), then sweep and cap.
    def step(self, now_s: float, reports: list[TrafficReport], ownship: OwnshipState | None = None) -> list[str]:
        """Advance to ``now_s`` with ``reports``; returns the keys of tracks deleted on the way."""
        self._update_batch(self._associate(reports, ownship))
        return self._sweep(now_s)

    def _associate(self, reports: list[TrafficReport], ownship: OwnshipState | None) -> list[tuple]:
        """Place and associate every report and start tracks; the updates are returned to be done together (one
        per track: a second report for a track first flushes the others)."""
        reports = self._prepare(reports, ownship)
        return self._associate_placed(reports, self._place(reports))

    def _prepare(self, reports: list[TrafficReport], ownship: OwnshipState | None) -> list[TrafficReport]:
        """Settle the frame (re-anchor near the ownship, or anchor at the first report); the reports in time order."""
        if ownship is not None:
            self._maybe_reanchor(ownship)
        reports = sorted(reports, key=lambda r: r.t_s)
        if reports and self.anchor is None:
            self.anchor = geo.Anchor(reports[0].lat_deg, reports[0].lon_deg, reports[0].alt_m)
        return reports

    def _over_budget(self, reports: list[TrafficReport], placed: np.ndarray) -> set[str]:
        """Addresses not tracked yet beyond this step's initiation budget: all but the nearest to the ownship."""
        new: dict[str, float] = {}
        own = self._own_local[2] if self._own_local is not None else np.zeros(3)
        for report, ned in zip(reports, placed):
            if report.key and report.key not in self.tracks and report.key not in new:
                new[report.key] = float(np.hypot(ned[0] - own[0], ned[1] - own[1]))
        budget = self.cfg.max_initiations_per_step
        return set(sorted(new, key=new.get)[budget:]) if len(new) > budget else set()

    def _associate_placed(self, reports: list[TrafficReport], placed: np.ndarray) -> list[tuple]:
        batch: dict[str, tuple] = {}
        waiting = self._over_budget(reports, placed)
        for report, ned in zip(reports, placed):
            if report.key in waiting:
                self.rejected["initiation_budget"] += 1
                continue
            z, h, r = self._measure(report, ned)
            track = self.associator.associate(report, self.tracks, self.gate, z, h, r)
            if track is not None and track.key in batch:
                self._update_batch(list(batch.values()))
                batch.clear()
                track = self.tracks.get(track.key)
            if track is not None and len(z) == 6 and track.velocity_check is not None:
                keep = track.velocity_check.trusted_rows()
                if keep is not None:  # the reports' velocity on a doubted axis is left out
                    z, h, r = z[keep], h[keep], r[np.ix_(keep, keep)]
            if track is None:
                key = report.key or f"anon:{self.counts['anon']}"
                self.counts["anon"] += not report.key
                self._start(key, report, z, r)
                self.counts["initiated"] += 1
            elif report.t_s <= track.filter.t_s:
                self.rejected["older_than_track"] += 1
            else:
                batch[track.key] = (track, report, z, h, r)
        return list(batch.values())

    def _start(self, key: str, report: TrafficReport, z, r) -> None:
        self.tracks[key] = self.initiator.initiate(key, report, z, r)
        self._quiet_until_s = min(self._quiet_until_s, report.t_s + self._silence_s)

    @property
    def _silence_s(self) -> float:
        """The shortest silence after which the deleter acts on a track."""
        return min(self.cfg.coast_after_s, self.cfg.delete_after_s)

    def _sweep(self, now_s: float) -> list[str]:
        if now_s <= self._quiet_until_s and len(self.tracks) <= self.cfg.max_tracks:
            return []
        gone = self.deleter.sweep(self.tracks, now_s) + self._cap()
        self.deleted.extend(gone)
        self._quiet_until_s = min((t.last_report_t_s for t in self.tracks.values()), default=math.inf) \
            + self._silence_s
        return gone

    def _place(self, reports: list[TrafficReport]) -> np.ndarray:
        """Every report's position in the local frame, in one vectorised conversion."""
        return _place_many([self], [reports])[0]

    def _measure(self, report: TrafficReport, ned: np.ndarray | None = None):
        if ned is None:
            ned = self._place([report])[0]
        vel = np.array([report.vn_mps, report.ve_mps, report.vd_mps]) if report.has_velocity else None
        return measurement(self.cfg, report, ned, vel)

    def _update_batch(self, items: list[tuple]) -> None:
        _update_many([(self, it) for it in items])

    def _updated(self, track: Track, report: TrafficReport, z, h, r, accepted: bool) -> None:
        if not accepted:
            track.outliers.append((report.t_s, z, h, r))
            self.rejected["gate"] += 1
            if self._outliers_consistent(track):
                # N consistent "outliers": the aircraft really is there (or the address was reused) — start over.
                self._start(track.key, report, z, r)
                self.counts["reinitiated"] += 1
            return
        track.outliers.clear()
        track.last_report_t_s = report.t_s
        track.hits += 1
        track.turn.add(report.t_s, float(track.filter.x[3]), float(track.filter.x[4]))
        if report.has_velocity:
            self._check_velocity(track, report, z[:3])
        if report.callsign and report.callsign != track.callsign:
            track.callsign = report.callsign
            self.counts["callsign_changes"] += 1
        if track.status is not Status.CONFIRMED and track.hits >= self.cfg.confirm_reports:
            track.status = Status.CONFIRMED
        self.counts["updates"] += 1

    def _check_velocity(self, track: Track, report: TrafficReport, pos: np.ndarray) -> None:
        check = track.velocity_check
        if check is None:
            sp, sa, sv, sz = noise_sigmas(self.cfg, report.source is TrafficSource.ADSB)
            check = track.velocity_check = VelocityCheck((sp, sp, sa), (sv, sv, sz))
        for group in check.add(report.t_s, pos, np.array([report.vn_mps, report.ve_mps, report.vd_mps])):
            self.counts[f"velocity_doubted_{group}"] += 1
            # What the reports made of this velocity is doubtful too: let the positions re-determine it.
            track.filter.doubt_velocity(list(GROUPS[group]), check.disagreement_mps[group] ** 2 + 1.0)

    def _outliers_consistent(self, track: Track) -> bool:
        """Enough recent outliers that agree with each other (a straight line through them fits)."""
        need = self.cfg.reinit_after_outliers
        if len(track.outliers) < need:
            return False
        pts = track.outliers[-need:]
        t0, z0 = pts[0][0], pts[0][1][:3]
        span = pts[-1][0] - t0
        if span <= 0:
            return False
        v = (pts[-1][1][:3] - z0) / span
        sigma = math.sqrt(float(np.max(np.diag(pts[0][3])[:3])))
        return all(np.linalg.norm(p[1][:3] - (z0 + v * (p[0] - t0))) < 4 * sigma + 1e-9 for p in pts[1:-1])

    def _cap(self) -> list[str]:
        excess = len(self.tracks) - self.cfg.max_tracks
        if excess <= 0:
            return []
        # the farthest from the anchor (≈ the ownship) go
        evicted = heapq.nlargest(excess, self.tracks, key=lambda k: math.hypot(*self.tracks[k].filter.x[:2]))
        for key in evicted:
            del self.tracks[key]
            self.counts["evicted_far"] += 1
        return evicted

    def _maybe_reanchor(self, own: OwnshipState) -> None:
        if self.anchor is None:
            self.anchor = geo.Anchor(own.lat_deg, own.lon_deg, own.alt_msl_m)
            return
        n, e, _ = self.ownship_local(own)
        if math.hypot(n, e) <= self.cfg.reanchor_distance_m:
            return
        new = geo.Anchor(own.lat_deg, own.lon_deg, own.alt_msl_m)
        rot = geo.frame_rotation(self.anchor, new)
        for track in self.tracks.values():
            f = track.filter
            lat, lon, alt = geo.from_ned(self.anchor, *f.x[:3])
            pos = np.array(geo.to_ned(new, lat, lon, alt), dtype=float)
            f.reframe(pos, rot)
        self.anchor = new
        self.counts["reanchored"] += 1

    # -- the decision interface -------------------------------------------------------------------------------
    def predict_all(self, now_s: float, ownship: OwnshipState) -> TrackView:
        """Every confirmed or coasting track at ``now_s``, relative to the ownship, vectorised."""
        return Prediction([self], now_s, [ownship]).view(0)

    def ownship_local(self, own: OwnshipState) -> np.ndarray:
        """The ownship's position in the tracker's frame (remembered: step and predict ask for the same one)."""
        memo = self._own_local
        if memo is not None and memo[0] is own and memo[1] is self.anchor:
            return memo[2]
        ned = np.array(geo.to_ned(self.anchor, own.lat_deg, own.lon_deg, own.alt_msl_m), dtype=float)
        self._own_local = (own, self.anchor, ned)
        return ned

    def live(self) -> list[Track]:
        return [t for t in self.tracks.values() if t.status is not Status.TENTATIVE]

    def summary(self) -> dict:
        by = Counter(t.status.value for t in self.tracks.values())
        return {"tracks": dict(by), "rejected": dict(self.rejected), **{k: v for k, v in self.counts.items()
                                                                         if k != "anon"}}



class Prediction:
    """Every live track of many trackers (one per ownship, configured alike) predicted to one ``now`` at
    constant velocity in one vectorised step; ``view(j)`` is tracker j's ``TrackView``."""

    def __init__(self, managers: list[TrackManager], now_s: float, ownships: list[OwnshipState]) -> None:
        self.t_s = now_s
        self.size = len(managers)
        self._lives = [m.live() if m.anchor is not None else [] for m in managers]
        counts = np.array([len(live) for live in self._lives])
        self._bounds = np.concatenate([[0], np.cumsum(counts)]).tolist()
        flat = [t for live in self._lives for t in live]
        self._own_v = np.array([[o.vn_mps, o.ve_mps, o.vd_mps] for o in ownships]).reshape(-1, 3)
        self._own_p = np.zeros((len(managers), 3))
        if not flat:
            self.x, self.p = np.zeros((0, DIM)), np.zeros((0, DIM, DIM))
            return
        has = counts > 0
        ages = np.array([max(0.0, now_s - o.t_s) for o in ownships])
        self._own_p[has] = np.array([m.ownship_local(o) for m, o, h in zip(managers, ownships, has) if h]) \
            + self._own_v[has] * ages[has, None]
        n = len(flat)
        cfg = managers[0].cfg
        dt = np.maximum(0.0, now_s - np.array([t.filter.t_s for t in flat]))
        f = np.broadcast_to(np.eye(DIM), (n, DIM, DIM)).copy()
        f[:, 0, 3] = f[:, 1, 4] = f[:, 2, 5] = dt
        q = process_noise(dt, cfg.accel_density_m2ps3, cfg.vertical_accel_density_m2ps3)
        self.x = np.einsum("nij,nj->ni", f, np.array([t.filter.x for t in flat]))
        self.p = f @ np.array([t.filter.P for t in flat]) @ f.transpose(0, 2, 1) + q

    def view(self, j: int) -> TrackView:
        live = self._lives[j]
        a, b = self._bounds[j], self._bounds[j + 1]
        if a == b:
            return TrackView(self.t_s, (), (), _EMPTY3, _EMPTY3, _EMPTY33, _EMPTY33, _NONE, _EMPTY)
        x, p = self.x[a:b], self.p[a:b]
        return TrackView(self.t_s, tuple([t.key for t in live]), tuple([t.icao for t in live]),
                         x[:, :3] - self._own_p[j], x[:, 3:], p[:, :3, :3], p[:, 3:, 3:],
                         np.array([t.status is Status.COASTING for t in live], dtype=bool),
                         np.array([t.turn.rate_radps for t in live]))


_EMPTY, _EMPTY3, _EMPTY33, _NONE = np.zeros(0), np.zeros((0, 3)), np.zeros((0, 3, 3)), np.zeros(0, dtype=bool)


def _update_many(items: list[tuple[TrackManager, tuple]]) -> None:
    """Gated updates of many tracks (of one tracker or of several configured alike) in one vectorised step per
    filter kind (IMM, constant velocity) and measurement model (with and without velocity, and the rows a
    doubted velocity leaves), then each track's bookkeeping in report order. (Grouped by the measurement's size
    alone until 2026-12-24: two tracks whose doubted velocity axes differed were updated with the first one's
    model.)"""
    if not items:
        return
    gate = items[0][0].gate
    results: dict[int, bool] = {}
    groups: dict[tuple, list[int]] = {}
    for i, (_, (track, _, _, h, _)) in enumerate(items):
        groups.setdefault((track.filter.is_imm, h.shape, h.tobytes()), []).append(i)
    for (imm, _, _), group in groups.items():
        accepted, _ = (imm_gated_updates if imm else cv_gated_updates)(
            [items[i][1][0].filter for i in group], np.array([items[i][1][1].t_s for i in group]),
            np.array([items[i][1][2] for i in group]), items[group[0]][1][3],
            np.array([items[i][1][4] for i in group]), gate.threshold(items[group[0]][1][3].shape[0]))
        results.update(zip(group, accepted.tolist()))
    for i, (manager, (track, report, z, h, r)) in enumerate(items):
        manager._updated(track, report, z, h, r, results[i])


def step_many(managers: list[TrackManager], now_s: list[float], reports: list[list[TrafficReport]],
              ownships: list[OwnshipState | None]) -> list[list[str]]:
    """``step`` for many trackers at once (fast-time evaluation: one per encounter, configured alike, each at its
    own ``now``): each associates its own reports, the IMM updates of all of them run as one vectorised step."""
    _remember_ownships(managers, ownships)
    prepared = [m._prepare(rep, own) for m, rep, own in zip(managers, reports, ownships)]
    placed = _place_many(managers, prepared)
    pending = [(m, it) for m, rep, ned in zip(managers, prepared, placed) for it in m._associate_placed(rep, ned)]
    _update_many(pending)
    return [m._sweep(t) for m, t in zip(managers, now_s)]


def _anchors(anchors: list[geo.Anchor]) -> geo.Anchor:
    return geo.Anchor(np.array([a.lat_deg for a in anchors]), np.array([a.lon_deg for a in anchors]),
                      np.array([a.alt_m for a in anchors]))


def _remember_ownships(managers: list[TrackManager], ownships: list[OwnshipState | None]) -> None:
    """Every anchored tracker's ownship position in its frame, in one geodetic conversion (what
    ``ownship_local`` would compute one by one)."""
    todo = [(m, o) for m, o in zip(managers, ownships) if o is not None and m.anchor is not None]
    if not todo:
        return
    n, e, d = geo.to_ned(_anchors([m.anchor for m, _ in todo]), np.array([o.lat_deg for _, o in todo]),
                         np.array([o.lon_deg for _, o in todo]), np.array([o.alt_msl_m for _, o in todo]))
    for (m, o), ned in zip(todo, np.column_stack([n, e, d])):
        m._own_local = (o, m.anchor, ned)


def _place_many(managers: list[TrackManager], reports: list[list[TrafficReport]]) -> list[np.ndarray]:
    """``_place`` for many trackers in one geodetic conversion, each report in its own tracker's frame."""
    counts = [len(r) for r in reports]
    flat = [r for rs in reports for r in rs]
    if not flat:
        return [np.zeros((0, 3)) for _ in reports]
    anchors = _anchors([m.anchor for m, c in zip(managers, counts) for _ in range(c)])
    ned = np.column_stack(geo.to_ned(anchors, np.array([r.lat_deg for r in flat]), np.array([r.lon_deg for r in flat]),
                                     np.array([r.alt_m for r in flat])))
    return np.split(ned, np.cumsum(counts)[:-1])
