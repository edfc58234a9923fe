"""Telemetry logs (.tlog): each frame prefixed by an 8-byte big-endian microsecond UNIX timestamp.

The format MAVProxy and Mission Planner write, and the one the SITL recordings in sitl_fixtures/ use.
"""

from __future__ import annotations

import struct
from collections.abc import Iterator
from pathlib import Path

from .mav import dialect

_STAMP = struct.Struct(">Q")


def read(path: str | Path) -> Iterator[tuple[float, object]]:
    """Yield (unix time s, message) for every good frame; bad bytes are skipped by the parser."""
    data = Path(path).read_bytes()
    mav = dialect.MAVLink(None)
    mav.robust_parsing = True
    i, n = 0, len(data)
    while i + _STAMP.size < n:
        (stamp_us,) = _STAMP.unpack_from(data, i)
        i += _STAMP.size
        start = data[i]
        if start == 0xFD:
            length = 12 + data[i + 1] + (13 if i + 2 < n and data[i + 2] & 0x01 else 0)
        elif start == 0xFE:
            length = 8 + data[i + 1]
        else:  # lost sync: step one byte and look again
            i -= _STAMP.size - 1
            continue
        frame = data[i:i + length]
        i += length
        for msg in mav.parse_buffer(frame) or []:
            if not isinstance(msg, (dialect.MAVLink_bad_data, dialect.MAVLink_unknown)):
                yield stamp_us / 1e6, msg


class Writer:
    """Append frames with their timestamps; ``write(t_unix_s, raw_frame_bytes)``."""

    def __init__(self, path: str | Path) -> None:
        self._f = open(path, "ab")  # noqa: SIM115 - closed by close()

    def write(self, t_unix_s: float, frame: bytes) -> None:
        self._f.write(_STAMP.pack(int(t_unix_s * 1e6)) + frame)

    def flush(self) -> None:
        self._f.flush()

    def close(self) -> None:
        self._f.close()
