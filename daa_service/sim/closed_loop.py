"""One encounter in fast time, no sockets: the service's own tracking → alerting → resolution → guidance →
commander code around a simulated ownship and an ADS-B sensor.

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

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from .. import config as config_mod
from .. import geo
from ..commander import Commander, ModeAck, SendSetpoint, SetMode
from ..config import Config
from ..detection.cpa import horizontal_cpa
from ..decision import Decider, Decision, snapshot_from_tracks
from ..model import AltitudeType, OwnshipState, TrafficReport, TrafficSource, VehicleStatus
from ..tracking.manager import TrackManager
from .dynamics import CopterState, Response, VelocityLoop
from .encounters import Encounter
from .trajectories import SensorSpec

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
        t = np.arange(ac.t_s[0] + rng.uniform(0, 1.0 / spec.rate_hz), ac.t_s[-1], 1.0 / spec.rate_hz)
        t = t[rng.random(len(t)) >= spec.dropout]
        pos, vel = ac.at(t)
        pos = pos + rng.normal(0, 1, pos.shape) * [spec.pos_sigma_m, spec.pos_sigma_m, spec.alt_sigma_m]
        vel = vel + rng.normal(0, 1, vel.shape) * [spec.vel_sigma_mps, spec.vel_sigma_mps, spec.vs_sigma_mps]
        lat, lon, alt = geo.from_ned(enc.origin, pos[:, 0], pos[:, 1], pos[:, 2])
        arrival = t + spec.latency_s * rng.uniform(0.5, 1.5, len(t))
        icao = 0xA00000 + k
        key = f"icao:{icao:06X}"
        for i in range(len(t)):
            out.append((float(arrival[i]), TrafficReport(
                float(t[i]), key, TrafficSource.ADSB, icao, ac.name[:8], float(lat[i]), float(lon[i]),
                float(alt[i]), AltitudeType.GEOMETRIC, float(vel[i, 0]), float(vel[i, 1]), float(vel[i, 2]),
                ac.emitter_type)))
    out.sort(key=lambda x: x[0])
    return out


class PathFollower:
    """AUTO: fly the nominal path at the nominal speed, steering back onto it (intercept capped) when off it."""

    def __init__(self, enc: Encounter, spec: LoopSpec) -> None:
        own = enc.ownship
        self._p = own.pos_m
        self._v = own.vel_mps
        self._seg = np.diff(own.pos_m, axis=0)
        self._len2 = np.maximum(np.einsum("ij,ij->i", self._seg, self._seg), 1e-12)
        self._k = spec.path_gain_per_s
        self._tan = math.tan(math.radians(spec.max_intercept_deg))
        self._i = 0

    def cross_track(self, pos: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(closest path point, nominal velocity there) — searched forward from the last segment."""
        lo, hi = self._i, min(self._i + 40, len(self._seg))
        rel = pos - self._p[lo:hi]
        s = np.clip(np.einsum("ij,ij->i", rel, self._seg[lo:hi]) / self._len2[lo:hi], 0.0, 1.0)
        pts = self._p[lo:hi] + s[:, None] * self._seg[lo:hi]
        j = int(np.argmin(np.einsum("ij,ij->i", pos - pts, pos - pts)))
        self._i = lo + j
        return pts[j], self._v[lo + j] + (self._v[min(lo + j + 1, len(self._v) - 1)] - self._v[lo + j]) * s[j]

    def velocity(self, pos: np.ndarray) -> np.ndarray:
        point, v_nom = self.cross_track(pos)
        err = point - pos
        speed = float(np.linalg.norm(v_nom[:2]))
        lateral = self._k * err
        lateral[:2] = lateral[:2] - v_nom[:2] * (lateral[:2] @ v_nom[:2]) / max(speed * speed, 1e-9)
        cap = self._tan * max(speed, 1.0)
        n = float(np.hypot(lateral[0], lateral[1]))
        if n > cap:
            lateral[:2] *= cap / n
        return v_nom + lateral


def _may_alert(view, own_velocity: np.ndarray, reach_m: float, lookahead_s: float) -> bool:
    if not len(view.keys):
        return False
    cpa = horizontal_cpa(view.rel_position_m, view.velocity_mps - own_velocity, lookahead_s)
    return bool(np.any(cpa.horizontal_m < reach_m))


