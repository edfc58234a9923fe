"""``daa-service eval --equipped both``: drone-vs-drone encounters with both aircraft running the service, each
its own tracker, decider and commander in one closed loop (``closed_loop.fly_pairs``), flown twice on the same
sensor noise: cooperative (intents heard, seed 002's sector manoeuvres negotiated) and non-cooperative (each
avoids the other as it would any traffic). Scored on the pair's flown trajectories against both unequipped.

A *mirrored* manoeuvre is one that undid the other's: both aircraft took control, and at the flown closest
approach one of them had moved more than ``MIRROR_M`` toward the other compared with its nominal flight.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ..config import Config, replace
from ..detection.detector import make_detector
from . import metrics
from .closed_loop import Flight, LoopSpec, fly_pairs
from .encounters import Encounter

COOPERATIVE, NONCOOPERATIVE = "cooperative", "non-cooperative"
MODES = (COOPERATIVE, NONCOOPERATIVE)
MIRROR_M = 10.0


def is_pair(enc: Encounter) -> bool:
    """A drone-vs-drone encounter: one intruder, and a drone (the generator's class, else ADS-B emitter type 14)."""
    if len(enc.intruders) != 1:
        return False
    kind = enc.params.get("class")  # a .daa file's parameters are the generator's reprs
    return str(kind).strip("'\"") == "drone" if kind is not None else enc.intruders[0].emitter_type == 14


def mode_config(cfg: Config, mode: str) -> Config:
    return replace(cfg, cooperative={"enabled": mode == COOPERATIVE})


def mirrored(enc: Encounter, a: Flight, b: Flight) -> bool:
    if not (a.takeovers and b.takeovers):
        return False
    rel = b.pos_m - a.pos_m
    k = int(np.argmin(np.hypot(rel[:, 0], rel[:, 1])))
    u = rel[k, :2] / max(float(np.hypot(*rel[k, :2])), 1e-9)  # from a to b
    a0, _ = enc.ownship.at(a.t_s[k])
    b0, _ = enc.intruders[0].at(b.t_s[k])
    toward_b = float(np.dot(a.pos_m[k, :2] - a0[:2], u))  # a moved toward b by this much
    toward_a = -float(np.dot(b.pos_m[k, :2] - b0[:2], u))
    return max(toward_b, toward_a) > MIRROR_M


def pair_row(enc: Encounter, mode: str, a: Flight, b: Flight, avoid_level: int,
             unequipped: metrics.PairMetrics) -> dict:
    m = metrics.pair_metrics(b.pos_m - a.pos_m, b.vel_mps - a.vel_mps)
    alerted = bool(np.any(a.max_level >= avoid_level) or np.any(b.max_level >= avoid_level)) \
        or a.takeovers > 0 or b.takeovers > 0
    na, _ = enc.ownship.at(a.t_s)
    nb, _ = enc.intruders[0].at(b.t_s)
    rejoin = [f.rejoin_t_s - f.handback_t_s for f in (a, b)
              if f.handback_t_s is not None and f.rejoin_t_s is not None]
    return {
        "encounter": enc.name, "weight": enc.weight, "law": mode,
        "min_horizontal_m": m.min_horizontal_m, "vertical_at_min_m": m.vertical_at_min_m,
        "min_slant_m": m.min_slant_m, "nmac": m.nmac, "lowc_suas": m.lowc_suas, "lowc_dwc": m.lowc_dwc,
        "alerted": alerted, "takeovers": a.takeovers + b.takeovers,
        "takeovers_ownship": a.takeovers, "takeovers_intruder": b.takeovers,
        "takeover_trigger": a.trigger or b.trigger,  # the ownship's first take-over's, else the intruder's
        "mirrored": mirrored(enc, a, b), "starts_inside": starts_inside(enc),
        "retaken": max(a.takeovers, b.takeovers) > 1,  # a vehicle handed back too early and took over again
        "unnecessary_alert": alerted and not unequipped.lowc_suas,
        "nmac_induced": m.nmac and not unequipped.nmac, "nmac_unresolved": m.nmac and unequipped.nmac,
        "lowc_induced": m.lowc_suas and not unequipped.lowc_suas,
        # the pair's manoeuvre cost: both aircraft's
        "max_lateral_deviation_m": metrics.max_lateral_deviation(a.pos_m, enc.ownship.pos_m)
        + metrics.max_lateral_deviation(b.pos_m, enc.intruders[0].pos_m),
        "max_vertical_excursion_m": float(np.abs(a.pos_m[:, 2] - na[:, 2]).max(initial=0.0))
        + float(np.abs(b.pos_m[:, 2] - nb[:, 2]).max(initial=0.0)),
        "extra_path_m": metrics.extra_path_m(a.pos_m, na) + metrics.extra_path_m(b.pos_m, nb),
        "time_to_rejoin_s": max(rejoin) if rejoin else float("nan"),
        "unequipped_min_horizontal_m": unequipped.min_horizontal_m,
        "unequipped_vertical_at_min_m": unequipped.vertical_at_min_m,
        "unequipped_nmac": unequipped.nmac, "unequipped_lowc_suas": unequipped.lowc_suas,
        "unequipped_lowc_dwc": unequipped.lowc_dwc,
        **{f"param_{k}": v for k, v in enc.params.items()},
    }


def run_pairs(encs: Sequence[Encounter], indices: Sequence[int], cfg: Config, loop: LoopSpec, seed: int,
              unequipped: Sequence[metrics.PairMetrics]) -> list[dict]:
    """Both modes over the pair encounters of ``encs`` (others skipped), each encounter with the noise of
    (seed, its index) in both."""
    chosen = [(e, i, u) for e, i, u in zip(encs, indices, unequipped) if is_pair(e)]
    if not chosen:
        return []
    avoid = make_detector(cfg.detection).avoid_level
    rows = []
    for mode in MODES:
        flights = fly_pairs([e for e, _, _ in chosen], mode_config(cfg, mode), loop,
                            [np.random.default_rng([seed, i]) for _, i, _ in chosen])
        rows += [pair_row(e, mode, a, b, avoid, u) for (e, _, u), (a, b) in zip(chosen, flights)]
    return rows


def starts_inside(enc: Encounter) -> bool:
    """The pair is inside the small-UAS well-clear volume at the start already (``metrics.starts_inside``)."""
    other = enc.intruders[0]
    return metrics.starts_inside([other.pos_m[0] - enc.ownship.at(other.t_s[0])[0]])


def counts(rows: list[dict], key: str) -> dict[str, int]:
    """Per mode, the encounters flagged ``key`` (``mirrored``, ``retaken``)."""
    return {mode: int(sum(bool(r[key]) for r in rows if r["law"] == mode)) for mode in MODES}


def started_clear(rows: list[dict]) -> dict[str, dict[str, int]]:
    """Per mode, over the encounters that start well clear: losses of well clear equipped and unequipped."""
    out = {}
    for mode in MODES:
        mine = [r for r in rows if r["law"] == mode and not r["starts_inside"]]
        out[mode] = {"encounters": len(mine), "lowc_equipped": int(sum(bool(r["lowc_suas"]) for r in mine)),
                     "lowc_unequipped": int(sum(bool(r["unequipped_lowc_suas"]) for r in mine)),
                     "nmac_equipped": int(sum(bool(r["nmac"]) for r in mine))}
    return out
