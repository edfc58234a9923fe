"""Seed 002's MDP for vertical collision avoidance: its state space, actions, costs and transitions. Pure numpy.

The encounter is seen in the seed's relative coordinate system, the vertical plane of the horizontal relative
track: X — horizontal distance to the intruder along that track, positive while it closes (the horizontal miss
is not in the state: the model treats every encounter as one that passes through, which errs towards
manoeuvring); Y — the intruder's height above us; the closure rate; the intruder's vertical speed; our vertical
speed. Each dimension is cut into non-uniform bins; a state is a 5-orthotope (a box). Start and done states,
one per own-vertical-speed bin, model flight before and after the encounter.

Actions (the seed's Action Space): 17 vertical accelerations spread evenly over ± the vehicle's limit (the seed's
±8 ft/s² is its aircraft's ±0.25 g; ours is ``own_accel_mps2``), each held for ``step_s`` (the controller
period 1/fT).

Costs (the seed's Reward Model, as negative rewards): ``collision_cost`` when the intruder is in a bin whose
closed X and Y intervals both touch the origin; ``protected_cost`` when its bin overlaps the protected volume
(|X| < ``protected_horizontal_m`` and |Y| < ``protected_vertical_m``); a level-flight penalty linear in the
centre of our vertical-speed bin, ``level_penalty`` at the largest.

Transitions (the seed's State-Transition Model): for each pair of intruder accelerations (closure, vertical),
probabilities multiplied, the vertices of the state's box move for one step under our action; the box they
span, B, overlaps each bin by a fraction — Pr(s' | s, a, a_o) — and what leaves the grid goes to done. As B is
a box, its overlap with a bin is the product of the overlaps of its edges per dimension: the transition factors
into one small matrix per dimension, which is what makes value iteration over the whole space cheap
(``solve.py``).

Where the seed is silent, chosen here (docs/MDP.md): the bin edges below (SI units, sized for a small drone
against general aviation with the small-UAS well clear as the protected volume: 2000 ft, 250 ft); the intruder
accelerates −1, 0 or +1 m/s² along the closure (probabilities ¼, ½, ¼) and −0.5, 0 or +0.5 m/s² vertically
(0.1, 0.8, 0.1: with coarse vertical-speed bins the box method spreads the speed faster than the model does);
a discount of 0.995 per step (encounters that hover at zero closure never leave the grid; a stronger discount
makes a collision 40 s ahead look cheap); our vertical speed is held to the grid's ends (the climb and descent
limits) and our displacement over a step is the mean of the speeds at its ends. One departure from the seed's
numbers, not its structure: the collision cost is ten times the protected-volume cost (the seed has both
−1000). A drone climbing at 2.5 m/s cannot leave a 250 ft volume in the time general aviation gives it, so with
equal costs the volume's unavoidable cost drowns the difference between passing 30 m apart and colliding.
The level-flight penalty is 0.5 per step at the climb limit (2.0 until 2026-12-23): with 2.0 the table waited
out a crossing descent until the last seconds its model allowed, and the real vehicle's lag and the track's
noise left it short (the generator's enc000706); 0.5 and 0.2 resolved the same encounters.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import asdict, dataclass, fields, replace

import numpy as np

FOOT_M = 0.3048
_EPS = 1e-9

# X: along-track distance to the horizontal closest approach, m (positive: closing)
X_EDGES_M = (-600.0, -300.0, -152.4, 0.0, 152.4, 300.0, 450.0, 609.6, 800.0, 1000.0, 1250.0, 1500.0, 1800.0,
             2100.0, 2500.0, 3000.0, 3500.0, 4200.0)
# Y: intruder height above ours, m; the bins touching zero are the NMAC's 100 ft, 76.2 m is the well clear's 250 ft
Y_EDGES_M = (-250.0, -200.0, -160.0, -125.0, -100.0, -76.2, -50.0, -30.48, 0.0, 30.48, 50.0, 76.2, 100.0, 125.0,
             160.0, 200.0, 250.0)
CLOSURE_EDGES_MPS = (0.0, 10.0, 20.0, 35.0, 50.0, 70.0, 100.0)
INTRUDER_VY_EDGES_MPS = (-10.0, -5.0, -2.0, -0.5, 0.5, 2.0, 5.0, 10.0)  # up positive
OWN_VY_EDGES_MPS = (-1.5, -0.9, -0.3, 0.3, 0.9, 1.5, 2.1, 2.5)  # its ends: descent and climb limits (config)


@dataclass(frozen=True, slots=True)
class MdpParams:
    x_edges_m: tuple[float, ...] = X_EDGES_M
    y_edges_m: tuple[float, ...] = Y_EDGES_M
    closure_edges_mps: tuple[float, ...] = CLOSURE_EDGES_MPS
    intruder_vy_edges_mps: tuple[float, ...] = INTRUDER_VY_EDGES_MPS
    own_vy_edges_mps: tuple[float, ...] = OWN_VY_EDGES_MPS
    own_accel_mps2: float = 1.0  # the vehicle's vertical acceleration limit (config vertical_accel_mps2)
    n_actions: int = 17
    step_s: float = 1.0  # 1/fT: an action is held this long
    protected_horizontal_m: float = 2000 * FOOT_M
    protected_vertical_m: float = 250 * FOOT_M
    collision_cost: float = 10000.0  # the seed's 1000, ×10: see below
    protected_cost: float = 1000.0
    level_penalty: float = 0.5  # per step, at the largest |own vertical speed| bin centre (was 2.0: see above)
    closure_accel_mps2: tuple[float, ...] = (-1.0, 0.0, 1.0)
    vertical_accel_mps2: tuple[float, ...] = (-0.5, 0.0, 0.5)
    closure_accel_probs: tuple[float, ...] = (0.25, 0.5, 0.25)
    vertical_accel_probs: tuple[float, ...] = (0.1, 0.8, 0.1)  # GA mostly holds its vertical speed
    discount: float = 0.995
    start_stay_prob: float = 0.9  # a start state stays a start state; else it enters the grid at its own Vy
    residual_tol: float = 0.1  # value iteration stops when the Bellman residual (max |ΔV|) is below this
    max_sweeps: int = 2000

    def __post_init__(self) -> None:
        for f in fields(self):  # one spelling per value (1 and 1.0 alike), so the digest is the model's
            val = getattr(self, f.name)
            if isinstance(val, (tuple, list)):
                object.__setattr__(self, f.name, tuple(float(x) for x in val))
            elif f.type == "float":
                object.__setattr__(self, f.name, float(val))
        for name in ("x_edges_m", "y_edges_m", "closure_edges_mps", "intruder_vy_edges_mps", "own_vy_edges_mps"):
            e = np.asarray(getattr(self, name), dtype=float)
            if len(e) < 3 or not np.all(np.diff(e) > 0) or not np.isfinite(e).all():
                raise ValueError(f"MdpParams.{name}: at least two bins, finite and increasing edges")
        w = self.own_vy_edges_mps
        if not any(lo < 0.0 < hi for lo, hi in zip(w[:-1], w[1:])):
            raise ValueError("MdpParams.own_vy_edges_mps: one bin must hold level flight (0 m/s) inside it")
        if self.n_actions < 2 or self.own_accel_mps2 <= 0 or self.step_s <= 0:
            raise ValueError("MdpParams: n_actions ≥ 2, own_accel_mps2 > 0, step_s > 0")
        if not 0 < self.discount < 1:
            raise ValueError("MdpParams.discount: in (0, 1)")
        for kind in ("closure", "vertical"):
            probs, accels = getattr(self, f"{kind}_accel_probs"), getattr(self, f"{kind}_accel_mps2")
            if abs(sum(probs) - 1.0) > 1e-9 or len(probs) != len(accels) or min(probs) < 0:
                raise ValueError(f"MdpParams.{kind}_accel_probs: one per intruder acceleration, summing to 1")

    @property
    def edges(self) -> tuple[np.ndarray, ...]:
        """(X, Y, closure, intruder Vy, own Vy): the state's dimensions, in the table's order."""
        return tuple(np.asarray(e, dtype=float) for e in (self.x_edges_m, self.y_edges_m, self.closure_edges_mps,
                                                          self.intruder_vy_edges_mps, self.own_vy_edges_mps))

    @property
    def shape(self) -> tuple[int, ...]:
        return tuple(len(e) - 1 for e in self.edges)

    @property
    def actions_mps2(self) -> np.ndarray:
        return np.linspace(-self.own_accel_mps2, self.own_accel_mps2, self.n_actions)

    def digest(self) -> str:
        """A hash of every parameter: a table is for the model it was built from."""
        return hashlib.sha256(json.dumps(asdict(self), sort_keys=True).encode()).hexdigest()[:16]


# The vehicle's vertical room: the whole climb/descent range, or none upward (at the ceiling), or none downward
# (at the floor). The online lookup takes the table for the room it has (policy.py): a table that plans to
# climb later would rank a descent under the ceiling below holding level.
VARIANTS = ("full", "no_climb", "no_descent")


def variant(p: MdpParams, name: str) -> MdpParams:
    """``p`` with its own-vertical-speed bins cut to the room ``name`` leaves (the level bin always kept)."""
    w = p.own_vy_edges_mps
    level = next(i for i, (lo, hi) in enumerate(zip(w[:-1], w[1:])) if lo < 0.0 < hi)
    if name == "full":
        return p
    if name == "no_climb":
        return replace(p, own_vy_edges_mps=w[:level + 2])
    if name == "no_descent":
        return replace(p, own_vy_edges_mps=w[level:])
    raise ValueError(f"unknown MDP variant {name!r} (one of {', '.join(VARIANTS)})")


def centres(edges: np.ndarray) -> np.ndarray:
    return 0.5 * (edges[:-1] + edges[1:])


def overlap(lo: np.ndarray, hi: np.ndarray, edges: np.ndarray) -> np.ndarray:
    """Fraction of each interval [lo, hi] inside each bin (shape ``lo.shape + (bins,)``); what is missing from a
    row's sum lies outside the grid. A point (lo = hi) falls in its bin (half and half on an edge)."""
    lo, hi = np.minimum(lo, hi), np.maximum(lo, hi)
    mid = 0.5 * (lo + hi)
    lo, hi = np.minimum(lo, mid - _EPS), np.maximum(hi, mid + _EPS)
    inside = np.minimum(hi[..., None], edges[1:]) - np.maximum(lo[..., None], edges[:-1])
    return np.clip(inside, 0.0, None) / (hi - lo)[..., None]