def fly_equipped(enc: Encounter, cfg: Config, spec: LoopSpec, rng: np.random.Generator,
                 response: Response | None = None) -> Flight:
    cfg = encounter_config(cfg, enc)
    cruise = cfg.resolution.max_speed_mps
    r = response or Response.recorded()
    r = dataclasses.replace(r, max_speed_mps=cruise, wp_speed_mps=cruise)
    tracker = TrackManager(cfg.tracking)
    decider = Decider(cfg.detection, cfg.resolution)
    commander = Commander(cfg.commander, decider.law.collision_action)
    follower = PathFollower(enc, spec)
    reports = adsb_reports(enc, spec.sensor, rng)
    p0, v0 = enc.ownship.at(enc.t0_s)
    loop = VelocityLoop(r, CopterState(pos=p0.copy(), vel=v0.copy()))
    detector = decider.detector
    screen_m = detector.reach_m + spec.screen_margin_m

    mode, pending, ack = _AUTO, None, None
    last_setpoint_t = -math.inf
    tick_dt = 1.0 / spec.tick_hz
    sub = max(1, int(round(tick_dt / spec.dynamics_dt_s)))
    dt = tick_dt / sub
    times = np.arange(enc.t0_s, enc.t1_s + 1e-9, tick_dt)
    n = len(times)
    pos, vel = np.empty((n, 3)), np.empty((n, 3))
    avoiding = np.zeros(n, bool)
    level = np.zeros(n, int)
    next_report, decisions, takeovers = 0, 0, 0
    handback_t = rejoin_t = None
    clear = None
    for k, now in enumerate(times):
        if k:
            for j in range(sub):
                t = now - tick_dt + j * dt
                if mode == _GUIDED:
                    if t - last_setpoint_t > r.guided_timeout_s:
                        loop.command(t, np.zeros(3))  # ArduCopter stops when the setpoints stop
                        last_setpoint_t = math.inf
                else:
                    loop.command(t, follower.velocity(loop.state.pos))
                loop.step(t, dt)
        s = loop.state
        if pending is not None and now >= pending[1]:
            mode, ack, pending = pending[0], ModeAck(now, True), None
        pos[k], vel[k] = s.pos, s.vel
        batch = []
        while next_report < len(reports) and reports[next_report][0] <= now:
            batch.append(reports[next_report][1])
            next_report += 1
        lat, lon, alt = geo.from_ned(enc.origin, float(s.pos[0]), float(s.pos[1]), float(s.pos[2]))
        own = OwnshipState(float(now), float(lat), float(lon), float(alt), float(-s.pos[2]), float(s.vel[0]),
                           float(s.vel[1]), float(s.vel[2]), None)
        decider.detector.forget(tracker.step(now, batch, own))
        view = tracker.predict_all(now, own)
        if decider.avoiding or _may_alert(view, s.vel, screen_m, detector.lookahead_s):
            decision = decider.step(snapshot_from_tracks(view, own))
            decisions += 1
            level[k] = max((t.alert_level for t in decision.threats), default=0)
        else:
            clear = clear or Decision(now, [], None, False, "clear")
            decision = clear
        status = VehicleStatus(float(now), cfg.mavlink.target_system, mode, 0, True, 3, 2)
        was = commander.in_control
        for cmd in commander.step(now, status, 0.0, decision, ack):
            if isinstance(cmd, SetMode):
                pending = (cmd.mode, now + spec.mode_delay_s)
            elif isinstance(cmd, SendSetpoint) and mode == _GUIDED:
                sp = cmd.setpoint
                loop.command(now, np.array([sp.vn_mps, sp.ve_mps, sp.vd_mps]))
                last_setpoint_t = now
        if commander.in_control and not was:
            takeovers += 1
        if was and not commander.in_control:
            handback_t, rejoin_t = float(now), None
            if commander.state.name == "LOCKED_OUT":
                decider.reset()
        avoiding[k] = commander.in_control
        if handback_t is not None and rejoin_t is None and not commander.in_control:
            point, _ = follower.cross_track(s.pos)
            if float(np.linalg.norm(point - s.pos)) < spec.rejoin_tolerance_m:
                rejoin_t = float(now)
    return Flight(times, pos, vel, avoiding, level, takeovers, handback_t, rejoin_t, list(commander.events),
                  decisions)
