"""How close the fake vehicle is to the real ArduCopter SITL, on the same command sequences (``daa-service bench
fidelity``).

The SITL recordings in ``sitl_fixtures/`` hold every frame a companion exchanged with a real ArduCopter SITL.
Their commands are played again, at their recorded times, into the fake vehicle over loopback TCP (a client of
ours speaking as that companion), and what the fake reports is compared with what SITL reported:

- GUIDED velocity response: the velocity setpoints of ``arducopter_guided_velocity.tlog``; RMSE of the fake's
  LOCAL_POSITION_NED velocity against SITL's, at SITL's sample times, from the first setpoint on;
- mode-change latency: each DO_SET_MODE of ``arducopter_handover.tlog`` to the first HEARTBEAT that shows the
  new mode, for SITL (from the recording) and for the fake (the same requests);
- AUTO and its resumption: that recording's whole companion sequence (AUTO to a waypoint, a GUIDED spell, AUTO
  again) from the same place; velocity RMSE over it and over the resumed leg (measured, no target yet).

The fitted model alone (``sim.fit.residual``, no sockets) is printed beside it for reference.
"""

from __future__ import annotations

import asyncio
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .. import geo
from ..clock import Clock
from ..link import outbound, tlog
from ..link.codec import MavCodec
from ..link.mav import dialect, mode_name
from ..link.transport import Endpoint
from . import fit
from . import scenario as sc
from ..model import Setpoint
from .dynamics import Response
from .fake_vehicle import FakeVehicle

FIXTURES = Path(__file__).resolve().parents[2] / "sitl_fixtures"
GUIDED_LOG = "arducopter_guided_velocity.tlog"
HANDOVER_LOG = "arducopter_handover.tlog"
VELOCITY_TARGET_MPS = 0.15  # issue 20: the fake within this of SITL (SITL against its own recording: 0.13)
LATENCY_TARGET_S = 0.2


@dataclass(frozen=True, slots=True)
class Fidelity:
    velocity_rmse_mps: float  # the fake over loopback against SITL's recording
    model_rmse_mps: float  # the fitted model alone against the same recording
    samples: int
    sitl_mode_latency_s: tuple[float, ...]
    fake_mode_latency_s: tuple[float, ...]
    # The handover sequence (AUTO, GUIDED spell, AUTO again): measured, no target yet — the fake's AUTO flies at
    # the waypoint with the GUIDED response; ArduCopter's follows the leg with jerk-limited S-curves (slower to
    # speed up, and holding the leg's gentle descent)
    auto_rmse_mps: float = math.nan
    auto_resumed_rmse_mps: float = math.nan

    @property
    def latency_gap_s(self) -> float:
        return abs(float(np.mean(self.fake_mode_latency_s)) - float(np.mean(self.sitl_mode_latency_s)))

    def as_dict(self) -> dict:
        return {
            "velocity_rmse_mps": round(self.velocity_rmse_mps, 4),
            "velocity_target_mps": VELOCITY_TARGET_MPS,
            "model_rmse_mps": round(self.model_rmse_mps, 4),
            "samples": self.samples,
            "sitl_mode_latency_s": [round(x, 4) for x in self.sitl_mode_latency_s],
            "fake_mode_latency_s": [round(x, 4) for x in self.fake_mode_latency_s],
            "mode_latency_gap_s": round(self.latency_gap_s, 4),
            "mode_latency_target_s": LATENCY_TARGET_S,
            "auto_handover_rmse_mps": round(self.auto_rmse_mps, 4),
            "auto_resumed_rmse_mps": round(self.auto_resumed_rmse_mps, 4),
        }


def _commands(path: Path) -> tuple[float, list[tuple[float, object]]]:
    """The companion's frames (component 191) with times from the first one, and that first time."""
    frames = [(t, m) for t, m in tlog.read(path) if m.get_srcComponent() == 191]
    if not frames:
        raise ValueError(f"{path}: no companion frames to play")
    t0 = frames[0][0]
    return t0, [(t - t0, m) for t, m in frames]


def sitl_mode_latencies(path: Path) -> list[float]:
    """DO_SET_MODE → the first autopilot HEARTBEAT showing that mode, as recorded."""
    out, pending = [], None
    for t, m in tlog.read(path):
        kind = m.get_type()
        if kind == "COMMAND_LONG" and m.command == dialect.MAV_CMD_DO_SET_MODE and m.get_srcComponent() == 191:
            pending = (t, int(m.param2))
        elif kind == "HEARTBEAT" and m.get_srcComponent() == 1 and pending and m.custom_mode == pending[1] \
                and t >= pending[0]:
            out.append(t - pending[0])
            pending = None
    return out


