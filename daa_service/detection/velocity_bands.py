"""Conflict-free velocities: which escape velocities keep every intruder out of the protected cylinder. Pure.

A multicopter changes its velocity vector, not a heading at constant speed: from ``v0`` to a candidate ``vc``
it flies ``v0`` through the autopilot's response time ``d``, then ramps its velocity at its acceleration limit
for ``tm = |vc − v0| / a`` (horizontal and vertical ramps share ``tm``), then holds ``vc``. Its path is a few
straight pieces in the relative frame: the response, the ramp as chords, the hold. Each piece of each
candidate × intruder pair is tested exactly against the cylinder (radius ``R``, half-height ``H``) over the
lookahead, as the evaluation's metrics test a flown path. When no candidate is free, each is ranked by how deep
it enters: the least cylinder distance min_t max(h/R, |z|/H) over the pieces (``clearance``: the factor by which
the volume would have to shrink for the candidate to be free, as DAIDALUS's recovery bands shrink it), and,
among candidates about as deep, by the least scaled distance min_t √((h/R)² + (z/H)²) (``spread``), which still
tells a pass 70 m below at zero range from one 70 m below at 500 m. Both are exact: a few roots per piece.
Vectors are NED, intruder relative to the ownship; candidates (C, 3), intruders (N, 3). The own pieces, the
pairs and the cylinder tests are compiled loops (``daa_service/compiled.py``); the ranking is numpy.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np
from numba import types

from ..compiled import A1, A2, A3, A4, B1, C1, C2, C3, C4, f8, i8, kernel, writable
from .cpa import cylinder_times, nan_max, nan_min

_RAMP_PIECES = 3
# Piece × candidate × intruder triples above which, with nothing free, the ranking is first worked out against the
# nearest intruders (``_ranked_in_a_crowd``), and the decider asks the aim's bands before the roomy ones.
_CROWD_TRIPLES = 20_000
RECOVERY_STEP = 0.05  # nothing free: candidates entering within this fraction of the volume count as deep

@dataclass(frozen=True, slots=True)
class Kinematics:
    accel_mps2: float  # horizontal acceleration limit
    vertical_accel_mps2: float
    response_s: float  # the autopilot's dead time plus velocity time constant


@dataclass(frozen=True, slots=True)
class Bands:
    """Per candidate: free of every intruder, the first entry into any intruder's cylinder (inf when free), and
    how far it stays from any intruder over the lookahead (the recovery ranking: larger is better)."""

    free: np.ndarray  # (C,) bool
    entry_s: np.ndarray  # (C,) may be NaN where not free when asked without ``first_entry``
    diverging_s: np.ndarray  # (C,) when the last pair reaches its horizontal closest approach on the hold
    clearance: np.ndarray | None  # (C,) least max(h/R, |z|/H); computed only when no candidate is free (in a
    # crowd exact where it ranks, within RECOVERY_STEP of the best, and an upper bound below that elsewhere)
    spread: np.ndarray | None = None  # (C,) least √((h/R)² + (z/H)²) where the clearance is within
    # RECOVERY_STEP of the best, −inf elsewhere (not computed); with ``clearance`` (``rank_all`` forces both)


def manoeuvre_time_s(v0: np.ndarray, candidates: np.ndarray, kin: Kinematics) -> np.ndarray:
    dv = candidates - v0
    return np.maximum(np.hypot(dv[:, 0], dv[:, 1]) / kin.accel_mps2, np.abs(dv[:, 2]) / kin.vertical_accel_mps2)


def _entry(p: np.ndarray, v: np.ndarray, t0: np.ndarray, t1: np.ndarray, r_m: float, h_m: float) -> np.ndarray:
    """First time in [t0, t1] that p + v·t is strictly inside the cylinder, +inf if never. Broadcast arrays."""
    shape = np.broadcast_shapes(p.shape[:-1], v.shape[:-1], np.shape(t0), np.shape(t1))
    flat = [writable(np.broadcast_to(x, shape + (3,)).reshape(1, 1, -1, 3)) for x in (p, v)]
    times = [writable(np.broadcast_to(x, shape).reshape(1, 1, -1)) for x in (t0, t1)]
    return _entries(*flat, *times, float(r_m), float(h_m)).reshape(shape)


@kernel(f8(A4, A4, A3, A3, i8, i8, i8, f8, f8), inline=True)
def _entry_at(p: np.ndarray, w: np.ndarray, t0: np.ndarray, t1: np.ndarray, k: int, c: int, m: int, r_m: float,
              h_m: float) -> float:
    lo, hi = cylinder_times(p[k, c, m, 0], p[k, c, m, 1], p[k, c, m, 2], w[k, c, m, 0], w[k, c, m, 1],
                            w[k, c, m, 2], r_m, h_m)
    lo, hi = nan_max(lo, t0[k, c, m]), nan_min(hi, t1[k, c, m])
    return lo if lo < hi else np.inf


@kernel(C3(A4, A4, A3, A3, f8, f8))
def _entries(p: np.ndarray, w: np.ndarray, t0: np.ndarray, t1: np.ndarray, r_m: float, h_m: float) -> np.ndarray:
    """``_entry`` of pieces × candidates × intruders (P, C, M, 3), (P, C, M): every pair's, (P, C, M)."""
    n_p, n_c, n_m = t0.shape
    out = np.empty((n_p, n_c, n_m))
    for k in range(n_p):
        for c in range(n_c):
            for m in range(n_m):
                out[k, c, m] = _entry_at(p, w, t0, t1, k, c, m, r_m, h_m)
    return out


