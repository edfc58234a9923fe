"""Seed 002's vertical logic online: look Q up for each threat, fuse over the threats, hold the action a step.

Q is interpolated multilinearly over the bins' centres (continuous everywhere inside the grid; beyond the last
centre a coordinate is held at it). A threat outside the grid on X (far, or well past) or Y is in the
model's done state: it contributes nothing. Several threats: ``"sum"`` adds their Q (every threat's cost counts,
as ACAS X's cost fusion), ``"worst"`` takes per action the lowest Q over them (the most threatened view).

The chosen acceleration is held for the model's step (1/fT, the seed's "held 1 s") and flown as a vertical-speed
setpoint: the speed at the decision plus the acceleration over the step, within the climb and descent limits,
and within what the vehicle can stop from before the altitude ceiling or floor (v² = 2·a·d).
"""

from __future__ import annotations

import bisect
import functools
import logging
import math
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import numpy as np

from ...config import ResolutionConfig
from ...detection.wellclear import NMAC
from ...guidance import vertical_room
from .model import centres
from .solve import Tables, load

log = logging.getLogger(__name__)
FUSIONS = ("sum", "worst")


def default_table_path() -> Path:
    return Path(str(resources.files(__package__) / "default.npz"))


@functools.cache
def _load(path: str) -> Tables:
    return load(path)


def _table_path(res: ResolutionConfig) -> str:
    return str(res.mdp_table or default_table_path())


def table_for(res: ResolutionConfig) -> Tables:
    """The configured table (``mdp_table``), or the one that ships; loaded once per process."""
    return _load(_table_path(res))


@functools.cache
def _lookups(path: str) -> dict[str, QLookup]:
    return {name: QLookup(t) for name, t in _load(path).tables.items()}


def mismatch(table: Tables, res: ResolutionConfig) -> str:
    """How the table's vehicle differs from the configured one ("" when it does not)."""
    p, notes = table.params, []
    lo, hi = p.own_vy_edges_mps[0], p.own_vy_edges_mps[-1]
    if not (math.isclose(-lo, res.descent_speed_mps) and math.isclose(hi, res.climb_speed_mps)):
        notes.append(f"built for descent {-lo:g} / climb {hi:g} m/s, configured "
                     f"{res.descent_speed_mps:g} / {res.climb_speed_mps:g}")
    if not math.isclose(p.own_accel_mps2, res.vertical_accel_mps2):
        notes.append(f"built for {p.own_accel_mps2:g} m/s² vertical acceleration, configured "
                     f"{res.vertical_accel_mps2:g}")
    return "; ".join(notes)


