"""Encounters in fast time, no sockets: the service's own ``Pipeline`` (tracking → alerting → resolution →
guidance → commander) around a simulated ownship and an ADS-B sensor, many encounters in lockstep
(``fly_many``), and many laws over the same encounters (``fly_laws``: the laws share each encounter's flight
until one acts).

Each vehicle's pipeline is stepped as the service steps it, with ADS-B reports (sampled from the intruders'
trajectories with noise, dropouts and latency) and the simulated autopilot's mode; ``batch.run_ticks`` does the
pipelines' work together. The loop here is only the world: the ownship is the fake vehicle's fitted GUIDED
velocity loop (``sim.dynamics``); in AUTO it flies its mission — the encounter's nominal ownship trajectory — by
following that path, and after a hand-back resumes it as ArduPilot resumes the current mission item: straight
from where it is to the waypoint (the path's end), which it reports as its route target; the autopilot switches
mode ``mode_delay_s`` after being asked. The unequipped flight is the nominal trajectory itself.
"""

from __future__ import annotations

import copy
import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from .. import config as config_mod
from .. import geo
from ..commander import ModeAck, SendSetpoint, SetMode
from ..config import Config
from ..detection.alerting import AlertFilterBank
from ..decision import max_alert_level
from ..detection.detector import make_detector
from ..model import AltitudeType, OwnshipState, RouteTarget, TrafficReport, TrafficSource, VehicleStatus
from ..cooperative.cooperation import Heard
from ..pipeline import Autopilot, Pipeline, Tick
from ..sim.dynamics import Response, accelerate, clip_horizontal, limit_command
from ..sim.trajectories import SensorSpec, observe
from .batch import run_ticks
from .encounters import Encounter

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
    trigger: str = ""  # what started the first take-over (decision.TRIGGERS); "" without one


def top_speed_mps(cfg: Config, enc: Encounter) -> float:
    """The world's vehicle: as fast as its configured limit, or 20 % above the cruise its mission flies (the
    10 m/s default is ArduCopter's WPNAV_SPEED; the generated ownships cruise at 10–30 m/s). The service is
    configured as it ships: it learns the cruise from the vehicle (guidance.limit)."""
    return max(cfg.resolution.max_speed_mps, 1.2 * cruise_mps(enc))


def cruise_mps(enc: Encounter) -> float:
    """The fastest the encounter's mission flies."""
    return float(np.max(np.hypot(enc.ownship.vel_mps[:, 0], enc.ownship.vel_mps[:, 1])))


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


def _report(t_s: float, icao: int, name: str, origin: geo.Anchor, pos: np.ndarray, vel: np.ndarray,
            emitter_type: int) -> TrafficReport:
    lat, lon, alt = geo.from_ned(origin, float(pos[0]), float(pos[1]), float(pos[2]))
    return TrafficReport(t_s, f"icao:{icao:06X}", TrafficSource.ADSB, icao, name[:8], float(lat), float(lon),
                         float(alt), AltitudeType.GEOMETRIC, float(vel[0]), float(vel[1]), float(vel[2]), emitter_type)


class LiveAdsb:
    """The ADS-B of another simulated vehicle (an equipped peer flying its own closed loop): the sample times,
    dropouts, noise and latency drawn up front as ``adsb_reports`` draws them, the state read from the peer's
    flight as it happens (its position at the tick, taken back to the sample time along its velocity)."""

    def __init__(self, partner: int, icao: int, t0_s: float, t1_s: float, spec: SensorSpec,
                 rng: np.random.Generator) -> None:
        times = np.arange(t0_s + rng.uniform(0, 1.0 / spec.rate_hz), t1_s, 1.0 / spec.rate_hz)
        def zero(t):  # the noise alone: the truth is read as the peer flies
            return np.zeros((len(t), 3)), np.zeros((len(t), 3))

        self.arrival, self.t, self.dpos, self.dvel = observe(times, zero, spec, rng)
        self.partner, self.icao, self._next = partner, icao, 0

    def sample(self, now: float, pos: np.ndarray, vel: np.ndarray, origin: geo.Anchor,
               out: list[tuple[float, TrafficReport]], first: int) -> None:
        """Reports of samples taken by ``now`` into ``out`` (its unread part, from ``first``, kept by arrival)."""
        added = False
        while self._next < len(self.t) and self.t[self._next] <= now:
            k = self._next
            ts = float(self.t[k])
            p = pos - vel * (now - ts) + self.dpos[k]
            out.append((float(self.arrival[k]), _report(ts, self.icao, "peer", origin, p, vel + self.dvel[k], 14)))
            self._next += 1
            added = True
        if added:
            out[first:] = sorted(out[first:], key=lambda x: x[0])


