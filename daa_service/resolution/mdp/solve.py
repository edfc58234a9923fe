"""Value iteration for seed 002's vertical MDP, and the table it writes. Offline; numpy only.

Q(s, a) = Σ_{a_o} p(a_o) Σ_{s'} Pr(s' | s, a, a_o) · (R(s') + γ·V(s')),  V(s) = max_a Q(s, a); the done
states (one per own-Vy bin) are absorbing for the encounter, but our vertical speed still moves there and the
level-flight penalty still counts: leaving the grid climbing costs the levelling-off. The transition factors per dimension (model.py), so the expectation over s' is five
small contractions rather than one sparse matrix of states × states: a sweep over the 80 000 states and 17
actions takes a few tens of milliseconds. One table per vertical room (model.VARIANTS), each stopped when the
Bellman residual max |V_{k+1} − V_k| < ``residual_tol``.
"""

from __future__ import annotations

import io
import time
import zipfile
from dataclasses import asdict, dataclass, fields
from pathlib import Path

import numpy as np

from .model import VARIANTS, MdpParams, Transitions, level_cost, rewards, transitions, variant

TABLE_VERSION = 1
Q_SCALE = 10.0  # Q is stored in tenths (the Bellman residual tolerance), as differences along the actions


@dataclass(frozen=True, slots=True)
class Table:
    """One variant's solution (model.VARIANTS: the vertical room it plans for)."""

    params: MdpParams  # the variant's
    q: np.ndarray  # float32 [X, Y, closure, intruder Vy, own Vy, action]
    start_values: np.ndarray  # V of the start states, one per own-Vy bin
    sweeps: int
    residual: float

    @property
    def policy(self) -> np.ndarray:
        """The best action index per state."""
        return np.argmax(self.q, axis=-1)


@dataclass(frozen=True, slots=True)
class Tables:
    """What ``daa-service mdp build`` writes: the model and one table per variant."""

    params: MdpParams
    tables: dict[str, Table]
    build_s: float = 0.0

    def __getitem__(self, name: str) -> Table:
        return self.tables[name]


def _expectation(u: np.ndarray, t, p: MdpParams) -> np.ndarray:
    """E[U(s') | s, a] for every state and action: shape ``p.shape + (n_actions,)``."""
    nx, ny, nr, no, nw = p.shape
    a = np.einsum("rq,pyqow->pyrow", t.closure, u, optimize=True)  # closure' → closure
    a = np.einsum("xrp,pyrow->xyrow", t.x, a, optimize=True)  # X' → X (it closes at the closure)
    a = np.einsum("oi,xyriw->xyrow", t.intruder_vy, a, optimize=True)  # intruder Vy' → intruder Vy
    # own Vy' → (own Vy, action): one matrix product
    a = (a.reshape(-1, nw) @ t.own_vy.reshape(nw * p.n_actions, nw).T).reshape(nx, ny, nr, no, nw, p.n_actions)
    # Y' → Y, which depends on both vertical speeds and the action
    return np.einsum("jowam,xmrowa->xjrowa", t.y, a, optimize=True)


def solve(p: MdpParams, progress=None) -> Table:
    """Value iteration on one model; ``progress(sweep, residual)`` is called after each sweep when given."""
    # float32: the sweeps are memory-bound, and Q to a tenth at |Q| < 10⁵ needs no more than its 24 bits
    t = transitions(p)
    t = Transitions(*(np.asarray(getattr(t, f.name), dtype=np.float32) for f in fields(Transitions)))
    r = rewards(p).astype(np.float32)
    # What leaves the grid enters the done state of its own-Vy bin: E over that of (level cost + γ·V_done).
    v_done = _chain_values(p, t.own_vy, lambda vd: level_cost(p) + p.discount * vd)
    to_done = ((1.0 - _expectation(np.ones(p.shape, dtype=np.float32), t, p))
               * np.einsum("wav,v->wa", t.own_vy, level_cost(p) + p.discount * v_done)).astype(np.float32)
    v = np.zeros(p.shape, dtype=np.float32)
    q = None
    residual, sweep = np.inf, 0
    while residual >= p.residual_tol and sweep < p.max_sweeps:
        q = _expectation(r + np.float32(p.discount) * v, t, p) + to_done
        v_new = q.max(axis=-1)
        residual = float(np.abs(v_new - v).max())
        v, sweep = v_new, sweep + 1
        if progress is not None:
            progress(sweep, residual)
    u_grid = (r + p.discount * v).reshape(-1, p.shape[-1]).mean(axis=0)  # a uniformly chosen state per own Vy
    stay = p.start_stay_prob
    v_start = _chain_values(p, t.own_vy, lambda vs: stay * (level_cost(p) + p.discount * vs) + (1 - stay) * u_grid)
    return Table(p, q, v_start, sweep, residual)


