"""MAVLink endpoints on asyncio transports: UDP in/out, TCP client/server, serial. Reconnect with backoff.

An :class:`Endpoint` owns one connection string, one :class:`MavCodec` and its counters. Received frames are
handed to ``on_message(endpoint, msg, t_s)`` in the event loop; nothing here blocks.
"""

from __future__ import annotations

import asyncio
import logging
from collections.abc import Callable

from .codec import MavCodec
from .connstr import ConnectionSpec, LinkKind, parse_connection_string

log = logging.getLogger(__name__)

OnMessage = Callable[["Endpoint", object, float], None]


class _Stream(asyncio.Protocol):
    def __init__(self, endpoint: "Endpoint", closed: asyncio.Future | None) -> None:
        self._endpoint = endpoint
        self._closed = closed
        self.transport: asyncio.Transport | None = None

    def connection_made(self, transport) -> None:
        self.transport = transport
        self._endpoint._peers.append(self)
        self._endpoint._connected_changed()

    def data_received(self, data: bytes) -> None:
        self._endpoint._feed(data)

    def connection_lost(self, exc) -> None:
        if self in self._endpoint._peers:
            self._endpoint._peers.remove(self)
        self._endpoint._connected_changed()
        if self._closed is not None and not self._closed.done():
            self._closed.set_result(exc)

    def write(self, data: bytes) -> None:
        assert self.transport is not None
        self.transport.write(data)


class _Datagram(asyncio.DatagramProtocol):
    def __init__(self, endpoint: "Endpoint", closed: asyncio.Future) -> None:
        self._endpoint = endpoint
        self._closed = closed
        self.transport: asyncio.DatagramTransport | None = None

    def connection_made(self, transport) -> None:
        self.transport = transport

    def datagram_received(self, data: bytes, addr) -> None:
        self._endpoint._udp_reply_to = addr
        self._endpoint._feed(data)

    def error_received(self, exc) -> None:  # ICMP port unreachable while the peer is down: not fatal
        log.debug("%s: %s", self._endpoint.name, exc)

    def connection_lost(self, exc) -> None:
        if not self._closed.done():
            self._closed.set_result(exc)


class Endpoint:
    """One MAVLink connection. ``await endpoint.run()`` keeps it open until cancelled."""

    def __init__(
        self,
        name: str,
        connection: str | ConnectionSpec,
        codec: MavCodec,
        on_message: OnMessage,
        now: Callable[[], float],
        reconnect_initial_s: float = 0.5,
        reconnect_max_s: float = 10.0,
    ) -> None:
        self.name = name
        self.spec = parse_connection_string(connection) if isinstance(connection, str) else connection
        self.codec = codec
        self._on_message = on_message
        self._now = now
        self._backoff0 = reconnect_initial_s
        self._backoff_max = reconnect_max_s
        self._peers: list[_Stream] = []
        self._udp: _Datagram | None = None
        self._udp_reply_to = None
        self._server: asyncio.base_events.Server | None = None
        self._serial = None
        self.reconnects = 0
        self.bound_port: int | None = None  # the real port after binding port 0
        self.ready = asyncio.Event()  # set once bound or connected the first time

    @property
    def counters(self):
        return self.codec.counters

    @property
    def connected(self) -> bool:
        if self.spec.kind is LinkKind.UDP_OUT:
            return self._udp is not None
        if self.spec.kind is LinkKind.UDP_IN:
            return self._udp_reply_to is not None
        if self.spec.kind is LinkKind.SERIAL:
            return self._serial is not None
        return bool(self._peers)

    def _connected_changed(self) -> None:
        log.info("%s %s: %s", self.name, self.spec, "connected" if self.connected else "disconnected")

    def _feed(self, data: bytes) -> None:
        t = self._now()
        for msg in self.codec.decode(data):
            try:
                self._on_message(self, msg, t)
            except Exception:  # one bad handler must not take the link down
                log.exception("%s: handler failed on %s", self.name, msg.get_type())

    def send(self, msg) -> bool:
        """Encode and send; False (and counted) when there is nobody to send to."""
        data = self.codec.encode(msg)
        return self.send_bytes(data)

    def send_bytes(self, data: bytes) -> bool:
        c = self.codec.counters
        try:
            if self._udp is not None and self._udp.transport is not None:
                if self.spec.kind is LinkKind.UDP_OUT:
                    self._udp.transport.sendto(data)
                elif self._udp_reply_to is not None:
                    self._udp.transport.sendto(data, self._udp_reply_to)
                else:
                    c.send_failures += 1
                    return False
            elif self._peers:
                for peer in list(self._peers):
                    peer.write(data)
            elif self._serial is not None:
                self._serial.write(data)
            else:
                c.send_failures += 1
                return False
        except (OSError, RuntimeError) as exc:
            log.debug("%s: send failed: %s", self.name, exc)
            c.send_failures += 1
            return False
        c.sent += 1
        return True

    async def run(self) -> None:
        backoff = self._backoff0
        while True:
            try:
                await self._run_once()
                backoff = self._backoff0  # a connection that opened and later closed starts the backoff over
            except OSError as exc:
                log.warning("%s %s: %s; retrying in %.1f s", self.name, self.spec, exc, backoff)
            self.reconnects += 1
            await asyncio.sleep(backoff)
            backoff = min(backoff * 2.0, self._backoff_max)

    async def _run_once(self) -> None:
        loop = asyncio.get_running_loop()
        closed: asyncio.Future = loop.create_future()
        kind, spec = self.spec.kind, self.spec
        try:
            if kind is LinkKind.TCP:
                await loop.create_connection(lambda: _Stream(self, closed), spec.host, spec.port)
                self.ready.set()
                await closed
            elif kind is LinkKind.TCP_IN:
                self._server = await loop.create_server(
                    lambda: _Stream(self, None), spec.host, spec.port, reuse_address=True)
                self.bound_port = self._server.sockets[0].getsockname()[1]
                self.ready.set()
                await asyncio.Future()  # serve until cancelled
            elif kind in (LinkKind.UDP_IN, LinkKind.UDP_OUT):
                addr = {"local_addr": (spec.host, spec.port)} if kind is LinkKind.UDP_IN \
                    else {"remote_addr": (spec.host, spec.port)}
                _, self._udp = await loop.create_datagram_endpoint(lambda: _Datagram(self, closed), **addr)
                self.bound_port = self._udp.transport.get_extra_info("sockname")[1]
                self.ready.set()
                await closed
            else:
                await self._run_serial(closed)
        finally:
            self._close()

    async def _run_serial(self, closed: asyncio.Future) -> None:
        import serial  # pyserial: only needed for serial links

        loop = asyncio.get_running_loop()
        try:
            port = serial.Serial(self.spec.device, self.spec.baud, timeout=0, write_timeout=0)
        except serial.SerialException as exc:
            raise OSError(str(exc)) from None
        self._serial = port

        def readable() -> None:
            try:
                data = port.read(4096)
            except serial.SerialException as exc:
                if not closed.done():
                    closed.set_result(exc)
                return
            if data:
                self._feed(data)

        loop.add_reader(port.fileno(), readable)
        self._connected_changed()
        self.ready.set()
        try:
            await closed
        finally:
            loop.remove_reader(port.fileno())

    def _close(self) -> None:
        for peer in list(self._peers):
            if peer.transport is not None:
                peer.transport.close()
        self._peers.clear()
        if self._server is not None:
            self._server.close()
            self._server = None
        if self._udp is not None and self._udp.transport is not None:
            self._udp.transport.close()
        self._udp = None
        self._udp_reply_to = None
        if self._serial is not None:
            self._serial.close()
            self._serial = None