@kernel(C1(A4, A4, A3, A3, B1, f8, f8))
def _first_entry(p: np.ndarray, w: np.ndarray, t0: np.ndarray, t1: np.ndarray, only: np.ndarray, r_m: float,
                 h_m: float) -> np.ndarray:
    """``_entry`` least over the pieces and intruders, per candidate (C,): ``_entries(…).min(axis=(0, 2))``
    without the (P, C, M) array; NaN for the candidates not ``only``."""
    n_p, n_c, n_m = t0.shape
    out = np.full(n_c, np.nan)
    for c in range(n_c):
        if not only[c]:
            continue
        out[c] = np.inf
        for k in range(n_p):
            for m in range(n_m):
                e = _entry_at(p, w, t0, t1, k, c, m, r_m, h_m)
                if e < out[c]:
                    out[c] = e
    return out


@kernel(types.Array(types.boolean, 1, "C")(A4, A4, A3, A3, B1, f8, f8))
def _free_of(p: np.ndarray, w: np.ndarray, t0: np.ndarray, t1: np.ndarray, only: np.ndarray, r_m: float,
             h_m: float) -> np.ndarray:
    """Which ``only`` candidates no piece takes into any intruder's cylinder: ``isinf(_first_entry)``, each
    candidate's pieces stopped at the first that enters — the hold first, where most conflicts are."""
    n_p, n_c, n_m = t0.shape
    free = np.zeros(n_c, dtype=np.bool_)
    for c in range(n_c):
        if not only[c]:
            continue
        entered = False
        for j in range(n_p):
            k = (n_p - 2 + j) % n_p  # the hold, the level after it, then the response and the ramp
            for m in range(n_m):
                if _entry_at(p, w, t0, t1, k, c, m, r_m, h_m) < np.inf:
                    entered = True
                    break
            if entered:
                break
        free[c] = not entered
    return free


def _least_scaled(p: np.ndarray, v: np.ndarray, t0: np.ndarray, t1: np.ndarray, scale: np.ndarray) -> np.ndarray:
    """min over t in [t0, t1] of |(p + v·t) / scale|, broadcast."""
    ps, vs = p / scale, v / scale
    vv = np.einsum("...i,...i->...", vs, vs)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(vv > 1e-12, -np.einsum("...i,...i->...", ps, vs) / vv, t0)
    t = np.clip(t, t0, t1)
    return np.linalg.norm(ps + vs * t[..., None], axis=-1)


def _least_cylinder_distance(p: np.ndarray, v: np.ndarray, t0: np.ndarray, t1: np.ndarray, r_m: float,
                             h_m: float) -> np.ndarray:
    """min over t in [t0, t1] of max(|p_h + v_h·t| / r, |p_z + v_z·t| / h), broadcast. Both terms are convex in
    t, so is their max: its minimum lies at an end, at either term's own minimum, or where the two are equal.
    Squared throughout (the order is the same), one square root at the end; fmin skips the times that do not
    exist (NaN: a term without a minimum, no crossing). In place where it can be: against a crowd the arrays
    outgrow the cache and each pass over them costs as much as its arithmetic (the same values either way)."""
    px, py, pz = p[..., 0] / r_m, p[..., 1] / r_m, p[..., 2] / h_m
    vx, vy, vz = v[..., 0] / r_m, v[..., 1] / r_m, v[..., 2] / h_m
    pv, vv, pp = px * vx + py * vy, vx * vx + vy * vy, px * px + py * py
    a, b, c = vv - vz * vz, 2.0 * (pv - pz * vz), pp - pz * pz  # h² − z² = 0 where the terms are equal
    pv2 = 2.0 * pv

    def sq(t: np.ndarray) -> np.ndarray:
        t = np.minimum(np.maximum(t, t0), t1)  # np.clip's values, without its overhead
        z = vz * t
        z += pz
        z *= z
        h = vv * t
        h += pv2
        h *= t
        h += pp
        return np.maximum(h, z)

    best = np.minimum(sq(t0), sq(t1))
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        root = np.sqrt(b * b - 4.0 * a * c)  # NaN where they never cross
        a2 = 2.0 * a
        for t in (-pv / vv, -pz / vz, (-b + root) / a2, (-b - root) / a2):
            best = np.fmin(best, sq(t))
    return np.sqrt(np.maximum(best, 0.0))


