"""``daa-service alerting``: DAIDALUS's DaidalusAlerting on a .daa file, same columns, vectorised.

Every traffic row of the file is projected into its time step's ownship frame at once, raw levels come from
:func:`alerting.assess` over all rows together, and only the per-intruder hysteresis runs row by row. A file
bigger than ``daidalus.PART_BYTES`` goes through in parts of whole time steps (``read_daa_parts``), the
filters carried from one to the next (``Filters``), so memory stays bounded whatever its size.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .. import geo
from . import chunks, csvbytes, wcv_sum
from .alerting import REGIONS, AlertFilterBank, AlertingConfig, assess
from .daidalus import UNITS, DaidalusFormatError, Encounter, read_daa_parts
from .tcas3d import Tcas3d
from .wellclear import CdCylinder, tcpa_s


@dataclass(frozen=True, slots=True)
class AlertingResult:
    time_s: np.ndarray  # (R,) one row per (time step, traffic aircraft)
    ownship: np.ndarray
    traffic: np.ndarray
    alerter: np.ndarray
    level: np.ndarray
    time_to_volume_s: np.ndarray  # (R, max level)
    s: np.ndarray  # (R, 3) ownship − intruder, m
    v: np.ndarray  # (R, 3)
    # DaidalusAlerting's DTA columns (configurations with dta_logic ≠ 0), else None
    dta_active: np.ndarray | None = None  # (R,) bool, per time step
    dta_guidance: np.ndarray | None = None  # (R,) "Departing", "Landing" or ""
    dta_distance_m: np.ndarray | None = None  # (R,) to the DTA's centre; NaN when it has no area


def step_rows(enc: Encounter, ownship: str | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(time, own row, traffic row) for every traffic row, grouped by time step."""
    times, owns, trafs = [], [], []
    for t, own, traffic in enc.steps(ownship):
        times.append(np.full(len(traffic), t))
        owns.append(np.full(len(traffic), own))
        trafs.append(traffic)
    t = np.concatenate(times) if times else np.zeros(0)
    own = np.concatenate(owns).astype(int) if owns else np.zeros(0, int)
    tr = np.concatenate(trafs).astype(int) if trafs else np.zeros(0, int)
    return t, own, tr


