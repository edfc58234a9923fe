"""Cooperative avoidance end to end over loopback: two services, two fake vehicles that hear each other as ADS-B,
the intents and the negotiation on a real Zenoh session between the services. A head-on, a crossing from each
side and an overtake, each flown with the seed's sector roles; and a head-on in which one peer's bus is cut
mid-negotiation (both fall back to their own resolution, still well clear)."""

from __future__ import annotations

import asyncio
import math

import numpy as np
import pytest

from daa_service import config as config_mod
from daa_service import geo
from daa_service.cooperative import negotiation as N
from daa_service.cooperative import sectors as S
from daa_service.sim.encounter import FleetMember, fly_fleet
from daa_service.sim.scenario import Scenario, VehicleSpec
from test_status import free_port

HOME = geo.Anchor(51.5, -0.1, 50.0)
ALT = 60.0
ICAO = (0xC0FFE1, 0xC0FFE2)
SCALE = 8.0
WELL_CLEAR_M = 2000 * 0.3048


def vehicle(name: str, start_ne: tuple[float, float], course_deg: float, speed: float) -> Scenario:
    lat, lon, _ = geo.from_ned(HOME, start_ne[0], start_ne[1], 0.0)
    c = math.radians(course_deg)
    goal = (6000.0 * math.cos(c), 6000.0 * math.sin(c), ALT)
    return Scenario(name, 260.0, VehicleSpec(float(lat), float(lon), HOME.alt_m, True, "AUTO", ALT, speed,
                                             (goal,), seed=3))


def configs() -> tuple[config_mod.Config, config_mod.Config]:
    pa, pb = free_port(), free_port()
    base = config_mod.replace(config_mod.Config(), resolution={"max_speed_mps": 20.0}, status={"bands_hz": 0.0})
    a = config_mod.replace(base, service={"vehicle_id": "uav1"}, ingest={"own_icao": ICAO[0]},
                           status={"listen": [f"tcp/127.0.0.1:{pa}"]})
    b = config_mod.replace(base, service={"vehicle_id": "uav2"}, ingest={"own_icao": ICAO[1]},
                           status={"listen": [f"tcp/127.0.0.1:{pb}"], "connect": [f"tcp/127.0.0.1:{pa}"]})
    return a, b


GEOMETRIES = {  # (a's start, course, speed), (b's ...): a flies north; they meet about 120 s in
    "head-on": (((0, 0), 0, 12.0), ((2900, 30), 180, 12.0), "A"),
    # b comes from a's left, 20 s behind a at the crossing point: a (the other on its left) speeds up, b slows
    "crossing-left": (((0, 0), 0, 12.0), ((1500, -1740), 90, 12.0), "B"),
    # from a's right, 20 s ahead of a: b (a on its left) speeds up, a slows
    "crossing-right": (((0, 0), 0, 12.0), ((1500, 1260), 270, 12.0), "C"),
    "overtake": (((0, 0), 0, 14.0), ((950, 20), 0, 5.0), "D"),
}


def roles_watch(log: list):
    """A hook recording, every second, each service's negotiation states and the cooperative role it flies."""
    async def hook(vehicles, services, clock):
        while True:
            for k, s in enumerate(services):
                used = s.pipeline.decider.advice_used if s.commander.in_control else None
                log.append((clock.now(), k, dict(s.pipeline.cooperation.last.states),
                            None if used is None else (used.plan.sector, used.role.kind, used.role.speed_mps)))
            await clock.sleep(1.0)
    return hook


def lateral_m(result) -> float:
    """Largest distance from the straight mission line (through the start, along the first course)."""
    p = np.array([r.pos[:2] for r in result.trace])
    v = p[min(20, len(p) - 1)] - p[0]
    u = v / max(np.linalg.norm(v), 1e-9)
    rel = p - p[0]
    return float(np.max(np.abs(rel[:, 0] * u[1] - rel[:, 1] * u[0])))