@dataclass(frozen=True, slots=True)
class Paths:
    """Every candidate's path against every intruder's, piece by piece, before any volume is asked (``paths``):
    one set of paths answers the bands of several volumes (the decider asks with room, then without)."""

    count: int  # candidates
    p: np.ndarray | None  # (P, C, M, 3) relative positions back-projected to t = 0; None: no intruder
    w: np.ndarray | None  # (P, C, M, 3) relative velocities
    t0: np.ndarray | None  # (P, C, M) each piece's window
    t1: np.ndarray | None
    diverging: np.ndarray | None  # (C,)

    @property
    def crowded(self) -> bool:
        """So many pieces × candidates × intruders that a ranking is bounded first by the nearest intruders."""
        return self.p is not None and self.p[..., 0].size > _CROWD_TRIPLES


def paths(rel_pos: np.ndarray, intruder_vel: np.ndarray, v0: np.ndarray, candidates: np.ndarray,
          kin: Kinematics, lookahead_s: float, room_up_m: float = np.inf, room_down_m: float = np.inf,
          turn_radps: np.ndarray | None = None) -> Paths:
    """The relative paths ``bands`` tests (its arguments of the same names)."""
    rel_pos, intruder_vel = np.atleast_2d(rel_pos).astype(float), np.atleast_2d(intruder_vel).astype(float)
    candidates, v0 = np.atleast_2d(candidates).astype(float), np.asarray(v0, dtype=float)
    c = len(candidates)
    if not len(rel_pos):
        return Paths(c, None, None, None, None, None)
    start, vel, t0, t1 = _pieces(v0, candidates, kin, room_up_m, room_down_m)  # (P, C, 3) ×2, (P, C) ×2
    i_start, i_vel, s0, s1 = intruder_paths(rel_pos, intruder_vel, turn_radps, lookahead_s)  # (M, 3) ×2, (M,) ×2
    # The hold is judged until the pair diverges (its horizontal closest approach), not only over the lookahead:
    # running ahead of a slightly faster intruder along its track is free for the lookahead and a conflict later.
    # A turn's chords end within the lookahead; the last piece of each path is open.
    p, w, t0, t1, diverging = _relative(start, vel, t0, t1, i_start, i_vel, s0, s1, float(lookahead_s))
    # each component of every pair one contiguous block: the ranking's numpy on p[..., 0] and the like runs on
    # contiguous memory (broadcast over a last axis of 3, a subtraction alone took 3.5× as long)
    return Paths(c, p.transpose(1, 2, 3, 0), w.transpose(1, 2, 3, 0), t0, t1, diverging)  # np.moveaxis's view


@kernel(f8(A3, A3, A2, A2, A2, A2, A1, A1, f8, i8, i8, A4, A4, A3, A3), inline=True)
def _pair(start: np.ndarray, vel: np.ndarray, t0: np.ndarray, t1: np.ndarray, i_start: np.ndarray,
          i_vel: np.ndarray, s0: np.ndarray, s1: np.ndarray, lookahead_s: float, c: int, m: int, p: np.ndarray,
          w: np.ndarray, a: np.ndarray, b: np.ndarray) -> float:
    """``_relative``'s pair of own candidate ``c`` and intruder piece ``m`` into column ``c`` of ``p``, ``w``
    (3, P, C, M), ``a``, ``b`` (P, C, M); its horizontal closest approach on the hold (0 for a turn's chord)."""
    n_p = t0.shape[0]
    for k in range(n_p):
        for i in range(3):
            p[i, k, c, m] = i_start[m, i] - start[k, c, i]
            w[i, k, c, m] = i_vel[m, i] - vel[k, c, i]
    h = n_p - 1  # the last piece: the hold's horizontal velocity (level once the room is used)
    ww = w[0, h, c, m] * w[0, h, c, m] + w[1, h, c, m] * w[1, h, c, m]
    t_cpa = -(p[0, h, c, m] * w[0, h, c, m] + p[1, h, c, m] * w[1, h, c, m]) / ww if ww > 1e-9 else 0.0
    if not np.isinf(s1[m]):
        t_cpa = 0.0
    horizon = nan_max(t_cpa, lookahead_s)
    for k in range(n_p):
        a[k, c, m] = nan_min(nan_max(t0[k, c], s0[m]), horizon)
        b[k, c, m] = nan_min(nan_min(t1[k, c], s1[m]), horizon)
    return t_cpa


