"""``daa-service eval``: every law closed loop over an encounter set, against the same encounters unequipped.

Work is split into chunks of encounter files; a chunk runs every requested law on each of its encounters (with
the same sensor noise for every law: common random numbers make the rows comparable) and returns one row per
(encounter, law). Chunks run on a local process pool or on a Dask distributed cluster. The parent gathers the
rows, writes the per-encounter CSV and the JSON summary, and draws the plots.
"""

from __future__ import annotations

import csv
import errno
import json
import logging
import math
import os
import sys
import time
from collections.abc import Callable, Iterable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from ..config import Config
from ..decision import TRIGGERS
from . import metrics
from ..detection.detector import make_detector
from .closed_loop import Flight, LoopSpec, fly_laws
from .encounters import Encounter, load

UNEQUIPPED = "unequipped"
REJOIN_UNKNOWN = float("nan")


@dataclass(frozen=True, slots=True)
class Job:
    """Everything a worker needs (picklable, for process pools and Dask)."""

    paths: tuple[str, ...]
    indices: tuple[int, ...]
    laws: tuple[str, ...]
    config: Config
    loop: LoopSpec = LoopSpec()
    seed: int = 0
    equipped: str = "ownship"  # or "both": drone-vs-drone pairs, both aircraft equipped (pairs.py)
    own_start_alt_rel_m: float | None = None  # files without ``# ground_alt_m``: the ground this far below the ownship


def _pair_rows(enc: Encounter, t_s: np.ndarray, own_pos: np.ndarray, own_vel: np.ndarray) -> metrics.PairMetrics:
    """The worst of every intruder's separation metrics, each while it is in the file: a recorded track that
    begins late or ends early is not there before or after (not held at its ends, as a phantom in the drone's
    path that no ADS-B report ever showed)."""
    pairs = []
    for ac in enc.intruders:
        there = (t_s >= ac.t_s[0]) & (t_s <= ac.t_s[-1])
        if not there.any():
            continue
        p, v = ac.at(t_s[there])
        pairs.append(metrics.pair_metrics(p - own_pos[there], v - own_vel[there]))
    return metrics.worst(pairs)


def _starts_inside(enc: Encounter) -> bool:
    """Some intruder inside the small-UAS well clear at its first sample (with the ownship where it is then)."""
    return metrics.starts_inside([ac.pos_m[0] - enc.ownship.at(ac.t_s[0])[0] for ac in enc.intruders])


def unequipped_metrics(enc: Encounter) -> metrics.PairMetrics:
    own = enc.ownship
    return _pair_rows(enc, own.t_s, own.pos_m, own.vel_mps)


def flight_row(enc: Encounter, law: str, flight: Flight, avoid_level: int, unequipped: metrics.PairMetrics) -> dict:
    m = _pair_rows(enc, flight.t_s, flight.pos_m, flight.vel_mps)
    nominal_pos, _ = enc.ownship.at(flight.t_s)
    # alerted: the avoid level reached, or a take-over without it (the bands' early one) — either bothers the pilot
    alerted = bool(np.any(flight.max_level >= avoid_level)) or flight.takeovers > 0
    rejoin = REJOIN_UNKNOWN
    if flight.handback_t_s is not None and flight.rejoin_t_s is not None:
        rejoin = flight.rejoin_t_s - flight.handback_t_s
    return {
        "encounter": enc.name, "weight": enc.weight, "law": law,
        "min_horizontal_m": m.min_horizontal_m, "vertical_at_min_m": m.vertical_at_min_m,
        "min_slant_m": m.min_slant_m, "nmac": m.nmac, "lowc_suas": m.lowc_suas, "lowc_dwc": m.lowc_dwc,
        "alerted": alerted, "takeovers": flight.takeovers, "takeover_trigger": flight.trigger,
        "unnecessary_alert": alerted and not unequipped.lowc_suas,
        # an event the unequipped flight did not have was made by the avoidance; one it had was not resolved
        "nmac_induced": m.nmac and not unequipped.nmac, "nmac_unresolved": m.nmac and unequipped.nmac,
        "lowc_induced": m.lowc_suas and not unequipped.lowc_suas,
        "starts_inside": _starts_inside(enc),
        "own_start_alt_rel_m": float(-enc.ownship.pos_m[0, 2]),  # above the file's ground (0 without one)
        "ground_from_file": enc.ground_from_file,
        "max_lateral_deviation_m": metrics.max_lateral_deviation(flight.pos_m, enc.ownship.pos_m),
        "max_vertical_excursion_m": float(np.abs(flight.pos_m[:, 2] - nominal_pos[:, 2]).max(initial=0.0)),
        "extra_path_m": metrics.extra_path_m(flight.pos_m, nominal_pos),
        "time_to_rejoin_s": rejoin,
        "unequipped_min_horizontal_m": unequipped.min_horizontal_m,
        "unequipped_vertical_at_min_m": unequipped.vertical_at_min_m,
        "unequipped_nmac": unequipped.nmac, "unequipped_lowc_suas": unequipped.lowc_suas,
        "unequipped_lowc_dwc": unequipped.lowc_dwc,
        **{f"param_{k}": v for k, v in enc.params.items()},
    }


