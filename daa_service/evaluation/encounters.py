"""Encounter sets: DAIDALUS ``.daa`` files in, seeded generation out.

An encounter is a ``.daa`` file: its first aircraft is the ownship's nominal (unequipped) trajectory, which
becomes its mission; every other aircraft is an intruder replayed as ADS-B. Extra facts ride in ``#`` comment
lines DAIDALUS ignores: ``# weight = w`` (the encounter's probability weight, 1 if absent), ``# emitter NAME = k``
(ADS-B emitter type), ``# ground_alt_m = h`` (MSL ground height, for the ownship's relative altitude; 0 if
absent) and the generator's parameters.

The generator draws small-UAS ownships (10–30 m/s) against general aviation (40–80 m/s) and other drones with
controlled closest-approach geometry: the horizontal and vertical miss distances and the time of closest
approach are those of the straight-line encounter the intruder settles onto, optionally after a turn or a
climb/descent that ends shortly before CPA (the hardest case for a tracker and an alerter). Geometry is drawn
from a proposal that oversamples close encounters; each encounter's weight is nominal density / proposal density,
so weighted rates estimate the nominal model's (importance sampling).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .. import geo
from ..detection import daidalus
from ..detection.cpa import cylinder_interval
from ..detection.wellclear import SUAS_WELL_CLEAR

HOME = geo.Anchor(-35.363262, 149.165237, 584.0)  # ArduPilot SITL's default home (CMAC), MSL


@dataclass(frozen=True, slots=True)
class Aircraft:
    """A trajectory sampled at ``t_s`` in the encounter's local NED frame (origin at ``Encounter.origin``)."""

    name: str
    t_s: np.ndarray  # (K,)
    pos_m: np.ndarray  # (K, 3)
    vel_mps: np.ndarray  # (K, 3)
    emitter_type: int = 0

    def at(self, t_s) -> tuple[np.ndarray, np.ndarray]:
        """Position and velocity at ``t_s`` (scalar or array), linear between samples, held at the ends."""
        t = np.atleast_1d(np.asarray(t_s, dtype=float))
        pos = np.column_stack([np.interp(t, self.t_s, self.pos_m[:, k]) for k in range(3)])
        vel = np.column_stack([np.interp(t, self.t_s, self.vel_mps[:, k]) for k in range(3)])
        return (pos[0], vel[0]) if np.ndim(t_s) == 0 else (pos, vel)


@dataclass(frozen=True, slots=True)
class Encounter:
    name: str
    ownship: Aircraft
    intruders: tuple[Aircraft, ...]
    origin: geo.Anchor
    weight: float = 1.0
    params: dict = field(default_factory=dict)
    ground_from_file: bool = True  # the file said where the ground is (``# ground_alt_m``)

    @property
    def t0_s(self) -> float:
        return float(self.ownship.t_s[0])

    @property
    def t1_s(self) -> float:
        return float(self.ownship.t_s[-1])


# -- files ----------------------------------------------------------------------------------------------------
def save(enc: Encounter, path: str | Path) -> None:
    """Write ``enc`` as a lat/lon .daa file (ownship first at every time step; an intruder at the ownship's time
    steps within its own span only), facts in comment lines."""
    aircraft = (enc.ownship, *enc.intruders)
    t = enc.ownship.t_s
    names, times, pos, vel = [], [], [], []
    for k, tk in enumerate(t):
        for ac in aircraft:
            if not ac.t_s[0] <= tk <= ac.t_s[-1]:
                continue
            p, v = (ac.pos_m[k], ac.vel_mps[k]) if len(ac.t_s) == len(t) else ac.at(tk)
            names.append(ac.name)
            times.append(tk)
            pos.append(p)
            vel.append(v)
    pos, vel = np.array(pos), np.array(vel)
    lat, lon, alt = geo.from_ned(enc.origin, pos[:, 0], pos[:, 1], pos[:, 2])
    daidalus.write_daa(path, names, np.array(times), lat, lon, alt, vel[:, 1], vel[:, 0], -vel[:, 2])
    comments = [f"# daa-service encounter {enc.name}", f"# weight = {enc.weight!r}",
                f"# ground_alt_m = {enc.origin.alt_m!r}"]
    comments += [f"# emitter {ac.name} = {ac.emitter_type}" for ac in enc.intruders]
    comments += [f"# param {k} = {v!r}" for k, v in enc.params.items()]
    text = Path(path).read_text(encoding="utf-8")
    Path(path).write_text("\n".join(comments) + "\n" + text, encoding="utf-8")


