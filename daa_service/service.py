"""The asyncio supervisor: named tasks under one TaskGroup, graceful stop in reverse order of start-up.

Tasks: ``link:<name>`` per MAVLink endpoint, ``ingest`` (decode → domain types), ``streams`` (ask the autopilot
for what we need), ``heartbeat`` (1 Hz companion heartbeat), ``tick`` (the vehicle's ``Pipeline`` stepped at a
fixed rate: tracks, alerting, decision, commands, which this task sends), ``status`` and ``health``. Inputs flow
through a bounded queue that drops the oldest frame when full (latest wins, drops counted); commands come from
the pipeline's commander alone.
"""

from __future__ import annotations

import asyncio
import contextlib
import gc
import logging
import math
import signal
import time
from collections import deque
from dataclasses import dataclass

import numpy as np

from .clock import Clock, Ticker
from .commander import Commander, ModeAck, ReportCollision, SendPositionTarget, SendSetpoint, SetMode
from . import config as config_mod
from . import control_record
from . import guidance
from .config import Config
from .cooperative.cooperation import Heard
from .cooperative.intent import to_wire as intent_wire
from .decision import Decider, Decision
from .link import outbound
from .link import signing
from .link.autopilot import AutopilotBackend, MavlinkAutopilot
from .link.codec import MavCodec
from .link.ingest import Ingest
from .link.mav import dialect
from .link.transport import Endpoint
from .systemd import Notifier
from .status import payloads
from .atc.clearance import ack_to_wire
from .atc.onboard import Onboard
from .pipeline import Autopilot, Pipeline, Tick
from .status.bus import StatusBus

log = logging.getLogger(__name__)

_STREAMS = (
    ("GLOBAL_POSITION_INT", "position_rate_hz"),
    ("LOCAL_POSITION_NED", "position_rate_hz"),
    ("ATTITUDE", "attitude_rate_hz"),
    ("ADSB_VEHICLE", "adsb_rate_hz"),
    ("POSITION_TARGET_LOCAL_NED", "target_rate_hz"),  # what a GUIDED flight is flying to, to resume it
    ("POSITION_TARGET_GLOBAL_INT", "target_rate_hz"),  # the waypoint AUTO flies to: judged before a hand-back
)
_INPUT_QUEUE = 4096
_RESTART_INITIAL_S, _RESTART_MAX_S, _RESTART_RESET_S = 0.2, 5.0, 30.0
_HANDBACK_FLUSH_S = 2.0  # at most this long for the stop's hand-back to leave (PX4: until MAVSDK has it acknowledged)


def freeze_startup_objects() -> None:
    """Move everything alive after start-up (modules, numpy, scipy, the config) out of the garbage collector's
    sight: its full collections then walk only what the service made since — tens of milliseconds less at the
    worst tick under a flood of tracks (``daa-service bench flood``)."""
    gc.collect()
    gc.freeze()


@dataclass(slots=True)
class TickStats:
    ticks: int = 0
    max_ms: float = 0.0
    total_ms: float = 0.0