def states(enc: Encounter, own: np.ndarray, tr: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Ownship and traffic (s, v) in each row's ownship frame (east, north, up), air velocities, for rows
    (own row, traffic row) of ``enc``: (s_own, v_own, s_traffic, v_traffic), each (R, 3)."""
    # DAIDALUS works in air velocities: the ownship's wind (ground − air) is applied to every aircraft.
    ve, vn = enc.v_east, enc.v_north
    own_e, own_n = (enc.air_east, enc.air_north) if enc.air_east is not None else (ve, vn)
    wind_e, wind_n = ve[own] - own_e[own], vn[own] - own_n[own]
    tr_ve, tr_vn = ve[tr] - wind_e, vn[tr] - wind_n

    def state(rows: np.ndarray, ref: np.ndarray, v_e: np.ndarray, v_n: np.ndarray):
        if enc.latlon:
            return geo.sphere_tangent_state(enc.lat_deg[ref], enc.lon_deg[ref], enc.lat_deg[rows], enc.lon_deg[rows],
                                            enc.alt_m[rows], v_e, v_n, enc.v_up[rows])
        pos = np.stack([enc.x_m[rows], enc.y_m[rows], enc.alt_m[rows]], axis=-1)
        vel = np.stack([v_e, v_n, enc.v_up[rows]], axis=-1)
        return pos, vel

    steps, at = np.unique(own, return_inverse=True)  # one ownship per time step: project it once per step
    so, vo = state(steps, steps, own_e[steps], own_n[steps])
    si, vi = state(tr, own, tr_ve, tr_vn)
    return so[at], vo[at], si, vi


def relative(enc: Encounter, own: np.ndarray, tr: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Ownship − intruder s, v in each row's ownship frame, for rows (own row, traffic row) of ``enc``."""
    so, vo, si, vi = states(enc, own, tr)
    return so - si, vo - vi


@dataclass(slots=True)
class Filters:
    """The alerting hysteresis of every aircraft (and the DTA's), carried from one part of a file to the next."""

    levels: AlertFilterBank
    dta: AlertFilterBank
    last_step_s: float | None = None  # the previous time step's (DAIDALUS clears all hysteresis on a jump)

    @classmethod
    def of(cls, cfg: AlertingConfig) -> "Filters":
        return cls(AlertFilterBank(cfg), AlertFilterBank(cfg))


@dataclass(frozen=True, slots=True)
class AlertingSummary:
    rows: int
    traffic_aircraft: int
    alerts: int  # rows with an alert level above 0
    time_steps: int
    parts: int


def run(enc: Encounter, cfg: AlertingConfig, ownship: str | None = None,
        filters: Filters | None = None) -> AlertingResult:
    """``filters``: the hysteresis as the file's earlier parts left it (a fresh one when None)."""
    filters = filters or Filters.of(cfg)
    t, own, tr = step_rows(enc, ownship)
    alerter_idx = enc.alerter[own] if cfg.ownship_centric else enc.alerter[tr]
    if cfg.dta_areas:
        alerter_idx = _dta_alerters(enc, cfg, t, own if cfg.ownship_centric else tr, alerter_idx, filters.dta,
                                    filters.last_step_s)
    # DAIDALUS's SUM: for WCV_TAUMOD_SUM levels, from the scenario's standard deviations where it has them
    uses_sum = bool(enc.std) and any(lvl.sum for a in cfg.alerters for lvl in a.levels)

    def raw_levels(rows: slice):
        # rows are independent until the filters: project and assess a chunk of them
        so, vo, si, vi = states(enc, own[rows], tr[rows])
        s, v = so - si, vo - vi
        raw = np.zeros(len(s), dtype=int)
        ttv = np.full((len(s), cfg.max_alert_level), np.inf)
        early = np.zeros((len(s), cfg.max_alert_level), dtype=bool)
        hits = np.zeros((len(s), cfg.max_alert_level), dtype=bool)
        errs = None
        if uses_sum:
            errs = wcv_sum.errors(cfg.sum, {k: c[own[rows]] for k, c in enc.std.items()},
                                  {k: c[tr[rows]] for k, c in enc.std.items()}, np.hypot(s[:, 0], s[:, 1]))
        for a, alerter in enumerate(cfg.alerters, 1):
            mine = np.flatnonzero(alerter_idx[rows] == a)
            if len(mine):
                res = assess(alerter, s[mine], v[mine], cfg.lookahead_s, own=(so[mine], vo[mine]),
                             sum_errors=None if errs is None else errs[mine])
                raw[mine] = res.levels
                ttv[mine, :alerter.most_severe] = res.time_to_volume_s
                early[mine, :alerter.most_severe] = res.early
                hits[mine, :alerter.most_severe] = res.hits
        return s, v, raw, ttv, early, hits

    s, v, raw, ttv, early, hits = (np.concatenate(parts) for parts in zip(*chunks.map_rows(raw_levels, len(t))))
    bank = filters.levels
    names = enc.names
    traffic = names[tr].astype(str)
    traffic_names, which = np.unique(traffic, return_inverse=True)
    slot = bank.slots(traffic_names)[which]  # one slot per traffic aircraft, looked up once
    level = np.empty(len(t), dtype=int)
    valid = (alerter_idx >= 1) & (alerter_idx <= len(cfg.alerters))
    guidance = np.zeros(len(t), dtype=bool) if cfg.dta is not None else None
    bounds = np.flatnonzero(np.diff(t) != 0) + 1  # rows come grouped by time step
    for rows in np.split(np.arange(len(t)), bounds):
        if len(rows):
            now = float(t[rows[0]])
            if filters.last_step_s is not None and not 0 <= now - filters.last_step_s <= cfg.hysteresis_time_s:
                bank.clear()  # DAIDALUS's setOwnshipState: time back, or a jump past the hysteresis time
            filters.last_step_s = now
            before = bank.state(slot[rows]) if guidance is not None else None
            level[rows] = bank.update_slots(slot[rows], raw[rows], now, early[rows])
            if guidance is not None:
                guidance[rows] = _beyond_corrective(cfg, rows, valid, alerter_idx, hits, early, before,
                                                    bank.state(slot[rows]), now)
    level = np.where(valid, level, -1)
    dta_cols = {}
    if cfg.dta is not None:
        dta_cols = _dta_columns(enc, cfg, t, own if cfg.ownship_centric else tr, alerter_idx, valid, guidance)
    res = AlertingResult(t, names[own].astype(str), traffic, alerter_idx, level, ttv, s, v, **dta_cols)
    # DAIDALUS writes no row for an intruder whose alerter index names no alerter
    return res if valid.all() else AlertingResult(*(None if getattr(res, f) is None else getattr(res, f)[valid]
                                                    for f in res.__dataclass_fields__))


def _beyond_corrective(cfg: AlertingConfig, rows: np.ndarray, valid: np.ndarray, alerter_idx: np.ndarray,
                       hits: np.ndarray, early: np.ndarray, before, after, now: float) -> bool:
    """DaidalusCore.greater_than_corrective for one time step: some aircraft in conflict, within the alerting
    time, at a level whose bands region is more severe than the corrective region. Early alerting times count
    as DAIDALUS's conflict_aircraft counts them: a level the aircraft was raised to before now and is still at.
    DaidalusAlerting asks once per step, right after the first written row's alert level: that aircraft's
    hysteresis is then this step's, every other one's the step before's (``before``/``after``: (last level,
    raise time, last update) per row)."""
    written = rows[valid[rows]]
    if not len(written):
        return False
    need = REGIONS.index(cfg.corrective_region)
    for j, r in enumerate(rows):
        if not valid[r]:
            continue
        last, init_t, last_t = (x[j] for x in (after if r == written[0] else before))
        alerter = cfg.alerters[alerter_idx[r] - 1]
        for region in REGIONS[need + 1:]:
            level = next((k for k, lvl in enumerate(alerter.levels, 1) if lvl.region == region), 0)
            if level == 0:
                continue
            known = not np.isnan(last_t)
            held = known and not np.isnan(init_t) and init_t < now and last == level
            if (early if held else hits)[r, level - 1]:
                return True
    return False


def _dta_columns(enc: Encounter, cfg: AlertingConfig, t: np.ndarray, ac: np.ndarray, alerter_idx: np.ndarray,
                 valid: np.ndarray, guidance: np.ndarray) -> dict:
    """DaidalusAlerting's DTA Active (some aircraft — the ownship, when ownship-centric — has the DTA's alerter
    this step), DTA Guidance (active and beyond the corrective region: "Departing" with dta_logic > 0, else
    "Landing") and Distance to DTA (the deciding aircraft's, along DAIDALUS's sphere)."""
    dta = cfg.dta
    in_dta = valid & (alerter_idx == dta.alerter) if dta.alerter != 0 else np.zeros(len(t), dtype=bool)
    active = np.zeros(len(t), dtype=bool)
    for rows in np.split(np.arange(len(t)), np.flatnonzero(np.diff(t) != 0) + 1):
        if len(rows):
            active[rows] = in_dta[rows].any()
    words = np.where(active & guidance, "Departing" if dta.logic > 0 else "Landing", "")
    if dta.radius_m == 0 and dta.height_m == 0 or not enc.latlon:
        distance = np.full(len(t), np.nan)
    else:
        distance = geo.great_circle_m(dta.lat_deg, dta.lon_deg, enc.lat_deg[ac], enc.lon_deg[ac])
    return {"dta_active": active, "dta_guidance": words, "dta_distance_m": distance}


def _dta_alerters(enc: Encounter, cfg: AlertingConfig, t: np.ndarray, ac: np.ndarray,
                  alerter_idx: np.ndarray, bank: AlertFilterBank, last_step_s: float | None) -> np.ndarray:
    """DAIDALUS's DTA: each aircraft whose alerter decides (the ownship, when ownship-centric) is inside the
    area or not, that 0/1 through the alerting hysteresis (per aircraft, once per time step); inside, the DTA's
    alerter instead of its own."""
    dta = cfg.dta
    if not enc.latlon:
        raise DaidalusFormatError(f"{cfg.source}: dta_logic: the DTA is a latitude/longitude area, the scenario "
                                  "has Euclidean positions")
    inside = (geo.great_circle_m(dta.lat_deg, dta.lon_deg, enc.lat_deg[ac], enc.lon_deg[ac]) <= dta.radius_m) & \
        (enc.alt_m[ac] <= dta.height_m)
    names, which = np.unique(enc.names[ac].astype(str), return_inverse=True)
    slots = bank.slots(names)
    status = np.zeros(len(t), dtype=int)
    for rows in np.split(np.arange(len(t)), np.flatnonzero(np.diff(t) != 0) + 1):
        if len(rows):
            now = float(t[rows[0]])
            if last_step_s is not None and not 0 <= now - last_step_s <= cfg.hysteresis_time_s:
                bank.clear()  # as the levels' filters (``run``)
            last_step_s = now
            first = {}  # one update per aircraft per step, as DAIDALUS's DTA hysteresis caches it
            for r in rows:
                first.setdefault(which[r], r)
            keys = np.fromiter(first, dtype=int)
            done = bank.update_slots(slots[keys], inside[[first[k] for k in keys]].astype(int), now)
            got = dict(zip(keys.tolist(), done.tolist()))
            status[rows] = [got[w] for w in which[rows]]
    return np.where(status == 1, dta.alerter, alerter_idx)


# -- output ----------------------------------------------------------------------------------------------------
def write_csv(res: AlertingResult, cfg: AlertingConfig, path: str | Path) -> None:
    with open(path, "wb") as f:
        f.write(csv_header(cfg))
        write_rows(res, cfg, f)


def csv_header(cfg: AlertingConfig) -> bytes:
    uh = cfg.units.get("min_horizontal_recovery", "nmi")
    uv = cfg.units.get("min_vertical_recovery", "ft")
    uhs = cfg.units.get("step_hs", "knot")
    uvs = cfg.units.get("step_vs", "fpm")
    lvls = cfg.max_alert_level
    # DAIDALUS names the TAUMOD column only for well-clear detectors (a CD3D row still ends with its blank cell)
    wcv = not all(isinstance(lvl.detector, (CdCylinder, Tcas3d)) for a in cfg.alerters for lvl in a.levels)
    dta = cfg.dta is not None  # DaidalusAlerting's DTA columns, whenever dta_logic ≠ 0
    header = (" Time, Ownship, Traffic, Alerter, Alert Level"
              + (", DTA Active, DTA Guidance, Distance to DTA" if dta else "")
              + "".join(f", Time to Volume of Alert({k})" for k in range(1, lvls + 1))
              + ", Horizontal Separation, Vertical Separation, Horizontal Closure Rate, Vertical Closure Rate, "
                "Projected HMD, Projected VMD, Projected TCPA, Projected DCPA, Projected TCOA"
              + (", Projected TAUMOD (WCV*)\n" if wcv else "\n")
              + "[s],,,," + (f",,, [{uh}]" if dta else "") + ", [s]" * lvls
              + f", [{uh}], [{uv}], [{uhs}], [{uvs}], [{uh}], [{uv}], [s], [{uh}], [s]"
              + (", [s]\n" if wcv else "\n"))
    return header.encode()


def write_rows(res: AlertingResult, cfg: AlertingConfig, f) -> None:
    """``res``'s rows as DaidalusAlerting writes them, to the binary file ``f``."""
    scales = tuple(1.0 / UNITS[cfg.units.get(k, u)] for k, u in (("min_horizontal_recovery", "nmi"),
                                                                   ("min_vertical_recovery", "ft"),
                                                                   ("step_hs", "knot"), ("step_vs", "fpm")))
    for part in chunks.map_rows(lambda rows: _csv_rows(res, cfg, scales, rows), len(res.time_s)):
        f.write(part)


def _csv_rows(res: AlertingResult, cfg: AlertingConfig, scales: tuple[float, ...], rows: slice) -> bytes:
    """The CSV text of ``rows``: DaidalusAlerting's columns, every cell of a column formatted at once."""
    kh, kv, khs, kvs = scales
    corrective = cfg.alerters[0].levels[cfg.alerters[0].corrective_level(cfg.corrective_region) - 1].detector
    T = cfg.lookahead_s
    s2, v2 = res.s[rows, :2], res.v[rows, :2]
    sz, vz = res.s[rows, 2], res.v[rows, 2]
    tcpa = np.maximum(0.0, tcpa_s(s2, v2))
    hmd_t = np.minimum(tcpa, T)
    hmd = np.hypot(*(s2 + v2 * hmd_t[:, None]).T)
    dcpa = np.hypot(*(s2 + v2 * tcpa[:, None]).T)
    with np.errstate(divide="ignore", invalid="ignore"):
        tcoa = np.where(sz * vz < 0, -sz / np.where(vz == 0, 1.0, vz), -1.0)
    vmd = np.abs(sz + vz * np.clip(tcoa, 0.0, T))
    taumod = corrective.taumod_s(s2, v2)
    cols = [np.hypot(s2[:, 0], s2[:, 1]) * kh, np.abs(sz) * kv, np.hypot(v2[:, 0], v2[:, 1]) * khs,
            np.abs(vz) * kvs, hmd * kh, vmd * kv, tcpa, dcpa * kh]
    cells = [csvbytes.fixed6(res.time_s[rows]), csvbytes.strings(res.ownship[rows]),
             csvbytes.strings(res.traffic[rows]), csvbytes.integers(res.alerter[rows]),
             csvbytes.integers(res.level[rows])]
    if res.dta_active is not None:
        cells += [csvbytes.strings(np.where(res.dta_active[rows], "true", "false")),
                  csvbytes.strings(res.dta_guidance[rows]), csvbytes.fixed6(res.dta_distance_m[rows] * kh)]
    cells += [csvbytes.fixed6(res.time_to_volume_s[rows, k]) for k in range(cfg.max_alert_level)]
    cells += [csvbytes.fixed6(c) for c in cols]
    cells.append(csvbytes.fixed6(np.where(tcoa >= 0, tcoa, np.nan)))  # blank unless closing vertically
    cells.append(csvbytes.fixed6(np.where(taumod > 0, taumod, np.nan)))  # blank unless closing horizontally
    return csvbytes.table(cells)


def alerting_command(conf: str, daa: str, out: str | None, nohys: bool, ownship: str | None) -> AlertingSummary:
    """The file part by part (``read_daa_parts``: one part unless it is big), the CSV written as it goes."""
    import contextlib

    from .alerting import load_conf

    cfg = load_conf(conf)
    if nohys:
        cfg = cfg.without_hysteresis()
    filters = Filters.of(cfg)
    rows = alerts = steps = parts = 0
    traffic: set[str] = set()
    with open(out, "wb") if out else contextlib.nullcontext() as f:
        if f is not None:
            f.write(csv_header(cfg))
        for enc in read_daa_parts(daa):
            res = run(enc, cfg, ownship, filters)
            if f is not None:
                write_rows(res, cfg, f)
            rows, alerts, parts = rows + len(res.level), alerts + int((res.level > 0).sum()), parts + 1
            # sets, not np.unique: its plain form imports numpy.ma (35 ms of a 0.45 s command)
            steps += len(set(res.time_s.tolist()))
            traffic.update(res.traffic.tolist())
    return AlertingSummary(rows, len(traffic), alerts, steps, parts)
