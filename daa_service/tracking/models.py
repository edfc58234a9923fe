"""Motion and measurement models: filterpy's KalmanFilter, and the IMM cycle of filterpy's IMMEstimator.

State: [n, e, d, vn, ve, vd] in the tracker's local NED frame. Process noise is continuous white-noise
acceleration with separate horizontal and vertical densities. The IMM mixes constant velocity with two
coordinated turns (±turn rate, the horizontal velocity rotating at a fixed rate), for manoeuvring aircraft.
"""

from __future__ import annotations

import functools
import math

import numpy as np
from filterpy.kalman import KalmanFilter

from ..config import TrackingConfig
from ..model import TrafficReport, TrafficSource

DIM = 6
H_POS = np.hstack([np.eye(3), np.zeros((3, 3))])
H_FULL = np.eye(DIM)
H_POS.setflags(write=False)
H_FULL.setflags(write=False)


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
    h, r = _measurement_model(cfg, report.source is TrafficSource.ADSB, vel_ned is not None)
    return (pos_ned if vel_ned is None else np.concatenate([pos_ned, vel_ned])), h, r


def noise_sigmas(cfg: TrackingConfig, adsb: bool) -> tuple[float, float, float, float]:
    """The configured report noise of a source: horizontal and vertical position, horizontal and vertical speed."""
    if adsb:
        return cfg.adsb_pos_sigma_m, cfg.adsb_alt_sigma_m, cfg.adsb_vel_sigma_mps, cfg.adsb_vs_sigma_mps
    return cfg.mavlink_pos_sigma_m, cfg.mavlink_alt_sigma_m, cfg.mavlink_vel_sigma_mps, cfg.mavlink_vs_sigma_mps


@functools.lru_cache(maxsize=64)
def _measurement_model(cfg: TrackingConfig, adsb: bool, with_velocity: bool) -> tuple[np.ndarray, np.ndarray]:
    """(H, R) per source and report kind: a few constant matrices, shared (read-only) by every report."""
    sp, sa, sv, sz = noise_sigmas(cfg, adsb)
    if not with_velocity:
        r = np.diag([sp ** 2, sp ** 2, sa ** 2])
        h = H_POS
    else:
        r = np.diag([sp ** 2, sp ** 2, sa ** 2, sv ** 2, sv ** 2, sz ** 2])
        h = H_FULL
    r.setflags(write=False)
    return h, r


def ct_transitions(dt: np.ndarray, omegas) -> np.ndarray:
    """``ct_transition`` for many time steps and modes at once: (T, M, 6, 6)."""
    dt = np.asarray(dt, dtype=float)
    f = np.broadcast_to(_EYE, (len(dt), len(omegas), DIM, DIM)).copy()
    for m, w in enumerate(omegas):
        if abs(w) < 1e-9:
            f[:, m, 0, 3] = f[:, m, 1, 4] = dt
        else:
            s, c = np.sin(w * dt), np.cos(w * dt)
            f[:, m, 0, 3], f[:, m, 0, 4] = s / w, (c - 1) / w
            f[:, m, 1, 3], f[:, m, 1, 4] = (1 - c) / w, s / w
            f[:, m, 3, 3], f[:, m, 3, 4] = c, -s
            f[:, m, 4, 3], f[:, m, 4, 4] = s, c
        f[:, m, 2, 5] = dt
    return f


