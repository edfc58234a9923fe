"""Resolution laws, one module per law, chosen by name from config and the command line."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from ..config import ResolutionConfig
from ..model import Setpoint


@dataclass(frozen=True, slots=True)
class Encounter:
    """What a law sees of one threat: NED vectors, intruder relative to the ownship."""

    rel_position_m: np.ndarray  # (3,) p_intruder − p_ownship
    intruder_velocity_mps: np.ndarray  # (3,) absolute
    own_velocity_mps: np.ndarray  # (3,) absolute
    own_alt_rel_m: float


class Law(Protocol):
    name: str
    collision_action: str  # MAV_COLLISION_ACTION_<this>, reported while the law flies

    def resolve(self, now_s: float, encounter: Encounter) -> Setpoint: ...

    def reset(self) -> None:
        """Forget the manoeuvre: the next ``resolve`` starts one against a new threat (side, observer, κu)."""


def _perpendicular(cfg: ResolutionConfig) -> Law:
    from .perpendicular import MovePerpendicular

    return MovePerpendicular(cfg)


def _dg(cfg: ResolutionConfig) -> Law:
    from .dg import DifferentialGeometry

    return DifferentialGeometry(cfg)


def _ndi(cfg: ResolutionConfig) -> Law:
    from .ndi import NdiCone

    return NdiCone(cfg)


def _adrc(cfg: ResolutionConfig) -> Law:
    from .adrc import AdrcCone

    return AdrcCone(cfg)


def _bluesky_mvp(cfg: ResolutionConfig) -> Law:
    from .bluesky_mvp import BlueSkyMvp

    return BlueSkyMvp(cfg)


LAWS: dict[str, Callable[[ResolutionConfig], Law]] = {
    "perpendicular": _perpendicular,
    "ndi": _ndi,
    "adrc": _adrc,
    "dg": _dg,
    "bluesky_mvp": _bluesky_mvp,  # a reference peer, when BlueSky is installed
}
OUR_LAWS = ("perpendicular", "ndi", "adrc", "dg")


def make_law(cfg: ResolutionConfig) -> Law:
    return LAWS[cfg.law](cfg)