def _comments(path: Path) -> dict[str, tuple[str, int]]:
    """The header's ``# key = value`` lines: each value with its line number."""
    out = {}
    with open(path, encoding="utf-8", errors="replace") as f:
        for n, line in enumerate(f, 1):
            s = line.strip()
            if s and not s.startswith("#"):
                break
            if "=" in s:
                key, _, value = s.lstrip("# ").partition("=")
                out[key.strip()] = (value.strip(), n)
    return out


def _number(facts: dict[str, tuple[str, int]], key: str, default: float, path: Path) -> float:
    """A header fact as a finite number, or an error naming the key, the file and the line."""
    if key not in facts:
        return default
    text, line = facts[key]
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not math.isfinite(value):
        raise daidalus.DaidalusFormatError(f"{path}:{line}: {key} must be a finite number, got {text!r}")
    return value


def load(path: str | Path, ownship: str | None = None, own_start_alt_rel_m: float | None = None) -> Encounter:
    """Read any .daa file as an encounter: the first aircraft (or ``ownship``) flies the mission. Heights above
    ground are above the file's ``# ground_alt_m``; a file without one has its ground at 0 MSL, or, given
    ``own_start_alt_rel_m``, that far below the ownship's first sample (a set of MSL altitudes whose drones are
    known to fly, say, 400 ft above ground)."""
    p = Path(path)
    daa = daidalus.read_daa(p)
    facts = _comments(p)
    own_name = ownship or str(daa.names[0])
    if own_name not in set(daa.names):
        raise daidalus.DaidalusFormatError(f"{p}: no aircraft named {own_name!r}")
    own_rows = np.flatnonzero(daa.names == own_name)
    steps = len(np.unique(daa.time_s[own_rows]))
    if steps < 2:  # its path is the mission: one point is no route to fly
        raise daidalus.DaidalusFormatError(f"{p}: the ownship {own_name!r} has {steps} time step(s); an encounter "
                                           "needs at least 2")
    first = own_rows[np.argmin(daa.time_s[own_rows])]
    if "ground_alt_m" in facts:  # heights above it are the ownship's relative altitude
        ground = _number(facts, "ground_alt_m", 0.0, p)
    elif own_start_alt_rel_m is not None:
        ground = float(daa.alt_m[first]) - own_start_alt_rel_m
    else:
        ground = 0.0
    if daa.latlon:
        origin = geo.Anchor(float(daa.lat_deg[first]), float(daa.lon_deg[first]), ground)
        n, e, d = geo.to_ned(origin, daa.lat_deg, daa.lon_deg, daa.alt_m)
    else:  # Euclidean files: sx east, sy north; put them at the SITL home so the pipeline has lat/lon
        origin = geo.Anchor(HOME.lat_deg, HOME.lon_deg, ground)
        n, e, d = daa.y_m, daa.x_m, ground - daa.alt_m
    pos = np.column_stack([n, e, d])
    vel = np.column_stack([daa.v_north, daa.v_east, -daa.v_up])

    def aircraft(name: str) -> Aircraft:
        rows = np.flatnonzero(daa.names == name)
        rows = rows[np.argsort(daa.time_s[rows], kind="stable")]
        emitter = int(_number(facts, f"emitter {name}", 0.0, p))
        return Aircraft(name, daa.time_s[rows], pos[rows], vel[rows], emitter)

    others = [str(nm) for nm in dict.fromkeys(daa.names) if nm != own_name]
    weight = _number(facts, "weight", 1.0, p)
    if weight < 0:
        raise daidalus.DaidalusFormatError(f"{p}:{facts['weight'][1]}: weight must be ≥ 0, got {facts['weight'][0]}")
    params = {k[len("param "):]: v for k, (v, _) in facts.items() if k.startswith("param ")}
    return Encounter(p.stem, aircraft(own_name), tuple(aircraft(nm) for nm in others), origin, weight, params,
                     "ground_alt_m" in facts)


