"""``daa-service bench fuzz``: a hostile link. The autopilot's genuine stream (heartbeats in AUTO, armed, a steady
position) interleaved with what an unlucky or hostile world sends: frames from other systems with random field
values (NaN, ±inf, extremes, random modes, addresses and positions), bit flips, truncations, splices, MAVLink 1
frames and raw garbage, in random chunk sizes — through the real codec, ingest and pipeline. Nothing may raise,
and nothing may make the service command: no foreign frame is believed enough to take the vehicle."""

from __future__ import annotations

import contextlib
import logging
import math
import os
import time
import traceback

import numpy as np

from . import config as config_mod
from .config import Config
from .link.codec import MavCodec
from .link.ingest import Ingest
from .link.mav import dialect as D
from .pipeline import Autopilot, Pipeline

_EXTREME = (math.nan, math.inf, -math.inf, 3.4e38, -3.4e38, 0.0, -0.0, 1e-38)  # float32 fields


def _rss_mb() -> float:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20


class _Hostile:
    """Random frames of the types we read, from systems that are not the autopilot, with wild fields."""

    def __init__(self, rng: np.random.Generator) -> None:
        self.rng = rng
        self.codecs = [MavCodec(s, c) for s, c in ((42, 1), (255, 190), (7, 156), (1, 42), (200, 1))]

    def _f(self) -> float:
        r = self.rng
        if r.random() < 0.3:
            return float(_EXTREME[r.integers(len(_EXTREME))])
        return float(r.normal(0, 10 ** r.integers(0, 7)))

    def _i(self, bits: int, signed: bool = False) -> int:
        lo, hi = (-(2 ** (bits - 1)), 2 ** (bits - 1) - 1) if signed else (0, 2 ** bits - 1)
        r = self.rng
        return int(r.choice([lo, hi, 0, 1, -1 if signed else 2])) if r.random() < 0.3 else int(r.integers(lo, hi + 1))

    def frame(self) -> bytes:
        r, f, i = self.rng, self._f, self._i
        codec = self.codecs[r.integers(len(self.codecs))]
        mav = codec.mav
        kind = r.integers(8)
        if kind == 0:
            m = mav.heartbeat_encode(i(8), i(8), i(8), i(32), i(8))
        elif kind == 1:
            m = mav.global_position_int_encode(i(32), i(32, True), i(32, True), i(32, True), i(32, True), i(16, True),
                                               i(16, True), i(16, True), i(16))
        elif kind == 2:
            m = mav.adsb_vehicle_encode(i(24), i(32, True), i(32, True), i(8), i(32, True), i(16), i(16), i(16, True),
                                        bytes(r.integers(0, 256, 8, dtype=np.uint8)), i(8), i(8), i(16), i(16))
        elif kind == 3:
            m = mav.local_position_ned_encode(i(32), f(), f(), f(), f(), f(), f())
        elif kind == 4:
            m = mav.command_ack_encode(i(16), i(8), i(8), i(32, True), i(8), i(8))
        elif kind == 5:
            m = mav.position_target_local_ned_encode(i(32), i(8), i(16), f(), f(), f(), f(), f(), f(), f(), f(), f(),
                                                     f(), f())
        elif kind == 6:
            m = mav.attitude_encode(i(32), f(), f(), f(), f(), f(), f())
        else:
            m = mav.home_position_encode(i(32, True), i(32, True), i(32, True), f(), f(), f(), [f(), f(), f(), f()],
                                         f(), f(), f())
        return bytes(m.pack(mav, force_mavlink1=bool(r.random() < 0.2)))

    def mangle(self, data: bytes) -> bytes:
        r = self.rng
        b = bytearray(data)
        how = r.integers(4)
        if how == 0 and b:
            for _ in range(int(r.integers(1, 4))):
                b[int(r.integers(len(b)))] ^= 1 << int(r.integers(8))
        elif how == 1:
            b = b[: int(r.integers(0, max(1, len(b))))]
        elif how == 2:
            b = bytes(r.integers(0, 256, int(r.integers(1, 64)), dtype=np.uint8))
        else:
            b = b[: len(b) // 2] + self.frame()[len(b) // 2:]
        return bytes(b)


@contextlib.contextmanager
def _quiet():
    """The point is the counts, not a log line each; the level is given back (tests call these in-process)."""
    logger = logging.getLogger("daa_service")
    level = logger.level
    logger.setLevel(logging.CRITICAL)
    try:
        yield
    finally:
        logger.setLevel(level)


def bench_fuzz(frames: int = 1_000_000, seed: int = 0) -> dict:
    with _quiet():
        return _bench_fuzz(frames, seed)


def _bench_fuzz(frames: int, seed: int) -> dict:
    rng = np.random.default_rng(seed)
    cfg = config_mod.replace(Config(), status={"enabled": False})
    m = cfg.mavlink
    ap = MavCodec(m.target_system, m.target_component)
    us = MavCodec(m.system_id, m.component_id, (m.target_system, m.target_component))
    ingest, pipeline, hostile = Ingest(m, cfg.ingest), Pipeline(cfg), _Hostile(rng)
    t, boot_ms, sent, commands, failures, first = 0.0, 0, 0, 0, 0, ""
    rss0 = _rss_mb()
    t0 = time.perf_counter()
    buf = bytearray()
    while sent < frames:
        t += 0.01
        boot_ms += 10
        if sent % 10 == 0:  # the autopilot's own: 10 % of the stream
            if sent % 20:
                genuine = ap.mav.global_position_int_encode(boot_ms, 515000000, -1000000, 80000, 30000, 500, 0, 0, 9000)
            else:  # armed, custom mode AUTO
                genuine = ap.mav.heartbeat_encode(D.MAV_TYPE_QUADROTOR, D.MAV_AUTOPILOT_ARDUPILOTMEGA, 0x81 | 0x08, 3,
                                                  D.MAV_STATE_ACTIVE)
            buf += ap.encode(genuine)
        else:
            data = hostile.frame()
            buf += hostile.mangle(data) if rng.random() < 0.5 else data
        sent += 1
        if len(buf) > int(rng.integers(1, 600)):  # chunks as a socket delivers them
            try:
                for msg in us.decode(bytes(buf)):
                    ingest.handle(msg, t, "autopilot" if rng.random() < 0.8 else "gcs")
            except Exception:  # noqa: BLE001 - the fuzz counts what escapes
                failures += 1
                first = first or traceback.format_exc()
            buf.clear()
        if sent % 100 == 0:
            try:
                ingest.expire_traffic(t)
                tick = pipeline.step(t, ingest.drain_reports(), ingest.ownship, Autopilot(ingest.status))
                commands += sum(1 for c in tick.commands if type(c).__name__ in ("SetMode", "SendSetpoint"))
            except Exception:  # noqa: BLE001
                failures += 1
                first = first or traceback.format_exc()
    seconds = time.perf_counter() - t0
    c = us.counters
    return {"frames": frames, "frames_per_s": round(frames / seconds), "unhandled_exceptions": failures,
            "first_exception": first, "commands_caused": commands, "rss_growth_mb": round(_rss_mb() - rss0, 1),
            "decoded": c.frames, "bad_crc": c.bad_crc, "bad_data": c.bad_data, "unknown_ids": c.unknown_ids,
            "rejected": dict(ingest.rejected), "traffic_believed": len(ingest.traffic),
            "ownship_known": ingest.ownship is not None,
            "mode": ingest.status.mode if ingest.status is not None else None}


def bench_soak(intruders: int = 500, minutes: float = 30.0, tick_hz: float = 10.0, seed: int = 0) -> dict:
    """The service's pipeline in real time for ``minutes``: ``intruders`` aircraft (ADS-B at 1 Hz each, spread
    over 0.5–30 km, coming and going) and the ownship flying its leg. RSS growth after the first minute (the
    tracks and caches fill it) and ticks that overran their period."""
    with _quiet():
        return _bench_soak(intruders, minutes, tick_hz, seed)


def _bench_soak(intruders: int, minutes: float, tick_hz: float, seed: int) -> dict:
    from .model import AltitudeType, OwnshipState, TrafficReport, TrafficSource, VehicleStatus

    rng = np.random.default_rng(seed)
    cfg = config_mod.replace(Config(), status={"enabled": False}, detection={"alerter": "sUAS"})
    pipeline = Pipeline(cfg)
    period = 1.0 / tick_hz
    brg, dist = rng.uniform(0, 2 * math.pi, intruders), rng.uniform(500, 30_000, intruders)
    hdg, speed = rng.uniform(0, 2 * math.pi, intruders), rng.uniform(20, 80, intruders)
    icao = 0xA00000 + np.arange(intruders)
    t0 = time.monotonic()
    warm, rss_warm, ticks, overruns, worst = 60.0, None, 0, 0, 0.0
    next_t = t0
    while (now := time.monotonic()) - t0 < minutes * 60:
        t = now - t0
        k = int(t * tick_hz)
        due = np.arange(intruders) % int(tick_hz) == k % int(tick_hz)  # each intruder once a second
        n, e = dist * np.cos(brg) + speed * np.cos(hdg) * t, dist * np.sin(brg) + speed * np.sin(hdg) * t
        gone = np.hypot(n, e) > 35_000  # out of range: a new aircraft (address) takes its place
        if gone.any():
            icao[gone] += 0x1000 * (1 + k)
            brg[gone], dist[gone] = rng.uniform(0, 2 * math.pi, gone.sum()), rng.uniform(500, 30_000, gone.sum())
        reports = [TrafficReport(t, f"icao:{int(icao[i]) & 0xFFFFFF:06X}", TrafficSource.ADSB, int(icao[i]) & 0xFFFFFF,
                                 "", 51.5 + n[i] / 111_250, -0.1 + e[i] / 69_300, 500.0, AltitudeType.GEOMETRIC,
                                 float(speed[i] * np.cos(hdg[i])), float(speed[i] * np.sin(hdg[i])), 0.0, 1)
                   for i in np.flatnonzero(due)]
        own = OwnshipState(t, 51.5 + 10.0 * t / 111_250, -0.1, 120.0, 100.0, 10.0, 0.0, 0.0, None)
        started = time.monotonic()
        pipeline.step(t, reports, own, Autopilot(VehicleStatus(t, 1, "AUTO", 0, True, 3, 2)))
        took = time.monotonic() - started
        ticks += 1
        overruns += took > period
        worst = max(worst, took)
        if rss_warm is None and t >= min(warm, minutes * 60 / 2):
            rss_warm = _rss_mb()
        next_t += period
        time.sleep(max(0.0, next_t - time.monotonic()))
    return {"intruders": intruders, "minutes": minutes, "ticks": ticks, "tick_overruns": overruns,
            "overrun_fraction": round(overruns / max(ticks, 1), 5), "tick_max_ms": round(worst * 1000, 2),
            "rss_growth_mb": round(_rss_mb() - (rss_warm or _rss_mb()), 2), "targets": {"rss_growth_mb": 5.0,
                                                                                   "overrun_fraction": 0.001}}
