"""MAVLink 2 signing keys (ArduPilot's SETUP_SIGNING): the 32-byte secret, read from a file only we can read.

The file holds the key as 32 raw bytes or as 64 hexadecimal digits. The same key goes to the autopilot once
(MAVProxy: ``signing key …``, or SETUP_SIGNING from a ground station over USB); from then on both sign what they
send and, with signing required on the autopilot (``BRD_OPTIONS``/signing set up), refuse what is unsigned.
"""

from __future__ import annotations

import os
import stat
import time
from pathlib import Path

from ..config import ConfigError

KEY = "mavlink.signing_key_file"
_EPOCH_2015 = 1420070400  # MAVLink signing timestamps count 10 µs units from 2015-01-01


def load_key(path: str, source: str) -> bytes:
    p = Path(path)
    try:
        st = p.stat()
        raw = p.read_bytes()
    except OSError as exc:
        raise ConfigError(f"{source}: key '{KEY}': cannot read {p}: {exc.strerror}") from None
    if st.st_mode & (stat.S_IRWXG | stat.S_IRWXO):
        raise ConfigError(f"{source}: key '{KEY}': {p} is readable by others (mode {stat.S_IMODE(st.st_mode):o}); "
                          "a signing key must be private: chmod 600")
    if len(raw) == 32:
        return raw
    text = raw.decode("ascii", errors="replace").strip()
    try:
        key = bytes.fromhex(text)
    except ValueError:
        key = b""
    if len(key) != 32:
        raise ConfigError(f"{source}: key '{KEY}': {p} holds {len(raw)} bytes, expected a 32-byte key (raw, or as "
                          "64 hexadecimal digits)")
    return key


def timestamp_now() -> int:
    return int((time.time() - _EPOCH_2015) * 1e5)


def write_key(path: str | os.PathLike, key: bytes) -> None:
    """A key file as ``load_key`` wants it (tests, and setting a vehicle up)."""
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "w") as f:
        f.write(key.hex() + "\n")
