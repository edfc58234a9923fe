"""The miss a law aims for: the avoid level's volume, plus what tracking error and the vehicle's lag eat. Pure.

A law steering the straight-line closest approach onto the volume's edge loses the well clear to the first
metre of error. The margin is the track's horizontal position uncertainty grown to the time of closest
approach, σh(t) = √(λmax(Pp) + λmax(Pv)·t²), at ``aim_z_score`` standard deviations, plus the distance the
ownship covers while the autopilot responds (``response_time_s``: the fitted GUIDED model's dead time plus its
velocity time constant). Recomputed every tick, so the aim shrinks as the track firms up and the CPA nears.
``required_miss_m`` can only raise it.

The vertical aim is the same for the volume's height: σz(t) = √(Pp,zz + Pv,zz·t²) at ``aim_z_score``, plus the
height the vehicle covers while it responds. Without it the bands called a velocity free at the bare height:
a drone that had descended to 77 m under a 76.2 m half-height levelled off there, and the altitude's noise
(ADS-B, 10 m) put the intruder back inside.
"""

from __future__ import annotations

import numpy as np

from ..config import ConfigError, ResolutionConfig


def horizontal_sigma_m(pos_cov: np.ndarray | None, vel_cov: np.ndarray | None, t_s: float) -> float:
    """σh of a track's horizontal position ``t_s`` ahead: the covariance ellipses' semi-major axes."""
    if pos_cov is None or vel_cov is None:
        return 0.0
    p = float(np.linalg.eigvalsh(np.asarray(pos_cov)[:2, :2])[-1])
    v = float(np.linalg.eigvalsh(np.asarray(vel_cov)[:2, :2])[-1])
    return float(np.sqrt(max(p, 0.0) + max(v, 0.0) * t_s * t_s))


def _ahead_s(t_cpa_s: float) -> float:
    """How far ahead a margin grows: the time to closest approach, 0 when it is past or unknown."""
    return max(float(t_cpa_s), 0.0) if np.isfinite(t_cpa_s) else 0.0


def vertical_sigma_m(pos_cov: np.ndarray | None, vel_cov: np.ndarray | None, t_s: float) -> float:
    """σz of a track's altitude ``t_s`` ahead."""
    if pos_cov is None or vel_cov is None:
        return 0.0
    p, v = float(np.asarray(pos_cov)[2, 2]), float(np.asarray(vel_cov)[2, 2])
    return float(np.sqrt(max(p, 0.0) + max(v, 0.0) * t_s * t_s))


def aim_vertical_m(cfg: ResolutionConfig, volume_vertical_m: float, own_climb_mps: float, t_cpa_s: float,
                   pos_cov: np.ndarray | None = None, vel_cov: np.ndarray | None = None) -> float:
    """The vertical separation aimed for: the volume's half-height plus the track's and the vehicle's margins."""
    t = _ahead_s(t_cpa_s)
    margin = cfg.aim_z_score * vertical_sigma_m(pos_cov, vel_cov, t) + abs(own_climb_mps) * cfg.response_time_s
    return volume_vertical_m + margin


def aim_miss_m(cfg: ResolutionConfig, volume_horizontal_m: float, own_speed_mps: float, t_cpa_s: float,
               pos_cov: np.ndarray | None = None, vel_cov: np.ndarray | None = None) -> float:
    t = _ahead_s(t_cpa_s)
    margin = cfg.aim_z_score * horizontal_sigma_m(pos_cov, vel_cov, t) + own_speed_mps * cfg.response_time_s
    return max(cfg.required_miss_m, volume_horizontal_m + margin)


def check(cfg: ResolutionConfig, volume_horizontal_m: float, volume: str, source: str) -> None:
    """A configured miss inside the volume would aim at a loss of well clear."""
    if 0.0 < cfg.required_miss_m < volume_horizontal_m:
        raise ConfigError(f"{source}: key 'resolution.required_miss_m': got {cfg.required_miss_m:g}, expected 0 "
                          f"(aim from the volume) or at least {volume_horizontal_m:g} m, the horizontal size of "
                          f"the {volume} avoidance starts at")