class QLookup:
    """Q(state, ·) by multilinear interpolation over the bin centres; vectorised over states."""

    def __init__(self, table) -> None:  # a solve.Table
        p = table.params
        self.params = p
        self.centres = [centres(e) for e in p.edges]
        self._index = [np.arange(len(c), dtype=float) for c in self.centres]
        shape = p.shape
        self._q = np.ascontiguousarray(table.q.reshape(-1, p.n_actions), dtype=np.float64)
        self._q_grid = self._q.reshape(shape + (p.n_actions,))  # the same memory, indexed by cell
        strides = np.cumprod((1,) + shape[::-1])[:-1][::-1]  # C order over the state dims
        self._strides = strides
        bits = np.array(np.meshgrid(*[[0, 1]] * len(shape), indexing="ij")).reshape(len(shape), -1).T  # (32, 5)
        self._bits = bits
        self._corner_offsets = bits @ strides
        # per dimension, for the single-state path: centres, first and last centre, last cell
        self._dims = [(c.tolist(), float(c[0]), float(c[-1]), len(c) - 2) for c in self.centres]

    def one(self, state) -> np.ndarray:
        """Q of one state (5 floats): the same interpolation in plain Python up to the gather, as the tick
        mostly sees a single threat and numpy's per-call cost dominates there (≈ 8 µs against ≈ 30)."""
        cell, fracs = [], []
        for v, (c, first, final, last) in zip(state, self._dims):
            if v <= first:  # held at the end centres
                i, f = 0, 0.0
            elif v >= final:
                i, f = last, 1.0
            else:
                i = bisect.bisect_right(c, v) - 1
                f = (v - c[i]) / (c[i + 1] - c[i])
            fracs.append(f)
            cell.append(slice(i, i + 2))
        a, b, c, d, e = fracs  # the 32 corners' weights in C order: (a, b) outer (c, d, e)
        ab = ((1.0 - a) * (1.0 - b), (1.0 - a) * b, a * (1.0 - b), a * b)
        cd = ((1.0 - c) * (1.0 - d), (1.0 - c) * d, c * (1.0 - d), c * d)
        f = 1.0 - e
        cde = (cd[0] * f, cd[0] * e, cd[1] * f, cd[1] * e, cd[2] * f, cd[2] * e, cd[3] * f, cd[3] * e)
        # contracted in two stages, (a, b) then (c, d, e): fewer Python products than the 32 corner weights
        by_ab = np.array(ab).dot(self._q_grid[tuple(cell)].reshape(4, -1))
        return np.array(cde).dot(by_ab.reshape(8, -1))

    def __call__(self, states: np.ndarray) -> np.ndarray:
        """``states`` (N, 5) in the table's units and order → Q (N, n_actions)."""
        s = np.atleast_2d(np.asarray(states, dtype=float))
        base = np.zeros(len(s), dtype=np.int64)
        frac = np.empty_like(s)
        for d, c in enumerate(self.centres):
            at = np.interp(s[:, d], c, self._index[d])  # the fractional bin index, held at the ends
            i = np.minimum(at.astype(np.int64), len(c) - 2)
            frac[:, d] = at - i
            base += i * self._strides[d]
        # weight of each corner: Π over dims of frac (bit 1) or 1 − frac (bit 0)
        w = np.where(self._bits[None, :, :], frac[:, None, :], 1.0 - frac[:, None, :]).prod(axis=2)  # (N, 32)
        corners = self._q[base[:, None] + self._corner_offsets[None, :]]  # (N, 32, A)
        return np.einsum("nc,nca->na", w, corners)


def encounter_states(rel_ned: np.ndarray, intruder_v_ned: np.ndarray, own_v_ned: np.ndarray) -> np.ndarray:
    """Each threat in the model's coordinates: (X along-track m, Y up m, closure m/s, intruder Vy up, own Vy up)."""
    rel = np.atleast_2d(rel_ned)
    vel = np.atleast_2d(intruder_v_ned)
    own = np.asarray(own_v_ned, dtype=float)
    v_rel = vel[:, :2] - own[:2]  # intruder relative to us, horizontal
    closure = np.hypot(v_rel[:, 0], v_rel[:, 1])
    with np.errstate(invalid="ignore", divide="ignore"):
        along = -np.einsum("ij,ij->i", rel[:, :2], v_rel) / closure  # distance to go to the horizontal CPA
    along = np.where(closure > 1e-6, along, np.hypot(rel[:, 0], rel[:, 1]))
    return np.column_stack([along, -rel[:, 2], closure, -vel[:, 2], np.full(len(rel), -own[2])])


def encounter_state(rel_ned, intruder_v_ned, own_v_ned) -> tuple[float, float, float, float, float]:
    """``encounter_states`` for one threat, in plain floats (the tick's usual case)."""
    rn, re, rd = _floats(rel_ned)
    vn, ve, vd = _floats(intruder_v_ned)
    on, oe, od = _floats(own_v_ned)
    un, ue = vn - on, ve - oe
    closure = math.hypot(un, ue)
    along = -(rn * un + re * ue) / closure if closure > 1e-6 else math.hypot(rn, re)
    return along, -rd, closure, -vd, -od


def _floats(v) -> list[float]:
    # tolist: numpy scalars one by one cost more; a float array as it is (the tick's), anything else converted
    return v.tolist() if type(v) is np.ndarray and v.dtype == np.float64 else np.asarray(v, dtype=float).tolist()


