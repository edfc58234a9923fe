"""Encounters in fast time, no sockets: the service's own tracking → alerting → resolution → guidance →
commander code around a simulated ownship and an ADS-B sensor, many encounters in lockstep (``fly_many``), and
many laws over the same encounters (``fly_laws``: the laws share each encounter's flight until one acts).

Same pieces as ``Service.decide`` and the commander task, fed directly: ADS-B reports (sampled from the
intruders' trajectories with noise, dropouts and latency) go to the ``TrackManager``; its ``predict_all`` view goes
to the ``Decider``; the ``Commander`` turns decisions into mode changes and GUIDED setpoints. The ownship is the
fake vehicle's fitted GUIDED velocity loop (``dynamics.VelocityLoop``); in AUTO it flies its mission — the
encounter's nominal ownship trajectory — by following that path and rejoining it after an avoidance. The
unequipped flight is the nominal trajectory itself.

While no track's horizontal closest approach within the lookahead comes within the detector's reach (plus a
margin), the decider is not consulted: every alert level would be 0 and it could only answer "clear". Tracking
runs on every report regardless.
"""

from __future__ import annotations

import copy
import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from .. import config as config_mod
from .. import geo
from ..commander import Commander, ModeAck, SendSetpoint, SetMode
from ..config import Config
from ..detection.alerting import AlertFilterBank
from ..detection.cpa import horizontal_cpa
from ..detection.detector import take
from ..decision import Decider, Decision, snapshot_from_tracks
from ..model import AltitudeType, OwnshipState, TrafficReport, TrafficSource, VehicleStatus
from ..tracking.manager import Prediction, TrackManager, step_many
from .dynamics import Response, accelerate, clip_horizontal, limit_command
from .encounters import Encounter
from .trajectories import SensorSpec, observe

_GUIDED, _AUTO = "GUIDED", "AUTO"


@dataclass(frozen=True, slots=True)
class LoopSpec:
    """How the fast-time world behaves around the service code."""

    tick_hz: float = 2.0  # decision tick (ADS-B comes at 1 Hz); the commander steps with it
    dynamics_dt_s: float = 0.1
    mode_delay_s: float = 0.2  # the autopilot switches mode this long after being asked (and acknowledges)
    path_gain_per_s: float = 0.4  # mission path following: cross-track error → lateral velocity
    max_intercept_deg: float = 45.0  # rejoining the path at most this steeply
    rejoin_tolerance_m: float = 10.0  # back on the path within this cross-track distance
    screen_margin_m: float = 300.0  # beyond the detector's reach: tracking error, the ownship's own manoeuvres
    sensor: SensorSpec = SensorSpec()


@dataclass(slots=True)
class Flight:
    """What happened: the ownship's trajectory at the tick times and the service's reactions."""

    t_s: np.ndarray  # (K,)
    pos_m: np.ndarray  # (K, 3) NED in the encounter frame
    vel_mps: np.ndarray
    avoiding: np.ndarray  # (K,) bool: the commander in control
    max_level: np.ndarray  # (K,) int: the highest alert level of any intruder
    takeovers: int
    handback_t_s: float | None  # the last hand-back
    rejoin_t_s: float | None  # back on the mission path after the last hand-back
    events: list
    decisions: int


def encounter_config(base: Config, enc: Encounter) -> Config:
    """``base`` with the vehicle's speed limits raised to the encounter's ownship cruise speed (the 10 m/s
    defaults are ArduCopter's; the generated ownships fly 10–30 m/s)."""
    cruise = float(np.max(np.hypot(enc.ownship.vel_mps[:, 0], enc.ownship.vel_mps[:, 1])))
    res = base.resolution
    top = max(res.max_speed_mps, 1.2 * cruise)
    return config_mod.replace(base, resolution={"max_speed_mps": top,
                                                "avoid_speed_mps": max(res.avoid_speed_mps, cruise)})


