"""PX4 through MAVSDK: the autopilot backend for the other autopilot (``[links] autopilot_kind = "px4"``).

MAVSDK (the ``mavsdk`` 4.x package: its native library in the wheel, no ``mavsdk_server`` process to run or
supervise) owns the connection, discovers the vehicle and sends our companion heartbeat. What we use of it:

* ``MavlinkDirect.subscribe_message``: every message the vehicle sends, handed on in pymavlink's shape, so the
  one ``Ingest`` validates PX4's traffic, position, heartbeat and acks exactly as ArduPilot's;
* ``MavlinkDirect.send_command``: mode changes and stream requests, retransmitted by MAVSDK until acknowledged;
* ``MavlinkDirect.send_message``: setpoints and COLLISION reports, built by the same ``outbound`` encoders as
  ArduPilot's (one source for type masks and scalings).

Not MAVSDK's ``Offboard`` plugin, deliberately: it re-sends the last setpoint at 20 Hz on its own until
``offboard.stop()``, so a service that withholds setpoints from stale ownship data (or has died) would keep
the vehicle flying its last velocity, and PX4's offboard-loss failsafe (``COM_OF_LOSS_T``) could never fire.
Here a setpoint leaves only when the commander sends one, as on ArduPilot. PX4 refuses OFFBOARD unless
setpoints already stream: the commander starts them with its request (``AutopilotModes.setpoints_before_control``)
and this backend's one ordered queue sends them ahead of the mode command; a refusal is retried by the commander.
Corrupt frames are MAVSDK's to drop: it does not count them for us (``summary`` says what it can).
"""

from __future__ import annotations

import asyncio
import json
import logging
from collections import Counter
from collections.abc import Callable

from ..config import Config
from ..model import GuidedTarget, Setpoint, Threat
from . import outbound
from .connstr import ConnectionSpec, LinkKind, parse_connection_string
from .mav import dialect

log = logging.getLogger(__name__)
_sdk_log = logging.getLogger(__name__ + ".mavsdk")

_CONNECTED_WITHIN_S = 3.0  # a vehicle heard within this long is connected
_WANTED = frozenset({"HEARTBEAT", "GLOBAL_POSITION_INT", "LOCAL_POSITION_NED", "ATTITUDE", "HOME_POSITION",
                     "POSITION_TARGET_LOCAL_NED", "POSITION_TARGET_GLOBAL_INT", "ADSB_VEHICLE", "COMMAND_ACK"})


def mavsdk_url(spec: ConnectionSpec) -> str:
    """Our connection string in MAVSDK's URL syntax."""
    if spec.kind is LinkKind.SERIAL:
        return f"serial://{spec.device}:{spec.baud}"
    scheme = {LinkKind.UDP_IN: "udpin", LinkKind.UDP_OUT: "udpout", LinkKind.TCP: "tcpout",
              LinkKind.TCP_IN: "tcpin"}[spec.kind]
    return f"{scheme}://{spec.host}:{spec.port}"


class DirectMessage:
    """A MAVSDK ``MavlinkMessage`` (fields as JSON) in pymavlink's shape, as ``Ingest`` reads messages."""

    __slots__ = ("_type", "_src", "_fields")

    def __init__(self, name: str, system_id: int, component_id: int, fields: dict) -> None:
        self._type, self._src, self._fields = name, (system_id, component_id), fields

    def get_type(self) -> str:
        return self._type

    def get_srcSystem(self) -> int:  # noqa: N802 (pymavlink's names)
        return self._src[0]

    def get_srcComponent(self) -> int:  # noqa: N802
        return self._src[1]

    def __getattr__(self, name: str):
        try:
            return self._fields[name]
        except KeyError:
            raise AttributeError(f"{self._type} has no field {name!r}") from None


