"""The service clock. Real time by default; a scaled clock runs a whole loopback session faster than real time.

Only the edges (service, links, fake vehicle) read it; the maths takes ``now`` as an argument.
"""

from __future__ import annotations

import asyncio
import heapq
import itertools
import time


class Clock:
    """Monotonic seconds, optionally sped up by ``scale``. ``sleep`` waits in the same (scaled) seconds."""

    def __init__(self, scale: float = 1.0) -> None:
        if not scale > 0:
            raise ValueError(f"clock scale must be positive, got {scale!r}")
        self.scale = scale
        self._wall0 = time.monotonic()
        self._t0 = 0.0

    def now(self) -> float:
        return self._t0 + (time.monotonic() - self._wall0) * self.scale

    async def sleep(self, seconds: float) -> None:
        await asyncio.sleep(max(0.0, seconds) / self.scale)


class Ticker:
    """Fixed-rate loop without drift: ``await ticker.wait()`` returns at t0 + k/rate, skipping missed ticks."""

    def __init__(self, clock: Clock, rate_hz: float) -> None:
        self._clock = clock
        self._period = 1.0 / rate_hz
        self._next = clock.now()
        self.overruns = 0

    async def wait(self) -> float:
        self._next += self._period
        now = self._clock.now()
        if now > self._next:
            missed = int((now - self._next) / self._period) + 1
            self.overruns += missed
            self._next += missed * self._period
        await self._clock.sleep(self._next - now)
        return self._next


class VirtualClock(Clock):
    """The running event loop's own time: with :class:`VirtualTimeLoop`, simulated seconds that pass only when
    nothing is left to do now. A whole loopback session is then deterministic and as fast as the machine."""

    def __init__(self) -> None:
        super().__init__(1.0)

    def now(self) -> float:
        return asyncio.get_running_loop().time()

    async def sleep(self, seconds: float) -> None:
        await asyncio.sleep(max(0.0, seconds))


class _JumpingSelector:
    """The loop's selector, but a wait for the next timer is not slept: when no I/O is ready, the loop's clock
    jumps to that timer. Loopback TCP delivers inside the sender's ``send`` call, so whatever was sent is ready
    at the poll and every run of the same session sees the same order of events."""

    def __init__(self, selector, loop: "VirtualTimeLoop") -> None:
        self._selector, self._loop = selector, loop

    def select(self, timeout=None):
        events = self._selector.select(0)
        if events or timeout == 0:
            return events
        if timeout is None:  # nothing scheduled: only I/O from elsewhere (a thread, the kernel) can wake us
            return self._selector.select(None)
        # exactly to the next timer (now + timeout would round differently as jumps split differently)
        scheduled = self._loop._scheduled
        self._loop.virtual_s = max(self._loop.virtual_s, scheduled[0]._when if scheduled else
                                   self._loop.virtual_s + timeout)
        return []

    def __getattr__(self, name):
        return getattr(self._selector, name)


class _OrderedTimer(asyncio.TimerHandle):
    """Timers due at the same instant run in the order they were set (asyncio's own leave that to the heap's
    shape, which any unrelated timer — a status publisher started by a thread — changes)."""

    __slots__ = ("_seq",)

    def __lt__(self, other) -> bool:
        return (self._when, self._seq) < (other._when, other._seq)


class VirtualTimeLoop(asyncio.SelectorEventLoop):
    """An asyncio loop on simulated time (``time()``), for deterministic fast-time sessions over real sockets."""

    def __init__(self) -> None:
        super().__init__()
        self.virtual_s = 0.0
        self._selector = _JumpingSelector(self._selector, self)
        self._timer_seq = itertools.count()

    def time(self) -> float:
        return self.virtual_s

    def call_at(self, when, callback, *args, context=None):
        self._check_closed()
        # On a microsecond grid: timers a rounding error apart are one instant (asyncio runs everything due
        # within its clock resolution together, at whichever of them the loop happened to reach first)
        when = round(when * 1e6) / 1e6
        timer = _OrderedTimer(when, callback, args, self, context)
        timer._seq = next(self._timer_seq)
        heapq.heappush(self._scheduled, timer)
        timer._scheduled = True
        return timer


def run_virtual(coro):
    """``asyncio.run`` on a :class:`VirtualTimeLoop`."""
    with asyncio.Runner(loop_factory=VirtualTimeLoop) as runner:
        return runner.run(coro)
