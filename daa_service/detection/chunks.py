"""Row-chunked work on a small thread pool, for the file commands' big vectorised passes.

numpy releases the GIL inside its array loops, so disjoint row ranges project, assess or format in parallel
threads; results come back in row order. The pool is made on first use and sized to the CPUs this process may
run on (at most four: beyond that the chunks are too small to pay for themselves).
"""

from __future__ import annotations

import os
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from typing import TypeVar

T = TypeVar("T")
MIN_ROWS = 6000  # below this a chunk costs more in dispatch than it saves

_pool: ThreadPoolExecutor | None = None


def workers() -> int:
    try:
        cpus = len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        cpus = os.cpu_count() or 1
    return max(1, min(4, cpus))


def row_slices(n: int, min_rows: int | None = None) -> list[slice]:
    k = max(1, min(workers(), n // (min_rows or MIN_ROWS)))
    edges = [n * i // k for i in range(k + 1)]
    return [slice(a, b) for a, b in zip(edges, edges[1:])]


def map_rows(fn: Callable[[slice], T], n: int, min_rows: int | None = None) -> list[T]:
    """``fn`` over consecutive row slices covering range(n), in parallel when there are enough rows."""
    global _pool
    slices = row_slices(n, min_rows)
    if len(slices) == 1:
        return [fn(slices[0])]
    if _pool is None:
        _pool = ThreadPoolExecutor(workers(), thread_name_prefix="daa-rows")
    return list(_pool.map(fn, slices))