@dataclass(frozen=True, slots=True)
class Transitions:
    """The per-dimension factors of Pr(s' | s, a) (out-of-grid mass is what each row lacks of 1). The intruder's
    accelerations act on its speeds; their ½·a·dt² on the positions over one step (≤ 0.5 m against bins of
    30 m and more) is dropped, so they are summed out of the speed factors at once (exact under that)."""

    x: np.ndarray  # [X, closure, X']
    closure: np.ndarray  # [closure, closure'], over the intruder's closure accelerations
    intruder_vy: np.ndarray  # [intruder Vy, intruder Vy'], over its vertical accelerations
    own_vy: np.ndarray  # [own Vy, action, own Vy']  (held inside the limits: rows sum to 1)
    y: np.ndarray  # [Y, intruder Vy, own Vy, action, Y']


def transitions(p: MdpParams) -> Transitions:
    ex, ey, er, eo, ew = p.edges
    dt, acts = p.step_s, p.actions_mps2
    ac, av = np.asarray(p.closure_accel_mps2), np.asarray(p.vertical_accel_mps2)
    tx = overlap(ex[:-1, None] - er[None, 1:] * dt, ex[1:, None] - er[None, :-1] * dt, ex)  # X closes
    tr = np.einsum("k,rkq->rq", np.asarray(p.closure_accel_probs),
                   overlap(er[:-1, None] + ac * dt, er[1:, None] + ac * dt, er))
    to = np.einsum("k,okq->oq", np.asarray(p.vertical_accel_probs),
                   overlap(eo[:-1, None] + av * dt, eo[1:, None] + av * dt, eo))
    w_lo = np.clip(ew[:-1, None] + acts * dt, ew[0], ew[-1])
    w_hi = np.clip(ew[1:, None] + acts * dt, ew[0], ew[-1])
    inner = (ew[0] + 1e-6, ew[-1] - 1e-6)  # held at the limits: a point at the grid's end stays inside
    tw = overlap(np.clip(w_lo, *inner), np.clip(w_hi, *inner), ew)
    # Our climb over the step: the mean of the vertical speeds at its ends (the limit holds the end speed)
    climb_lo = 0.5 * (ew[:-1, None] + w_lo) * dt  # [own Vy, action]
    climb_hi = 0.5 * (ew[1:, None] + w_hi) * dt
    y_lo = ey[:-1, None, None, None] + eo[None, :-1, None, None] * dt - climb_hi[None, None, :, :]
    y_hi = ey[1:, None, None, None] + eo[None, 1:, None, None] * dt - climb_lo[None, None, :, :]
    return Transitions(tx, tr, to, tw, overlap(y_lo, y_hi, ey))


def rewards(p: MdpParams) -> np.ndarray:
    """R(s) over the grid, shape ``p.shape``: the seed's three costs, as negative rewards."""
    ex, ey, _, _, ew = p.edges
    touch_x = (ex[:-1] <= 0.0) & (ex[1:] >= 0.0)  # the bin's closed interval touches the origin
    touch_y = (ey[:-1] <= 0.0) & (ey[1:] >= 0.0)
    prot_x = (ex[:-1] < p.protected_horizontal_m) & (ex[1:] > -p.protected_horizontal_m)
    prot_y = (ey[:-1] < p.protected_vertical_m) & (ey[1:] > -p.protected_vertical_m)
    xy = -p.collision_cost * (touch_x[:, None] & touch_y[None, :]) \
        - p.protected_cost * (prot_x[:, None] & prot_y[None, :])
    wc = np.abs(centres(ew))
    level = -p.level_penalty * wc / wc.max()
    return xy[:, :, None, None, None] + level[None, None, None, None, :]


def level_cost(p: MdpParams) -> np.ndarray:
    """The level-flight penalty alone, per own-Vy bin (the start and done states carry it too)."""
    wc = np.abs(centres(p.edges[4]))
    return -p.level_penalty * wc / wc.max()