def expand(paths: list[str | Path]) -> list[Path]:
    """Files and directories (every .daa inside, sorted) → .daa paths."""
    out: list[Path] = []
    for p in map(Path, paths):
        out += sorted(p.glob("*.daa")) if p.is_dir() else [p]
    return out


# -- generation -----------------------------------------------------------------------------------------------
@dataclass(frozen=True, slots=True)
class GeneratorSpec:
    own_speed_mps: tuple[float, float] = (10.0, 30.0)
    ga_speed_mps: tuple[float, float] = (40.0, 80.0)
    drone_speed_mps: tuple[float, float] = (10.0, 30.0)
    ga_fraction: float = 0.7
    own_alt_agl_m: tuple[float, float] = (60.0, 120.0)
    max_hmd_m: float = 1500.0  # horizontal miss distances up to here (most beyond the sUAS well clear)
    max_vmd_m: float = 150.0
    t_cpa_s: tuple[float, float] = (60.0, 90.0)
    after_cpa_s: float = 60.0  # long enough to see most avoidances rejoin their path
    turn_fraction: float = 0.2
    climb_fraction: float = 0.2
    proposal_power: float = 1.5  # x = max·u^p oversamples small miss distances
    step_s: float = 1.0
    # False: manoeuvres end 5–25 s before CPA, so the designed miss distance is flown. True: the intruder
    # manoeuvres at any time (through CPA too): turns, climbs or descents, speed changes, or all three.
    manoeuvre_anytime: bool = False


STANDARD = GeneratorSpec()
# Closer to the airspace a small UAS shares with general aviation: GA at 40–100 m/s that turns (≤ 3°/s), climbs
# or descends (≤ 1500 ft/min) and changes speed at any time; the drone at 10–25 m/s, 100–120 m above ground.
AIRSPACE = GeneratorSpec(own_speed_mps=(10.0, 25.0), ga_speed_mps=(40.0, 100.0), own_alt_agl_m=(100.0, 120.0),
                         turn_fraction=0.25, climb_fraction=0.25, manoeuvre_anytime=True)
# The airspace's traffic with most encounters near misses, as a set built around conflicts is: GA only, designed
# misses within 900 m and 100 m, the drone at 115–122 m (up to 400 ft, above the 120 m default ceiling). Half the
# unequipped flights lose well clear; the rest pass just outside it, where unnecessary alerts are made.
CLOSE = dataclasses.replace(AIRSPACE, ga_fraction=1.0, max_hmd_m=900.0, max_vmd_m=100.0, own_alt_agl_m=(115.0, 122.0))
PROFILES = {"standard": STANDARD, "airspace": AIRSPACE, "close": CLOSE}


def _proposal(rng: np.random.Generator, max_value: float, power: float) -> tuple[float, float]:
    """A miss distance in [0, max) oversampling small values, and its weight against the uniform nominal."""
    x = max_value * rng.random() ** power
    # proposal density (1/(p·max))·(x/max)^(1/p − 1); nominal density 1/max
    weight = power * (x / max_value) ** (1.0 - 1.0 / power) if x > 0 else 0.0
    return x, weight


