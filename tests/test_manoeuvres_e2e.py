"""Planned manoeuvres flown end to end: the service against the fake ArduCopter over loopback TCP, on simulated
time — GUIDED taken from AUTO, the plan's legs flown as setpoints, handed back to AUTO at its end, the mission
resumed; and detect-and-avoid overriding a plan when traffic comes."""

import math

import numpy as np
import pytest

from daa_service import config as config_mod
from daa_service.clock import run_virtual
from daa_service.config import Config
from daa_service.manoeuvres import Route
from daa_service.manoeuvres import approach, level_off, path_stretch, speed, trombone, vector_turn
from daa_service.sim import scenario as sc
from daa_service.sim.encounter import fly

pytestmark = pytest.mark.e2e
CFG = config_mod.replace(Config(), status={"enabled": False})
ALT = 30.0
MISSION = ((3000.0, 0.0, ALT), (3000.0, 600.0, ALT), (0.0, 600.0, ALT))


def _scenario(mission=MISSION, start_alt=ALT, duration=400.0):
    v = sc.VehicleSpec(wp_speed_mps=10.0, mission=mission, start_alt_rel_m=start_alt)
    return sc.Scenario("manoeuvre", duration, v, ())


def _here(service):
    lp = service.ingest.local
    return (lp.x_m, lp.y_m, -lp.z_m)


PLANS = {
    "symmetric_path_stretch": lambda here: path_stretch.symmetric_for_delay(here, (1500.0, 0.0, ALT), 0, 10.0, 20.0),
    "elliptic_path_stretch": lambda here: path_stretch.elliptic(here, 0.0, (1500.0, 0.0, ALT), 0, 10.0, 20.0,
                                                                math.radians(-35)),
    "speed_reduction": lambda here: speed.speed_reduction(
        here, Route(((800.0, 0.0, ALT),), 10.0), 0, 0, 30.0, 5.0),
    "vector_turn": lambda here: vector_turn.vector_turn(
        here, 0.0, 10.0, (here[0] + 3000.0, 0.0, ALT), (-20.0, 0.0, 0.0), 609.6, math.radians(15),
        (2400.0, 0.0, ALT), 0),
    "trombone": lambda here: trombone.trombone(
        here, Route(((600.0, 0.0, ALT), (600.0, 300.0, ALT), (0.0, 300.0, ALT)), 10.0), 0, 30.0),
    "delayed_turn_back": lambda here: trombone.delayed_turn_back(
        here, Route(((600.0, 0.0, ALT), (300.0, 150.0, ALT)), 10.0), 0, 200.0),
    "fanning": lambda here: approach.fanning(here, (2500.0, 600.0, ALT), 1, 0.0, 300.0, 10.0, 15.0),
    "temporary_level_off": lambda here: level_off.temporary_level_off(
        here, (1500.0, 0.0, 60.0), 0, 10.0, 60.0, 120.0, 30.0),
}


def _fly(kind: str):
    made = {}
    climbing = kind == "temporary_level_off"  # from 15 m up to a mission at 60 m
    mission = tuple((n, e, 60.0) for n, e, _ in MISSION) if climbing else MISSION
    t_plan = 2.0 if climbing else 10.0

    async def hook(vehicle, service, clock):
        while service.ingest.local is None or service.ingest.status is None or clock.now() < t_plan:
            await clock.sleep(0.5)
        plan = PLANS[kind](_here(service))
        made["plan"], made["start"] = plan, _here(service)
        service.fly_plan(plan)

    s = _scenario(mission, 15.0 if climbing else ALT)
    res = run_virtual(fly(s, CFG, virtual=True, hook=hook, settle_s=20.0))
    return res, made["plan"], made["start"]


@pytest.mark.parametrize("kind", list(PLANS))
def test_a_planned_manoeuvre_is_flown_and_handed_back(kind):
    res, plan, start = _fly(kind)
    kinds = [e.kind for e in res.events]
    assert kinds.count("takeover") == 1 and kinds.count("handback_confirmed") == 1, kinds
    assert res.final_mode == "AUTO"
    pos = np.array([r.pos for r in res.trace])  # NED from home
    # every leg's end was flown through (the follower's 10 m acceptance, a few metres of the vehicle's lag)
    for leg in plan.legs:
        d = np.hypot(pos[:, 0] - leg.to_m[0], pos[:, 1] - leg.to_m[1])
        assert d.min() < 25.0, (kind, leg, d.min())
    t_back = res.event_times("handback_confirmed")[0]
    after = np.array([r.pos for r in res.trace if r.t_s > t_back + 5.0])
    wp = np.array(MISSION[0][:2])  # AUTO resumed: closing on its waypoint (or past it)
    assert np.hypot(*(wp - after[-1, :2])) < np.hypot(*(wp - after[0, :2])) or res.wp_index >= 1
    if kind == "temporary_level_off":  # held at the level, then climbed on
        level = plan.legs[0].to_m[2]
        assert level < 50.0 and -pos[:, 2].min() > 57.0  # below the conflict, then on up to the mission's 60 m
        t_take = res.event_times("takeover")[0]
        mid = [-r.pos[2] for r in res.trace if t_take + 20.0 < r.t_s < t_take + 28.0]
        assert mid and max(abs(h - level) for h in mid) < 3.0


def test_detect_and_avoid_overrides_a_plan_when_traffic_comes():
    """A plan being flown, an intruder head-on: the avoidance's own advisory is flown, then the plan resumes;
    one take-over and one hand-back in all."""
    s = sc.load(__import__("conftest").FIXTURES / "scenarios" / "headon.toml")
    laws = []

    async def hook(vehicle, service, clock):
        while service.ingest.local is None or service.ingest.status is None or clock.now() < 2.0:
            await clock.sleep(0.5)
        here = _here(service)
        wp = s.vehicle.mission[0]
        service.fly_plan(speed.speed_reduction(here, Route((wp,), s.vehicle.wp_speed_mps), 0, 0, 5.0,
                                               0.9 * s.vehicle.wp_speed_mps))
        while True:
            d = service.pipeline.last.decision if service.pipeline.last else None
            if d is not None and d.advisory is not None and (not laws or laws[-1] != d.advisory.law):
                laws.append(d.advisory.law)
            await clock.sleep(0.5)

    cfg = config_mod.replace(CFG, detection={"alerter": "cylinder"}, resolution={"law": "perpendicular",
                                                                                   "vertical": "off"})
    res = run_virtual(fly(s, cfg, virtual=True, hook=hook, duration_s=s.duration_s))
    assert laws[0] == "manoeuvre:speed_reduction" and "perpendicular" in laws, laws
    kinds = [e.kind for e in res.events]
    assert kinds.count("takeover") == 1, kinds
    assert not res.separation(cfg.detection.horizontal_protection_m, cfg.detection.vertical_protection_m).lost