@dataclass(frozen=True, slots=True)
class VerticalChoice:
    vd_mps: float  # the setpoint, NED (positive down)
    accel_mps2: float  # the MDP's action (up positive)
    threats: int  # how many threats were in the model's grid
    held: bool  # the action chosen earlier, still held


# Within this of the ceiling (floor) mid-manoeuvre the vehicle is there: plan on without that direction.
AT_LIMIT_M = 1.0
# The separation at the closest approach that makes a sense good enough to keep to (``variant``): the NMAC's
# 100 ft and half as much again for what the straight-line projection of a threat's climb cannot know.
ADEQUATE_M = 1.5 * NMAC.vertical_m
# A threat's vertical speed within this is taken as level when the sense is chosen: a level aircraft's tracked
# vertical speed reads up to ~0.9 m/s at a take-over (NACv-style noise), 10–40 m over the minute looked ahead.
LEVEL_VY_MPS = 1.0


def steady(states: np.ndarray) -> np.ndarray:
    """``states`` with every vertical speed within ``LEVEL_VY_MPS`` taken as level."""
    out = np.array(states, dtype=float)
    out[np.abs(out[:, 3]) <= LEVEL_VY_MPS, 3] = 0.0
    return out


def reach_m(v0_mps: float, v_max_mps: float, accel_mps2: float, t_s: float) -> float:
    """How far the vehicle moves one way in ``t_s`` from vertical speed ``v0_mps`` (that way positive),
    accelerating at ``accel_mps2`` to ``v_max_mps``."""
    v0, t = min(v0_mps, v_max_mps), max(t_s, 0.0)
    t_acc = min(t, (v_max_mps - v0) / accel_mps2)
    d = v0 * t_acc + 0.5 * accel_mps2 * t_acc ** 2 + v_max_mps * (t - t_acc)
    return d