def _backward_path(p_end: np.ndarray, v_end: np.ndarray, t_end: float, t: np.ndarray, turn_degps: float,
                   climb_mps: float, manoeuvre_s: float, dt: float = 0.1) -> tuple[np.ndarray, np.ndarray]:
    """Positions and velocities at times ``t`` ≤ ``t_end`` of an aircraft that is at (p_end, v_end) at ``t_end``
    and, before that, turned at ``turn_degps`` / climbed at ``climb_mps`` for ``manoeuvre_s`` (straight before)."""
    span = t_end - float(t[0])
    fine = t_end - np.arange(0.0, span + dt, dt)  # backward in time
    age = t_end - fine
    in_man = age <= manoeuvre_s
    # heading change accumulated going back: ω·min(age, manoeuvre)
    dpsi = -math.radians(turn_degps) * np.minimum(age, manoeuvre_s)
    psi0 = math.atan2(v_end[1], v_end[0])
    gs = math.hypot(v_end[0], v_end[1])
    vd = np.where(in_man, -climb_mps, 0.0) + v_end[2]
    vel = np.column_stack([gs * np.cos(psi0 + dpsi), gs * np.sin(psi0 + dpsi), vd])
    # integrate backward: p(t − dt) = p(t) − v·dt (trapezoid)
    mid = 0.5 * (vel[1:] + vel[:-1])
    pos = p_end - np.vstack([np.zeros(3), np.cumsum(mid * dt, axis=0)])
    order = np.argsort(fine)
    out_p = np.column_stack([np.interp(t, fine[order], pos[order, k]) for k in range(3)])
    out_v = np.column_stack([np.interp(t, fine[order], vel[order, k]) for k in range(3)])
    return out_p, out_v


# An encounter begins with time to act: flown on their first velocities, the pair comes inside the small-UAS well
# clear no sooner than this after the start (the corrective alert's time); else it starts earlier, both aircraft
# flown back along those velocities. Without it a slow overtake (a drone 1–5 m/s faster) drawn 60–90 s before
# its closest approach began inside the volume: a loss no resolution can prevent, counted against every law
# alike (11 of seed 1's 2000 generated encounters, the same 11 in its drone-vs-drone pairs).
START_LEAD_S = 30.0
MAX_START_MOVE_S = 1200.0  # a pair closing at well under 1 m/s flies in formation more than it meets


def with_lead(enc: Encounter, step_s: float) -> Encounter:
    """``enc``, begun earlier if its start gives less than ``START_LEAD_S`` before the well clear (params'
    times shifted with it, ``start_moved_s`` saying by how much)."""
    own = enc.ownship
    move = 0.0
    for intr in enc.intruders:
        lo, hi = cylinder_interval(intr.pos_m[0] - own.pos_m[0], intr.vel_mps[0] - own.vel_mps[0],
                                   SUAS_WELL_CLEAR.horizontal_m, SUAS_WELL_CLEAR.vertical_m)
        if lo < hi and hi > 0.0 and lo < START_LEAD_S:
            move = max(move, START_LEAD_S - float(lo))
    move = min(math.ceil(move / step_s - 1e-9) * step_s, MAX_START_MOVE_S)
    params = {**enc.params, "start_moved_s": move}
    if move <= 0.0:
        return dataclasses.replace(enc, params=params)
    for key in ("t_cpa_s", "manoeuvre_start_s", "manoeuvre_end_s"):
        if key in params:
            params[key] = round(params[key] + move, 3)
    back = np.arange(-move, 0.0 - 1e-9, step_s)  # before the old start, along the first velocities

    def earlier(ac: Aircraft) -> Aircraft:
        pre_p, pre_v = ac.pos_m[0] + np.outer(back, ac.vel_mps[0]), np.tile(ac.vel_mps[0], (len(back), 1))
        return dataclasses.replace(ac, t_s=np.concatenate([back, ac.t_s]) + move,
                                   pos_m=np.vstack([pre_p, ac.pos_m]), vel_mps=np.vstack([pre_v, ac.vel_mps]))

    return dataclasses.replace(enc, ownship=earlier(own), intruders=tuple(earlier(i) for i in enc.intruders),
                               params=params)


def generate_one(rng: np.random.Generator, spec: GeneratorSpec, name: str) -> Encounter:
    return with_lead(_drawn(rng, spec, name), spec.step_s)