class Service:
    def __init__(self, cfg: Config, clock: Clock | None = None) -> None:
        self.cfg = cfg
        self.clock = clock or Clock(cfg.service.time_scale)
        self.ingest = Ingest(cfg.mavlink, cfg.ingest)
        self.pipeline = Pipeline(cfg)
        self.status_errors = 0
        self._heard: dict[int, Heard] = {}  # equipped peers' intents (cooperative/)
        self._live_bands = None  # the dashboard's direction bands (alerters only), their .conf read at start-up
        if cfg.status.enabled and cfg.status.bands_hz > 0 and cfg.detection.alerter != "cylinder":
            from .detection.live_bands import LiveBands

            self._live_bands = LiveBands(cfg.detection.alerter)
        self.bus = StatusBus(cfg.status, cfg.service.vehicle_id, config_mod.to_dict(cfg)) if cfg.status.enabled \
            else None
        self.tick_stats = TickStats()
        self.altitude_limits = guidance.AltitudeLimitsWatch(cfg.resolution)
        self.queue_drops = 0
        self._inbox: deque = deque(maxlen=_INPUT_QUEUE)
        self._inbox_ready = asyncio.Event()
        self._notifier = Notifier()
        self._t0 = self.clock.now()
        self._streams_requested_at: float | None = None
        self._reboots_seen = 0
        self.endpoints: dict[str, Endpoint] = {}
        m = cfg.mavlink
        key = signing.load_key(m.signing_key_file, "[mavlink]") if m.signing_key_file else None
        links = cfg.links
        backoff = (links.reconnect_initial_s, links.reconnect_max_s)
        self.autopilot: AutopilotBackend
        if links.autopilot_kind == "px4":  # MAVSDK's connection
            from .link.px4 import Px4Autopilot

            self.autopilot = Px4Autopilot("autopilot", links.autopilot, cfg, self._received, self.clock.now, *backoff)
        else:  # our endpoint: on the autopilot's link only its own frames set our MAVLink version, and the key signs
            codec = MavCodec(m.system_id, m.component_id, (m.target_system, m.target_component), key)
            self.autopilot = MavlinkAutopilot(Endpoint("autopilot", links.autopilot, codec, self._received,
                                                       self.clock.now, *backoff), cfg)
        for name in ("adsb", "gcs"):  # the other links
            conn = getattr(links, name)
            if conn:
                self.endpoints[name] = Endpoint(name, conn, MavCodec(m.system_id, m.component_id), self._received,
                                                self.clock.now, *backoff)
        self.tasks: dict[str, asyncio.Task] = {}
        self.task_failures: dict[str, int] = {}
        self._state_dir = control_record.state_dir(cfg.service.state_dir)
        self._recorded: str | None = None  # the origin mode our control record on disk says
        self._inherited = control_record.load(self._state_dir, cfg.service.vehicle_id) \
            if self._state_dir is not None else None
        self.atc = Onboard(cfg, self.pipeline, self.ingest) if cfg.atc.enabled else None
        self._stop = asyncio.Event()
        self.started = asyncio.Event()

    @property
    def decider(self) -> Decider:
        return self.pipeline.decider

    @property
    def commander(self) -> Commander:
        return self.pipeline.commander

    @property
    def decision(self) -> Decision | None:
        last = self.pipeline.last
        return last.decision if last is not None else None

    # -- inputs ---------------------------------------------------------------------------------------------
    def _received(self, endpoint: Endpoint, msg, t_s: float) -> None:
        if len(self._inbox) == self._inbox.maxlen:
            self.queue_drops += 1
        self._inbox.append((msg, t_s, endpoint.name))
        self._inbox_ready.set()

    async def _ingest(self) -> None:
        while True:
            await self._inbox_ready.wait()
            self._inbox_ready.clear()
            while self._inbox:
                msg, t_s, link = self._inbox.popleft()
                self.ingest.handle(msg, t_s, link)

    # -- outputs --------------------------------------------------------------------------------------------
    def _boot_ms(self) -> int:
        return int((self.clock.now() - self._t0) * 1000)

    def _execute(self, cmd) -> None:
        if isinstance(cmd, SendSetpoint):
            self.autopilot.send_setpoint(cmd.setpoint, self._boot_ms())
        elif isinstance(cmd, SendPositionTarget):
            tg = cmd.target
            log.info("resuming GUIDED target (%.0f, %.0f, %.0f) m NED", tg.n_m, tg.e_m, tg.d_m)
            self.autopilot.send_position_target(tg, self._boot_ms())
        elif isinstance(cmd, SetMode):
            log.info("requesting mode %s", cmd.mode)
            self.autopilot.set_mode(cmd.mode)
        elif isinstance(cmd, ReportCollision):
            gcs = self.endpoints.get("gcs")
            if gcs is not None:
                gcs.send(outbound.collision(gcs.codec.mav, cmd.threat, cmd.action))
            else:
                self.autopilot.report_collision(cmd.threat, cmd.action)

    # -- tasks ----------------------------------------------------------------------------------------------
    async def _heartbeat(self) -> None:
        ticker = Ticker(self.clock, self.cfg.mavlink.heartbeat_hz)
        while True:
            self.autopilot.heartbeat()
            for ep in self.endpoints.values():
                ep.send(outbound.heartbeat(ep.codec.mav))
            await ticker.wait()

    async def _streams(self) -> None:
        """Ask for our streams once the autopilot is heard, again after a reboot or while position is missing."""
        m = self.cfg.mavlink
        while True:
            now = self.clock.now()
            heard = self.ingest.status is not None
            reboots = sum(c.reboots for c in self.ingest.boot_clocks.values())
            due = self._streams_requested_at is None or reboots != self._reboots_seen or (
                self.ingest.ownship_age_s(now) > 2.0 and now - self._streams_requested_at > 3.0) or (
                now - self._streams_requested_at > m.request_streams_every_s and self.ingest.ownship_age_s(now) > 1.0)
            if heard and due:
                for name, rate_key in _STREAMS:
                    self.autopilot.request_interval(getattr(dialect, f"MAVLINK_MSG_ID_{name}"), getattr(m, rate_key))
                self._streams_requested_at = now
                self._reboots_seen = reboots
                log.info("requested telemetry streams")
            await self.clock.sleep(1.0)

    async def _tick(self) -> None:
        ticker = Ticker(self.clock, self.cfg.service.tick_hz)
        loop = asyncio.get_running_loop()
        watchdog_period = (self._notifier.watchdog_s or 4.0) / 4.0
        last_kick = -math.inf
        while True:
            t0 = loop.time()
            for cmd in self.step(self.clock.now()).commands:
                self._execute(cmd)
            ms = (loop.time() - t0) * 1000
            st = self.tick_stats
            st.ticks += 1
            st.total_ms += ms
            st.max_ms = max(st.max_ms, ms)
            if loop.time() - last_kick >= watchdog_period:  # fed from the decision tick: a stuck tick is a dead service
                self._notifier.watchdog()
                last_kick = loop.time()
            await ticker.wait()

    def step(self, now: float) -> Tick:
        """One pipeline tick on what ingest holds now (the commands are the caller's to send)."""
        ing = self.ingest
        ing.expire_traffic(now)
        if self._inherited is not None and ing.status is not None:
            self._inherit(now, ing.status)
        if self.atc is not None and self.bus is not None:
            here = Autopilot(ing.status, local_position=ing.local)
            for ack in self.atc.take(self.bus.clearances(), time.time(), here, now):
                self.bus.offer("clearance_ack", ack_to_wire(ack))
        ack = next((ModeAck(a.t_s, a.result == dialect.MAV_RESULT_ACCEPTED) for a in reversed(ing.acks)
                    if a.command == dialect.MAV_CMD_DO_SET_MODE), None)
        tick = self.pipeline.step(now, ing.drain_reports(), ing.ownship, Autopilot(ing.status, ack, ing.guided_target,
                                                                                    ing.route_target, ing.local),
                                  self._peers(now))
        if ing.ownship is not None:
            self._watch_altitude(ing.ownship.alt_rel_m)
        if tick.intent is not None and self.bus is not None:
            self.bus.offer_intent(intent_wire(tick.intent))
        self._keep_record()
        return tick

    def _watch_altitude(self, alt_rel_m: float) -> None:
        """Say when the vehicle leaves the configured altitude limits, and when it is back within them: outside,
        the avoidance has one vertical sense fewer (an operator flying above the ceiling should know)."""
        change = self.altitude_limits.step(alt_rel_m)
        res = self.cfg.resolution
        if change == "above":
            log.warning("vehicle %.0f m above home, above the ceiling (resolution.max_alt_rel_m = %g): the avoidance "
                        "will not climb while it is there", alt_rel_m, res.max_alt_rel_m)
        elif change == "below":  # on the ground, taking off and landing: as it should be, said quietly
            log.info("vehicle %.0f m above home, below the floor (resolution.min_alt_rel_m = %g): the avoidance "
                     "will not descend while it is there", alt_rel_m, res.min_alt_rel_m)
        elif change == "":
            log.info("vehicle back within the altitude limits (%g–%g m above home)", res.min_alt_rel_m,
                     res.max_alt_rel_m)

    def request_landing(self, priority: int = 0) -> None:
        """Ask the fleet's traffic agent to land at the pad ([atc]); 4 is an emergency."""
        if self.atc is None:
            raise RuntimeError("[atc] enabled = false: no traffic agent to ask")
        self.atc.request_landing(priority)

    def cancel_landing(self) -> None:
        """Withdraw the landing request (a vehicle holding is then told to leave its fix: AUTO resumes)."""
        if self.atc is None:
            raise RuntimeError("[atc] enabled = false: no landing request to withdraw")
        self.atc.client.cancel()

    def fly_plan(self, plan) -> None:
        """Fly a planned manoeuvre (manoeuvres/: points in the autopilot's local frame) through the commander,
        from the next tick; detect-and-avoid overrides it while it has an advisory of its own, and the vehicle
        is handed back when the plan's last leg is flown (AUTO resumes its mission)."""
        self.pipeline.fly(plan, Autopilot(self.ingest.status, local_position=self.ingest.local))

    def _peers(self, now: float) -> dict[int, Heard]:
        """Equipped peers' latest intents from the bus, stamped when taken (the service's clock)."""
        if self.bus is None:
            return {}
        for icao, intent in self.bus.intents().items():
            self._heard[icao] = Heard(intent, now)
        forget = 10.0 * self.cfg.cooperative.intent_timeout_s
        self._heard = {k: h for k, h in self._heard.items() if now - h.received_s <= forget}
        return self._heard

    def _inherit(self, now: float, status) -> None:
        """A record from a run of ours that ended while it held the vehicle: take it up if still in GUIDED."""
        record, self._inherited = self._inherited, None
        age = time.time() - record.wall_time
        if self.commander.adopt(now, status, record.origin_mode, f"control record of a previous run ({age:.0f} s "
                                f"old): back to {record.origin_mode} once clear"):
            self._recorded = record.origin_mode
        else:
            log.warning("control record found, but the vehicle is in %s: not ours any more", status.mode)
            self._write_record(None)

    def _keep_record(self) -> None:
        """On disk while we hold the vehicle: the mode to hand back to."""
        c = self.commander
        origin = c.origin_mode if c.in_control else None
        if origin != self._recorded:
            self._write_record(origin)

    def _write_record(self, origin: str | None) -> None:
        self._recorded = origin
        if self._state_dir is None:
            return
        try:
            if origin is None:
                control_record.clear(self._state_dir)
            else:
                control_record.save(self._state_dir, control_record.ControlRecord(
                    self.cfg.service.vehicle_id, origin, time.time(), "take-over"))
        except OSError as exc:  # a full or read-only disk must not stop the avoidance
            log.error("control record in %s not written: %s", self._state_dir, exc)

    async def _status(self) -> None:
        """Publish at each topic's rate; building payloads is cheap, the bus's thread does the I/O."""
        if self.bus is None:
            return
        await asyncio.get_running_loop().run_in_executor(None, self.bus.start)
        st = self.cfg.status
        rates = {"status": st.status_hz, "tracks": st.tracks_hz, "alerts": st.alerts_hz,
                 "advisory": st.advisory_hz, "health": st.health_hz}
        if self._live_bands is not None:
            rates["bands"] = st.bands_hz
        if self.atc is not None:
            rates["landing"] = self.cfg.atc.status_hz
        due = dict.fromkeys(rates, self.clock.now())
        ticker = Ticker(self.clock, max(rates.values()) * 2)
        while True:
            now = self.clock.now()
            for topic, hz in rates.items():
                if now >= due[topic]:
                    due[topic] = max(due[topic] + 1.0 / hz, now)
                    try:
                        if topic == "bands":  # tens of ms of DAIDALUS search: off the loop that ticks
                            payload = await asyncio.get_running_loop().run_in_executor(None, self._bands_payload,
                                                                                       now)
                        elif topic == "landing":
                            payload = self.atc.status()  # None: no landing requested
                        else:
                            payload = self._payload(topic, now)
                        if payload is not None:
                            self.bus.offer(topic, payload)
                    except Exception:  # a status bug must never take avoidance down with it
                        self.status_errors += 1
                        if self.status_errors == 1:
                            log.exception("status payload %s failed (further failures only counted)", topic)
            await ticker.wait()

    def _payload(self, topic: str, now: float) -> dict:
        vid, wall = self.cfg.service.vehicle_id, time.time()
        ing, dec, state = self.ingest, self.decision, self.commander.state.value
        det = self.decider.detector
        if topic == "status":
            return payloads.status(vid, now, wall, ing.status, ing.ownship, state, self.decider.law.name, det.name,
                                   (det.volume_horizontal_m, det.volume_vertical_m), det.avoid_level,
                                   self.commander.events)
        if topic == "tracks":
            levels = {t.key: t.alert_level for t in dec.threats} if dec is not None else {}
            view = self.pipeline.last.view if self.pipeline.last is not None else None
            avoided = dec.advisory.threat.key if dec is not None and dec.advisory is not None and \
                dec.advisory.threat is not None and self.commander.in_control else None
            return payloads.tracks(vid, now, wall, ing.ownship, view, levels, avoided, det.avoid_level)
        if topic == "alerts":
            return payloads.alerts(vid, now, wall, dec)
        if topic == "advisory":
            return payloads.advisory(vid, now, wall, dec, state)
        return payloads.health(vid, now, wall, self.health())

    def _bands_payload(self, now: float) -> dict:
        """The direction bands against the tick's picture (the tracker's view and the ownship it was built for)."""
        vid, wall = self.cfg.service.vehicle_id, time.time()
        last, own, dec = self.pipeline.last, self.ingest.ownship, self.decision
        if last is None or last.view is None or own is None:
            return payloads.bands(vid, now, wall, None)
        view = last.view
        levels = {t.key: t.alert_level for t in dec.threats} if dec is not None else {}
        own_v = np.array([own.vn_mps, own.ve_mps, own.vd_mps])
        return payloads.bands(vid, now, wall, self._live_bands.step(view.t_s, view.keys, view.rel_position_m,
                                                                     view.velocity_mps, own_v, own.alt_msl_m, levels))

    async def _health(self) -> None:
        while True:
            await self.clock.sleep(self.cfg.service.health_period_s)
            log.info("health %s", self.health())

    def health(self) -> dict:
        now = self.clock.now()
        st = self.tick_stats
        return {
            "t_s": round(now, 3),
            "commander": self.commander.state.value,
            "ownship_age_s": round(self.ingest.ownship_age_s(now), 3),
            "mode": self.ingest.status.mode if self.ingest.status else None,
            "heartbeat_age_s": round(now - self.ingest.status.t_s, 3) if self.ingest.status else None,
            "autopilot_silent": self.ingest.status is None
            or now - self.ingest.status.t_s > self.cfg.commander.heartbeat_timeout_s,
            "traffic": len(self.ingest.traffic),
            "clock_rate": {sys_id: round(c.rate, 3) for sys_id, c in self.ingest.boot_clocks.items()
                           if c.rate is not None},  # vehicle s per our s; far from 1: time_scale mismatch
            "tracking": self.pipeline.tracker.summary(),
            "accepted": dict(self.ingest.accepted),
            "rejected": dict(self.ingest.rejected),
            "links": {"autopilot": self.autopilot.summary()} | {
                n: {"connected": ep.connected, "reconnects": ep.reconnects, **ep.counters.as_dict()}
                for n, ep in self.endpoints.items()},
            "input_queue_drops": self.queue_drops,
            "task_failures": dict(self.task_failures),
            "ticks": st.ticks,
            "tick_mean_ms": round(st.total_ms / st.ticks, 3) if st.ticks else None,
            "tick_max_ms": round(st.max_ms, 3),
            "setpoints_sent": self.commander.setpoints_sent,
            "setpoints_withheld_stale": self.commander.setpoints_withheld_stale,
            "outside_altitude_limits": self.altitude_limits.state,  # "above" the ceiling, "below" the floor, or ""
            "control_events": [(round(e.t_s, 2), e.kind, e.reason) for e in self.commander.events[-10:]],
            "status_bus": {**self.bus.summary(), "payload_errors": self.status_errors}
            if self.bus is not None else None,
        }

    # -- lifecycle ------------------------------------------------------------------------------------------
    def stop(self) -> None:
        self._stop.set()

    async def run(self) -> None:
        """Run until :meth:`stop` or SIGTERM/SIGINT; tasks stop in reverse order of start-up."""
        loop = asyncio.get_running_loop()
        with contextlib.suppress(NotImplementedError, RuntimeError):
            for sig in (signal.SIGTERM, signal.SIGINT):
                loop.add_signal_handler(sig, self.stop)
        try:
            async with asyncio.TaskGroup() as tg:
                order = [("link:autopilot", self.autopilot.run)] + [
                    (f"link:{n}", ep.run) for n, ep in self.endpoints.items()] + [
                    ("ingest", self._ingest), ("streams", self._streams), ("heartbeat", self._heartbeat),
                    ("tick", self._tick), ("status", self._status),
                    ("health", self._health)]
                freeze_startup_objects()
                for name, fn in order:
                    self.tasks[name] = tg.create_task(self._supervised(name, fn), name=name)
                self._notifier.ready()
                self.started.set()
                log.info("daa-service %s running: law %s, links %s", self.cfg.service.vehicle_id,
                         self.decider.law.name, {"autopilot": f"{self.autopilot.kind} {self.autopilot.spec}"}
                         | {n: str(e.spec) for n, e in self.endpoints.items()})
                await self._stop.wait()
                self._notifier.stopping()
                await self._shutdown()
        finally:
            with contextlib.suppress(NotImplementedError, RuntimeError):
                for sig in (signal.SIGTERM, signal.SIGINT):
                    loop.remove_signal_handler(sig)

    async def _supervised(self, name: str, fn) -> None:
        """Run a task; if it fails, log it with its traceback, count it, contain it and restart it with backoff.
        While the tick is down the commander is too: a vehicle under our control is handed back at once."""
        backoff = _RESTART_INITIAL_S
        while True:
            started = self.clock.now()
            try:
                await fn()
                return
            except asyncio.CancelledError:
                raise
            except Exception as exc:
                self.task_failures[name] = self.task_failures.get(name, 0) + 1
                log.exception("task %s failed (%d so far); restarting in %.1f s", name, self.task_failures[name],
                              backoff)
                if name == "tick":
                    self._emergency_hand_back(f"decision tick failed: {type(exc).__name__}: {exc}")
            if self.clock.now() - started > _RESTART_RESET_S:
                backoff = _RESTART_INITIAL_S  # it ran well for a while: a new failure starts the backoff over
            await self.clock.sleep(backoff)
            backoff = min(2 * backoff, _RESTART_MAX_S)

    def _emergency_hand_back(self, reason: str) -> None:
        try:
            for cmd in self.commander.hand_back_now(self.clock.now(), reason):
                self._execute(cmd)
            self.decider.reset()
        except Exception:  # nothing more we can send: stop the setpoints, the autopilot's GUIDED timeout applies
            log.exception("hand-back after a failed tick could not be sent")

    async def _shutdown(self) -> None:
        # The tick (and with it the commander) stops first; a vehicle we control is handed back before the links close.
        for name in reversed(list(self.tasks)):
            task = self.tasks[name]
            if name == "tick" and self.commander.in_control:
                task.cancel()
                with contextlib.suppress(asyncio.CancelledError):
                    await task
                self._emergency_hand_back("service stopping")
                await self.autopilot.flush(_HANDBACK_FLUSH_S)  # the mode change out before the link closes
                continue
            task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await task
        if self.bus is not None:
            await asyncio.get_running_loop().run_in_executor(None, self.bus.stop)  # liveliness goes with it
        log.info("daa-service stopped: %s", self.health())