@kernel(types.Tuple((C4, C4, C3, C3, C1))(A3, A3, A2, A2, A2, A2, A1, A1, f8))
def _relative(start: np.ndarray, vel: np.ndarray, t0: np.ndarray, t1: np.ndarray, i_start: np.ndarray,
              i_vel: np.ndarray, s0: np.ndarray, s1: np.ndarray, lookahead_s: float) -> tuple:
    """``paths``' pairs: intruder piece − own piece (3, P, C, M) for positions and velocities, their common
    windows (P, C, M), cut at the pair's horizon (its horizontal closest approach on the hold, at least the
    lookahead), and per candidate the latest such approach (C,)."""
    n_p, n_c, n_m = t0.shape[0], t0.shape[1], s0.shape[0]
    p, w = np.empty((3, n_p, n_c, n_m)), np.empty((3, n_p, n_c, n_m))
    a, b = np.empty((n_p, n_c, n_m)), np.empty((n_p, n_c, n_m))
    diverging = np.empty(n_c)
    for c in range(n_c):
        latest = 0.0
        for m in range(n_m):
            t_cpa = _pair(start, vel, t0, t1, i_start, i_vel, s0, s1, lookahead_s, c, m, p, w, a, b)
            latest = nan_max(latest, nan_max(t_cpa, 0.0))
        diverging[c] = latest
    return p, w, a, b, diverging


def bands(rel_pos: np.ndarray, intruder_vel: np.ndarray, v0: np.ndarray, candidates: np.ndarray,
          kin: Kinematics, radius_m: float, half_height_m: float, lookahead_s: float,
          rank_all: bool = False, room_up_m: float = np.inf, room_down_m: float = np.inf,
          rank: bool = True, turn_radps: np.ndarray | None = None, first_entry: bool = True) -> Bands:
    """``rank``: with no candidate free, rank them (``clearance``, ``spread``); False leaves both None (a first
    try whose ranking would not be used). ``rank_all``: rank even when some are free. ``turn_radps``: per
    intruder, the turn it is seen flying (clockwise positive, 0: straight): it is judged along that turn
    (``intruder_paths``). ``first_entry`` False (with ``rank`` False): only which candidates are free is asked
    — ``entry_s`` is NaN where not free — and a candidate's pieces stop being tested once one enters (the hold
    first, where most conflicts are): the same ``free``, for a fraction of the work."""
    return bands_of(paths(rel_pos, intruder_vel, v0, candidates, kin, lookahead_s, room_up_m, room_down_m,
                          turn_radps), radius_m, half_height_m, rank_all, rank, first_entry)


def bands_of(pp: Paths, radius_m: float, half_height_m: float, rank_all: bool = False, rank: bool = True,
             first_entry: bool = True, only: np.ndarray | None = None) -> Bands:
    """``bands`` on paths already built (``paths``), for the cylinder ``radius_m`` × ``half_height_m``.
    ``only`` (C,) bool, with ``rank`` and ``first_entry`` False: the candidates that can be free at all (free
    of a cylinder inside this one, say); the others are not tested, not free, entry NaN."""
    c = pp.count
    if pp.p is None:
        free = np.ones(c, bool) if only is None else only.copy()
        return Bands(free, np.where(free, np.inf, np.nan), np.zeros(c), np.full(c, np.inf), np.full(c, np.inf))
    p, w, t0, t1, diverging = pp.p, pp.w, pp.t0, pp.t1, pp.diverging
    if only is not None and (rank or first_entry or rank_all):
        raise ValueError("bands_of: only= asks which are free, without ranking or first entries")
    if not (first_entry or rank_all):
        free = _free_of(p, w, t0, t1, np.ones(c, dtype=bool) if only is None else only, radius_m, half_height_m)
        entry = np.where(free, np.inf, np.nan)
        if free.any() or not rank:
            return Bands(free, entry, diverging, None)
        if pp.crowded:
            return _ranked_in_a_crowd(p, w, t0, t1, radius_m, half_height_m, free, entry, diverging)
    entry = _first_entry(p, w, t0, t1, np.ones(c, dtype=bool), radius_m, half_height_m)
    free = np.isinf(entry)
    if (free.any() or not rank) and not rank_all:
        return Bands(free, entry, diverging, None)
    scale = np.array([radius_m, radius_m, half_height_m])
    apart = t0 > t1  # an own piece and a turn's chord that do not overlap in time
    deep = np.where(apart, np.inf, _least_cylinder_distance(p, w, t0, t1, radius_m, half_height_m)).min(axis=(0, 2))
    shallow = deep >= deep.max() - RECOVERY_STEP  # only these are ranked further
    near = np.full(c, -np.inf)
    near[shallow] = np.where(apart[:, shallow], np.inf, _least_scaled(p[:, shallow], w[:, shallow], t0[:, shallow],
                                                                      t1[:, shallow], scale)).min(axis=(0, 2))
    return Bands(free, entry, diverging, deep, near)