def mirrored(enc: Encounter) -> Encounter:
    """The encounter seen from its (first) intruder: its trajectory the mission, the ownship the traffic."""
    return dataclasses.replace(enc, ownship=enc.intruders[0], intruders=(enc.ownship,))


PEER_ICAO = 0xC00000  # the simulated equipped vehicles' addresses: PEER_ICAO + world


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

    def end(self) -> np.ndarray:
        """Each vehicle's waypoint: the end of its path."""
        return self._p[self._path, -1]

    def velocity(self, pos: np.ndarray, resumed: np.ndarray | None = None) -> np.ndarray:
        """AUTO's command per vehicle. ``resumed``: vehicles handed back after an avoidance, which fly straight
        to their waypoint at the nominal speed, as ArduPilot resumes the current mission item (from where it
        is, not back onto the leg)."""
        point, v_nom = self.cross_track(pos)
        cmd = self._track(pos, point, v_nom)
        if resumed is not None and resumed.any():
            to_end = self.end()[resumed] - pos[resumed]
            dist = np.maximum(np.linalg.norm(to_end, axis=1), 1e-9)
            speed = np.linalg.norm(v_nom[resumed], axis=1)
            cmd[resumed] = to_end * (np.minimum(speed, dist) / dist)[:, None]
        return cmd

    def _track(self, pos: np.ndarray, point: np.ndarray, v_nom: np.ndarray) -> np.ndarray:
        speed2 = np.maximum(np.einsum("mi,mi->m", v_nom[:, :2], v_nom[:, :2]), 1e-9)
        lateral = self._k * (point - pos)
        along = np.einsum("mi,mi->m", lateral[:, :2], v_nom[:, :2]) / speed2
        lateral[:, :2] -= v_nom[:, :2] * along[:, None]
        cap = self._tan * np.maximum(np.sqrt(speed2), 1.0)
        lateral[:, :2] = clip_horizontal(lateral[:, :2], cap)
        return v_nom + lateral


def _pad(a: np.ndarray, k: int) -> np.ndarray:
    return np.vstack([a, np.repeat(a[-1:], k - len(a), axis=0)]) if len(a) < k else a


@dataclass(slots=True)
class _World:
    """One encounter's vehicle: its pipeline and the autopilot's state that is not dynamics, standing for every
    law in ``laws`` (more than one only until the first take-over: before a law acts, all fly alike)."""

    enc_index: int
    laws: tuple[str, ...]
    cfgs: dict[str, Config]  # per law
    pipeline: Pipeline
    reports: list
    n_ticks: int
    next_report: int = 0
    mode: str = _AUTO
    pending_mode: tuple[str, float] | None = None
    ack: ModeAck | None = None
    last_setpoint_t: float = -math.inf
    live: LiveAdsb | None = None  # an equipped peer's ADS-B (flown in the same loop), else ``reports`` replayed
    intent: object = None  # what the pipeline told its peer last tick (``Tick.intent``), and when
    intent_t: float = -math.inf
    in_control: bool = False  # the commander, after the last tick
    takeovers: int = 0
    trigger: str = ""  # the first take-over's (decision.TRIGGERS)
    handback_t: float | None = None
    rejoin_t: float | None = None

    @property
    def cfg(self) -> Config:
        return self.cfgs[self.laws[0]]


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
    pending_setpoint: np.ndarray  # (W,) bool: the pending command is a GUIDED setpoint
    rec_pos: np.ndarray  # (capacity, ticks, 3)
    rec_vel: np.ndarray
    rec_avoid: np.ndarray  # (capacity, ticks)
    rec_level: np.ndarray

    _ROWS = ("t0", "origin", "top_speed", "pos", "vel", "acc", "active", "pending", "pending_t", "pending_setpoint")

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


def fly_pairs(encs: list[Encounter], cfg: Config, spec: LoopSpec, rngs: list[np.random.Generator],
              response: Response | None = None) -> list[tuple[Flight, Flight]]:
    """Both aircraft of each encounter equipped with ``cfg``, each its own vehicle, tracker, decider and
    commander, seeing the other by ADS-B as it flies; with ``cooperative.enabled`` each also hears the other's
    intent one tick late (the bus's latency at the evaluation's tick). Returns (ownship's, intruder's) flights."""
    law = cfg.resolution.law
    flights = fly_laws(encs, cfg, [law], spec, rngs, response, pairs=True)[law]
    return list(zip(flights[0::2], flights[1::2]))


