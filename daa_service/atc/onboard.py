"""The traffic agent's side in the service: each tick, the clearances the bus received are answered and flown
(``LandingClient``), in the autopilot's local frame, after a check against the traffic we track; each second
while a landing is requested, our request and stage go out on ``daa/<vehicle_id>/landing``."""

from __future__ import annotations

import logging
import math

import numpy as np

from .. import geo
from ..config import Config
from ..manoeuvres import check
from ..manoeuvres.plan import Plan
from .clearance import Ack, LandingStatus, landing_to_wire
from .client import LandingClient
from .landing import Pad

log = logging.getLogger(__name__)


class Onboard:
    def __init__(self, cfg: Config, pipeline, ingest) -> None:
        self.cfg = cfg
        self.pipeline, self.ingest = pipeline, ingest
        self.client = LandingClient(cfg.service.vehicle_id)
        self.acks: list[Ack] = []
        self._not_flown_again = ""  # why a plan given up is not flown again yet (logged once a reason)

    def request_landing(self, priority: int) -> None:
        self.client.request(priority)

    # -- frames ---------------------------------------------------------------------------------------------
    def _here(self):
        """Our position in the autopilot's local frame (north, east, altitude) and our heading, or None."""
        lp, own = self.ingest.local, self.ingest.ownship
        if lp is None or own is None:
            return None
        return (lp.x_m, lp.y_m, -lp.z_m), math.atan2(own.ve_mps, own.vn_mps)

    def pad(self) -> Pad | None:
        """The configured pad in our local frame: where it is from us, added to where we are in that frame."""
        a, own, here = self.cfg.atc, self.ingest.ownship, self._here()
        if here is None or (a.pad_lat_deg == 0.0 and a.pad_lon_deg == 0.0):
            return None
        n, e, d = geo.to_ned(geo.Anchor(own.lat_deg, own.lon_deg, own.alt_msl_m), a.pad_lat_deg, a.pad_lon_deg,
                             a.pad_alt_msl_m)
        p = here[0]
        return Pad((p[0] + float(n), p[1] + float(e), p[2] - float(d)), math.radians(a.final_course_deg),
                   speed_mps=a.speed_mps)

    def _route(self):
        """AUTO's waypoint in our local frame, or None."""
        rt, own, here = self.ingest.route_target, self.ingest.ownship, self._here()
        if rt is None or here is None:
            return None
        n, e, d = geo.to_ned(geo.Anchor(own.lat_deg, own.lon_deg, own.alt_msl_m), rt.lat_deg, rt.lon_deg,
                             rt.alt_msl_m)
        p = here[0]
        return (p[0] + float(n), p[1] + float(e), p[2] - float(d))

    def _speed(self) -> float:
        own = self.ingest.ownship
        return math.hypot(own.vn_mps, own.ve_mps) if own is not None else 0.0

    def _conflict(self, plan: Plan) -> str:
        """Why flying ``plan`` would bring tracked traffic inside the alerter's volume, or ""."""
        view, here = self.pipeline.tracker_view(), self._here()
        if view is None or here is None or not len(view.keys):
            return ""
        start = here[0]
        rel = view.rel_position_m
        pos = np.column_stack([start[0] + rel[:, 0], start[1] + rel[:, 1], start[2] - rel[:, 2]])
        vel = np.column_stack([view.velocity_mps[:, 0], view.velocity_mps[:, 1], -view.velocity_mps[:, 2]])
        det, res = self.pipeline.detector, self.cfg.resolution
        hit = check.first_conflict(plan, start, pos, vel, det.volume_horizontal_m, det.volume_vertical_m,
                                   det.lookahead_s, res.climb_speed_mps, res.descent_speed_mps)
        if hit is None:
            return ""
        k, t, h = hit
        return f"would lose well clear of {view.keys[k]} in {t:.0f} s ({h:.0f} m)"

    # -- the tick's part ---------------------------------------------------------------------------------------
    def take(self, clearances, wall_s: float, autopilot, now_s: float) -> list[Ack]:
        """Answer and fly this tick's clearances; the acknowledgements to publish (``now_s``: the clock of the
        autopilot's messages, for their age)."""
        out = []
        here = self._here()
        for c in clearances:
            if here is None:
                ack = Ack(self.client.vehicle_id, c.seq, False, "no position yet")
                out.append(ack)
                continue
            flying = self.pipeline.flying_plan
            ack, fly = self.client.handle(c, wall_s, self.pad(), here[0], here[1], self.pipeline.remaining_legs(),
                                          self._conflict, self._route(), self._speed(),
                                          flying.then_mode if flying is not None else "")
            if fly is not None:
                self.pipeline.fly(fly.plan, autopilot)
            if ack is not None:
                out.append(ack)
        self._fly_again(now_s, autopilot)
        self._follow_phase()
        return out

    def _fly_again(self, now_s: float, autopilot) -> None:
        """The approach or the holding of the clearance in force, given up by the pipeline (no local position
        for a while), flown again from where we are once the position is fresh: the agent holds the others on
        it. Checked against the traffic as a new clearance is; until it is flown, the stage says we are not on
        the way in."""
        ended, lp, here = self.pipeline.plan_ended, self.ingest.local, self._here()
        if self.pipeline.flying_plan is not None or ended is None or ended[1] != "abandoned":
            return
        if here is None or now_s - lp.t_s > self.cfg.commander.ownship_max_age_s:
            return
        plan = self.client.replan(self.pad(), here[0])  # (an avoid given up: the approach or holding it rejoined)
        if plan is None:
            return
        why = self._conflict(plan)
        if why:
            if why != self._not_flown_again:
                log.warning("manoeuvre %s not flown again yet: %s", plan.kind, why)
            self._not_flown_again = why
            return
        self._not_flown_again = ""
        log.warning("manoeuvre %s flown again from here: the clearance stands", plan.kind)
        self.pipeline.fly(plan, autopilot)

    def _follow_phase(self) -> None:
        """Landing → landed as the autopilot flies it."""
        st, c = self.ingest.status, self.client
        if st is None:
            return
        if c.phase == "cleared" and st.mode == "LAND":
            c.phase = "landing"
        elif c.phase == "landing" and not st.armed:
            c.phase = "landed"
            log.info("landed")

    def stage(self) -> str:
        c = self.client
        if c.phase in ("requested", "holding", "landed"):
            return c.phase
        if c.phase == "landing":
            return "4"
        if c.phase == "cleared":
            plan = self.pipeline.flying_plan
            here = self._here()
            pad = self.pad()
            if plan is None or plan.kind != "landing_approach":
                # "3" only for the approach flown to its end (the autopilot's LAND asked for): one given up on the
                # way is not lined up on final, whatever the clearance says
                ended = self.pipeline.plan_ended
                return "3" if ended is not None and ended[1] == "flown" and ended[0].then_mode == "LAND" else "0"
            if pad is None or here is None:
                return "0"
            leg = self.pipeline.plan_leg - pad.approach_leg_offset(plan)  # counted from the entry
            return pad.stage(leg, False, False, here[0], here[1]) or "0"
        return ""

    def status(self) -> dict | None:
        """``daa.landing/1`` while a landing is requested, or withdrawn while still holding (priority −1), or
        landed; else None."""
        own = self.ingest.ownship
        if own is None or (self.client.priority < 0 and self.client.phase not in ("holding", "landed")):
            return None
        return landing_to_wire(LandingStatus(self.client.vehicle_id, self.client.priority, self.stage(),
                                             own.lat_deg, own.lon_deg, own.alt_msl_m, own.vn_mps, own.ve_mps,
                                             own.vd_mps))
