"""The control record: which mode we took the vehicle from, kept on disk while we hold it, so a service that is
killed or restarted mid-avoidance can give the mission back instead of stranding the vehicle in GUIDED.

One small JSON file in the state directory (systemd's ``StateDirectory=daa-service``, i.e. $STATE_DIRECTORY, or
``service.state_dir``), written atomically (temporary file, fsync, rename, fsync of the directory) when control
is taken and removed when it is given back or lost. A record is trusted only if it is this vehicle's and
recent: after ``MAX_AGE_S`` the vehicle may well have been flown by someone else meanwhile.
"""

from __future__ import annotations

import json
import logging
import os
import time
from dataclasses import asdict, dataclass
from pathlib import Path

log = logging.getLogger(__name__)

FILE_NAME = "control.json"
MAX_AGE_S = 120.0


@dataclass(frozen=True, slots=True)
class ControlRecord:
    vehicle_id: str
    origin_mode: str  # the mode to hand back to
    wall_time: float  # when control was taken (UNIX seconds)
    reason: str = ""


def state_dir(configured: str) -> Path | None:
    """``service.state_dir``, else systemd's $STATE_DIRECTORY (its first entry), else none (nothing persisted)."""
    raw = configured or os.environ.get("STATE_DIRECTORY", "").split(":")[0]
    return Path(raw) if raw else None


def save(directory: Path, record: ControlRecord) -> None:
    directory.mkdir(parents=True, exist_ok=True)
    path = directory / FILE_NAME
    tmp = path.with_suffix(".tmp")
    data = json.dumps(asdict(record)).encode()
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    try:
        os.write(fd, data)
        os.fsync(fd)
    finally:
        os.close(fd)
    os.replace(tmp, path)
    _fsync_dir(directory)


def clear(directory: Path) -> None:
    try:
        (directory / FILE_NAME).unlink()
    except FileNotFoundError:
        return
    _fsync_dir(directory)


def load(directory: Path, vehicle_id: str, now_wall: float | None = None) -> ControlRecord | None:
    """This vehicle's recent record, or None (missing, unreadable, someone else's or too old — each logged)."""
    path = directory / FILE_NAME
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
        record = ControlRecord(str(data["vehicle_id"]), str(data["origin_mode"]), float(data["wall_time"]),
                               str(data.get("reason", "")))
    except FileNotFoundError:
        return None
    except (OSError, ValueError, KeyError, TypeError) as exc:
        log.warning("control record %s unreadable (%s): ignored", path, exc)
        return None
    age = (now_wall if now_wall is not None else time.time()) - record.wall_time
    if record.vehicle_id != vehicle_id or not 0 <= age <= MAX_AGE_S:
        log.warning("control record %s ignored: %s, %.0f s old", path, record.vehicle_id, age)
        return None
    return record


def _fsync_dir(directory: Path) -> None:
    fd = os.open(directory, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)
