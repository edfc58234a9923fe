"""The service clock. Real time by default; a scaled clock runs a whole loopback session faster than real time.

Only the edges (service, links, fake vehicle) read it; the maths takes ``now`` as an argument.
"""

from __future__ import annotations

import asyncio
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
