"""BlueSky's Modified Voltage Potential resolution, as a reference peer (optional: pip ``bluesky-simulator``).

BlueSky's own ``MVP.MVP`` computes the resolution velocity for one conflict pair from its state-based
detection's quantities (bearing, distance, time to CPA, time to loss of separation); this adapter feeds it our
tracked geometry and applies its ``resolve`` step as BlueSky does with default switches — the cooperative half
of the vertical component, subtracted from the ownship's velocity, horizontal resolution only (heading and
speed). Detection, alerting, the arbiter and the commander stay ours, so a row for this law compares resolution
logic alone. The protected zone is the encounter's aim (what our geometric laws aim for, resolution/aim.py)
× BlueSky's 1.01 margin; once the pair is no longer in conflict by MVP's own test, the last resolution velocity is held, as
BlueSky keeps resolutions until the pair is past CPA.
"""

from __future__ import annotations

import contextlib
import io
import math
from types import SimpleNamespace

import numpy as np

from ..config import ConfigError, ResolutionConfig
from ..model import Setpoint
from .base import Encounter

LAW_NAME = "bluesky_mvp"
_ZONE_MARGIN = 1.01  # BlueSky's asas_marh / asas_marv defaults
_VERTICAL_ZONE_M = 250 * 0.3048


def load_mvp():
    """BlueSky's MVP class, or None when BlueSky is not installed. (Its import chatters on stdout: muted.)"""
    try:
        with contextlib.redirect_stdout(io.StringIO()):
            from bluesky.traffic.asas.mvp import MVP
    except ImportError:
        return None
    return MVP


def available() -> bool:
    return load_mvp() is not None


class BlueSkyMvp:
    name = LAW_NAME
    collision_action = "MOVE_HORIZONTALLY"

    def __init__(self, cfg: ResolutionConfig) -> None:
        mvp = load_mvp()
        if mvp is None:
            raise ConfigError("key 'resolution.law': 'bluesky_mvp' needs BlueSky (pip install bluesky-simulator)")
        self._mvp = mvp.MVP  # the pair function, called unbound with the two settings it reads from self
        self._settings = SimpleNamespace(resofach=_ZONE_MARGIN, resofacv=_ZONE_MARGIN)
        self._cfg = cfg
        self._hold: Setpoint | None = None

    def reset(self) -> None:
        self._hold = None

    def resolve(self, now_s: float, enc: Encounter) -> Setpoint:
        rel = enc.rel_position_m  # NED, intruder − ownship
        vo, vi = enc.own_velocity_mps, enc.intruder_velocity_mps
        d_en = np.array([rel[1], rel[0]])
        v_rel = np.array([vi[1] - vo[1], vi[0] - vo[0]])
        dist = max(float(np.hypot(*d_en)), 1e-3)
        vv = float(v_rel @ v_rel)
        tcpa = -float(d_en @ v_rel) / vv if vv > 1e-9 else 0.0
        rpz = enc.miss_m
        dcpa = float(np.hypot(*(d_en + v_rel * tcpa)))
        if tcpa <= 0 or dcpa >= rpz * _ZONE_MARGIN:  # not (or no longer) in conflict by MVP's own measure
            return self._hold or Setpoint(float(vo[0]), float(vo[1]), float(vo[2]))
        # time to loss of separation: entry into the rpz circle on the straight line
        t_los = tcpa - math.sqrt(max(rpz * rpz - dcpa * dcpa, 0.0) / vv)
        own = SimpleNamespace(alt=np.array([0.0]), gseast=np.array([vo[1]]), gsnorth=np.array([vo[0]]),
                              vs=np.array([-vo[2]]))
        intr = SimpleNamespace(alt=np.array([-rel[2]]), gseast=np.array([vi[1]]), gsnorth=np.array([vi[0]]),
                               vs=np.array([-vi[2]]))
        conf = SimpleNamespace(rpz=np.array([rpz]), hpz=np.array([_VERTICAL_ZONE_M]), dtlookahead=np.array([60.0]))
        qdr = math.degrees(math.atan2(d_en[0], d_en[1]))
        with np.errstate(invalid="ignore", divide="ignore"):  # its np.where evaluates the level-flight branch too
            dv, _ = self._mvp(self._settings, own, intr, conf, qdr, dist, tcpa, max(t_los, 0.0), 0, 0)
        dv = np.array(dv, dtype=float)
        dv[2] *= 0.5  # MVP.resolve without priority rules: the cooperative half of the vertical part
        new_e, new_n = vo[1] - dv[0], vo[0] - dv[1]  # horizontal resolution only (swresohoriz): vs kept
        self._hold = Setpoint(float(new_n), float(new_e), float(vo[2]), yaw_rad=math.atan2(new_e, new_n))
        return self._hold
