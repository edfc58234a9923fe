"""Seed 002's catalogue of evasive and sequencing manoeuvres, each a pure planner returning a :class:`Plan`:
legs from where the vehicle is, at a speed, ending where its route is rejoined (docs/MANOEUVRES.md).

=========================  =====================================================================
``speed.speed_reduction``   the route flown slower to a fix: a delay, no change of path
``speed.hold_speed``        the route's speed held longer before it slows: time gained
``trombone.trombone``       the downwind leg extended in steps before the turn to base
``path_stretch.symmetric``  an auxiliary waypoint on the perpendicular bisector (by turn or delay)
``path_stretch.elliptic``   constant delay: the auxiliary waypoint on the ellipse of that path length
``vector_turn.vector_turn`` the smallest heading change for a separation, waypoint ~30 s past it
``trombone.delayed_turn_back`` past a turn of over 90°, then 90° back towards the next fix
``approach.fanning``        the final approach intercepted further upstream, at most 60°
``approach.compound``       fanning, then a path stretch for the rest of the delay
``level_off.temporary_level_off`` a climb held at a lower level until the conflict has passed
=========================  =====================================================================
"""

from .follow import PlanFollower
from .plan import Leg, Plan, Point, Route

__all__ = ["Leg", "Plan", "PlanFollower", "Point", "Route"]