def _drawn(rng: np.random.Generator, spec: GeneratorSpec, name: str) -> Encounter:
    own_speed = rng.uniform(*spec.own_speed_mps)
    ga = rng.random() < spec.ga_fraction
    intr_speed = rng.uniform(*(spec.ga_speed_mps if ga else spec.drone_speed_mps))
    own_alt = rng.uniform(*spec.own_alt_agl_m)
    t_cpa = rng.uniform(*spec.t_cpa_s)
    hmd, w_h = _proposal(rng, spec.max_hmd_m, spec.proposal_power)
    vmd, w_v = _proposal(rng, spec.max_vmd_m, spec.proposal_power)
    vmd *= rng.choice([-1.0, 1.0])
    own_hdg = rng.uniform(0, 2 * math.pi)
    approach = rng.uniform(-math.pi, math.pi)  # intruder track relative to the ownship's
    side = rng.choice([-1.0, 1.0])
    u = rng.random()
    kind = "turn" if u < spec.turn_fraction else "climb" if u < spec.turn_fraction + spec.climb_fraction \
        else "straight"
    turn = rng.choice([-1, 1]) * rng.uniform(1.5, 3.0) if kind == "turn" else 0.0
    climb = rng.choice([-1, 1]) * rng.uniform(1.0, 5.0) if kind == "climb" else 0.0
    man_end = t_cpa - rng.uniform(5.0, 25.0)  # manoeuvres end this long before CPA
    man_len = rng.uniform(10.0, 30.0) if kind != "straight" else 0.0
    if spec.manoeuvre_anytime:
        return _anytime(rng, spec, name, own_speed, ga, intr_speed, own_alt, t_cpa, hmd, w_h, vmd, w_v, own_hdg,
                        approach, side, u)

    t = np.arange(0.0, t_cpa + spec.after_cpa_s + 1e-9, spec.step_s)
    v_own = own_speed * np.array([math.cos(own_hdg), math.sin(own_hdg), 0.0])
    p_own = np.array([0.0, 0.0, -own_alt]) + np.outer(t, v_own)
    own = Aircraft("ownship", t, p_own, np.tile(v_own, (len(t), 1)))

    hdg = own_hdg + approach
    v_int = intr_speed * np.array([math.cos(hdg), math.sin(hdg), 0.0])
    v_rel = v_int - v_own
    perp = np.array([-v_rel[1], v_rel[0], 0.0]) / max(math.hypot(v_rel[0], v_rel[1]), 1e-9)
    p_cpa = v_own * t_cpa + np.array([0.0, 0.0, -own_alt]) + side * hmd * perp + np.array([0.0, 0.0, -vmd])
    after = t >= man_end
    pos = np.empty((len(t), 3))
    vel = np.empty((len(t), 3))
    pos[after] = p_cpa + np.outer(t[after] - t_cpa, v_int)
    vel[after] = v_int
    p_m = p_cpa + v_int * (man_end - t_cpa)
    pos[~after], vel[~after] = _backward_path(p_m, v_int, man_end, t[~after], turn, climb, man_len)
    intruder = Aircraft("intruder", t, pos, vel, 1 if ga else 14)
    params = {"class": "ga" if ga else "drone", "own_speed_mps": round(own_speed, 3),
              "intruder_speed_mps": round(intr_speed, 3), "hmd_m": round(hmd, 3), "vmd_m": round(float(vmd), 3),
              "t_cpa_s": round(t_cpa, 3), "approach_deg": round(math.degrees(approach), 3), "manoeuvre": kind,
              "manoeuvre_end_s": round(float(man_end), 3),
              "turn_degps": round(float(turn), 3), "climb_mps": round(float(climb), 3)}
    return Encounter(name, own, (intruder,), HOME, w_h * w_v, params)


