"""The C allocator, tuned for a tick that makes and frees numpy arrays of a few megabytes.

glibc serves an allocation above its mmap threshold (128 KiB at start, raised as big blocks are freed) with a
fresh ``mmap`` and gives it back with ``munmap`` when freed, and trims the heap top above its trim threshold:
the velocity bands' per-tick arrays (pieces × candidates × intruders, 1–3 MB against 200 intruders) were then
page-faulted in anew on every tick. Measured with ``daa-service bench decide`` (2026-12-24): 200 intruders
36 ms a tick as the process starts, 23 ms with the thresholds below — the cost of the work itself. Freed
memory up to ``TRIM_THRESHOLD_B`` stays with the process for the next tick instead of going back to the system.
"""

from __future__ import annotations

import ctypes
import logging
import sys

log = logging.getLogger(__name__)

M_TRIM_THRESHOLD, M_MMAP_THRESHOLD = -1, -3  # glibc's mallopt parameters (malloc.h)
MMAP_THRESHOLD_B = 32 * 1024 * 1024  # glibc's largest on 64-bit: arrays below this come from the heap
TRIM_THRESHOLD_B = 64 * 1024 * 1024


def tune() -> bool:
    """Set the thresholds (glibc on Linux; elsewhere nothing to do): True when set."""
    if not sys.platform.startswith("linux"):
        return False
    try:
        mallopt = ctypes.CDLL("libc.so.6").mallopt
    except (OSError, AttributeError):  # another C library (musl has no mallopt)
        return False
    mallopt.argtypes, mallopt.restype = (ctypes.c_int, ctypes.c_int), ctypes.c_int
    done = mallopt(M_MMAP_THRESHOLD, MMAP_THRESHOLD_B) == 1 and mallopt(M_TRIM_THRESHOLD, TRIM_THRESHOLD_B) == 1
    if not done:
        log.debug("mallopt refused the thresholds: the allocator as it is")
    return done
