"""``mdp``: seed 002's vertical logic as a law of its own: hold the course, climb or descend as the MDP says."""

from __future__ import annotations

import math

import numpy as np

from ...config import ResolutionConfig
from ...model import Setpoint
from ..base import Encounter
from .policy import MdpVertical


class MdpLaw:
    name = "mdp"
    collision_action = "MOVE_VERTICALLY"

    def __init__(self, cfg: ResolutionConfig) -> None:
        self.vertical = MdpVertical(cfg)

    def reset(self) -> None:
        self.vertical.reset()

    def resolve(self, now_s: float, enc: Encounter) -> Setpoint:
        """Against one threat, on the current course (the decider gives the MDP every threat at once, on the
        course AUTO will resume: ``Decider._vertical_only``)."""
        return self.resolve_all(now_s, enc.rel_position_m[None, :], enc.intruder_velocity_mps[None, :],
                                enc.own_velocity_mps, enc.own_alt_rel_m)

    def resolve_all(self, now_s: float, rel_ned: np.ndarray, intruder_v_ned: np.ndarray, own_v_ned: np.ndarray,
                    own_alt_rel_m: float) -> Setpoint:
        choice = self.vertical.choose(now_s, rel_ned, intruder_v_ned, own_v_ned, own_alt_rel_m)
        vn, ve = float(own_v_ned[0]), float(own_v_ned[1])
        return Setpoint(vn, ve, choice.vd_mps, math.atan2(ve, vn))