def run_encounters(encs: Sequence[Encounter], indices: Sequence[int], laws: Sequence[str], cfg: Config,
                   loop: LoopSpec, seed: int) -> tuple[list[dict], dict[str, list[Flight]]]:
    """Every law over ``encs`` (flown in lockstep), each encounter with the sensor noise of (seed, its index)."""
    un = [unequipped_metrics(e) for e in encs]
    avoid = make_detector(cfg.detection).avoid_level
    flights = fly_laws(list(encs), cfg, list(laws), loop, [np.random.default_rng([seed, i]) for i in indices])
    rows, done = [], {}
    for law in laws:
        for e, f, u in zip(encs, flights[law], un):
            row = done.get(id(f))  # the same flight for several laws (none of them acted): the same row
            if row is None:
                row = done[id(f)] = flight_row(e, law, f, avoid, u)
            rows.append({**row, "law": law})
    return rows, flights


def run_job(job: Job) -> list[dict]:
    """A worker's chunk (top level so process pools and Dask can ship it)."""
    logging.getLogger("daa_service").setLevel(logging.ERROR)  # thousands of take-overs are the point, not news
    encs = [load(p, own_start_alt_rel_m=job.own_start_alt_rel_m) for p in job.paths]
    if job.equipped == "both":
        from .pairs import run_pairs

        return run_pairs(encs, job.indices, job.config, job.loop, job.seed, [unequipped_metrics(e) for e in encs])
    return run_encounters(encs, job.indices, job.laws, job.config, job.loop, job.seed)[0]


# -- the summary ----------------------------------------------------------------------------------------------
def _col(rows: list[dict], key: str) -> np.ndarray:
    return np.array([r[key] for r in rows], dtype=float)