class MdpVertical:
    """The MDP's vertical-speed setpoint for the threats of one tick. Plain data and ``now``."""

    def __init__(self, res: ResolutionConfig, tables: Tables | None = None) -> None:
        self._res = res
        if tables is None:  # the configured table's lookups are shared by every decider in the process
            path = _table_path(res)
            self.tables, self._lookups = _load(path), _lookups(path)
        else:
            self.tables, self._lookups = tables, {name: QLookup(t) for name, t in tables.tables.items()}
        self.params = self.tables.params
        self._x_range, self._y_top = self.params.edges[0][[0, -1]], self.params.edges[1][-1]
        self._actions = self.params.actions_mps2
        self._steps = self._actions * self.params.step_s  # each action's change of vertical speed over its hold
        self._steps_list, self._actions_list = self._steps.tolist(), self._actions.tolist()
        if self._actions_list != sorted(self._actions_list):  # the single-threat path relies on the order
            raise ValueError(f"MDP table {self.params.digest()}: actions not in ascending order")
        self._x_range_f, self._y_top_f = tuple(self._x_range.tolist()), float(self._y_top)
        self._fusion = res.mdp_fusion
        if self._fusion not in FUSIONS:
            raise ValueError(f"mdp_fusion: got {self._fusion!r}, expected one of {', '.join(FUSIONS)}")
        note = mismatch(self.tables, res)
        if note:
            log.warning("MDP table %s: %s", self.params.digest(), note)
        self._held: tuple[float, float, float, int] | None = None  # (since, accel, target climb m/s, threats)
        self._variant: str | None = None  # the table this manoeuvre plans with (``variant``)

    def reset(self) -> None:
        self._held = None
        self._variant = None

    def inside(self, states: np.ndarray) -> np.ndarray:
        """The threats the model covers: inside the grid on X (from closing to just past) and Y."""
        (x_lo, x_hi), y_top = self._x_range, self._y_top
        return (states[:, 0] >= x_lo) & (states[:, 0] <= x_hi) & (np.abs(states[:, 1]) <= y_top) \
            & np.isfinite(states).all(axis=1)

    def variant(self, own_alt_rel_m: float, states: np.ndarray | None = None) -> str:
        """The table for the vertical room the vehicle has. The tables do not know the room: the full one plans
        climbs past the ceiling and descents through the floor. So when a manoeuvre starts, the separation each
        direction can open against every threat by its closest approach (``states``: the threats inside the
        grid) is worked out with and without the room. Where the room cuts neither short, the full table plans.
        Otherwise the manoeuvre keeps to one sense, chosen as TCAS chooses it: away from the threats (not
        crossing their altitude) when that opens at least ``ADEQUATE_M``, else the sense that opens more — each
        with the threats holding their vertical speed, one within ``LEVEL_VY_MPS`` taken as level (a level
        aircraft's measured vertical speed, projected over the minute the model looks ahead, moves it 10–40 m
        and picked the sense crossing it). The choice is kept: chosen afresh each tick, a vehicle just below the
        ceiling flipped tables with every metre and dithered level into an NMAC. No reversal: against threats
        that level off after a climb it was a coin flip (docs/MDP.md). The full table gives way only at the
        ceiling or floor itself, where its plan to go on is no longer possible."""
        res = self._res
        if self._variant is None:
            self._variant = self._first_variant(own_alt_rel_m, states)
        elif self._variant == "full":
            above, below = res.max_alt_rel_m - own_alt_rel_m, own_alt_rel_m - res.min_alt_rel_m
            if min(above, below) < AT_LIMIT_M:
                self._variant = "no_climb" if above < below else "no_descent"
        return self._variant

    def _first_variant(self, own_alt_rel_m: float, states: np.ndarray) -> str:
        (up, up_free), (down, down_free) = self.separations(own_alt_rel_m, states)
        if up >= up_free - 1e-6 and down >= down_free - 1e-6:
            return "full"
        level = steady(states)
        (up, _), (down, _) = self.separations(own_alt_rel_m, level)
        if (level[:, 1] < 0).all() and up >= ADEQUATE_M:  # every threat below: climbing does not cross
            return "no_descent"
        if (level[:, 1] > 0).all() and down >= ADEQUATE_M:
            return "no_climb"
        return "no_descent" if up > down else "no_climb"

    def separations(self, own_alt_rel_m: float, states: np.ndarray | None
                    ) -> tuple[tuple[float, float], tuple[float, float]]:
        """((climb, climb without the ceiling), (descent, descent without the floor)): the least vertical
        separation over the threats (``states``, the model's coordinates) at their closest approach when the
        vehicle climbs (descends) from now as fast as it can, each threat holding its vertical speed. With no
        threat given: the room, and no limit."""
        res = self._res
        above, below = res.max_alt_rel_m - own_alt_rel_m, own_alt_rel_m - res.min_alt_rel_m
        if states is None or not len(states):
            return (above, math.inf), (below, math.inf)
        a = self.params.own_accel_mps2
        up, up_free, down, down_free = math.inf, math.inf, math.inf, math.inf
        for x, y, closure, vy, own_vy in np.asarray(states, dtype=float):
            t = x / closure if closure > 1e-6 and x > 0 else 0.0
            y_cpa = y + vy * t  # its height above where we are now, then, holding its vertical speed
            climb, descent = reach_m(own_vy, res.climb_speed_mps, a, t), reach_m(-own_vy, res.descent_speed_mps, a, t)
            up, up_free = min(up, min(climb, above) - y_cpa), min(up_free, climb - y_cpa)
            down, down_free = min(down, min(descent, below) + y_cpa), min(down_free, descent + y_cpa)
        return (up, up_free), (down, down_free)

    def q(self, states: np.ndarray, variant: str = "full", inside: np.ndarray | None = None) -> np.ndarray:
        """Fused Q over ``states`` (those inside the grid); zeros when none is."""
        ins = self.inside(states) if inside is None else inside
        if not ins.any():
            return np.zeros(self.params.n_actions)
        lookup = self._lookups[variant]
        if len(states) == 1:
            return lookup.one(states[0])
        q = lookup(states[ins] if not ins.all() else states)
        return q.sum(axis=0) if self._fusion == "sum" else q.min(axis=0)

    def choose(self, now_s: float, rel_ned: np.ndarray, intruder_v_ned: np.ndarray, own_v_ned: np.ndarray,
               own_alt_rel_m: float) -> VerticalChoice:
        """The vertical-speed setpoint for this tick. With no threat in the grid, level off."""
        res, p = self._res, self.params
        climb_now = -float(own_v_ned[2])
        up, down = vertical_room(own_alt_rel_m, res)
        held = self._held
        if held is not None and now_s - held[0] < p.step_s - 1e-9:
            target = min(max(held[2], -down), up)
            return VerticalChoice(-target, held[1], held[3], True)
        if len(rel_ned) == 1:  # the usual case, in plain floats
            return self._choose_one(now_s, encounter_state(rel_ned[0], intruder_v_ned[0], own_v_ned), climb_now,
                                    up, down, own_alt_rel_m)
        else:
            states = encounter_states(rel_ned, intruder_v_ned, own_v_ned)
            ins = self.inside(states)
        n_in = int(ins.sum())
        acts = self._actions
        targets = np.minimum(np.maximum(climb_now + self._steps, -res.descent_speed_mps), res.climb_speed_mps)
        if n_in == 0:
            k = int(np.argmin(np.abs(targets)))  # nothing to avoid: towards level flight
        else:
            q = self.q(states, self.variant(own_alt_rel_m, states[ins]), ins)
            feasible = (targets <= up + 1e-6) & (targets >= -down - 1e-6)
            if feasible.any():
                k = int(np.argmax(np.where(feasible, q, -np.inf)))
            else:  # past what it can stop from: the action that turns back hardest
                k = int(np.argmin(acts)) if climb_now > up else int(np.argmax(acts))
        target = float(min(max(targets[k], -down), up))
        self._held = (now_s, float(acts[k]), target, n_in)
        return VerticalChoice(-target, float(acts[k]), n_in, False)

    def _choose_one(self, now_s: float, one: tuple, climb_now: float, up: float, down: float,
                    own_alt_rel_m: float) -> VerticalChoice:
        """``choose`` against a single threat, in plain floats: the same choice (a test holds them equal)."""
        res = self._res
        (x_lo, x_hi), y_top = self._x_range_f, self._y_top_f
        lo, hi, steps = -res.descent_speed_mps, res.climb_speed_mps, self._steps_list
        if not (x_lo <= one[0] <= x_hi and abs(one[1]) <= y_top and all(map(math.isfinite, one))):
            targets = [hi if (t := climb_now + step) > hi else lo if t < lo else t for step in steps]
            k = min(range(len(targets)), key=lambda j: (abs(targets[j]), j))  # nothing to avoid: towards level
            n_in = 0
        else:
            n_in = 1
            lookup = self._lookups[self.variant(own_alt_rel_m, np.array([one]) if self._variant is None else None)]
            # The targets clip(climb_now + step) are nondecreasing in the action (the accelerations are sorted),
            # so the feasible actions are one run of them, found on the steps: a bound beyond the clip admits all.
            floor_, ceiling = -down - 1e-6, up + 1e-6
            first = 0 if floor_ <= lo else bisect.bisect_left(steps, floor_ - climb_now)
            end = len(steps) if ceiling >= hi else bisect.bisect_right(steps, ceiling - climb_now)
            if first < end:
                q = lookup.one(one)
                k = int(q.argmax()) if end - first == len(q) else first + int(q[first:end].argmax())  # first of ties
            else:  # past what it can stop from: the action that turns back hardest
                k = 0 if climb_now > up else len(steps) - 1
        accel = self._actions_list[k]
        t = climb_now + steps[k]
        t = hi if t > hi else lo if t < lo else t
        target = up if t > up else -down if t < -down else t
        self._held = (now_s, accel, target, n_in)
        return VerticalChoice(-target, accel, n_in, False)
