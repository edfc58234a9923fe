"""Motion and measurement models, with filterpy's KalmanFilter and IMMEstimator.

State: [n, e, d, vn, ve, vd] in the tracker's local NED frame. Process noise is continuous white-noise
acceleration with separate horizontal and vertical densities. The IMM mixes constant velocity with two
coordinated turns (±turn rate, the horizontal velocity rotating at a fixed rate), for manoeuvring aircraft.
"""

from __future__ import annotations

import math
import numpy as np
from filterpy.kalman import IMMEstimator, KalmanFilter

from ..config import TrackingConfig
from ..model import TrafficReport, TrafficSource

DIM = 6
H_POS = np.hstack([np.eye(3), np.zeros((3, 3))])
H_FULL = np.eye(DIM)


_SHIFT = np.zeros((DIM, DIM))
_SHIFT[:3, 3:] = np.eye(3)
_EYE = np.eye(DIM)


def cv_transition(dt: float) -> np.ndarray:
    return _EYE + _SHIFT * dt


def ct_transition(dt: float, omega: float) -> np.ndarray:
    """Coordinated turn at ``omega`` rad/s (clockwise seen from above, as headings grow) in the horizontal."""
    if abs(omega) < 1e-9:
        return cv_transition(dt)
    s, c = math.sin(omega * dt), math.cos(omega * dt)
    f = np.eye(DIM)
    f[0, 3], f[0, 4] = s / omega, (c - 1) / omega
    f[1, 3], f[1, 4] = (1 - c) / omega, s / omega
    f[3, 3], f[3, 4] = c, -s
    f[4, 3], f[4, 4] = s, c
    f[2, 5] = dt
    return f