def summarise(rows: list[dict], law: str, seed: int = 0) -> dict:
    mine = [r for r in rows if r["law"] == law]
    w = _col(mine, "weight")
    rng = np.random.default_rng(seed)
    nmac_rr = metrics.risk_ratio(_col(mine, "nmac"), _col(mine, "unequipped_nmac"), w, rng)
    lowc_rr = metrics.risk_ratio(_col(mine, "lowc_suas"), _col(mine, "unequipped_lowc_suas"), w, rng)
    dwc_rr = metrics.risk_ratio(_col(mine, "lowc_dwc"), _col(mine, "unequipped_lowc_dwc"), w, rng)
    alerted = _col(mine, "alerted").astype(bool)
    unnecessary = _col(mine, "unnecessary_alert").astype(bool)
    clear_unequipped = ~_col(mine, "unequipped_lowc_suas").astype(bool)
    rejoin = _col(mine, "time_to_rejoin_s")
    dev = _col(mine, "max_lateral_deviation_m")

    def weighted_rate(mask: np.ndarray, within: np.ndarray | None = None) -> float:
        within = np.ones_like(mask, bool) if within is None else within
        den = float(np.sum(w[within]))
        return float(np.sum(w[mask & within])) / den if den > 0 else float("nan")

    def rr(r: metrics.RiskRatio) -> dict:
        return {"value": _finite(r.value), "ci95": [_finite(r.low), _finite(r.high)]}

    return {
        "law": law, "encounters": len(mine),
        "nmac_equipped": int(_col(mine, "nmac").sum()), "nmac_unequipped": int(_col(mine, "unequipped_nmac").sum()),
        "lowc_equipped": int(_col(mine, "lowc_suas").sum()),
        "lowc_unequipped": int(_col(mine, "unequipped_lowc_suas").sum()),
        "nmac_induced": int(_col(mine, "nmac_induced").sum()),
        "nmac_unresolved": int(_col(mine, "nmac_unresolved").sum()),
        "lowc_induced": int(_col(mine, "lowc_induced").sum()),
        # losses in encounters that begin inside the volume: no resolution can prevent them
        "lowc_starting_inside": int(sum(bool(r["lowc_suas"]) and bool(r.get("starts_inside")) for r in mine)),
        "lowc_dwc_equipped": int(_col(mine, "lowc_dwc").sum()),
        "lowc_dwc_unequipped": int(_col(mine, "unequipped_lowc_dwc").sum()),
        "risk_ratio_nmac": _finite(nmac_rr.value), "risk_ratio_lowc": _finite(lowc_rr.value),
        "risk_ratio_lowc_dwc": _finite(dwc_rr.value),
        "risk_ratios": {"nmac": rr(nmac_rr), "lowc_suas": rr(lowc_rr), "lowc_dwc": rr(dwc_rr)},
        "alerts": int(alerted.sum()), "alert_rate": weighted_rate(alerted),
        "unnecessary_alerts": int(unnecessary.sum()),
        "unnecessary_alert_rate": _finite(weighted_rate(alerted, clear_unequipped)),
        "unnecessary_by_trigger": unnecessary_by_trigger(mine),
        "mean_max_lateral_deviation_m": float(dev[alerted].mean()) if alerted.any() else 0.0,
        "mean_max_vertical_excursion_m": float(_col(mine, "max_vertical_excursion_m")[alerted].mean())
        if alerted.any() else 0.0,
        "mean_extra_path_m": float(_col(mine, "extra_path_m")[alerted].mean()) if alerted.any() else 0.0,
        "mean_time_to_rejoin_s": _finite(float(np.nanmean(rejoin))) if np.isfinite(rejoin).any() else None,
        "min_horizontal_m": float(_col(mine, "min_horizontal_m").min()) if mine else None,
    }


def unnecessary_by_trigger(rows: list[dict]) -> dict[str, int]:
    """The unnecessary alerts by what started the take-over (decision.TRIGGERS), and ``alert_only``: the avoid
    level reached without a take-over (the pilot was alerted all the same)."""
    out = dict.fromkeys((*TRIGGERS, "alert_only"), 0)
    for r in rows:
        if r["unnecessary_alert"]:
            out[r.get("takeover_trigger") or "alert_only"] += 1
    return out


def unequipped_summary(rows: list[dict], law: str) -> dict:
    mine = [r for r in rows if r["law"] == law]
    return {"law": UNEQUIPPED, "encounters": len(mine),
            "nmac_unequipped": int(_col(mine, "unequipped_nmac").sum()),
            "lowc_unequipped": int(_col(mine, "unequipped_lowc_suas").sum()),
            "lowc_dwc_unequipped": int(_col(mine, "unequipped_lowc_dwc").sum()),
            "risk_ratio_nmac": 1.0, "risk_ratio_lowc": 1.0,
            "min_horizontal_m": float(_col(mine, "unequipped_min_horizontal_m").min()) if mine else None}


def _finite(x: float) -> float | None:
    return float(x) if x is not None and math.isfinite(x) else None


# -- running --------------------------------------------------------------------------------------------------
@dataclass(slots=True)
class Progress:
    total: int
    stream: object = field(default_factory=lambda: sys.stderr)
    done: int = 0
    t0: float = field(default_factory=time.perf_counter)

    def advance(self, n: int) -> None:
        self.done += n
        elapsed = time.perf_counter() - self.t0
        rate = self.done / elapsed if elapsed > 0 else 0.0
        eta = (self.total - self.done) / rate if rate > 0 else float("inf")
        width = 30
        filled = int(width * self.done / max(self.total, 1))
        self.stream.write(f"\r[{'#' * filled}{'.' * (width - filled)}] {self.done}/{self.total} encounters "
                          f"{rate:.1f}/s, {eta:.0f} s left ")
        if self.done >= self.total:
            self.stream.write("\n")
        self.stream.flush()


