"""What every law takes and gives: the encounter it sees, and the ``Law`` protocol."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from ..model import Setpoint


@dataclass(frozen=True, slots=True)
class Encounter:
    """What a law sees of one threat: NED vectors, intruder relative to the ownship."""

    rel_position_m: np.ndarray  # (3,) p_intruder − p_ownship
    intruder_velocity_mps: np.ndarray  # (3,) absolute
    own_velocity_mps: np.ndarray  # (3,) absolute
    own_alt_rel_m: float
    miss_m: float  # the horizontal closest approach to aim for (the decider's: resolution/aim.py)


class Law(Protocol):
    name: str
    collision_action: str  # MAV_COLLISION_ACTION_<this>, reported while the law flies

    def resolve(self, now_s: float, encounter: Encounter) -> Setpoint: ...

    def reset(self) -> None:
        """Forget the manoeuvre: the next ``resolve`` starts one against a new threat (side, observer, κu)."""