# The intruders a crowd's ranking is first worked out against (``_ranked_in_a_crowd``): the nearest, scaled.
_FIRST_RANKED = 8


def _ranked_in_a_crowd(p: np.ndarray, w: np.ndarray, t0: np.ndarray, t1: np.ndarray, r_m: float, h_m: float,
                       free: np.ndarray, entry: np.ndarray, diverging: np.ndarray) -> Bands:
    """``bands_of``'s ranking with nothing free, in a crowd, with the same answer for less work: a candidate's
    depth is its least over the intruders, so against the nearest few it is an upper bound; a candidate whose
    bound is below the depth of the one bounded best (computed exactly), less ``RECOVERY_STEP``, can be neither
    the shallowest nor within a step of it, and is not worked out further. ``clearance`` is exact where it
    ranks (within ``RECOVERY_STEP`` of the best) and an upper bound below that elsewhere; ``entry_s`` (the
    ranking's tie-break, after the spread) is worked out only where it can break a tie — the candidates of the
    largest spread —, NaN elsewhere."""
    apart = t0 > t1
    here = p[0, 0]  # the pieces start at t = 0 from where the pair is now: the same for every candidate
    scaled = np.maximum(np.hypot(here[:, 0], here[:, 1]) / r_m, np.abs(here[:, 2]) / h_m)
    first = np.zeros(p.shape[2], dtype=bool)
    first[np.argsort(scaled, kind="stable")[:_FIRST_RANKED]] = True
    # The response (piece 0) flies v0 whatever the candidate: worked out once, for the first candidate, when its
    # windows are the same for all (the lookahead outlasts the response, as it does) — a sixth of the work.
    shared = bool((t0[0] == t0[0, :1]).all() and (t1[0] == t1[0, :1]).all())
    own = slice(1, None) if shared else slice(None)  # the pieces worked out per candidate
    response = [x[:1, :1] for x in (p, w, t0, t1, apart)]

    def least(f, pc, wc, a, b, gap, which=slice(None)) -> np.ndarray:
        """min over pieces and intruders of ``f`` (np.inf where a piece and a chord do not overlap in time),
        per candidate; the response's, shared, folded in."""
        out = np.where(gap, np.inf, f(pc, wc, a, b)).min(axis=(0, 2))
        if shared:
            r = [x[:, :, which] for x in response]
            out = np.minimum(out, np.where(r[4], np.inf, f(*r[:4])).min())
        return out

    def lcd(pc, wc, a, b):
        return _least_cylinder_distance(pc, wc, a, b, r_m, h_m)

    every = slice(None)
    bound = least(lcd, *(_take(x[own], every, first) for x in (p, w, t0, t1, apart)), which=first)  # ≥ the depth
    best = int(np.argmax(bound))
    floor = least(lcd, *(_take(x[own], [best], every) for x in (p, w, t0, t1, apart)))[0] - RECOVERY_STEP
    kept = np.flatnonzero(bound >= floor)  # the shallowest are among these: worked out against every intruder
    sub = [_take(x[own], kept, every) for x in (p, w, t0, t1, apart)]  # one copy each, for the rest of the ranking
    deep = bound.copy()
    deep[kept] = least(lcd, *sub)  # the least over every intruder: what the bound was one of
    shallow = deep >= deep.max() - RECOVERY_STEP  # all of them kept (the floor is at most the best less the step)
    inner = shallow[kept]
    if not inner.all():
        sub = [_take(x, inner, every) for x in sub]
    scale = np.array([r_m, r_m, h_m])
    near = np.full(len(deep), -np.inf)
    near[shallow] = least(lambda *x: _least_scaled(*x, scale), *sub)
    tie = near == near.max()  # the entry decides only among these (decision.py: spread, then entry)
    at = tie[shallow]
    entry = entry.copy()
    entry[tie] = least(lambda *x: _entry(*x, r_m, h_m), *(_take(x, at, every) for x in sub))
    return Bands(free, entry, diverging, deep, near)