def chunks(paths: Sequence[Path], laws: Sequence[str], cfg: Config, loop: LoopSpec, seed: int,
           size: int, equipped: str = "ownship", own_start_alt_rel_m: float | None = None) -> list[Job]:
    return [Job(tuple(map(str, paths[i:i + size])), tuple(range(i, min(i + size, len(paths)))), tuple(laws), cfg,
                loop, seed, equipped, own_start_alt_rel_m) for i in range(0, len(paths), size)]


def run_jobs(jobs: list[Job], workers: int, scheduler: str | None,
             on_done: Callable[[int], None] = lambda n: None) -> tuple[list[dict], int]:
    """Every job's rows, and how many cores did the work (a Dask cluster's worker threads)."""
    rows: list[dict] = []
    if scheduler:
        from distributed import Client, as_completed as dask_completed

        with Client(scheduler) as client:
            cores = max(1, sum(client.nthreads().values()))
            futures = dict(zip(client.map(run_job, jobs, pure=False), jobs))
            for fut in dask_completed(list(futures)):
                rows += fut.result()
                on_done(len(futures[fut].paths))
        return rows, cores
    if workers <= 1:
        for job in jobs:
            rows += run_job(job)
            on_done(len(job.paths))
        return rows, 1
    with ProcessPoolExecutor(max_workers=workers) as pool:
        futures = {pool.submit(run_job, job): job for job in jobs}
        for fut in as_completed(futures):
            rows += fut.result()
            on_done(len(futures[fut].paths))
    return rows, workers


def write_csv(rows: list[dict], path: Path) -> None:
    keys: list[str] = []
    for r in rows:
        keys += [k for k in r if k not in keys]
    with open(path, "w", newline="", encoding="utf-8") as f:
        w = csv.DictWriter(f, fieldnames=keys)
        w.writeheader()
        for r in rows:
            w.writerow(r)


@dataclass(frozen=True, slots=True)
class Report:
    summary: dict
    rows: list[dict]