def separation(ra, rb) -> float:
    """Least horizontal distance over the flight, from vehicle a's own trace of b (same clock)."""
    return float(min(np.hypot(*(r.intruders[0][:2] - r.pos[:2])) for r in ra.trace if r.intruders))


@pytest.mark.parametrize("name", list(GEOMETRIES))
def test_a_pair_resolves_with_the_seeds_sector_roles(name):
    (sa, ca, va), (sb, cb, vb), sector = GEOMETRIES[name]
    cfg_a, cfg_b = configs()
    log: list = []
    ra, rb = asyncio.run(fly_fleet([FleetMember(vehicle("a", sa, ca, va), cfg_a, ICAO[0]),
                                    FleetMember(vehicle("b", sb, cb, vb), cfg_b, ICAO[1])], SCALE, 260.0,
                                   hook=roles_watch(log)))
    flown = {k: {x[3] for x in log if x[1] == k and x[3] is not None} for k in (0, 1)}
    assert separation(ra, rb) >= WELL_CLEAR_M, (name, flown)
    sectors = {f[0] for k in (0, 1) for f in flown[k]}
    assert sectors == {sector}, (name, flown)  # the computing aircraft's (the lower address, a's) view
    for r in (ra, rb):
        takeovers = [e for e in r.events if e.kind == "takeover"]
        handbacks = [e for e in r.events if e.kind == "handback"]
        assert len(takeovers) == len(handbacks) <= 1, (name, [(e.kind, e.reason) for e in r.events])
        assert r.final_mode == "AUTO"
    kinds = {k: {f[1] for f in flown[k]} for k in (0, 1)}
    if sector in "AD":
        offset = [k for k in (0, 1) if S.OFFSET in kinds[k]]
        assert len(offset) == 1, kinds  # one aircraft offsets
        holder = (ra, rb)[1 - offset[0]]
        assert kinds[1 - offset[0]] <= {S.HOLD}
        assert lateral_m(holder) < 30.0  # the other held its course: nothing mirrored
        if sector == "D":
            assert offset == [0]  # the rear one (a, faster, behind) computes
    else:
        assert kinds[0] == kinds[1] == {S.SPEED}, kinds
        fast = {k: max(f[2] for f in flown[k]) for k in (0, 1)}
        slow = {k: min(f[2] for f in flown[k]) for k in (0, 1)}
        left_one = 0 if sector == "B" else 1  # the one with the other on its left speeds up
        assert fast[left_one] > 12.0 + 0.5 and slow[1 - left_one] < 12.0 - 0.5, (fast, slow)
        assert lateral_m(ra) < 30.0 and lateral_m(rb) < 30.0  # speed only: both on their lines
        assert sum(len([e for e in r.events if e.kind == "takeover"]) for r in (ra, rb)) == 2


def test_a_peer_cut_off_the_bus_mid_negotiation_both_still_avoid_well_clear():
    (sa, ca, va), (sb, cb, vb), _ = GEOMETRIES["head-on"]
    cfg_a, cfg_b = configs()
    cut = {}

    async def hook(vehicles, services, clock):
        a, b = services
        while not any(st in (N.PROPOSED, N.ANSWERED) for st in a.pipeline.cooperation.last.states.values()):
            await clock.sleep(0.1)
        cut["t"] = clock.now()
        await asyncio.get_running_loop().run_in_executor(None, b.bus.stop)  # b's Zenoh goes away

    ra, rb = asyncio.run(fly_fleet([FleetMember(vehicle("a", sa, ca, va), cfg_a, ICAO[0]),
                                    FleetMember(vehicle("b", sb, cb, vb), cfg_b, ICAO[1])], SCALE, 260.0,
                                   hook=hook))
    assert "t" in cut
    assert separation(ra, rb) >= WELL_CLEAR_M
    for r in (ra, rb):
        kinds = [e.kind for e in r.events]
        assert kinds.count("takeover") == 1 and kinds.count("handback") == 1, kinds
        assert r.final_mode == "AUTO"