def adsb_reports(enc: Encounter, spec: SensorSpec, rng: np.random.Generator) -> list[tuple[float, TrafficReport]]:
    """Every intruder's ADS-B reports as (arrival time, report), sorted by arrival: sampled at the sensor rate
    with a random phase, position/velocity noise, dropouts, and latency (the report's own time is the sample's)."""
    out: list[tuple[float, TrafficReport]] = []
    for k, ac in enumerate(enc.intruders):
        times = np.arange(ac.t_s[0] + rng.uniform(0, 1.0 / spec.rate_hz), ac.t_s[-1], 1.0 / spec.rate_hz)
        arrival, t, pos, vel = observe(times, ac.at, spec, rng)
        lat, lon, alt = geo.from_ned(enc.origin, pos[:, 0], pos[:, 1], pos[:, 2])
        icao = 0xA00000 + k
        key = f"icao:{icao:06X}"
        name = ac.name[:8]
        for a, ti, la, lo, al, (vn, ve, vd) in zip(arrival.tolist(), t.tolist(), lat.tolist(), lon.tolist(),
                                                    alt.tolist(), vel.tolist()):
            out.append((a, TrafficReport(ti, key, TrafficSource.ADSB, icao, name, la, lo, al, AltitudeType.GEOMETRIC,
                                         vn, ve, vd, ac.emitter_type)))
    out.sort(key=lambda x: x[0])
    return out


