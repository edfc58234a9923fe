"""Encounter metrics: separations, NMAC and loss of well clear, manoeuvre cost, weighted risk ratios. Pure.

Trajectories are sampled; between samples relative motion is taken as linear, and the cylinder tests (NMAC,
small-UAS well clear) are exact on each linear piece, so a fast crossing between two samples is not missed.
The DO-365 well-clear test (WCV_TAUMOD, DWC) is instantaneous at the samples, as DAIDALUS evaluates it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..detection.cpa import cylinder_interval
from ..detection.wellclear import NMAC, SUAS_WELL_CLEAR, Cylinder, WcvTaumod

DWC = WcvTaumod()  # DO-365 DWC: 4000 ft, 450 ft, 35 s


def _segments(rel: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    return rel[:-1], np.diff(rel, axis=0)


def min_horizontal(rel: np.ndarray) -> tuple[float, float, float]:
    """(minimum horizontal separation, vertical separation there, fraction-of-samples index of it) over the
    piecewise-linear relative trajectory ``rel`` (K, 3)."""
    if len(rel) == 1:
        return float(np.hypot(*rel[0, :2])), float(abs(rel[0, 2])), 0.0
    a, d = _segments(rel)
    dd = np.einsum("ij,ij->i", d[:, :2], d[:, :2])
    s = np.clip(-np.einsum("ij,ij->i", a[:, :2], d[:, :2]) / np.maximum(dd, 1e-12), 0.0, 1.0)
    p = a + s[:, None] * d
    h = np.hypot(p[:, 0], p[:, 1])
    i = int(np.argmin(h))
    return float(h[i]), float(abs(p[i, 2])), i + float(s[i])


def min_slant(rel: np.ndarray) -> float:
    if len(rel) == 1:
        return float(np.linalg.norm(rel[0]))
    a, d = _segments(rel)
    s = np.clip(-np.einsum("ij,ij->i", a, d) / np.maximum(np.einsum("ij,ij->i", d, d), 1e-12), 0.0, 1.0)
    return float(np.min(np.linalg.norm(a + s[:, None] * d, axis=1)))


def cylinder_violated(rel: np.ndarray, cyl: Cylinder) -> bool:
    """Whether the piecewise-linear relative trajectory enters the cylinder (strictly inside) at any moment."""
    if len(rel) == 1:
        return bool(cyl.inside(rel)[0])
    a, d = _segments(rel)
    lo, hi = cylinder_interval(a, d, cyl.horizontal_m, cyl.vertical_m)  # in segment fractions s
    return bool(np.any(np.maximum(lo, 0.0) < np.minimum(hi, 1.0)))


def dwc_violated(rel: np.ndarray, rel_vel: np.ndarray) -> bool:
    """DO-365 DWC (WCV_TAUMOD) violated at any sample; ``rel`` = intruder − ownship, NED."""
    s = -rel * np.array([1.0, 1.0, -1.0])  # DAIDALUS: ownship − intruder, z up
    v = -rel_vel * np.array([1.0, 1.0, -1.0])
    return bool(np.any(DWC.violation(s, v)))


@dataclass(frozen=True, slots=True)
class PairMetrics:
    min_horizontal_m: float
    vertical_at_min_m: float
    min_slant_m: float
    nmac: bool
    lowc_suas: bool
    lowc_dwc: bool


def pair_metrics(rel: np.ndarray, rel_vel: np.ndarray) -> PairMetrics:
    h, v, _ = min_horizontal(rel)
    return PairMetrics(h, v, min_slant(rel), cylinder_violated(rel, NMAC), cylinder_violated(rel, SUAS_WELL_CLEAR),
                       dwc_violated(rel, rel_vel))


def starts_inside(first_rel_m) -> bool:
    """Some intruder is inside the small-UAS well-clear volume when it first appears (its position then minus the
    ownship's, NED): a loss of well clear no avoidance can prevent (the generator begins its encounters with time
    to act; other sets may not)."""
    return any(bool(SUAS_WELL_CLEAR.inside(np.asarray(r, float)[None, :])[0]) for r in first_rel_m)


def worst(pairs: list[PairMetrics]) -> PairMetrics:
    """Over every intruder of an encounter: the smallest separations, any violation."""
    if not pairs:
        inf = float("inf")
        return PairMetrics(inf, inf, inf, False, False, False)
    i = int(np.argmin([p.min_horizontal_m for p in pairs]))
    return PairMetrics(pairs[i].min_horizontal_m, pairs[i].vertical_at_min_m, min(p.min_slant_m for p in pairs),
                       any(p.nmac for p in pairs), any(p.lowc_suas for p in pairs), any(p.lowc_dwc for p in pairs))


# -- manoeuvre cost -------------------------------------------------------------------------------------------
def path_length(pos: np.ndarray) -> float:
    return float(np.sum(np.linalg.norm(np.diff(pos, axis=0), axis=1))) if len(pos) > 1 else 0.0


def _distances(pn, pe, an, ae, dn, de) -> np.ndarray:
    """Horizontal distance from points (pn, pe) to segments from (an, ae) along (dn, de), broadcast; the north
    and east components kept apart (numpy reduces a length-2 axis slowly; the sums are the same)."""
    s = np.clip(((pn - an) * dn + (pe - ae) * de) / np.maximum(dn * dn + de * de, 1e-12), 0.0, 1.0)
    xn, xe = pn - (an + s * dn), pe - (ae + s * de)
    return np.sqrt(xn * xn + xe * xe)


def lateral_deviation(pos: np.ndarray, path: np.ndarray) -> np.ndarray:
    """Horizontal distance of each point of ``pos`` from the polyline ``path`` (both (K, 3))."""
    d = np.diff(path[:, :2], axis=0)
    dist = _distances(pos[None, :, 0], pos[None, :, 1], path[:-1, 0, None], path[:-1, 1, None], d[:, 0, None],
                      d[:, 1, None])
    return dist.min(axis=0)


def max_lateral_deviation(pos: np.ndarray, path: np.ndarray, window: int = 6) -> float:
    """``lateral_deviation(pos, path).max()`` without the all-pairs distance matrix (exact, not approximate).

    A point's distance to the few segments around its own index bounds its true distance from above; the
    points are then settled in order of that bound, exactly, until the next bound cannot beat the best found.
    """
    if len(pos) == 0:
        return 0.0
    if len(path) < 2:
        return float(lateral_deviation(pos, path).max()) if len(path) else 0.0
    nseg = len(path) - 1
    idx = np.minimum(np.arange(len(pos)) * nseg // max(len(pos) - 1, 1), nseg - 1)
    near = np.clip(idx[:, None] + np.arange(-window, window + 1)[None, :], 0, nseg - 1)
    d = np.diff(path[:, :2], axis=0)
    bound = _distances(pos[:, 0, None], pos[:, 1, None], path[near, 0], path[near, 1], d[near, 0],
                       d[near, 1]).min(axis=1)
    order = np.argsort(-bound)
    best = -1.0
    for start in range(0, len(order), 16):
        batch = order[start:start + 16]
        if bound[batch[0]] <= best:
            break
        best = max(best, float(lateral_deviation(pos[batch], path).max()))
    return best


def extra_path_m(pos: np.ndarray, nominal: np.ndarray) -> float:
    """Extra distance flown: the equipped path plus the way back to where the nominal flight ended, minus the
    nominal path (0 when it flew the nominal)."""
    back = float(np.linalg.norm(nominal[-1] - pos[-1]))
    return max(0.0, path_length(pos) + back - path_length(nominal))


# -- risk ratios ----------------------------------------------------------------------------------------------
@dataclass(frozen=True, slots=True)
class RiskRatio:
    value: float
    low: float  # 95% bootstrap confidence interval
    high: float


def risk_ratio(equipped: np.ndarray, unequipped: np.ndarray, weights: np.ndarray, rng: np.random.Generator,
               resamples: int = 2000) -> RiskRatio:
    """Σw·event_equipped / Σw·event_unequipped, with a 95% percentile bootstrap over encounters."""
    e = np.asarray(equipped, float)
    u = np.asarray(unequipped, float)
    w = np.asarray(weights, float)
    den = float(np.sum(w * u))
    value = float(np.sum(w * e)) / den if den > 0 else float("nan")
    n = len(w)
    if n == 0 or den <= 0:
        return RiskRatio(value, float("nan"), float("nan"))
    idx = rng.integers(0, n, size=(resamples, n))
    num_b = np.sum((w * e)[idx], axis=1)
    den_b = np.sum((w * u)[idx], axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        ratios = np.where(den_b > 0, num_b / den_b, np.nan)
    ratios = ratios[np.isfinite(ratios)]
    if len(ratios) == 0:
        return RiskRatio(value, float("nan"), float("nan"))
    low, high = np.percentile(ratios, [2.5, 97.5])
    return RiskRatio(value, float(low), float(high))