def evaluate(paths: Iterable[str | Path], laws: Sequence[str], cfg: Config, out: Path | None,
             loop: LoopSpec | None = None, workers: int | None = None, scheduler: str | None = None, seed: int = 0,
             progress: bool = True, chunk_size: int = 0, plots: bool = True, equipped: str = "ownship",
             own_start_alt_rel_m: float | None = None) -> Report:
    """``equipped = "both"``: the set's drone-vs-drone encounters with both aircraft equipped, cooperative and
    non-cooperative (pairs.py), as the two rows; ``laws`` then holds the one law both fly.
    ``own_start_alt_rel_m``: for files without ``# ground_alt_m``, the ownship's height above ground at its first
    sample (else their ground is at 0 MSL)."""
    logging.getLogger("daa_service").setLevel(logging.ERROR)
    loop = loop or LoopSpec()
    paths = [Path(p) for p in paths]
    workers = workers or max(1, (os.cpu_count() or 1))
    workers = min(workers, max(1, len(paths)))
    # Big chunks vectorise better (encounters fly in lockstep: 200 a chunk ran 4 % faster than 100, 10 % faster than
    # 50); a few per worker keep the progress bar moving.
    size = chunk_size or max(1, min(200, math.ceil(len(paths) / (4 * workers))))
    jobs = chunks(paths, laws, cfg, loop, seed, size, equipped, own_start_alt_rel_m)
    flown_law = laws[0]
    if equipped == "both":
        from .pairs import MODES, counts, started_clear

        laws, plots = list(MODES), False
    bar = Progress(len(paths)) if progress else None
    t0 = time.perf_counter()
    # Before the flights: a run of minutes is not lost to a directory it cannot write. (The files are read by the
    # workers as they fly them, not first as well: a 10 Hz file costs ~30 ms to read, 60 s for 2000 of them.)
    if out is not None:
        writable_dir(out, make=False)  # made once there is something to write
    rows, cores = run_jobs(jobs, workers, scheduler, bar.advance if bar else (lambda n: None))
    wall = time.perf_counter() - t0
    rank = {str(p.stem): i for i, p in enumerate(paths)}
    law_rank = {law: i for i, law in enumerate(laws)}
    rows.sort(key=lambda r: (rank.get(r["encounter"], 0), law_rank[r["law"]]))
    counted = len({r["encounter"] for r in rows}) if equipped == "both" else len(paths)
    flights = counted * len(laws) * (2 if equipped == "both" else 1)
    summary = {
        "encounters": counted, "laws": list(laws), "law": laws[0], "equipped": equipped,
        "rows": [unequipped_summary(rows, laws[0])] + [summarise(rows, law, seed) for law in laws],
        "wall_s": wall, "workers": cores, "scheduler": scheduler,
        "flights": flights, "flights_per_s": flights / wall if wall > 0 else None,
        "encounters_per_s": flights / wall / cores if wall > 0 else None,
        "loop": asdict(loop),
        "ownship_outside_altitude_limits": outside_limits(rows, laws[0], cfg),
        "ground": ground_assumed(rows, laws[0], own_start_alt_rel_m),
    }
    if equipped == "both":  # the two rows are the modes; both fly this law
        summary.update({"law": flown_law, "mirrored": counts(rows, "mirrored"), "retaken": counts(rows, "retaken"),
                        "started_clear": started_clear(rows)})
        for r in summary["rows"][1:]:
            r["mirrored"], r["retaken"] = summary["mirrored"][r["law"]], summary["retaken"][r["law"]]
    best = summary["rows"][1]
    summary.update({k: best[k] for k in ("nmac_equipped", "nmac_unequipped", "lowc_equipped", "lowc_unequipped",
                                         "risk_ratio_nmac", "risk_ratio_lowc", "risk_ratios", "unnecessary_alerts",
                                         "unnecessary_alert_rate", "nmac_induced", "nmac_unresolved",
                                         "lowc_induced", "mean_max_lateral_deviation_m",
                                         "mean_max_vertical_excursion_m")})
    if out is not None:
        writable_dir(out)
        write_csv(rows, out / "encounters.csv")
        (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n", encoding="utf-8")
        if plots:
            from .plots import plot_all

            plot_all(rows, paths, laws, cfg, loop, seed, out)
    return Report(summary, rows)


def writable_dir(path: Path, make: bool = True) -> None:
    """Make ``path`` (and its parents) if need be; an OSError naming it if it is not a directory we can write.
    ``make`` False: only ask whether it could be made and written (nothing created yet)."""
    existing = path
    while not existing.exists() and existing != existing.parent:
        existing = existing.parent
    if not existing.is_dir():
        raise NotADirectoryError(errno.ENOTDIR, "not a directory (the results are files in one)", str(existing))
    if not os.access(existing, os.W_OK | os.X_OK):
        raise PermissionError(errno.EACCES, "cannot write the results there", str(existing))
    if make:
        path.mkdir(parents=True, exist_ok=True)


def outside_limits(rows: list[dict], law: str, cfg: Config) -> dict:
    """How many encounters begin with the ownship above the configured ceiling or below the floor (its height
    above the file's ``ground_alt_m``, 0 when the file has none: a file of MSL altitudes without it puts a drone
    hundreds of metres "above ground"): no climb, or no descent, is possible there."""
    res = cfg.resolution
    alts = [r["own_start_alt_rel_m"] for r in rows if r["law"] == law and "own_start_alt_rel_m" in r]
    return {"floor_m": res.min_alt_rel_m, "ceiling_m": res.max_alt_rel_m,
            "below_floor": sum(a < res.min_alt_rel_m for a in alts),
            "above_ceiling": sum(a > res.max_alt_rel_m for a in alts)}


def ground_assumed(rows: list[dict], law: str, own_start_alt_rel_m: float | None) -> dict:
    """How many files said nothing of the ground (no ``# ground_alt_m``), and the ownship's height above it
    assumed for them (None: the ground at 0 MSL)."""
    without = sum(not r.get("ground_from_file", True) for r in rows if r["law"] == law)
    return {"files_without_ground_alt_m": without, "own_start_alt_rel_m": own_start_alt_rel_m}


def table(summary: dict) -> str:
    """NMAC and LoWC as counts (induced: the unequipped flight had none), risk ratios with their 95 % intervals,
    alerts, unnecessary alerts (and their rate among the encounters the unequipped flight kept well clear)."""
    head = f"{'law':<14}{'NMAC':>5}{'ind':>4}{'LoWC':>6}{'ind':>5}{'DWC':>6}   {'RR NMAC [95% CI]':<22}" \
           f"{'RR LoWC [95% CI]':<22}{'alerts':>6}{'unneeded':>14}{'lat dev m':>10}{'|dh| m':>7}"
    lines = [head, "-" * len(head)]
    for r in summary["rows"]:
        if r["law"] == UNEQUIPPED:
            lines.append(f"{r['law']:<14}{r['nmac_unequipped']:>5}{'':>4}{r['lowc_unequipped']:>6}{'':>5}"
                         f"{r['lowc_dwc_unequipped']:>6}   {1.0:<22.3f}{1.0:<22.3f}")
            continue

        def rr(key: str) -> str:
            v, (lo, hi) = r["risk_ratios"][key]["value"], r["risk_ratios"][key]["ci95"]
            f = (lambda x: "n/a" if x is None else f"{x:.3f}")
            return f"{f(v)} [{f(lo)}, {f(hi)}]"
        rate = r["unnecessary_alert_rate"]
        unneeded = f"{r['unnecessary_alerts']} ({'n/a' if rate is None else f'{rate:.2f}'})"
        lines.append(f"{r['law']:<14}{r['nmac_equipped']:>5}{r['nmac_induced']:>4}{r['lowc_equipped']:>6}"
                     f"{r['lowc_induced']:>5}{r['lowc_dwc_equipped']:>6}   {rr('nmac'):<22}{rr('lowc_suas'):<22}"
                     f"{r['alerts']:>6}{unneeded:>14}{r['mean_max_lateral_deviation_m']:>10.0f}"
                     f"{r['mean_max_vertical_excursion_m']:>7.0f}")
    if summary.get("equipped") == "both":
        lines.append(f"both aircraft equipped, flying {summary['law']}; mirrored manoeuvres: "
                     + ", ".join(f"{k} {v}" for k, v in summary["mirrored"].items())
                     + "; taken over again: " + ", ".join(f"{k} {v}" for k, v in summary["retaken"].items())
                     + "; lat dev and |dh|: both aircraft's")
        lines.append("starting well clear: " + ", ".join(
            f"{k} {v['lowc_equipped']} LoWC of {v['lowc_unequipped']} unequipped in {v['encounters']}"
            for k, v in summary["started_clear"].items()))
    for r in summary["rows"]:
        if r.get("unnecessary_alerts"):
            lines.append(f"{r['law']}: unnecessary alerts by what started the take-over — " + ", ".join(
                f"{k.replace('_', ' ')} {n}" for k, n in r["unnecessary_by_trigger"].items()))
    inside = max((r.get("lowc_starting_inside", 0) for r in summary["rows"]), default=0)
    if inside:
        lines.append(f"{inside} of the encounters lose well clear from their first sample: they begin inside the "
                     "volume, no resolution can prevent it (column starts_inside)")
    lim = summary.get("ownship_outside_altitude_limits") or {}
    ground = summary.get("ground") or {}
    if lim.get("above_ceiling") or lim.get("below_floor"):
        lines.append(f"{lim['above_ceiling']} encounters begin with the ownship above the ceiling "
                     f"({lim['ceiling_m']:g} m above ground: no climb there), {lim['below_floor']} below the floor "
                     f"({lim['floor_m']:g} m: no descent) — heights above each file's `# ground_alt_m` (column "
                     "own_start_alt_rel_m)")
    if ground.get("files_without_ground_alt_m"):
        said = "the ground at 0 MSL (--own-start-alt-rel-m H puts it H below each one's ownship)" \
            if ground.get("own_start_alt_rel_m") is None else \
            f"the ownship {ground['own_start_alt_rel_m']:g} m above the ground at its first sample"
        lines.append(f"{ground['files_without_ground_alt_m']} files have no `# ground_alt_m`: flown with {said}")
    lines.append(f"{summary['encounters']} encounters × {len(summary['laws'])} laws in {summary['wall_s']:.1f} s on "
                 f"{summary['workers']} worker(s): {summary['encounters_per_s']:.1f} encounters/s per core")
    return "\n".join(lines)
