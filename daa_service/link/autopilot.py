"""The autopilot backend: what the service needs of the autopilot, behind one small interface.

The service feeds every message the backend delivers to ``Ingest`` and sends the commander's commands through
it. Two implementations: :class:`MavlinkAutopilot` (ArduPilot over pymavlink, ``link/transport.py``) and
``link/px4.Px4Autopilot`` (PX4 over MAVSDK). Both deliver pymavlink-shaped messages (``get_type()``,
``get_srcSystem()``, the fields as attributes), so one ingest validates both. Our companion heartbeat is the
service's through ``heartbeat`` on ArduPilot's endpoint, MAVSDK's own on PX4.
"""

from __future__ import annotations

import asyncio
from typing import Protocol

from ..config import Config
from ..model import GuidedTarget, Setpoint, Threat
from . import outbound
from .transport import Endpoint


class AutopilotBackend(Protocol):
    name: str
    kind: str  # "ardupilot" | "px4"
    spec: object  # the connection, as configured

    @property
    def connected(self) -> bool: ...

    def summary(self) -> dict: ...  # connection state and counters, for the health topic

    async def run(self) -> None: ...  # connect (and reconnect), deliver messages until cancelled

    def send_setpoint(self, sp: Setpoint, time_boot_ms: int) -> None: ...

    def send_position_target(self, target: GuidedTarget, time_boot_ms: int) -> None: ...

    def set_mode(self, mode: str) -> None: ...  # the answer comes back as a COMMAND_ACK and the next HEARTBEAT

    def report_collision(self, threat: Threat, action: str) -> None: ...

    def request_interval(self, message_id: int, rate_hz: float) -> None: ...

    def heartbeat(self) -> None: ...  # our companion heartbeat, where the backend does not send its own

    async def flush(self, timeout_s: float) -> None: ...  # what was handed to it has left (or the timeout passed)


class MavlinkAutopilot:
    """ArduPilot: our own MAVLink endpoint (pymavlink framing, signing, reconnects)."""

    kind = "ardupilot"

    def __init__(self, endpoint: Endpoint, cfg: Config) -> None:
        self.endpoint = endpoint
        self.name = endpoint.name
        self.spec = endpoint.spec
        self._target = (cfg.mavlink.target_system, cfg.mavlink.target_component)

    @property
    def connected(self) -> bool:
        return self.endpoint.connected

    def summary(self) -> dict:
        ep = self.endpoint
        return {"connected": ep.connected, "reconnects": ep.reconnects, **ep.counters.as_dict()}

    async def run(self) -> None:
        await self.endpoint.run()

    def _send(self, build) -> bool:
        return self.endpoint.send(build(self.endpoint.codec.mav))

    def send_setpoint(self, sp: Setpoint, time_boot_ms: int) -> None:
        self._send(lambda mav: outbound.velocity_setpoint(mav, *self._target, sp, time_boot_ms))

    def send_position_target(self, target: GuidedTarget, time_boot_ms: int) -> None:
        self._send(lambda mav: outbound.position_target(mav, *self._target, target.n_m, target.e_m, target.d_m,
                                                        time_boot_ms))

    def set_mode(self, mode: str) -> None:
        self._send(lambda mav: outbound.set_mode(mav, *self._target, mode))

    def report_collision(self, threat: Threat, action: str) -> None:
        self._send(lambda mav: outbound.collision(mav, threat, action))

    def request_interval(self, message_id: int, rate_hz: float) -> None:
        self._send(lambda mav: outbound.message_interval(mav, *self._target, message_id, rate_hz))

    def heartbeat(self) -> None:
        self._send(outbound.heartbeat)

    async def flush(self, timeout_s: float) -> None:
        await asyncio.sleep(min(0.05, timeout_s))  # our transport writes at once; a moment for the OS to send