def _take(x: np.ndarray, cand, which) -> np.ndarray:
    """``x[:, cand][:, :, which]`` (pieces × candidates × intruders, each an index, mask or slice of its own
    axis), a (…, 3) array of ``paths``' kept component first: indexed as it lies, the copy stays contiguous
    per component."""
    if x.ndim == 3:
        return x[:, cand][:, :, which]
    return np.moveaxis(np.moveaxis(x, -1, 0)[:, :, cand][:, :, :, which], 0, -1)


# A turn seen is judged flown on through this much more heading, then straight (measured, docs/EVALUATION.md:
# 90° and 45° lost more encounters than they saved — most turns end sooner —, 30° and 15° saved a few).
TURN_LIMIT_RAD = np.radians(30.0)
TURN_CHORD_RAD = np.radians(15.0)  # its chords: the arc strays R(1 − cos 7.5°) inside, 9 m at 60 m/s and 3°/s


def intruder_paths(rel_pos: np.ndarray, vel: np.ndarray, turn_radps: np.ndarray | None,
                   lookahead_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Each intruder's path: straight, or for a turning one along its turn (flown on for the lookahead or
    ``TURN_LIMIT_RAD``, whichever ends first, then straight) as chords of the arc. Stacked pieces (straight
    intruders first): back-projected starts (M, 3) and velocities (M, 3), valid over [s0, s1] (M,). Without
    turns, the intruders themselves over [0, ∞). (Judging a turning intruder both straight and turning was
    measured too: it leaves nothing free more often and lost more than it saved.)"""
    n = len(rel_pos)
    opened = (np.zeros(n), np.full(n, np.inf))
    if turn_radps is None or not np.any(turn_radps):
        return rel_pos, vel, *opened
    straight = turn_radps == 0
    starts, vels, s0s, s1s = [rel_pos[straight]], [vel[straight]], [opened[0][straight]], [opened[1][straight]]
    for k in np.flatnonzero(turn_radps):
        omega = float(turn_radps[k])
        duration = min(lookahead_s, TURN_LIMIT_RAD / abs(omega))
        chords = max(1, int(np.ceil(abs(omega) * duration / TURN_CHORD_RAD)))
        t = np.linspace(0.0, duration, chords + 1)
        heading, speed = np.arctan2(vel[k, 1], vel[k, 0]), float(np.hypot(vel[k, 0], vel[k, 1]))
        along = heading + omega * t
        radius = speed / omega  # signed: dn/dt = V cos ψ, de/dt = V sin ψ, ψ = ψ0 + ω t
        pos = np.column_stack([rel_pos[k, 0] + radius * (np.sin(along) - np.sin(heading)),
                               rel_pos[k, 1] - radius * (np.cos(along) - np.cos(heading)),
                               rel_pos[k, 2] + vel[k, 2] * t])
        v = np.diff(pos, axis=0) / np.diff(t)[:, None]
        v_out = np.array([speed * np.cos(along[-1]), speed * np.sin(along[-1]), vel[k, 2]])
        v = np.concatenate([v, v_out[None]])
        starts.append(pos - v * t[:, None])
        vels.append(v)
        s0s.append(t)
        s1s.append(np.append(t[1:], np.inf))
    return np.concatenate(starts), np.concatenate(vels), np.concatenate(s0s), np.concatenate(s1s)


def _pieces(v0: np.ndarray, candidates: np.ndarray, kin: Kinematics, room_up_m: float = np.inf,
            room_down_m: float = np.inf) -> tuple:
    """The own path as straight pieces, stacked: back-projected starts and velocities (P, C, 3), windows (P, C).
    The response at ``v0``, the ramp as ``_RAMP_PIECES`` chords (each exact at its ends; a chord strays at most
    |Δv|²/(8a·k²) from the curve), the hold at the candidate until its climb or descent has used the room to the
    ceiling or floor, then level at the candidate's horizontal velocity: a climb held for a whole closest-approach
    horizon would otherwise be credited with altitude the vehicle cannot reach."""
    return _own_pieces(writable(v0), writable(candidates),
                       float(kin.accel_mps2), float(kin.vertical_accel_mps2), float(kin.response_s),
                       float(room_up_m), float(room_down_m), _RAMP_PIECES)


@kernel(types.none(A1, A2, i8, f8, f8, f8, f8, f8, i8, A1, A3, A3, A2, A2, i8), inline=True)
def _own_piece(v0: np.ndarray, cands: np.ndarray, c: int, accel: float, vertical_accel: float, response_s: float,
               room_up_m: float, room_down_m: float, ramp: int, times: np.ndarray, start: np.ndarray, vel: np.ndarray,
               t0: np.ndarray, t1: np.ndarray, col: int) -> None:
    """Candidate ``c``'s pieces (``_own_pieces``) into column ``col`` of ``start``, ``vel`` (P, ·, 3) and ``t0``,
    ``t1`` (P, ·); ``times`` (P + 1,) is scratch."""
    n_p = ramp + 3
    dx, dy, dz = cands[c, 0] - v0[0], cands[c, 1] - v0[1], cands[c, 2] - v0[2]
    tm = max(np.hypot(dx, dy) / accel, abs(dz) / vertical_accel)
    times[0] = 0.0
    for j in range(ramp + 1):  # the ramp's breakpoints
        times[1 + j] = response_s + (j / ramp) * tm
    for i in range(3):
        vel[0, col, i] = v0[i]
        vel[ramp + 1, col, i] = cands[c, i]
    for j in range(ramp):
        f = (j / ramp + (j + 1) / ramp) / 2
        vel[1 + j, col, 0], vel[1 + j, col, 1], vel[1 + j, col, 2] = v0[0] + f * dx, v0[1] + f * dy, v0[2] + f * dz
    z_hold = 0.0  # down, metres: where the hold begins, the response and ramp pieces flown
    for j in range(ramp + 1):
        z_hold += vel[j, col, 2] * (times[j + 1] - times[j])
    vz = cands[c, 2]
    room = room_up_m + z_hold if vz < 0 else room_down_m - z_hold
    hold_s = max(room, 0.0) / abs(vz) if abs(vz) > 1e-9 else np.inf
    t_stop = min(times[ramp + 1] + hold_s, 1e9)  # 1e9: never (kept finite for the back-projection)
    times[ramp + 2] = t_stop
    vel[ramp + 2, col, 0], vel[ramp + 2, col, 1] = cands[c, 0], cands[c, 1]
    vel[ramp + 2, col, 2] = 0.0 if t_stop < 1e9 else vz
    # each piece's start, back-projected to t = 0
    x, y, z = 0.0, 0.0, 0.0
    for j in range(n_p):
        t0[j, col] = times[j]
        t1[j, col] = times[j + 1] if j + 1 < n_p else np.inf
        start[j, col, 0] = x - vel[j, col, 0] * times[j]
        start[j, col, 1] = y - vel[j, col, 1] * times[j]
        start[j, col, 2] = z - vel[j, col, 2] * times[j]
        if j + 1 < n_p:
            dt = min(times[j + 1] - times[j], 1e9)
            x, y, z = x + vel[j, col, 0] * dt, y + vel[j, col, 1] * dt, z + vel[j, col, 2] * dt


@kernel(types.Tuple((C3, C3, C2, C2))(A1, A2, f8, f8, f8, f8, f8, i8))
def _own_pieces(v0: np.ndarray, cands: np.ndarray, accel: float, vertical_accel: float, response_s: float,
                room_up_m: float, room_down_m: float, ramp: int) -> tuple:
    n_c, n_p = cands.shape[0], ramp + 3  # the response, the ramp's chords, the hold, level
    start, vel = np.empty((n_p, n_c, 3)), np.empty((n_p, n_c, 3))
    t0, t1 = np.empty((n_p, n_c)), np.empty((n_p, n_c))
    times = np.empty(n_p + 1)
    for c in range(n_c):
        _own_piece(v0, cands, c, accel, vertical_accel, response_s, room_up_m, room_down_m, ramp, times, start, vel,
                   t0, t1, c)
    return start, vel, t0, t1


def any_free(rel_pos: np.ndarray, intruder_vel: np.ndarray, v0: np.ndarray, candidates: np.ndarray,
             kin: Kinematics, radius_m: float, half_height_m: float, lookahead_s: float, room_up_m: float = np.inf,
             room_down_m: float = np.inf, turn_radps: np.ndarray | None = None) -> bool:
    """``bands(…, rank=False, first_entry=False).free.any()``: is any candidate free? Each candidate's path is
    built and tested in turn, and the first free one ends it — most such questions (is anything left to fly?)
    end within the first few, where ``bands`` builds every candidate's path first."""
    rel_pos, intruder_vel = np.atleast_2d(rel_pos).astype(float), np.atleast_2d(intruder_vel).astype(float)
    candidates = np.atleast_2d(candidates).astype(float)
    if not len(candidates) or not len(rel_pos):
        return bool(len(candidates))
    i_start, i_vel, s0, s1 = intruder_paths(rel_pos, intruder_vel, turn_radps, lookahead_s)
    return bool(_any_free(writable(np.asarray(v0, dtype=float)), writable(candidates), float(kin.accel_mps2),
                          float(kin.vertical_accel_mps2), float(kin.response_s), float(room_up_m), float(room_down_m),
                          _RAMP_PIECES, writable(i_start), writable(i_vel), writable(s0), writable(s1),
                          float(lookahead_s), float(radius_m), float(half_height_m)))