# The IMM cycle on stacks of tracks: T tracks × M modes. One implementation for one track and for many.
def imm_mix(mu: np.ndarray, trans: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(c̄, ω) from mode probabilities (T, M): c̄ = μ·Π and ω[i, j] = P(mode i before | mode j now)."""
    cbar = mu @ trans
    return cbar, trans[None] * mu[:, :, None] / cbar[:, None, :]


def imm_predict(xs, ps, omega, fs, q) -> tuple[np.ndarray, np.ndarray]:
    """Mix each mode's initial condition, then predict it with its own transition (T, M, 6, 6) and Q (T, 6, 6)."""
    x0 = np.einsum("tij,tik->tjk", omega, xs)
    y = xs[:, None, :, :] - x0[:, :, None, :]  # (t, j now, i before, 6)
    p0 = np.einsum("tij,tjikl->tjkl", omega, y[..., :, None] * y[..., None, :] + ps[:, None])
    return np.einsum("tmij,tmj->tmi", fs, x0), fs @ p0 @ fs.transpose(0, 1, 3, 2) + q[:, None]


def imm_update(xs, ps, cbar, z, h, r):
    """Every mode of every track updated with its measurement (filterpy's Joseph form); new mode probabilities
    from the likelihoods, in logs so that far-off modes cannot underflow to 0/0. Returns xs, ps, μ, d² (T, M)."""
    y = z[:, None, :] - xs @ h.T  # (T, M, k)
    pht = ps @ h.T
    s = h @ pht + r[:, None]
    si = np.linalg.inv(s)
    k = pht @ si
    xs = xs + np.einsum("tmik,tmk->tmi", k, y)
    ikh = _EYE - k @ h
    ps = ikh @ ps @ ikh.transpose(0, 1, 3, 2) + k @ r[:, None] @ k.transpose(0, 1, 3, 2)
    d2 = np.einsum("tmi,tmij,tmj->tm", y, si, y)
    _, logdet_si = np.linalg.slogdet(si)
    log_l = -0.5 * (d2 - logdet_si + z.shape[1] * math.log(2 * math.pi))
    w = cbar * np.exp(log_l - log_l.max(axis=1, keepdims=True))
    return xs, ps, w / w.sum(axis=1, keepdims=True), d2


def imm_combine(mu, xs, ps) -> tuple[np.ndarray, np.ndarray]:
    x = np.einsum("tm,tmi->ti", mu, xs)
    y = xs - x[:, None]
    return x, np.einsum("tm,tmij->tij", mu, y[..., :, None] * y[..., None, :] + ps)


class StackedImm:
    """The IMM cycle of filterpy's ``IMMEstimator`` (mixing, mode-matched predict and update, combination), with
    the mode filters stacked as (M, 6) / (M, 6, 6) arrays so one numpy call serves every mode — and, through
    ``imm_gated_updates``, every track of a tracker step at once. Tested equal to ``IMMEstimator`` over
    filterpy ``KalmanFilter`` modes. Updates use filterpy's Joseph form."""

    def __init__(self, x0: np.ndarray, p0: np.ndarray, mu: np.ndarray, transition: np.ndarray) -> None:
        m = len(mu)
        self.xs = np.repeat(x0[None].astype(float), m, axis=0)
        self.ps = np.repeat(p0[None].astype(float), m, axis=0)
        self.mu = np.array(mu, dtype=float)
        self.trans = np.array(transition, dtype=float)
        self._mix()
        self._combine()

    def _mix(self) -> None:
        cbar, omega = imm_mix(self.mu[None], self.trans)
        self.cbar, self.omega = cbar[0], omega[0]

    def _combine(self) -> None:
        x, p = imm_combine(self.mu[None], self.xs[None], self.ps[None])
        self.x, self.P = x[0], p[0]

    def set(self, xs, ps, mu) -> None:
        self.xs, self.ps, self.mu = xs, ps, mu
        self._mix()
        self._combine()

    def assign(self, xs, ps, mu, cbar, omega, x, p) -> None:
        """``set`` with the mixing and the combination already computed (for many filters at once)."""
        self.xs, self.ps, self.mu, self.cbar, self.omega, self.x, self.P = xs, ps, mu, cbar, omega, x, p

    def predict(self, fs: np.ndarray, q: np.ndarray) -> None:
        """``fs``: each mode's transition (M, 6, 6); ``q``: the process noise (6, 6)."""
        xs, ps = imm_predict(self.xs[None], self.ps[None], self.omega[None], fs[None], q[None])
        self.xs, self.ps = xs[0], ps[0]
        self._combine()

    def update(self, z: np.ndarray, h: np.ndarray, r: np.ndarray) -> float:
        """Update every mode with ``z``; returns the innovation Mahalanobis² of the mode that explains it best
        (the gate's: a report one of the modes predicts is the aircraft flying as that mode models)."""
        xs, ps, mu, d2 = imm_update(self.xs[None], self.ps[None], self.cbar[None], z[None], h, r[None])
        self.set(xs[0], ps[0], mu[0])
        return float(d2[0].min())

    def state(self) -> tuple:
        return self.xs.copy(), self.ps.copy(), self.mu.copy(), self.x.copy(), self.P.copy()

    def restore(self, saved: tuple) -> None:
        self.xs, self.ps, self.mu, self.x, self.P = (a.copy() for a in saved)
        self._mix()

    def reframe(self, position: np.ndarray, rotation: np.ndarray) -> None:
        big = np.zeros((DIM, DIM))
        big[:3, :3] = big[3:, 3:] = rotation
        self.xs = np.column_stack([np.repeat(position[None], len(self.xs), axis=0), self.xs[:, 3:] @ rotation.T])
        self.ps = big @ self.ps @ big.T
        self._combine()


def imm_gated_updates(filters: list["TrackFilter"], t_s: np.ndarray, z: np.ndarray, h: np.ndarray, r: np.ndarray,
                      threshold: float) -> tuple[np.ndarray, np.ndarray]:
    """``gated_update`` for many IMM track filters (configured alike, one measurement model ``h``) in one
    vectorised step; a rejected track is left untouched. Returns (accepted, d²) per track."""
    imms = [f._imm for f in filters]
    cfg = filters[0]._cfg
    xs, ps = np.stack([m.xs for m in imms]), np.stack([m.ps for m in imms])
    mu, trans = np.stack([m.mu for m in imms]), imms[0].trans
    dt = np.asarray(t_s, dtype=float) - np.array([f.t_s for f in filters])
    moving = dt > 0  # as predict_to: no prediction (and no mixing) for a report at the track's own time
    step = np.where(moving, dt, 0.0)
    cbar, omega = imm_mix(mu, trans)
    xp, pp = imm_predict(xs, ps, omega, ct_transitions(step, filters[0]._omegas),
                         process_noise(step, cfg.accel_density_m2ps3, cfg.vertical_accel_density_m2ps3))
    xp = np.where(moving[:, None, None], xp, xs)
    pp = np.where(moving[:, None, None, None], pp, ps)
    xu, pu, mu_u, d2 = imm_update(xp, pp, cbar, z, h, r)
    # Gated on the mode that explains the report best: gated on the constant-velocity mode alone, a turn's first
    # reports fell outside, the track was started over after them and its turn history lost (a GA turn at
    # 2.6°/s was seen turning 11 s after it began, not 4)
    d2 = d2.min(axis=1)
    accepted = d2 <= threshold
    take = np.flatnonzero(accepted)
    if len(take):
        xu, pu, mu_u = xu[take], pu[take], mu_u[take]
        cbar_u, omega_u = imm_mix(mu_u, trans)  # what each filter's set() would compute, all at once
        x_u, p_u = imm_combine(mu_u, xu, pu)
        for k, i in enumerate(take.tolist()):
            imms[i].assign(xu[k], pu[k], mu_u[k], cbar_u[k], omega_u[k], x_u[k], p_u[k])
            if moving[i]:
                filters[i].t_s = float(t_s[i])
    return accepted, d2


def cv_gated_updates(filters: list["TrackFilter"], t_s: np.ndarray, z: np.ndarray, h: np.ndarray, r: np.ndarray,
                     threshold: float) -> tuple[np.ndarray, np.ndarray]:
    """``gated_update`` for many constant-velocity track filters (configured alike, one measurement model
    ``h``) in one vectorised step: predicted to each report's time, updated in filterpy's Joseph form (``imm_update``
    with one mode), gated on the innovation's Mahalanobis²; a rejected track is left untouched. Returns
    (accepted, d²) per track. One by one through filterpy's ``KalmanFilter`` this was most of a tracker step's
    time against a crowd of non-manoeuvring traffic (``daa-service bench tracking``)."""
    kfs = [f._kf for f in filters]
    cfg = filters[0]._cfg
    x, p = np.stack([kf.x for kf in kfs]), np.stack([kf.P for kf in kfs])
    dt = np.maximum(np.asarray(t_s, dtype=float) - np.array([f.t_s for f in filters]), 0.0)
    f = _EYE + _SHIFT * dt[:, None, None]
    xp = np.einsum("tij,tj->ti", f, x)
    pp = f @ p @ f.transpose(0, 2, 1) + process_noise(dt, cfg.accel_density_m2ps3, cfg.vertical_accel_density_m2ps3)
    xu, pu, _, d2 = imm_update(xp[:, None], pp[:, None], np.ones((len(kfs), 1)), z, h, r)
    d2 = d2[:, 0]
    accepted = d2 <= threshold
    for i in np.flatnonzero(accepted).tolist():
        kfs[i].x, kfs[i].P = xu[i, 0], pu[i, 0]
        filters[i].t_s = max(filters[i].t_s, float(t_s[i]))
    return accepted, d2


class TrackFilter:
    """One track's estimator: filterpy's constant-velocity KF, or an IMM of CV and ±coordinated turns."""

    MODE_PROBABILITIES = (0.8, 0.1, 0.1)
    MODE_TRANSITIONS = ((0.96, 0.02, 0.02), (0.1, 0.9, 0.0), (0.1, 0.0, 0.9))

    def __init__(self, x0: np.ndarray, p0: np.ndarray, t_s: float, cfg: TrackingConfig, imm: bool) -> None:
        self.t_s = t_s
        self._cfg = cfg
        w = math.radians(cfg.turn_rate_degps)
        self._omegas = (0.0, w, -w)
        self._imm = StackedImm(x0, p0, np.array(self.MODE_PROBABILITIES), np.array(self.MODE_TRANSITIONS)) \
            if imm else None
        self._kf = None
        if not imm:
            self._kf = KalmanFilter(DIM, DIM)
            self._kf.x = x0.copy()
            self._kf.P = p0.copy()

    @property
    def is_imm(self) -> bool:
        return self._imm is not None

    @property
    def x(self) -> np.ndarray:
        return (self._imm or self._kf).x

    @property
    def P(self) -> np.ndarray:  # noqa: N802 - the filter literature's name
        return (self._imm or self._kf).P

    def _q(self, dt: float) -> np.ndarray:
        return process_noise(dt, self._cfg.accel_density_m2ps3, self._cfg.vertical_accel_density_m2ps3)

    def predict_to(self, t_s: float) -> None:
        dt = t_s - self.t_s
        if dt <= 0:
            return
        if self._imm is not None:
            self._imm.predict(np.array([ct_transition(dt, w) for w in self._omegas]), self._q(dt))
        else:
            self._kf.F, self._kf.Q = cv_transition(dt), self._q(dt)
            self._kf.predict()
        self.t_s = t_s

    def predicted(self, t_s: float) -> tuple[np.ndarray, np.ndarray]:
        """(x, P) extrapolated to ``t_s`` at constant velocity, without changing the filter."""
        dt = max(0.0, t_s - self.t_s)
        f = cv_transition(dt)
        return f @ self.x, f @ self.P @ f.T + self._q(dt)

    def doubt_velocity(self, axes: list[int], variance: float) -> None:
        """Grow the variance of these velocity components (3 + axis), so the positions that follow re-determine
        them: the reports' velocity for them was found wrong."""
        idx = [3 + a for a in axes]
        if self._imm is not None:
            ps = self._imm.ps.copy()
            ps[:, idx, idx] += variance
            self._imm.set(self._imm.xs, ps, self._imm.mu)
        else:
            self._kf.P[idx, idx] += variance

    def reframe(self, position: np.ndarray, rotation: np.ndarray) -> None:
        """Move the state into another tangent plane: new position, velocity and covariance rotated."""
        if self._imm is not None:
            self._imm.reframe(position, rotation)
            return
        big = np.zeros((DIM, DIM))
        big[:3, :3] = big[3:, 3:] = rotation
        kf = self._kf
        kf.x = np.concatenate([position, rotation @ kf.x[3:]])
        kf.P = big @ kf.P @ big.T

    def update(self, z: np.ndarray, h: np.ndarray, r: np.ndarray) -> None:
        if self._imm is not None:
            self._imm.update(z, h, r)
            return
        self._kf.H, self._kf.R, self._kf.dim_z = h, r, len(z)
        self._kf.update(z)

    def gated_update(self, t_s: float, z: np.ndarray, h: np.ndarray, r: np.ndarray,
                     threshold: float) -> tuple[bool, float]:
        """Predict to ``t_s`` and update, unless the innovation's Mahalanobis² exceeds ``threshold``.

        The gate reads the update's own innovation statistics and rolls back on rejection (rare), so the
        common path does the Kalman algebra once. Returns (accepted, d²).
        """
        if self._imm is not None:
            saved, t_saved = self._imm.state(), self.t_s
            self.predict_to(t_s)
            d2 = self._imm.update(z, h, r)  # the best-explaining mode's innovation
            if d2 > threshold:
                self._imm.restore(saved)
                self.t_s = t_saved
                return False, d2
            return True, d2
        kf = self._kf
        saved = (kf.x, kf.P, self.t_s)
        x, p = self.predicted(t_s)
        kf.x, kf.P = x, p
        kf.H, kf.R, kf.dim_z = h, r, len(z)  # position-only reports have 3 measurements, full ones 6
        kf.update(z)
        d2 = float(kf.mahalanobis) ** 2
        if d2 > threshold:
            kf.x, kf.P, self.t_s = saved
            return False, d2
        self.t_s = max(self.t_s, t_s)
        return True, d2


def mahalanobis2(y: np.ndarray, s: np.ndarray) -> float:
    return float(y @ np.linalg.solve(s, y))