def _anytime(rng: np.random.Generator, spec: GeneratorSpec, name: str, own_speed: float, ga: bool,
             intr_speed: float, own_alt: float, t_cpa: float, hmd: float, w_h: float, vmd: float, w_v: float,
             own_hdg: float, approach: float, side: float, u: float) -> Encounter:
    """The intruder on the straight line through the designed closest approach, perturbed by one manoeuvre
    window anywhere from the start to 20 s past CPA: a turn, a climb or descent, a speed change, or all three
    (then the miss distance flown is not the designed one, as with real traffic)."""
    kind = "turn" if u < spec.turn_fraction else "climb" if u < spec.turn_fraction + spec.climb_fraction \
        else "combined" if u < 0.5 + 0.5 * (spec.turn_fraction + spec.climb_fraction) else "straight"
    t = np.arange(0.0, t_cpa + spec.after_cpa_s + 1e-9, spec.step_s)
    v_own = own_speed * np.array([math.cos(own_hdg), math.sin(own_hdg), 0.0])
    own = Aircraft("ownship", t, np.array([0.0, 0.0, -own_alt]) + np.outer(t, v_own), np.tile(v_own, (len(t), 1)))
    hdg = own_hdg + approach
    v_int = intr_speed * np.array([math.cos(hdg), math.sin(hdg), 0.0])
    v_rel = v_int - v_own
    perp = np.array([-v_rel[1], v_rel[0], 0.0]) / max(math.hypot(v_rel[0], v_rel[1]), 1e-9)
    p_cpa = v_own * t_cpa + np.array([0.0, 0.0, -own_alt]) + side * hmd * perp + np.array([0.0, 0.0, -vmd])
    turn = climb = accel = 0.0
    if kind in ("turn", "combined"):
        turn = rng.choice([-1, 1]) * rng.uniform(0.5, 3.0)
    if kind in ("climb", "combined"):
        climb = rng.choice([-1, 1]) * rng.uniform(1.0, 1500 * 0.3048 / 60)
    if kind == "combined":
        accel = rng.uniform(-0.5, 0.5)
    start = rng.uniform(0.0, t_cpa + 20.0) if kind != "straight" else 0.0
    length = rng.uniform(10.0, 40.0) if kind != "straight" else 0.0
    dt = 0.1
    fine = np.arange(0.0, t[-1] + dt, dt)
    active = (fine >= start) & (fine < start + length)
    psi = hdg + np.cumsum(np.where(active, math.radians(turn) * dt, 0.0))
    gs = np.clip(intr_speed + np.cumsum(np.where(active, accel * dt, 0.0)), min(30.0, intr_speed), 110.0)
    vel_f = np.column_stack([gs * np.cos(psi), gs * np.sin(psi), np.where(active, -climb, 0.0)])
    p0 = p_cpa - v_int * t_cpa  # where the straight line through the designed CPA starts
    pos_f = p0 + np.vstack([np.zeros(3), np.cumsum(0.5 * (vel_f[1:] + vel_f[:-1]) * dt, axis=0)])
    pos = np.column_stack([np.interp(t, fine, pos_f[:, k]) for k in range(3)])
    vel = np.column_stack([np.interp(t, fine, vel_f[:, k]) for k in range(3)])
    params = {"class": "ga" if ga else "drone", "own_speed_mps": round(own_speed, 3),
              "intruder_speed_mps": round(intr_speed, 3), "hmd_m": round(hmd, 3), "vmd_m": round(float(vmd), 3),
              "t_cpa_s": round(t_cpa, 3), "approach_deg": round(math.degrees(approach), 3), "manoeuvre": kind,
              "manoeuvre_start_s": round(float(start), 3), "manoeuvre_end_s": round(float(start + length), 3),
              "turn_degps": round(float(turn), 3), "climb_mps": round(float(climb), 3),
              "accel_mps2": round(float(accel), 3)}
    return Encounter(name, own, (Aircraft("intruder", t, pos, vel, 1 if ga else 14),), HOME, w_h * w_v, params)


def generate(count: int, seed: int, spec: GeneratorSpec | None = None) -> list[Encounter]:
    """``count`` encounters; encounter i depends only on (seed, i), so sets are reproducible and extendable."""
    spec = spec or GeneratorSpec()
    return [generate_one(np.random.default_rng([seed, i]), spec, f"enc{i:06d}") for i in range(count)]
