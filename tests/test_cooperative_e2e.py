"""Cooperative avoidance end to end over loopback: two services, two fake vehicles that hear each other as ADS-B,
the intents and the negotiation on a real Zenoh session between the services. A head-on, a crossing from each
side and an overtake, each flown with the seed's sector roles; and a head-on in which one peer's bus is cut
mid-negotiation (both fall back to their own resolution, still well clear)."""

from __future__ import annotations

import asyncio
import functools
import math
import multiprocessing
import os
from concurrent.futures import ProcessPoolExecutor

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
# The five flights are independent (their own ports): two at a time — one while the suite's other worker runs
# another module (xdist), so the real-time flights are not slowed by three processes sharing two cores.
POOL_WORKERS = 1 if os.environ.get("PYTEST_XDIST_WORKER") else 2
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
    # a closes at 9 m/s from 1300 m: the early take-over's question (from 50 s before the corrective volume) comes
    # about 27 s in, when the peers have heard each other (from 950 m it came at the first track, before that)
    "overtake": (((0, 0), 0, 14.0), ((1300, 20), 0, 5.0), "D"),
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


def _fly(name: str) -> dict:
    """One flight in its own process: the pair, each service's roles as flown, the bus cut if asked."""
    (sa, ca, va), (sb, cb, vb), _ = GEOMETRIES[name.removesuffix(" cut")]
    cfg_a, cfg_b = configs()
    log: list = []
    cut: dict = {}

    async def cutter(vehicles, services, clock):
        a, b = services
        while not any(st in (N.PROPOSED, N.ANSWERED) for st in a.pipeline.cooperation.last.states.values()):
            await clock.sleep(0.1)
        cut["t"] = clock.now()
        await asyncio.get_running_loop().run_in_executor(None, b.bus.stop)  # b's Zenoh goes away

    hook = cutter if name.endswith(" cut") else roles_watch(log)
    ra, rb = asyncio.run(fly_fleet([FleetMember(vehicle("a", sa, ca, va), cfg_a, ICAO[0]),
                                    FleetMember(vehicle("b", sb, cb, vb), cfg_b, ICAO[1])], SCALE, 260.0, hook=hook))
    flown = {k: {x[3] for x in log if x[1] == k and x[3] is not None} for k in (0, 1)}
    return {"separation": separation(ra, rb), "flown": flown, "cut": "t" in cut,
            "events": [[(e.kind, e.reason) for e in r.events] for r in (ra, rb)],
            "final": [r.final_mode for r in (ra, rb)], "lateral": [lateral_m(ra), lateral_m(rb)]}


@functools.cache
def flights() -> dict[str, dict]:
    names = [*GEOMETRIES, "head-on cut"]
    # spawned, not forked: the suite's process has Zenoh's runtime threads by now, which a fork does not survive
    with ProcessPoolExecutor(POOL_WORKERS, mp_context=multiprocessing.get_context("spawn")) as pool:
        return dict(zip(names, pool.map(_fly, names)))


def _control(f: dict, k: int, kind: str) -> int:
    return sum(e[0] == kind for e in f["events"][k])


@pytest.mark.timeout(300)
@pytest.mark.parametrize("name", list(GEOMETRIES))
def test_a_pair_resolves_with_the_seeds_sector_roles(name):
    sector = GEOMETRIES[name][2]
    f = flights()[name]
    flown = f["flown"]
    assert f["separation"] >= WELL_CLEAR_M, (name, f)
    assert {x[0] for k in (0, 1) for x in flown[k]} == {sector}, f  # as the computing aircraft (a) sees it
    for k in (0, 1):  # at most once each, and every take-over handed back
        assert _control(f, k, "takeover") == _control(f, k, "handback") <= 1, f["events"][k]
        assert f["final"][k] == "AUTO"
    kinds = {k: {x[1] for x in flown[k]} for k in (0, 1)}
    if sector in "AD":
        offset = [k for k in (0, 1) if S.OFFSET in kinds[k]]
        assert len(offset) == 1, kinds  # one aircraft offsets
        assert _control(f, offset[0], "takeover") == 1
        # the other holds its course: under control (GUIDED, flying `hold`), or — when the offset has cleared
        # the conflict before its own alert came (seen once under CI's load) — still on its mission in AUTO
        assert kinds[1 - offset[0]] <= {S.HOLD}
        assert f["lateral"][1 - offset[0]] < 30.0  # the other held its course: nothing mirrored
        if sector == "D":
            assert offset == [0]  # the rear one (a, faster, behind) computes
    else:
        assert kinds[0] == kinds[1] == {S.SPEED}, kinds
        fast = {k: max(x[2] for x in flown[k]) for k in (0, 1)}
        slow = {k: min(x[2] for x in flown[k]) for k in (0, 1)}
        left_one = 0 if sector == "B" else 1  # the one with the other on its left speeds up
        assert fast[left_one] > 12.0 + 0.5 and slow[1 - left_one] < 12.0 - 0.5, (fast, slow)
        assert max(f["lateral"]) < 30.0  # speed only: both on their lines
        assert _control(f, 0, "takeover") == _control(f, 1, "takeover") == 1


@pytest.mark.timeout(300)
def test_a_peer_cut_off_the_bus_mid_negotiation_both_still_avoid_well_clear():
    f = flights()["head-on cut"]
    assert f["cut"]
    assert f["separation"] >= WELL_CLEAR_M, f
    for k in (0, 1):  # each avoided on its own (two independent avoiders may need a second go)
        assert _control(f, k, "takeover") == _control(f, k, "handback") >= 1, f["events"][k]
        assert not any("cooperative," in reason for _, reason in f["events"][k])  # no plan was flown
        assert f["final"][k] == "AUTO"