def build(p: MdpParams | None = None, progress=None) -> Tables:
    """Every variant of the model ``p`` (default: the shipped one)."""
    p = p or MdpParams()
    t0 = time.perf_counter()
    tables = {name: solve(variant(p, name), progress) for name in VARIANTS}
    return Tables(p, tables, time.perf_counter() - t0)


def _chain_values(p: MdpParams, own_vy: np.ndarray, backup) -> np.ndarray:
    """Value iteration on the start or done states (one per own-Vy bin; our vertical speed moves under the
    action): V(w) = max_a Σ_w' Pr(w' | w, a) · backup(V)(w')."""
    v = np.zeros(p.shape[-1])
    for _ in range(p.max_sweeps):
        new = np.einsum("wav,v->wa", own_vy, backup(v)).max(axis=1)
        if np.abs(new - v).max() < p.residual_tol:
            return new
        v = new
    return v


def save(tables: Tables, path: str | Path) -> None:
    """A compressed ``.npz`` (DEFLATE, as ``np.savez_compressed``): per variant Q in tenths (the Bellman residual
    tolerance), the start values, sweeps and residual; every parameter of the model and its digest.
    Byte-reproducible for the same tables (fixed member order, no timestamps). (LZMA made it 1.97 MB against
    3.2 MB, but took 11 s to write, two thirds of a build.)"""
    arrays = {"version": np.array(TABLE_VERSION), "digest": np.array(tables.params.digest())}
    for k, val in asdict(tables.params).items():
        arrays[f"param_{k}"] = np.asarray(val)
    for name, t in tables.tables.items():
        q = np.round(t.q.astype(np.float64) * Q_SCALE).astype(np.int32)
        arrays[f"{name}_q_tenths_diff"] = np.diff(q, axis=-1, prepend=0)  # compresses to two thirds
        arrays[f"{name}_start_values"] = t.start_values.astype(np.float64)
        arrays[f"{name}_sweeps"] = np.array(t.sweeps)
        arrays[f"{name}_residual"] = np.array(t.residual)
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED, compresslevel=6) as z:
        for name in sorted(arrays):
            member = io.BytesIO()
            np.lib.format.write_array(member, np.asarray(arrays[name]).copy(order="C"), allow_pickle=False)
            info = zipfile.ZipInfo(f"{name}.npy", date_time=(1980, 1, 1, 0, 0, 0))
            info.compress_type = zipfile.ZIP_DEFLATED
            z.writestr(info, member.getvalue(), compresslevel=6)
    Path(path).write_bytes(buf.getvalue())


class TableError(ValueError):
    pass


def load(path: str | Path) -> Tables:
    try:
        with np.load(path, allow_pickle=False) as z:
            version = int(z["version"])
            if version != TABLE_VERSION:
                raise TableError(f"{path}: MDP table version {version}, this service reads {TABLE_VERSION}")
            kw = {}
            for f in fields(MdpParams):
                val = z[f"param_{f.name}"]
                kw[f.name] = tuple(float(x) for x in val) if val.ndim else val.item()
            params = MdpParams(**kw)
            if str(z["digest"]) != params.digest():
                raise TableError(f"{path}: the MDP table's digest does not match its parameters")
            tables = {}
            for name in VARIANTS:
                vp = variant(params, name)
                q = np.cumsum(z[f"{name}_q_tenths_diff"], axis=-1).astype(np.float32) / Q_SCALE
                if q.shape != vp.shape + (vp.n_actions,):
                    raise TableError(f"{path}: {name} Q has shape {q.shape}, its grid says "
                                     f"{vp.shape + (vp.n_actions,)}")
                tables[name] = Table(vp, q, z[f"{name}_start_values"], int(z[f"{name}_sweeps"]),
                                     float(z[f"{name}_residual"]))
            return Tables(params, tables)
    except (OSError, KeyError, ValueError, zipfile.BadZipFile) as exc:
        if isinstance(exc, TableError):
            raise
        raise TableError(f"{path}: not an MDP table ({exc})") from None