class PathFollower:
    """AUTO for many vehicles: fly each one's nominal path at its nominal speed, steering back onto it (intercept
    capped) when off it. Paths are padded to one length so every vehicle is served in one vectorised step."""

    _WINDOW = 8  # segments searched ahead of the last match (1 s segments, called every dynamics step)

    def __init__(self, encs: list[Encounter], spec: LoopSpec) -> None:
        k = max(len(e.ownship.t_s) for e in encs)
        self._p = np.stack([_pad(e.ownship.pos_m, k) for e in encs])
        self._v = np.stack([_pad(e.ownship.vel_mps, k) for e in encs])
        self._seg = np.diff(self._p, axis=1)
        self._len2 = np.maximum(np.einsum("mki,mki->mk", self._seg, self._seg), 1e-12)
        self._k = spec.path_gain_per_s
        self._tan = math.tan(math.radians(spec.max_intercept_deg))
        self._path = np.arange(len(encs))  # each vehicle's path (encounter)
        self._i = np.zeros(len(encs), dtype=int)  # and the segment it was last matched to

    def fork(self, vehicle: int) -> None:
        """One more vehicle: a copy of ``vehicle``, on the same path at the same point."""
        self._path = np.append(self._path, self._path[vehicle])
        self._i = np.append(self._i, self._i[vehicle])

    def cross_track(self, pos: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(closest path point, nominal velocity there) per vehicle — searched forward from the last match."""
        e, m = self._path, np.arange(len(self._path))
        idx = np.minimum(self._i[:, None] + np.arange(self._WINDOW), self._seg.shape[1] - 1)
        a, d = self._p[e[:, None], idx], self._seg[e[:, None], idx]
        s = np.clip(np.einsum("mwi,mwi->mw", pos[:, None] - a, d) / self._len2[e[:, None], idx], 0.0, 1.0)
        pts = a + s[..., None] * d
        j = np.argmin(np.einsum("mwi,mwi->mw", pos[:, None] - pts, pos[:, None] - pts), axis=1)
        self._i = idx[m, j]
        v0, v1 = self._v[e, self._i], self._v[e, np.minimum(self._i + 1, self._v.shape[1] - 1)]
        return pts[m, j], v0 + (v1 - v0) * s[m, j][:, None]

    def velocity(self, pos: np.ndarray) -> np.ndarray:
        point, v_nom = self.cross_track(pos)
        speed2 = np.maximum(np.einsum("mi,mi->m", v_nom[:, :2], v_nom[:, :2]), 1e-9)
        lateral = self._k * (point - pos)
        along = np.einsum("mi,mi->m", lateral[:, :2], v_nom[:, :2]) / speed2
        lateral[:, :2] -= v_nom[:, :2] * along[:, None]
        cap = self._tan * np.maximum(np.sqrt(speed2), 1.0)
        lateral[:, :2] = clip_horizontal(lateral[:, :2], cap)
        return v_nom + lateral


def _pad(a: np.ndarray, k: int) -> np.ndarray:
    return np.vstack([a, np.repeat(a[-1:], k - len(a), axis=0)]) if len(a) < k else a


def _may_alert(pred: Prediction, reach_m: float, lookahead_s: float) -> np.ndarray:
    """Per tracker of ``pred``: could any of its tracks raise an alert? (horizontal CPA within the lookahead
    within reach)"""
    out = np.zeros(pred.size, bool)
    rel_p, rel_v = pred.relative()
    if len(rel_p):
        out[np.unique(pred.owner[horizontal_cpa(rel_p, rel_v, lookahead_s).horizontal_m < reach_m])] = True
    return out


@dataclass(slots=True)
class _World:
    """One encounter's service-side objects and the autopilot's state that is not dynamics, standing for every
    law in ``laws`` (more than one only until the first take-over: before a law acts, all fly alike)."""

    enc_index: int
    laws: tuple[str, ...]
    cfgs: dict[str, Config]  # per law
    tracker: TrackManager
    decider: Decider
    commander: Commander
    reports: list
    n_ticks: int
    next_report: int = 0
    mode: str = _AUTO
    pending_mode: tuple[str, float] | None = None
    ack: ModeAck | None = None
    last_setpoint_t: float = -math.inf
    takeovers: int = 0
    handback_t: float | None = None
    rejoin_t: float | None = None
    decisions: int = 0

    @property
    def cfg(self) -> Config:
        return self.cfgs[self.laws[0]]


def _service(cfg: Config) -> tuple[Decider, Commander]:
    """A new decider and commander, as the service makes them."""
    decider = Decider(cfg.detection, cfg.resolution)
    return decider, Commander(cfg.commander, decider.law.collision_action)


@dataclass(slots=True)
class _Vehicles:
    """Every world's simulated vehicle, one row per world, and what was recorded at each tick (rows for every
    world there may come to be)."""

    t0: np.ndarray  # (W,)
    origin: np.ndarray  # (W, 3) lat, lon, alt of the encounter frame
    top_speed: np.ndarray  # (W,)
    pos: np.ndarray  # (W, 3) NED in the encounter frame
    vel: np.ndarray
    acc: np.ndarray
    active: np.ndarray  # the velocity command the autopilot is flying
    pending: np.ndarray  # and the one it will fly after the dead time
    pending_t: np.ndarray  # (W,)
    rec_pos: np.ndarray  # (capacity, ticks, 3)
    rec_vel: np.ndarray
    rec_avoid: np.ndarray  # (capacity, ticks)
    rec_level: np.ndarray

    _ROWS = ("t0", "origin", "top_speed", "pos", "vel", "acc", "active", "pending", "pending_t")

    def fork(self, i: int) -> None:
        """One more world: a copy of world ``i``'s vehicle and records."""
        for name in self._ROWS:
            a = getattr(self, name)
            setattr(self, name, np.concatenate([a, a[i:i + 1]]))
        j = len(self.pos) - 1
        for rec in (self.rec_pos, self.rec_vel, self.rec_avoid, self.rec_level):
            rec[j] = rec[i]


def fly_equipped(enc: Encounter, cfg: Config, spec: LoopSpec, rng: np.random.Generator,
                 response: Response | None = None) -> Flight:
    return fly_many([enc], cfg, spec, [rng], response)[0]


def fly_many(encs: list[Encounter], cfg: Config, spec: LoopSpec, rngs: list[np.random.Generator],
             response: Response | None = None) -> list[Flight]:
    """Fly every encounter equipped with ``cfg``, in lockstep (``fly_laws`` for its one law)."""
    return fly_laws(encs, cfg, [cfg.resolution.law], spec, rngs, response)[cfg.resolution.law]