def _q_parts(horizontal_density: float, vertical_density: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Q = A·dt³/3 + B·dt²/2 + C·dt: the constant matrices of the white-noise-acceleration model."""
    a, b, c = (np.zeros((DIM, DIM)) for _ in range(3))
    for axis, density in enumerate((horizontal_density, horizontal_density, vertical_density)):
        a[axis, axis] = density
        b[axis, axis + 3] = b[axis + 3, axis] = density
        c[axis + 3, axis + 3] = density
    return a, b, c


_Q_CACHE: dict[tuple[float, float], tuple[np.ndarray, np.ndarray, np.ndarray]] = {}


def process_noise(dt, horizontal_density: float, vertical_density: float) -> np.ndarray:
    """Q for continuous white-noise acceleration (spectral densities in m²/s³), ordered [pos…, vel…].

    Per axis: q·[[dt³/3, dt²/2], [dt²/2, dt]]. ``dt`` may be an array: then the result is (N, 6, 6).
    """
    key = (horizontal_density, vertical_density)
    parts = _Q_CACHE.get(key)
    if parts is None:
        parts = _Q_CACHE[key] = _q_parts(*key)
    a, b, c = parts
    dt = np.asarray(dt, dtype=float)
    if dt.ndim == 0:
        d = float(dt)
        return a * (d ** 3 / 3) + b * (d * d / 2) + c * d
    return (a[None] * (dt ** 3 / 3)[:, None, None] + b[None] * (dt ** 2 / 2)[:, None, None]
            + c[None] * dt[:, None, None])


def measurement(cfg: TrackingConfig, report: TrafficReport, pos_ned: np.ndarray, vel_ned: np.ndarray | None):
    """(z, H, R) for a report already placed in the local frame; noise per source from the config, since
    ADSB_VEHICLE carries no accuracy fields."""
    adsb = report.source is TrafficSource.ADSB
    sp = cfg.adsb_pos_sigma_m if adsb else cfg.mavlink_pos_sigma_m
    sa = cfg.adsb_alt_sigma_m if adsb else cfg.mavlink_alt_sigma_m
    if vel_ned is None:
        return pos_ned, H_POS, np.diag([sp ** 2, sp ** 2, sa ** 2])
    sv = cfg.adsb_vel_sigma_mps if adsb else cfg.mavlink_vel_sigma_mps
    sz = cfg.adsb_vs_sigma_mps if adsb else cfg.mavlink_vs_sigma_mps
    return np.concatenate([pos_ned, vel_ned]), H_FULL, np.diag([sp ** 2, sp ** 2, sa ** 2, sv ** 2, sv ** 2, sz ** 2])


class _FastLikelihoodKF(KalmanFilter):
    """filterpy's KalmanFilter with the measurement likelihood from numpy instead of scipy's logpdf (the IMM
    asks for it on every update; the generic path dominates its cost)."""

    @property
    def log_likelihood(self) -> float:
        y, si = np.atleast_1d(self.y), np.atleast_2d(self.SI)  # filterpy already inverted S in update()
        _, logdet_si = np.linalg.slogdet(si)
        return -0.5 * (float(y @ si @ y) - logdet_si + len(y) * math.log(2 * math.pi))


class TrackFilter:
    """One track's estimator: a constant-velocity KF, or an IMM of CV and ±coordinated turns."""

    def __init__(self, x0: np.ndarray, p0: np.ndarray, t_s: float, cfg: TrackingConfig, imm: bool) -> None:
        self.t_s = t_s
        self._cfg = cfg
        self._omegas = (0.0,) if not imm else (0.0, math.radians(cfg.turn_rate_degps),
                                                -math.radians(cfg.turn_rate_degps))
        self._kfs = []
        for _ in self._omegas:
            kf = _FastLikelihoodKF(DIM, DIM) if imm else KalmanFilter(DIM, DIM)
            kf.x = x0.copy()
            kf.P = p0.copy()
            self._kfs.append(kf)
        self._imm = IMMEstimator(self._kfs, np.array([0.8, 0.1, 0.1]),
                                 np.array([[0.96, 0.02, 0.02], [0.1, 0.9, 0.0], [0.1, 0.0, 0.9]])) if imm else None

    @property
    def is_imm(self) -> bool:
        return self._imm is not None

    @property
    def x(self) -> np.ndarray:
        return (self._imm or self._kfs[0]).x

    @property
    def P(self) -> np.ndarray:  # noqa: N802 - the filter literature's name
        return (self._imm or self._kfs[0]).P

    def predict_to(self, t_s: float) -> None:
        dt = t_s - self.t_s
        if dt <= 0:
            return
        q = process_noise(dt, self._cfg.accel_density_m2ps3, self._cfg.vertical_accel_density_m2ps3)
        for kf, omega in zip(self._kfs, self._omegas):
            kf.F = ct_transition(dt, omega)
            kf.Q = q
        (self._imm or self._kfs[0]).predict()
        self.t_s = t_s

    def predicted(self, t_s: float) -> tuple[np.ndarray, np.ndarray]:
        """(x, P) extrapolated to ``t_s`` at constant velocity, without changing the filter."""
        dt = max(0.0, t_s - self.t_s)
        f = cv_transition(dt)
        q = process_noise(dt, self._cfg.accel_density_m2ps3, self._cfg.vertical_accel_density_m2ps3)
        return f @ self.x, f @ self.P @ f.T + q

    def reframe(self, position: np.ndarray, rotation: np.ndarray) -> None:
        """Move the state into another tangent plane: new position, velocity and covariance rotated."""
        big = np.zeros((DIM, DIM))
        big[:3, :3] = big[3:, 3:] = rotation
        for kf in self._kfs:
            kf.x = np.concatenate([position, rotation @ kf.x[3:]])
            kf.P = big @ kf.P @ big.T
        if self._imm is not None:
            self._imm.x = np.concatenate([position, rotation @ self._imm.x[3:]])
            self._imm.P = big @ self._imm.P @ big.T

    def update(self, z: np.ndarray, h: np.ndarray, r: np.ndarray) -> None:
        for kf in self._kfs:
            kf.H, kf.R = h, r
        (self._imm or self._kfs[0]).update(z)

    def gated_update(self, t_s: float, z: np.ndarray, h: np.ndarray, r: np.ndarray,
                     threshold: float) -> tuple[bool, float]:
        """Predict to ``t_s`` and update, unless the innovation's Mahalanobis² exceeds ``threshold``.

        For a plain KF the gate reads filterpy's own innovation statistics after the update and rolls back on
        rejection (rare), so the common path does the Kalman algebra once. Returns (accepted, d²).
        """
        if self._imm is not None:
            imm = self._imm
            # copies: filterpy's IMM updates its x, P and mu in place
            saved = ([(kf.x.copy(), kf.P.copy()) for kf in self._kfs], imm.x.copy(), imm.P.copy(), imm.mu.copy(),
                     self.t_s, imm.cbar.copy(), imm.omega.copy())
            self.predict_to(t_s)
            self.update(z, h, r)
            d2 = float(self._kfs[0].mahalanobis) ** 2  # the constant-velocity mode's innovation
            if d2 > threshold:
                for kf, (x, p) in zip(self._kfs, saved[0]):
                    kf.x, kf.P = x, p
                imm.x[:], imm.P[:], imm.mu[:] = saved[1], saved[2], saved[3]
                self.t_s = saved[4]
                imm.cbar[:], imm.omega[:] = saved[5], saved[6]  # the mixing that the next predict uses
                return False, d2
            return True, d2
        kf = self._kfs[0]
        saved = (kf.x, kf.P, self.t_s)
        x, p = self.predicted(t_s)
        kf.x, kf.P = x, p
        kf.H, kf.R = h, r
        kf.update(z)
        d2 = float(kf.mahalanobis) ** 2
        if d2 > threshold:
            kf.x, kf.P, self.t_s = saved
            return False, d2
        self.t_s = max(self.t_s, t_s)
        return True, d2


def mahalanobis2(y: np.ndarray, s: np.ndarray) -> float:
    return float(y @ np.linalg.solve(s, y))