def fly_laws(encs: list[Encounter], cfg: Config, laws: list[str], spec: LoopSpec, rngs: list[np.random.Generator],
             response: Response | None = None, pairs: bool = False) -> dict[str, list[Flight]]:
    """Fly every encounter equipped with each of ``laws`` (``cfg`` otherwise), in lockstep: a pipeline per
    flight, while the dynamics, the path following, the geodesy and the pipelines' work (``batch``) are computed
    for all flights at once.

    Each encounter's ADS-B reports are drawn once from its ``rng``, so every law sees the same sensor noise; then
    its flights are one and the same until a law first acts (the first take-over), and that common part is flown
    once: one world per encounter, forked into one per law the tick a take-over starts. Encounter k's flight
    with a law does not depend on which other encounters or laws share its batch."""
    r = response or Response.recorded()
    tick_dt = 1.0 / spec.tick_hz
    sub = max(1, int(round(tick_dt / spec.dynamics_dt_s)))
    dt = tick_dt / sub
    law_cfgs = {law: config_mod.replace(cfg, resolution={"law": law}) for law in laws}
    # One alert-filter bank for every vehicle (each pipeline's filters are its scope of it): one vectorised
    # update a tick filters exactly as each pipeline's own bank would.
    bank = AlertFilterBank(make_detector(cfg.detection).cfg, sample_s=cfg.detection.alert_sample_s) \
        if cfg.detection.alerter != "cylinder" else None

    def pipeline(c: Config, w: int) -> Pipeline:
        return Pipeline(c, detector=make_detector(c.detection, bank.scope(w) if bank is not None else None))

    worlds = []
    if pairs:  # world 2e flies encounter e's ownship, 2e + 1 its intruder; each the other's traffic
        if len(laws) != 1:
            raise ValueError("pairs: one law")
        flown = [x for enc in encs for x in (enc, mirrored(enc))]
        for j, enc in enumerate(flown):
            c = config_mod.replace(cfg, ingest={"own_icao": PEER_ICAO + j}, resolution={"law": laws[0]})
            n = int(math.floor((enc.t1_s - enc.t0_s) / tick_dt + 1e-9)) + 1
            live = LiveAdsb(j ^ 1, PEER_ICAO + (j ^ 1), enc.t0_s, enc.t1_s, spec.sensor, rngs[j // 2])
            worlds.append(_World(j, tuple(laws), {laws[0]: c}, pipeline(c, j), [], n, live=live))
    else:
        flown = encs
        for e, (enc, rng) in enumerate(zip(encs, rngs)):
            cfgs = law_cfgs
            worlds.append(_World(e, tuple(laws), cfgs, pipeline(cfgs[laws[0]], e),
                                 adsb_reports(enc, spec.sensor, rng),
                                 int(math.floor((enc.t1_s - enc.t0_s) / tick_dt + 1e-9)) + 1))
    encs = flown
    m = len(worlds)
    follower = PathFollower(encs, spec)
    start = [e.ownship.at(e.t0_s) for e in encs]
    vel0 = np.array([v for _, v in start])
    n_ticks = max(w.n_ticks for w in worlds)
    rows = m * len(laws)
    veh = _Vehicles(np.array([e.t0_s for e in encs]),
                    np.array([[e.origin.lat_deg, e.origin.lon_deg, e.origin.alt_m] for e in encs]),
                    np.array([top_speed_mps(w.cfg, e) for w, e in zip(worlds, encs)]), np.array([p for p, _ in start]),
                    vel0, np.zeros((m, 3)), vel0.copy(), vel0.copy(), np.full(m, math.inf), np.zeros(m, bool),
                    np.full((rows, n_ticks, 3), np.nan), np.full((rows, n_ticks, 3), np.nan),
                    np.zeros((rows, n_ticks), bool), np.zeros((rows, n_ticks), int))

    def fork(i: int, autopilot: Autopilot) -> list[tuple[int, Tick]]:
        """World ``i`` keeps its first law; a world for each other law, with the same past: the vehicle, the
        tracks and their alert filters copied, and this tick decided again by the law's own pipeline."""
        w = worlds[i]
        born = []
        for law in w.laws[1:]:
            j = len(worlds)
            tracker = copy.deepcopy(w.pipeline.tracker, {id(w.cfg.tracking): w.cfg.tracking})
            detector = make_detector(w.cfgs[law].detection, bank.scope(j) if bank is not None else None)
            if bank is not None:
                w.pipeline.detector.filters.copy_to(detector.filters, w.pipeline.tracker.tracks)
            forked, tick = w.pipeline.fork(w.cfgs[law], tracker, detector, autopilot)
            worlds.append(dataclasses.replace(w, laws=(law,), pipeline=forked))
            veh.fork(i)
            follower.fork(i)
            born.append((j, tick))
        w.laws = w.laws[:1]
        return born

    for k in range(n_ticks):
        if k:
            guided = np.array([w.mode == _GUIDED for w in worlds])
            last_sp = np.array([w.last_setpoint_t for w in worlds])
            resumed = np.array([w.handback_t is not None for w in worlds])  # AUTO heads for its waypoint
            for j in range(sub):
                t = veh.t0 + (k - 1) * tick_dt + j * dt
                due = t >= veh.pending_t
                veh.active[due] = veh.pending[due]
                veh.pending_t[due] = math.inf
                auto_cmd = limit_command(follower.velocity(veh.pos, resumed), r, veh.top_speed)
                stop = guided & (t - last_sp > r.guided_timeout_s)  # ArduCopter stops when the setpoints stop
                issue = ~guided | stop
                veh.pending[issue] = np.where(stop[issue, None], 0.0, auto_cmd[issue])
                veh.pending_t[issue] = t[issue] + r.dead_time_s
                veh.pending_setpoint[issue] = False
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
        # AUTO's route target, as ArduPilot reports its waypoint (POSITION_TARGET_GLOBAL_INT): the path's end
        end = follower.end()
        r_lat, r_lon, r_alt = geo.from_ned(geo.Anchor(veh.origin[:, 0], veh.origin[:, 1], veh.origin[:, 2]),
                                           end[:, 0], end[:, 1], end[:, 2])
        routes = [RouteTarget(t, a, b, c) for t, a, b, c in zip(now.tolist(), r_lat.tolist(), r_lon.tolist(),
                                                               r_alt.tolist())]
        states = list(zip(now.tolist(), lat.tolist(), lon.tolist(), alt.tolist(), (-pos[:, 2]).tolist(), vel.tolist()))
        anchors = [geo.Anchor(*o) for o in veh.origin.tolist()] if pairs else None
        gens, autopilots = [], {}
        for i in live:
            w, (tn, la, lo, al, height, (vn, ve, vd)) = worlds[i], states[i]
            if w.pending_mode is not None and tn >= w.pending_mode[1]:
                w.mode, w.ack, w.pending_mode = w.pending_mode[0], ModeAck(tn, True), None
            batch, heard = [], None
            if w.live is not None:
                w.live.sample(tn, pos[w.live.partner], vel[w.live.partner], anchors[i], w.reports, w.next_report)
                peer = worlds[w.live.partner]
                if peer.intent is not None:
                    heard = {peer.intent.icao: Heard(peer.intent, peer.intent_t)}
            while w.next_report < len(w.reports) and w.reports[w.next_report][0] <= tn:
                batch.append(w.reports[w.next_report][1])
                w.next_report += 1
            autopilots[i] = Autopilot(VehicleStatus(tn, w.cfg.mavlink.target_system, w.mode, 0, True, 3, 2), w.ack,
                                      route_target=routes[i])
            gens.append(w.pipeline.tick(tn, batch, OwnshipState(tn, la, lo, al, height, vn, ve, vd, None),
                                        autopilots[i], heard))
        ticks = dict(zip(live, run_ticks(gens)))
        for i in list(live):  # a take-over in a world standing for several laws: from here on each flies its own
            if len(worlds[i].laws) > 1 and ticks[i].decision is not None and ticks[i].decision.avoiding:
                for j, tick in fork(i, autopilots[i]):
                    live.append(j)
                    ticks[j] = tick
        now = veh.t0 + k * tick_dt  # forked worlds included
        pos = veh.pos
        for i in live:
            w, tn, tick = worlds[i], float(now[i]), ticks[i]
            if pairs:  # heard by the peer next tick
                w.intent, w.intent_t = tick.intent, tn
            if tick.decision is not None:
                veh.rec_level[i, k] = max_alert_level(tick.decision.threats)
            for cmd in tick.commands:
                if isinstance(cmd, SetMode):
                    w.pending_mode = (cmd.mode, tn + spec.mode_delay_s)
                elif isinstance(cmd, SendSetpoint) and w.mode == _GUIDED:
                    if veh.pending_setpoint[i] and tn >= veh.pending_t[i]:
                        veh.active[i] = veh.pending[i]  # the last setpoint took effect before this one arrived
                    veh.pending_setpoint[i] = True
                    sp = cmd.setpoint
                    veh.pending[i] = limit_command(np.array([sp.vn_mps, sp.ve_mps, sp.vd_mps]), r, veh.top_speed[i])
                    veh.pending_t[i] = tn + r.dead_time_s
                    w.last_setpoint_t = tn
            was, w.in_control = w.in_control, w.pipeline.commander.in_control
            if w.in_control and not was:
                w.takeovers += 1
                adv = tick.decision.advisory if tick.decision is not None else None
                w.trigger = w.trigger or (adv.trigger if adv is not None else "")
            if was and not w.in_control:
                w.handback_t, w.rejoin_t = tn, None
            veh.rec_avoid[i, k] = w.in_control
        back = [i for i in live if worlds[i].handback_t is not None and worlds[i].rejoin_t is None
                and not worlds[i].pipeline.commander.in_control]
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
                        list(w.pipeline.commander.events), w.trigger)
        for law in w.laws:  # laws that never acted share one flight (one object: its metrics are computed once)
            flights[law][w.enc_index] = flight
    return flights