def fly_laws(encs: list[Encounter], cfg: Config, laws: list[str], spec: LoopSpec, rngs: list[np.random.Generator],
             response: Response | None = None) -> dict[str, list[Flight]]:
    """Fly every encounter equipped with each of ``laws`` (``cfg`` otherwise), in lockstep: the service's objects
    are per flight, while the dynamics, the path following, the geodesy, the tracks' IMM updates and prediction
    and the detector's raw geometry are computed for all flights at once.

    Each encounter's ADS-B reports are drawn once from its ``rng``, so every law sees the same sensor noise; then
    its flights are one and the same until a law first acts (the first take-over), and that common part is flown
    once: one world per encounter, forked into one per law the tick a take-over starts. Encounter k's flight
    with a law does not depend on which other encounters or laws share its batch."""
    r = response or Response.recorded()
    tick_dt = 1.0 / spec.tick_hz
    sub = max(1, int(round(tick_dt / spec.dynamics_dt_s)))
    dt = tick_dt / sub
    law_cfgs = {law: config_mod.replace(cfg, resolution={"law": law}) for law in laws}
    worlds = []
    for e, (enc, rng) in enumerate(zip(encs, rngs)):
        cfgs = {law: encounter_config(c, enc) for law, c in law_cfgs.items()}
        decider, commander = _service(cfgs[laws[0]])
        worlds.append(_World(e, tuple(laws), cfgs, TrackManager(cfgs[laws[0]].tracking), decider, commander,
                             adsb_reports(enc, spec.sensor, rng),
                             int(math.floor((enc.t1_s - enc.t0_s) / tick_dt + 1e-9)) + 1))
    m = len(worlds)
    detector = worlds[0].decider.detector  # raw geometry only: every world's detector is configured alike
    # One alert-filter bank for every world (keys (world, track)): per-key rows are independent, so one
    # vectorised update per tick filters exactly as each decider's own bank would.
    bank = AlertFilterBank(detector.cfg) if detector.filters is not None else None
    screen_m = detector.reach_m + spec.screen_margin_m
    follower = PathFollower(encs, spec)
    start = [e.ownship.at(e.t0_s) for e in encs]
    vel0 = np.array([v for _, v in start])
    n_ticks = max(w.n_ticks for w in worlds)
    rows = m * len(laws)
    veh = _Vehicles(np.array([e.t0_s for e in encs]),
                    np.array([[e.origin.lat_deg, e.origin.lon_deg, e.origin.alt_m] for e in encs]),
                    np.array([w.cfg.resolution.max_speed_mps for w in worlds]), np.array([p for p, _ in start]),
                    vel0, np.zeros((m, 3)), vel0.copy(), vel0.copy(), np.full(m, math.inf),
                    np.full((rows, n_ticks, 3), np.nan), np.full((rows, n_ticks, 3), np.nan),
                    np.zeros((rows, n_ticks), bool), np.zeros((rows, n_ticks), int))

    def fork(i: int) -> list[int]:
        """World ``i`` keeps its first law; a world for each other law, identical so far: tracks, alert-filter
        rows and vehicle copied; decider and commander new, as they are until a take-over."""
        w = worlds[i]
        born = []
        for law in w.laws[1:]:
            decider, commander = _service(w.cfgs[law])
            j = len(worlds)
            tracker = copy.deepcopy(w.tracker, {id(w.tracker.cfg): w.tracker.cfg})
            worlds.append(dataclasses.replace(w, laws=(law,), tracker=tracker, decider=decider, commander=commander))
            veh.fork(i)
            follower.fork(i)
            if bank is not None:
                bank.copy([((i, key), (j, key)) for key in w.tracker.tracks])
            born.append(j)
        w.laws = w.laws[:1]
        return born

    for k in range(n_ticks):
        if k:
            guided = np.array([w.mode == _GUIDED for w in worlds])
            last_sp = np.array([w.last_setpoint_t for w in worlds])
            for j in range(sub):
                t = veh.t0 + (k - 1) * tick_dt + j * dt
                due = t >= veh.pending_t
                veh.active[due] = veh.pending[due]
                veh.pending_t[due] = math.inf
                auto_cmd = limit_command(follower.velocity(veh.pos), r, veh.top_speed)
                stop = guided & (t - last_sp > r.guided_timeout_s)  # ArduCopter stops when the setpoints stop
                issue = ~guided | stop
                veh.pending[issue] = np.where(stop[issue, None], 0.0, auto_cmd[issue])
                veh.pending_t[issue] = t[issue] + r.dead_time_s
                last_sp[stop] = math.inf
                veh.pos, veh.vel, veh.acc = accelerate(veh.pos, veh.vel, veh.acc, veh.active, r, dt)
            for w, ls in zip(worlds, last_sp):
                w.last_setpoint_t = float(ls)
        now = veh.t0 + k * tick_dt
        pos, vel = veh.pos, veh.vel
        veh.rec_pos[:len(worlds), k], veh.rec_vel[:len(worlds), k] = pos, vel
        lat, lon, alt = geo.from_ned(geo.Anchor(veh.origin[:, 0], veh.origin[:, 1], veh.origin[:, 2]), pos[:, 0],
                                     pos[:, 1], pos[:, 2])
        live = [i for i, w in enumerate(worlds) if k < w.n_ticks]
        owns, batches = {}, []
        states = list(zip(now.tolist(), lat.tolist(), lon.tolist(), alt.tolist(), (-pos[:, 2]).tolist(), vel.tolist()))
        for i in live:
            w, (tn, la, lo, al, height, (vn, ve, vd)) = worlds[i], states[i]
            if w.pending_mode is not None and tn >= w.pending_mode[1]:
                w.mode, w.ack, w.pending_mode = w.pending_mode[0], ModeAck(tn, True), None
            batch = []
            while w.next_report < len(w.reports) and w.reports[w.next_report][0] <= tn:
                batch.append(w.reports[w.next_report][1])
                w.next_report += 1
            owns[i] = OwnshipState(tn, la, lo, al, height, vn, ve, vd, None)
            batches.append(batch)
        for i, gone in zip(live, step_many([worlds[i].tracker for i in live], [float(now[i]) for i in live],
                                           batches, [owns[i] for i in live])):
            worlds[i].decider.detector.forget(gone)
            if bank is not None and gone:
                bank.forget([(i, key) for key in gone])
        # Every world's tracks at its own "now" (the lockstep keeps their offsets fixed), screened as flat arrays;
        # the deciding worlds' rows gathered from them for the raw geometry at the ownship's velocity and, for
        # worlds avoiding, at the velocity it will resume (one vectorised call); then their alert levels.
        groups, deciding, resuming, where = [], [], [], {}  # where: world → (prediction, index)
        for t_now in np.unique(now[live]):
            group = [i for i in live if now[i] == t_now]
            pred = Prediction([worlds[i].tracker for i in group], float(t_now), [owns[i] for i in group])
            near = _may_alert(pred, screen_m, detector.lookahead_s)
            js = [j for j, i in enumerate(group) if near[j] or worlds[i].decider.avoiding]
            back_js = [j for j in js if worlds[group[j]].decider.avoiding]
            groups.append((pred, js, back_js, [worlds[group[j]].decider.resume_velocity for j in back_js]))
            deciding += [group[j] for j in js]
            resuming += [group[j] for j in back_js]
            where.update((group[j], (pred, j)) for j in js)
        feeds = [pred.gather(js) for pred, js, _, _ in groups] + \
            [pred.gather(back_js, np.array(v).reshape(-1, 3)) for pred, _, back_js, v in groups]
        rel_p, rel_v, pos_cov, vel_cov, counts = (np.concatenate(parts) for parts in zip(*feeds))
        bounds = np.concatenate([[0], np.cumsum(counts)]).astype(int)
        spans = [slice(a, b) for a, b in zip(bounds[:-1].tolist(), bounds[1:].tolist())]
        own_rows, resume_rows = dict(zip(deciding, spans)), dict(zip(resuming, spans[len(deciding):]))
        raw = detector.raw(rel_p, rel_v, pos_cov, vel_cov) if deciding else None
        keys = {i: where[i][0].keys(where[i][1]) for i in deciding}
        levels = _levels(detector, bank, deciding, keys, rel_p, rel_v, raw, own_rows, now) if deciding else {}
        decisions, clear_levels = {}, {}
        for i in deciding:
            if worlds[i].decider.stays_clear(levels[i]):
                clear_levels[i] = int(levels[i].max(initial=0))  # the step's answer: clear, nothing changed
                continue
            resume = resume_rows.get(i)
            view = where[i][0].view(where[i][1])
            # A take-over starts in a world standing for several laws: from here on each law flies its own.
            for j in [i] + (fork(i) if len(worlds[i].laws) > 1 else []):
                if j != i:
                    live.append(j)
                decisions[j] = worlds[j].decider.step(snapshot_from_tracks(view, owns[i]), take(raw, own_rows[i]),
                                                      take(raw, resume) if resume else None, levels[i])
        now = veh.t0 + k * tick_dt  # forked worlds included
        pos, vel = veh.pos, veh.vel
        for i in live:
            w, tn = worlds[i], float(now[i])
            decision = decisions.get(i)
            if decision is not None:
                w.decisions += 1
                veh.rec_level[i, k] = max((t.alert_level for t in decision.threats), default=0)
            else:
                if i in clear_levels:
                    w.decisions += 1
                    veh.rec_level[i, k] = clear_levels[i]
                if w.commander.idle:
                    continue  # "clear" to an idle commander: nothing would change (records stay False)
                decision = Decision(tn, [], None, False, "clear")  # the threats would only feed COLLISION reports
            status = VehicleStatus(tn, w.cfg.mavlink.target_system, w.mode, 0, True, 3, 2)
            was = w.commander.in_control
            for cmd in w.commander.step(tn, status, 0.0, decision, w.ack):
                if isinstance(cmd, SetMode):
                    w.pending_mode = (cmd.mode, tn + spec.mode_delay_s)
                elif isinstance(cmd, SendSetpoint) and w.mode == _GUIDED:
                    sp = cmd.setpoint
                    veh.pending[i] = limit_command(np.array([sp.vn_mps, sp.ve_mps, sp.vd_mps]), r, veh.top_speed[i])
                    veh.pending_t[i] = tn + r.dead_time_s
                    w.last_setpoint_t = tn
            if w.commander.in_control and not was:
                w.takeovers += 1
            if was and not w.commander.in_control:
                w.handback_t, w.rejoin_t = tn, None
                if w.commander.state.name == "LOCKED_OUT":
                    w.decider.reset()
            veh.rec_avoid[i, k] = w.commander.in_control
        back = [i for i in live if worlds[i].handback_t is not None and worlds[i].rejoin_t is None
                and not worlds[i].commander.in_control]
        if back:
            point, _ = follower.cross_track(pos)
            for i in back:
                if float(np.linalg.norm(point[i] - pos[i])) < spec.rejoin_tolerance_m:
                    worlds[i].rejoin_t = float(now[i])
    flights: dict[str, list] = {law: [None] * m for law in laws}
    for i, w in enumerate(worlds):
        n = w.n_ticks
        flight = Flight(veh.t0[i] + np.arange(n) * tick_dt, veh.rec_pos[i, :n], veh.rec_vel[i, :n],
                        veh.rec_avoid[i, :n], veh.rec_level[i, :n], w.takeovers, w.handback_t, w.rejoin_t,
                        list(w.commander.events), w.decisions)
        for law in w.laws:  # laws that never acted share one flight (one object: its metrics are computed once)
            flights[law][w.enc_index] = flight
    return flights


def _levels(detector, bank: AlertFilterBank | None, deciding: list[int], keys: dict, rel_p: np.ndarray,
            rel_v: np.ndarray, raw, own_rows: dict, now: np.ndarray) -> dict[int, np.ndarray]:
    """Every deciding world's alert levels: through the shared filter bank (one update over the worlds' rows, in
    ``deciding`` order), or straight from the raw geometry for a detector without memory."""
    if bank is None:
        return {i: detector.assess(float(now[i]), keys[i], rel_p[own_rows[i]], rel_v[own_rows[i]],
                                   take(raw, own_rows[i])).levels for i in deciding}
    flat = [(i, key) for i in deciding for key in keys[i]]
    stop = own_rows[deciding[-1]].stop
    filtered = bank.update_slots(bank.slots(flat), raw.levels[:stop],
                                 np.repeat(now[deciding], [len(keys[i]) for i in deciding])) if flat \
        else np.zeros(0, dtype=int)
    return {i: filtered[own_rows[i]] for i in deciding}
