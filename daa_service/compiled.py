"""Compiled kernels: numba's ``njit``, compiled for its stated signatures when the module is imported — never in
a decision tick — and cached on disk where a cache can be written.

The velocity bands test every piece of every candidate velocity against every intruder, thousands of tiny
cylinder tests a tick; as numpy calls on arrays of a few hundred values, the calls' own cost was most of the
work; so were the CD3D and WCV_TAUMOD interval tests the DAIDALUS bands ask of hundreds of manoeuvre points tens
of times a time step (`daidalus_bands.py`, `wellclear_rows.py`; `wellclear.py` stays numpy for the `alerting`
command, which numba's import would slow from 0.3 to 1.2 s), and the SUM interval the detector asks of each
alerter level every tick (`wcv_sum_rows.py`: 1 ms a level as numpy, more than half of a tick with one
intruder). The kernels are plain loops over the same
arithmetic, in the same order, so their floats are numpy's bit for bit (tests/test_compiled.py); the DG law's AC
search (plain-float Python and scipy's brentq before) too, but for its squares, exact products now where
Python's ``x ** 2`` was libm's pow. The signatures take any layout ('A') of writable float64 arrays.

The price is memory: numba and the loaded kernels add about 150 MB to the process (LLVM), measured: 110 MB →
236 MB for the service's imports. The decision tick gets 15–20 % faster, the fast-time evaluation 1.4×
(docs/EVALUATION.md).

The cache sits beside the sources, else in ``$NUMBA_CACHE_DIR`` (the systemd unit sets it to its cache
directory) or the user's cache; where none can be written, each start compiles in memory (about 45 s on the
2-core build machine: every kernel, cold).
"""

from __future__ import annotations

from collections.abc import Callable

import numba
import numpy as np
from numba import types

f8 = types.float64
i8 = types.int64
A1, A2, A3, A4 = (types.Array(f8, n, "A") for n in (1, 2, 3, 4))  # arguments: any layout
C1, C2, C3, C4 = (types.Array(f8, n, "C") for n in (1, 2, 3, 4))  # results: new, contiguous
B1 = types.Array(types.boolean, 1, "A")


def kernel(signature, inline: bool = False) -> Callable:
    """``numba.njit(signature)``, cached where it can be; ``inline``: inlined into the kernels that call it."""
    options = {"inline": "always"} if inline else {}

    def compile_(fn: Callable) -> Callable:
        try:
            return numba.njit(signature, cache=True, **options)(fn)
        except RuntimeError:  # no writable cache location (a read-only install, a user without a home)
            return numba.njit(signature, **options)(fn)

    return compile_


def writable(x) -> np.ndarray:
    """``x`` as the kernels take it: a float64 array they may be handed (a copy only of a read-only view, say a
    broadcast)."""
    return np.require(x, np.float64, "W")


# Every module that compiles kernels (tests/test_compiled.py checks the list against the sources): importing them
# builds the cache, as the image does at build time (`python -m daa_service.compiled`).
KERNEL_MODULES = ("daa_service.detection.cpa", "daa_service.detection.velocity_bands", "daa_service.detection.dg",
                  "daa_service.detection.wellclear_rows", "daa_service.detection.wcv_sum_rows",
                  "daa_service.detection.daidalus_bands")


def build() -> None:
    import importlib

    for name in KERNEL_MODULES:
        importlib.import_module(name)


if __name__ == "__main__":
    build()