@kernel(types.boolean(A1, A2, f8, f8, f8, f8, f8, i8, A2, A2, A1, A1, f8, f8, f8))
def _any_free(v0: np.ndarray, cands: np.ndarray, accel: float, vertical_accel: float, response_s: float,
              room_up_m: float, room_down_m: float, ramp: int, i_start: np.ndarray, i_vel: np.ndarray,
              s0: np.ndarray, s1: np.ndarray, lookahead_s: float, r_m: float, h_m: float) -> bool:
    """``any_free``: ``_own_pieces``, ``_relative`` and ``_free_of`` one candidate at a time (the same helpers,
    the same arithmetic), until one is free."""
    n_c, n_p, n_m = cands.shape[0], ramp + 3, s0.shape[0]
    start, vel = np.empty((n_p, 1, 3)), np.empty((n_p, 1, 3))
    t0, t1 = np.empty((n_p, 1)), np.empty((n_p, 1))
    times = np.empty(n_p + 1)
    p, w = np.empty((3, n_p, 1, n_m)), np.empty((3, n_p, 1, n_m))
    a, b = np.empty((n_p, 1, n_m)), np.empty((n_p, 1, n_m))
    pc, wc = p.transpose((1, 2, 3, 0)), w.transpose((1, 2, 3, 0))  # component last, as ``paths`` gives them
    for c in range(n_c):
        _own_piece(v0, cands, c, accel, vertical_accel, response_s, room_up_m, room_down_m, ramp, times, start, vel,
                   t0, t1, 0)
        for m in range(n_m):
            _pair(start, vel, t0, t1, i_start, i_vel, s0, s1, lookahead_s, 0, m, p, w, a, b)
        entered = False
        for j in range(n_p):
            k = (n_p - 2 + j) % n_p  # ``_free_of``'s order: the hold, the level after it, the response, the ramp
            for m in range(n_m):
                if _entry_at(pc, wc, a, b, k, 0, m, r_m, h_m) < np.inf:
                    entered = True
                    break
            if entered:
                break
        if not entered:
            return True
    return False


