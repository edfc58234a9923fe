"""MAVLink framing with pymavlink's generated parser and packer, and the counters a link reports."""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field

from .mav import dialect


@dataclass(slots=True)
class LinkCounters:
    frames: int = 0  # good frames decoded
    bad_crc: int = 0
    bad_data: int = 0  # garbage between frames, bad prefixes, other unparseable bytes
    unknown_ids: int = 0  # valid framing, message id not in our dialect
    sent: int = 0
    send_failures: int = 0
    per_system: Counter = field(default_factory=Counter)  # good frames by source system id
    mavlink1_frames: int = 0

    def as_dict(self) -> dict:
        return {
            "frames": self.frames, "bad_crc": self.bad_crc, "bad_data": self.bad_data,
            "unknown_ids": self.unknown_ids, "sent": self.sent, "send_failures": self.send_failures,
            "mavlink1_frames": self.mavlink1_frames, "per_system": dict(self.per_system),
        }


class MavCodec:
    """Decode bytes into messages, counting what is skipped; encode messages as our system/component.

    Replies go out in MAVLink 1 while the peer speaks only MAVLink 1, otherwise MAVLink 2.
    """

    def __init__(self, system_id: int, component_id: int) -> None:
        self._mav = dialect.MAVLink(None, srcSystem=system_id, srcComponent=component_id)
        self._mav.robust_parsing = True  # bad frames come back as MAVLink_bad_data instead of raising
        self.counters = LinkCounters()
        self.peer_mavlink1 = False

    @property
    def mav(self) -> "dialect.MAVLink":
        return self._mav

    def decode(self, data: bytes) -> list:
        out = self._mav.parse_buffer(data)
        if not out:
            return []
        good = []
        c = self.counters
        for msg in out:
            if isinstance(msg, dialect.MAVLink_bad_data):
                if "CRC" in msg.reason:
                    c.bad_crc += 1
                else:
                    c.bad_data += 1
                continue
            if isinstance(msg, dialect.MAVLink_unknown):
                c.unknown_ids += 1
                continue
            c.frames += 1
            c.per_system[msg.get_srcSystem()] += 1
            v1 = msg.get_msgbuf()[:1] == b"\xfe"  # MAVLink 1 start-of-frame marker
            if v1:
                c.mavlink1_frames += 1
            self.peer_mavlink1 = v1
            good.append(msg)
        return good

    def encode(self, msg) -> bytes:
        return bytes(msg.pack(self._mav, force_mavlink1=self.peer_mavlink1))
