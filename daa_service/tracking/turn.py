"""Is a track turning, and how fast? The least-squares slope of its filtered heading over the last few seconds.

The resolution predicts a turning intruder along its turn (detection/velocity_bands.py), so the estimate must be
steady: the IMM's mode-weighted turn rate jumps between its ±3°/s models and 0 from one report to the next on a
1.7°/s turn at ADS-B's noise. A regression over ``WINDOW_S`` of filtered headings is steady, lags a turn's start
by about half the window, and answers 0 unless the slope is both above ``MIN_RATE_RADPS`` and well outside its
own noise (``Z``·its standard error from the residuals) — a straight flight then predicts straight. Slow
aircraft (below ``MIN_SPEED_MPS``) have no heading worth the name: 0.
"""

from __future__ import annotations

import math
from collections import deque

WINDOW_S = 6.0
MIN_POINTS = 4
MIN_RATE_RADPS = math.radians(0.5)
MIN_SPEED_MPS = 5.0
Z = 3.0


class TurnEstimate:
    """Headings of one track after each accepted update; ``rate_radps`` clockwise positive (headings grow)."""

    __slots__ = ("_points", "rate_radps")

    def __init__(self) -> None:
        self._points: deque[tuple[float, float]] = deque()
        self.rate_radps = 0.0

    def add(self, t_s: float, vn_mps: float, ve_mps: float) -> None:
        points = self._points
        if math.hypot(vn_mps, ve_mps) < MIN_SPEED_MPS:
            points.clear()
            self.rate_radps = 0.0
            return
        heading = math.atan2(ve_mps, vn_mps)
        if points:  # unwrapped against the last one: the slope sees no jump at ±180°
            heading += 2.0 * math.pi * round((points[-1][1] - heading) / (2.0 * math.pi))
        points.append((t_s, heading))
        while points and t_s - points[0][0] > WINDOW_S:
            points.popleft()
        self.rate_radps = _significant_slope(points)


def _significant_slope(points) -> float:
    n = len(points)
    if n < MIN_POINTS:
        return 0.0
    t_mean = sum(t for t, _ in points) / n
    h_mean = sum(h for _, h in points) / n
    stt = sum((t - t_mean) ** 2 for t, _ in points)
    if stt <= 1e-9:
        return 0.0
    slope = sum((t - t_mean) * (h - h_mean) for t, h in points) / stt
    residual = sum((h - h_mean - slope * (t - t_mean)) ** 2 for t, h in points)
    se = math.sqrt(residual / (n - 2) / stt)
    return slope if abs(slope) >= MIN_RATE_RADPS and abs(slope) > Z * se else 0.0