class _Companion:
    """Our side of the replay: an endpoint speaking as the recorded companion, noting what the fake sends."""

    def __init__(self, port: int, clock: Clock) -> None:
        self.clock = clock
        self.codec = MavCodec(1, 191, (1, 1))
        self.endpoint = Endpoint("companion", f"tcp:127.0.0.1:{port}", self.codec, self._received, clock.now)
        self.velocity: list[tuple[float, tuple[float, float, float]]] = []
        self.modes: list[tuple[float, int]] = []

    def _received(self, endpoint, msg, t_s: float) -> None:
        kind = msg.get_type()
        if kind == "LOCAL_POSITION_NED":
            self.velocity.append((t_s, (msg.vx, msg.vy, msg.vz)))
        elif kind == "HEARTBEAT" and msg.get_srcComponent() == 1:
            self.modes.append((t_s, msg.custom_mode))

    def send(self, msg) -> None:
        self.endpoint.send(msg)

    def replay_setpoint(self, m, time_boot_ms: int) -> None:
        """A recorded SET_POSITION_TARGET_LOCAL_NED, sent again as ours."""
        self.send(self.codec.mav.set_position_target_local_ned_encode(
            time_boot_ms, 1, 1, m.coordinate_frame, m.type_mask, m.x, m.y, m.z, m.vx, m.vy, m.vz,
            m.afx, m.afy, m.afz, m.yaw, m.yaw_rate))

    def velocity_at(self, t0_s: float, times_s: np.ndarray) -> np.ndarray:
        """The fake's reported velocity at ``times_s`` after ``t0_s`` (interpolated), (len(times_s), 3)."""
        t = np.array([x[0] for x in self.velocity]) - t0_s
        v = np.array([x[1] for x in self.velocity])
        return np.column_stack([np.interp(times_s, t, v[:, k]) for k in range(3)])


async def _with_fake(vehicle: sc.VehicleSpec, time_scale: float, play, start_ned: np.ndarray | None = None) -> None:
    clock = Clock(time_scale)
    fake = FakeVehicle(sc.Scenario("fidelity", 1e6, vehicle), "tcpin:127.0.0.1:0", clock)
    if start_ned is not None:  # where the recording's vehicle was (a scenario starts over home)
        fake.copter.loop.state.pos = np.array(start_ned, dtype=float)
        fake.copter.hold_at = fake.copter.loop.state.pos.copy()
    async with asyncio.TaskGroup() as tg:
        ftask = tg.create_task(fake.run(), name="fake-vehicle")
        await fake.endpoint.ready.wait()
        me = _Companion(fake.endpoint.bound_port, clock)
        mtask = tg.create_task(me.endpoint.run(), name="companion")
        await me.endpoint.ready.wait()
        try:
            await play(me, clock)
        finally:
            mtask.cancel()
            ftask.cancel()


async def _velocity(time_scale: float) -> tuple[float, int]:
    rec = fit.load_recording(FIXTURES / GUIDED_LOG)
    _, frames = _commands(FIXTURES / GUIDED_LOG)
    setpoints = [(t, m) for t, m in frames if m.get_type() == "SET_POSITION_TARGET_LOCAL_NED"]
    t_first = setpoints[0][0]
    vehicle = sc.VehicleSpec(start_mode="GUIDED", start_alt_rel_m=30.0, mission=(), wp_speed_mps=0.0)
    result: dict = {}

    v_first = rec.sample_v[int(np.searchsorted(rec.sample_t, rec.command_t[0]))]

    async def play(me: _Companion, clock: Clock) -> None:
        # SITL's state at the first setpoint: flying at the recording's first velocity. Get there the same way,
        # with GUIDED setpoints, and hold it until the recorded sequence starts.
        t_roll = clock.now()
        while clock.now() - t_roll < 6.0:
            me.send(outbound.velocity_setpoint(me.codec.mav, 1, 1, Setpoint(*(float(x) for x in v_first)), 0))
            await clock.sleep(0.1)
        start = clock.now()
        for t, m in setpoints:
            await clock.sleep(start + (t - t_first) - clock.now())
            me.replay_setpoint(m, int((clock.now() - start) * 1000))
        # the recording goes on after its last setpoint (the GUIDED timeout): so do we
        await clock.sleep(rec.sample_t[-1] - rec.command_t[-1] + 0.5)
        # the recording's sample times, from its first setpoint
        ts = rec.sample_t - rec.command_t[0]
        result["keep"] = keep = (ts >= 0.0) & (ts <= me.velocity[-1][0] - start)
        result["fake"] = me.velocity_at(start, ts[keep])

    await _with_fake(vehicle, time_scale, play)
    keep = result["keep"]
    err = result["fake"] - rec.sample_v[keep]
    return float(np.sqrt(np.mean(err ** 2))), int(keep.sum())