def _to_python_logging(level, message: str, file: str | None, line: int) -> bool:
    # One level down: MAVSDK's errors are about its transport ("Sending message failed" before a TCP link is
    # up); what they cost the service (no ownship, a refused mode) is logged by the service at its own level.
    _sdk_log.log((logging.DEBUG, logging.DEBUG, logging.INFO, logging.WARNING)[min(int(level), 3)], "%s", message)
    return True  # handled: MAVSDK prints nothing itself


def fields_of(msg) -> dict:
    """A pymavlink message's fields, as MavlinkDirect takes them."""
    out = msg.to_dict()
    out.pop("mavpackettype", None)
    return out


class Px4Autopilot:
    kind = "px4"

    def __init__(self, name: str, connection: str, cfg: Config, on_message: Callable, now: Callable[[], float],
                 reconnect_initial_s: float = 0.5, reconnect_max_s: float = 10.0) -> None:
        self.name = name
        self.spec = parse_connection_string(connection)
        self.url = mavsdk_url(self.spec)
        m = cfg.mavlink
        self._own = (m.system_id, m.component_id)
        self._target = (m.target_system, m.target_component)
        self._on_message = on_message
        self._now = now
        self._backoff = (reconnect_initial_s, reconnect_max_s)
        # Messages are encoded by pymavlink's generated encoders (no I/O: a MAVLink object without a file).
        self._mav = dialect.MAVLink(None, srcSystem=m.system_id, srcComponent=m.component_id)
        self._outbox: asyncio.Queue | None = None
        self._direct = None
        self._last_rx: float | None = None
        self.counters = Counter()
        self._commands: set[asyncio.Task] = set()  # in flight until acknowledged
        self.reconnects = 0
        self.ready = asyncio.Event()  # set once the vehicle is discovered

    # -- state ----------------------------------------------------------------------------------------------
    @property
    def connected(self) -> bool:
        return self._last_rx is not None and self._now() - self._last_rx < _CONNECTED_WITHIN_S

    def summary(self) -> dict:
        return {"connected": self.connected, "reconnects": self.reconnects, "url": self.url, **self.counters}

    # -- the connection -------------------------------------------------------------------------------------
    async def run(self) -> None:
        from mavsdk.asyncio import Configuration, Mavsdk  # MAVSDK stays inside this backend
        from mavsdk.asyncio.plugins.mavlink_direct import MavlinkDirectAsync
        from mavsdk.logging import log_subscribe

        log_subscribe(_to_python_logging)  # MAVSDK's own log lines into ours (not coloured text on stdout)

        backoff = self._backoff[0]
        while True:
            try:
                config = Configuration.create_manual(self._own[0], self._own[1], True)
                async with Mavsdk(config) as sdk:
                    await sdk.add_any_connection(self.url)
                    system = await self._discover(sdk)
                    self._direct = MavlinkDirectAsync(system)
                    self._outbox = asyncio.Queue(maxsize=256)
                    self.ready.set()
                    log.info("PX4 system %d found on %s", self._target[0], self.url)
                    backoff = self._backoff[0]
                    async with asyncio.TaskGroup() as tg:
                        tg.create_task(self._receive(), name=f"{self.name}:receive")
                        tg.create_task(self._send_loop(), name=f"{self.name}:send")
            except asyncio.CancelledError:
                raise
            except Exception as exc:  # noqa: BLE001 (a link failure of any kind: back off and connect again)
                self.reconnects += 1
                log.warning("PX4 link %s: %s; reconnecting in %.1f s", self.url, exc, backoff)
            finally:
                self._direct, self._outbox = None, None
            await asyncio.sleep(backoff)
            backoff = min(2 * backoff, self._backoff[1])

    async def _discover(self, sdk):
        """The vehicle with our target system id (others on the link are ignored)."""
        while True:
            for system in await sdk.get_systems():
                if await system.has_autopilot() and await system.get_system_id() == self._target[0]:
                    return system
            await asyncio.sleep(0.2)

    async def _receive(self) -> None:
        """One subscription per message Ingest reads: MAVSDK filters in its own thread, and PX4's hundreds of
        other messages a second (at a simulator's speed-up, thousands) never cross into Python."""
        async with asyncio.TaskGroup() as tg:
            for name in sorted(_WANTED):
                tg.create_task(self._receive_one(name), name=f"{self.name}:receive:{name}")

    async def _receive_one(self, name: str) -> None:
        async for raw in self._direct.subscribe_message(name):
            self.counters["received"] += 1
            try:
                fields = json.loads(raw.fields_json)
            except ValueError:
                self.counters["bad_json"] += 1
                continue
            t = self._now()
            self._last_rx = t
            self._on_message(self, DirectMessage(raw.message_name, raw.system_id, raw.component_id, fields), t)

    async def _send_loop(self) -> None:
        """One queue, sent in order: a setpoint queued before a mode request leaves before it."""
        from mavsdk.plugins.mavlink_direct.mavlink_direct import MavlinkMessage

        while True:
            kind, msg = await self._outbox.get()
            wire = MavlinkMessage(msg.get_type(), self._own[0], self._own[1], *self._target,
                                  json.dumps(fields_of(msg)))
            try:
                if kind == "command":  # acknowledged (or not) while setpoints keep flowing
                    task = asyncio.create_task(self._command(wire, msg))
                    self._commands.add(task)
                    task.add_done_callback(self._commands.discard)
                else:
                    await self._direct.send_message(wire)
                    self.counters["sent"] += 1
            except Exception as exc:  # noqa: BLE001 (MavlinkDirectError and the like: count, log once, go on)
                self.counters["send_errors"] += 1
                if self.counters["send_errors"] == 1:
                    log.error("PX4 link: sending %s failed: %s", msg.get_type(), exc)

    async def _command(self, wire, msg) -> None:
        try:
            await self._direct.send_command(wire)  # its COMMAND_ACK also reaches Ingest through the subscription
            self.counters["commands"] += 1
        except Exception as exc:  # noqa: BLE001
            self.counters["commands_unacknowledged"] += 1
            log.warning("PX4 link: command %d not acknowledged: %s", msg.command, exc)

    def _queue(self, kind: str, msg) -> None:
        if self._outbox is None:
            self.counters["dropped_not_connected"] += 1
            return
        try:
            self._outbox.put_nowait((kind, msg))
        except asyncio.QueueFull:
            self.counters["dropped_queue_full"] += 1

    def heartbeat(self) -> None:
        pass  # MAVSDK sends ours (Configuration.create_manual(..., always_send_heartbeats=True))

    async def flush(self, timeout_s: float) -> None:
        """Until the queue is sent and every command in flight is acknowledged (or refused), at most
        ``timeout_s``: the service's stop hands the vehicle back through here before MAVSDK closes."""
        loop = asyncio.get_running_loop()
        deadline = loop.time() + timeout_s
        while (self._outbox is not None and not self._outbox.empty()) or self._commands:
            if loop.time() >= deadline:
                log.warning("PX4 link: %d message(s) and %d command(s) still unsent at stop",
                            self._outbox.qsize() if self._outbox is not None else 0, len(self._commands))
                return
            await asyncio.sleep(0.01)

    # -- the backend's commands -----------------------------------------------------------------------------
    def send_setpoint(self, sp: Setpoint, time_boot_ms: int) -> None:
        self._queue("message", outbound.velocity_setpoint(self._mav, *self._target, sp, time_boot_ms))

    def send_position_target(self, target: GuidedTarget, time_boot_ms: int) -> None:
        self._queue("message", outbound.position_target(self._mav, *self._target, target.n_m, target.e_m,
                                                        target.d_m, time_boot_ms))

    def set_mode(self, mode: str) -> None:
        self._queue("command", outbound.set_mode(self._mav, *self._target, mode, "px4"))

    def report_collision(self, threat: Threat, action: str) -> None:
        self._queue("message", outbound.collision(self._mav, threat, action))

    def request_interval(self, message_id: int, rate_hz: float) -> None:
        self._queue("command", outbound.message_interval(self._mav, *self._target, message_id, rate_hz))