def candidates(v0: np.ndarray, top_speed_mps: float, climb_mps: float, descent_mps: float, can_climb: bool,
               can_descend: bool, step_deg: float = 10.0, extra: tuple[np.ndarray, ...] = ()) -> np.ndarray:
    """Horizontal velocities on a polar grid (every ``step_deg``, at the top speed, half of it, and hover) with a
    climb, level flight or a descent where the altitude limits allow, the current velocity, and ``extra`` (these
    two within the same climb and descent: the current velocity may be a climb that reached the ceiling)."""
    h = _horizontal_grid(float(top_speed_mps), float(step_deg))
    vertical = [0.0] + ([-climb_mps] if can_climb else []) + ([descent_mps] if can_descend else [])
    given = np.concatenate([np.atleast_2d(np.asarray(v0, float))] + [np.atleast_2d(e) for e in extra])
    given[:, 2] = np.clip(given[:, 2], -climb_mps if can_climb else 0.0, descent_mps if can_descend else 0.0)
    out = np.empty((len(vertical) * len(h) + len(given), 3))
    for k, vz in enumerate(vertical):
        out[k * len(h):(k + 1) * len(h), :2] = h
        out[k * len(h):(k + 1) * len(h), 2] = vz
    out[len(vertical) * len(h):] = given
    return out


@functools.lru_cache(maxsize=256)
def _horizontal_grid(top_speed_mps: float, step_deg: float) -> np.ndarray:
    """``candidates``' polar grid, hover first (read-only: one array for every tick at the same top speed; the
    early take-over's question asks at the speed flown, a new one most ticks, so the circle is kept apart)."""
    speeds = np.array([top_speed_mps, 0.5 * top_speed_mps])
    h = np.concatenate([np.zeros((1, 2)), (speeds[:, None, None] * _unit_circle(step_deg)).reshape(-1, 2)])
    h.flags.writeable = False
    return h


@functools.lru_cache(maxsize=8)
def _unit_circle(step_deg: float) -> np.ndarray:
    headings = np.radians(np.arange(0.0, 360.0, step_deg))
    return np.stack([np.cos(headings), np.sin(headings)], -1)
