"""Does a track's reported velocity agree with its positions? (issue: an ADS-B vertical rate of +2.5 m/s on an
aircraft descending at 2.5 m/s was believed, and the track flew 44 m high at closest approach.)

Over the last ``WINDOW`` reports of a track, the reported velocities are integrated (trapezoids) into a path, and
the same least-squares slope is taken of that path and of the reported positions: if the velocities are the
positions' derivative the two slopes agree whatever the aircraft does (turns and climbs included: integrating
is exact to the trapezoid's error, where comparing a fitted slope with a mean velocity is biased in a turn).
Horizontally (north and east together) and vertically, the difference is a χ² test with the configured noise of
each (σ_p through the slope's weights, σ_v through the integration's). Beyond ``DOUBT_P`` (a false alarm once in
a million checks) the reports' velocity on that axis is not believed — the tracker then updates that axis from
positions alone — until the statistic falls below the 99% level again.
"""

from __future__ import annotations

import numpy as np
from scipy.stats import chi2

WINDOW = 20  # reports
MIN_REPORTS = 10
CHECK_EVERY = 4  # reports: the windows of neighbouring checks overlap almost wholly; this one costs ~20 µs
MIN_SPAN_S = 6.0
DOUBT_P, TRUST_P = 1e-6, 0.01
_DOUBT = {dof: float(chi2.isf(DOUBT_P, dof)) for dof in (1, 2)}
_TRUST = {dof: float(chi2.isf(TRUST_P, dof)) for dof in (1, 2)}
GROUPS = {"horizontal": (0, 1), "vertical": (2,)}


class VelocityCheck:
    def __init__(self, pos_sigma: tuple[float, float, float], vel_sigma: tuple[float, float, float]) -> None:
        self._t = np.zeros(WINDOW)
        self._p = np.zeros((WINDOW, 3))
        self._v = np.zeros((WINDOW, 3))
        self._n = 0
        self._added = 0
        self._sp2 = np.asarray(pos_sigma, dtype=float) ** 2
        self._sv2 = np.asarray(vel_sigma, dtype=float) ** 2
        self.doubted: set[str] = set()
        self.disagreement_mps: dict[str, float] = {}

    def add(self, t_s: float, pos: np.ndarray, vel: np.ndarray) -> set[str]:
        """One accepted report; returns the groups newly doubted by it."""
        if self._n == WINDOW:  # the oldest leaves (the window stays in time order)
            self._t[:-1], self._p[:-1], self._v[:-1] = self._t[1:], self._p[1:], self._v[1:]
            self._n -= 1
        k = self._n
        self._t[k], self._p[k], self._v[k] = t_s, pos, vel
        n = self._n = k + 1
        self._added += 1
        t = self._t[:n]
        if n < MIN_REPORTS or t[-1] - t[0] < MIN_SPAN_S or self._added % CHECK_EVERY:
            return set()
        dt = t - t.mean()
        w = dt / float(dt @ dt)  # least-squares slope weights
        half = np.diff(t) / 2
        # path[i] = Σ_{k<i} (v_k + v_{k+1}) · Δt_k / 2; its slope Σ_i w_i path[i] = u · v, where v_j weighs
        # Δt_j/2 in every path[i > j] and Δt_{j-1}/2 in every path[i ≥ j]: u_j = Δt_j/2·S_{j+1} + Δt_{j-1}/2·S_j
        tail = np.cumsum(w[::-1])[::-1]  # S_j = Σ_{i≥j} w_i
        u = np.zeros(n)
        u[:-1] += half * tail[1:]
        u[1:] += half * tail[1:]
        diff = w @ self._p[:n] - u @ self._v[:n]
        var = self._sp2 * float(w @ w) + self._sv2 * float(u @ u)
        newly = set()
        for name, axes in GROUPS.items():
            stat = sum(float(diff[a] ** 2 / var[a]) for a in axes)
            self.disagreement_mps[name] = float(np.sqrt(sum(float(diff[a]) ** 2 for a in axes)))
            if name not in self.doubted and stat > _DOUBT[len(axes)]:
                self.doubted.add(name)
                newly.add(name)
            elif name in self.doubted and stat < _TRUST[len(axes)]:
                self.doubted.discard(name)
        return newly

    def trusted_rows(self) -> list[int] | None:
        """Rows of a position + velocity measurement to keep (None: all of them)."""
        if not self.doubted:
            return None
        drop = {3 + a for g in self.doubted for a in GROUPS[g]}
        return [k for k in range(6) if k not in drop]
