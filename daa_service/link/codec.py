"""MAVLink framing with pymavlink's generated parser and packer, and the counters a link reports."""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field

from . import signing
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
    bad_signature: int = 0  # unsigned or wrongly signed frames on a link that requires signing

    def as_dict(self) -> dict:
        return {
            "frames": self.frames, "bad_crc": self.bad_crc, "bad_data": self.bad_data,
            "unknown_ids": self.unknown_ids, "sent": self.sent, "send_failures": self.send_failures,
            "mavlink1_frames": self.mavlink1_frames, "per_system": dict(self.per_system),
            "bad_signature": self.bad_signature,
        }


class MavCodec:
    """Decode bytes into messages, counting what is skipped; encode messages as our system/component.

    Replies go out in MAVLink 1 while the peer speaks only MAVLink 1, otherwise MAVLink 2; with ``follow``, only
    that (system, component)'s own frames say which (another sender's MAVLink 1 frame changes nothing). With a
    ``signing_key``, everything sent is signed and only frames signed with that key are accepted.
    """

    def __init__(self, system_id: int, component_id: int, follow: tuple[int, int] | None = None,
                 signing_key: bytes | None = None) -> None:
        self._mav = dialect.MAVLink(None, srcSystem=system_id, srcComponent=component_id)
        self._mav.robust_parsing = True  # bad frames come back as MAVLink_bad_data instead of raising
        self.counters = LinkCounters()
        self.peer_mavlink1 = False
        self._follow = follow
        self.signing = signing_key is not None
        if signing_key is not None:
            sig = self._mav.signing
            sig.secret_key, sig.sign_outgoing, sig.link_id = signing_key, True, 0
            sig.timestamp = signing.timestamp_now()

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
                elif "signature" in msg.reason:
                    c.bad_signature += 1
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
            if self._follow is None or (msg.get_srcSystem(), msg.get_srcComponent()) == self._follow:
                self.peer_mavlink1 = v1 and not self.signing
            good.append(msg)
        return good

    def encode(self, msg) -> bytes:
        return bytes(msg.pack(self._mav, force_mavlink1=self.peer_mavlink1))
