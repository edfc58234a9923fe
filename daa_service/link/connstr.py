"""MAVProxy-style connection strings.

``udpin:HOST:PORT`` listens (and answers whoever sent last), ``udpout:HOST:PORT`` sends to a peer,
``tcp:HOST:PORT`` connects, ``tcpin:HOST:PORT`` listens for one client at a time, ``DEVICE,BAUD`` (or
``serial:DEVICE:BAUD``) opens a serial port. Port 0 on ``udpin``/``tcpin`` binds any free port (tests).
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

from ..config import ConfigError, LinksConfig


class ConnectionStringError(ValueError):
    pass


class LinkKind(enum.Enum):
    UDP_IN = "udpin"
    UDP_OUT = "udpout"
    TCP = "tcp"
    TCP_IN = "tcpin"
    SERIAL = "serial"


@dataclass(frozen=True, slots=True)
class ConnectionSpec:
    kind: LinkKind
    host: str = ""
    port: int = 0
    device: str = ""
    baud: int = 0

    def __str__(self) -> str:
        if self.kind is LinkKind.SERIAL:
            return f"{self.device},{self.baud}"
        return f"{self.kind.value}:{self.host}:{self.port}"


_EXPECTED = "expected udpin:HOST:PORT, udpout:HOST:PORT, tcp:HOST:PORT, tcpin:HOST:PORT or DEVICE,BAUD"


def parse_connection_string(text: str) -> ConnectionSpec:
    text = text.strip()
    if not text:
        raise ConnectionStringError(f"empty connection string, {_EXPECTED}")
    if "," in text and ":" not in text.split(",", 1)[0].replace("serial:", ""):
        device, _, baud = text.partition(",")
        return ConnectionSpec(LinkKind.SERIAL, device=device, baud=_number(baud, text, "baud rate"))
    scheme, sep, rest = text.partition(":")
    if not sep:
        raise ConnectionStringError(f"{text!r}: no scheme, {_EXPECTED}")
    try:
        kind = LinkKind(scheme.lower())
    except ValueError:
        raise ConnectionStringError(f"{text!r}: unknown scheme {scheme!r}, {_EXPECTED}") from None
    if kind is LinkKind.SERIAL:
        device, _, baud = rest.rpartition(":")
        return ConnectionSpec(kind, device=device, baud=_number(baud, text, "baud rate"))
    host, sep, port = rest.rpartition(":")
    if not sep or not host:
        raise ConnectionStringError(f"{text!r}: missing host or port, {_EXPECTED}")
    port_n = _number(port, text, "port")
    if not 0 <= port_n <= 65535 or (port_n == 0 and kind in (LinkKind.UDP_OUT, LinkKind.TCP)):
        raise ConnectionStringError(f"{text!r}: port {port_n} out of range")
    return ConnectionSpec(kind, host=host.strip("[]"), port=port_n)


def _number(text: str, whole: str, what: str) -> int:
    try:
        return int(text)
    except ValueError:
        raise ConnectionStringError(f"{whole!r}: {what} {text!r} is not a number") from None


def check(links: LinksConfig, source: str) -> None:
    """The links section: every connection string given parses (the autopilot's is required)."""
    for key in ("autopilot", "adsb", "gcs"):
        value = getattr(links, key)
        if key == "autopilot" or value:
            try:
                parse_connection_string(value)
            except ConnectionStringError as exc:
                raise ConfigError(f"{source}: key 'links.{key}': {exc}") from None