async def _mode_latency(time_scale: float) -> list[float]:
    """The handover recording's DO_SET_MODE requests, one by one, into the fake flying AUTO."""
    _, frames = _commands(FIXTURES / HANDOVER_LOG)
    requests = [int(m.param2) for _, m in frames
                if m.get_type() == "COMMAND_LONG" and m.command == dialect.MAV_CMD_DO_SET_MODE]
    vehicle = sc.VehicleSpec(start_mode="AUTO", start_alt_rel_m=30.0)
    out: list[float] = []

    async def play(me: _Companion, clock: Clock) -> None:
        await clock.sleep(1.5)
        for mode in requests:
            t = clock.now()
            me.send(outbound.set_mode(me.codec.mav, 1, 1, mode_name(mode)))
            while not any(ts >= t and m == mode for ts, m in me.modes):
                if clock.now() - t > 5.0:
                    raise RuntimeError(f"the fake vehicle never showed mode {mode_name(mode)}")
                await asyncio.sleep(0.001)
            out.append(next(ts for ts, m in me.modes if ts >= t and m == mode) - t)
            await clock.sleep(1.3)  # off the heartbeat's phase

    await _with_fake(vehicle, time_scale, play)
    return out


async def _auto_resume(time_scale: float) -> tuple[float, float, int]:
    """The handover recording from its AUTO start to the ground station's LOITER: AUTO toward the waypoint, the
    companion's GUIDED spell (east at 4 m/s), the hand-back to AUTO and the resumed leg. Velocity RMSE over all
    of it and over the resumed leg alone (from the AUTO request on)."""
    path = FIXTURES / HANDOVER_LOG
    t_first, frames = _commands(path)
    local, target, home = [], None, None
    t_end = None
    for t, m in tlog.read(path):
        kind = m.get_type()
        if kind == "LOCAL_POSITION_NED" and m.get_srcComponent() == 1:
            local.append((t - t_first, (m.x, m.y, m.z), (m.vx, m.vy, m.vz)))
        elif kind == "POSITION_TARGET_GLOBAL_INT" and target is None and t >= t_first:
            target = (m.lat_int * 1e-7, m.lon_int * 1e-7, m.alt)
        elif kind == "HOME_POSITION" and home is None:
            home = (m.latitude * 1e-7, m.longitude * 1e-7, m.altitude / 1e3)
        elif kind == "HEARTBEAT" and m.get_srcComponent() == 1 and t > t_first and t_end is None \
                and mode_name(m.custom_mode) == "LOITER":
            t_end = t - t_first  # a ground station's mode change: the end of the companion's sequence
    if target is None or home is None or t_end is None:
        raise ValueError(f"{path}: no AUTO waypoint, home or LOITER to compare against")
    start = next(p for t, p, _ in local if t >= 0.0)
    wp = geo.to_ned(geo.Anchor(*home), *target)
    vehicle = sc.VehicleSpec(home_lat_deg=home[0], home_lon_deg=home[1], home_alt_msl_m=home[2],
                             start_mode="AUTO", start_alt_rel_m=-start[2], wp_speed_mps=0.0,
                             mission=((float(wp[0]), float(wp[1]), -float(wp[2])),))
    result: dict = {}
    sequence = [(t, m) for t, m in frames if t < t_end]

    async def play(me: _Companion, clock: Clock) -> None:
        start_t = clock.now()
        for t, m in sequence:
            await clock.sleep(start_t + t - clock.now())
            kind = m.get_type()
            if kind == "COMMAND_LONG":
                me.send(me.codec.mav.command_long_encode(1, 1, m.command, 0, m.param1, m.param2, m.param3,
                                                         m.param4, m.param5, m.param6, m.param7))
            elif kind == "SET_POSITION_TARGET_LOCAL_NED":
                me.replay_setpoint(m, int((clock.now() - start_t) * 1000))
        await clock.sleep(start_t + t_end - clock.now())
        result["keep"] = keep = (ts >= 0.5) & (ts <= min(t_end, me.velocity[-1][0] - start_t))
        result["fake"] = me.velocity_at(start_t, ts[keep])

    ts = np.array([x[0] for x in local])
    vs = np.array([x[2] for x in local])
    await _with_fake(vehicle, time_scale, play, start_ned=np.array(start))
    keep = result["keep"]
    err = np.linalg.norm(result["fake"] - vs[keep], axis=1)
    t_auto = max(t for t, m in sequence if m.get_type() == "COMMAND_LONG" and m.command == dialect.MAV_CMD_DO_SET_MODE)
    resumed = ts[keep] >= t_auto
    return float(np.sqrt(np.mean(err ** 2))), float(np.sqrt(np.mean(err[resumed] ** 2))), int(keep.sum())


def measure(time_scale: float = 5.0) -> Fidelity:
    if not (FIXTURES / GUIDED_LOG).exists():
        raise FileNotFoundError(f"{FIXTURES / GUIDED_LOG}: the SITL recordings come with the source tree")
    rmse, n = asyncio.run(_velocity(time_scale))
    fake_latency = asyncio.run(_mode_latency(time_scale))
    model = fit.residual(fit.load_recording(FIXTURES / GUIDED_LOG), Response.recorded())
    sitl = sitl_mode_latencies(FIXTURES / HANDOVER_LOG)
    if not sitl or not math.isfinite(rmse):
        raise ValueError("the recordings hold no mode change or no velocity samples")
    auto, resumed, _ = asyncio.run(_auto_resume(time_scale))
    return Fidelity(rmse, model, n, tuple(sitl), tuple(fake_latency), auto, resumed)
