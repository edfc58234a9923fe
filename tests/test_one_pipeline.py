"""One decision tick: the asyncio service (fake vehicle, loopback TCP, scaled time) and the fast-time closed loop
step the same ``Pipeline``, so the same encounter flown both ways gives the same take-over, the same escape and
the same hand-back. And the batched backend of fast time answers exactly what each piece of work's own ``run``
would."""

import dataclasses
import math
from collections.abc import Sequence

import numpy as np
import pytest

from daa_service import config as config_mod
from daa_service.clock import run_virtual
from daa_service import geo
from daa_service.config import Config
from daa_service.detection.alerting import AlertFilterBank
from daa_service.detection.detector import make_detector
from daa_service.evaluation.batch import run_ticks
from daa_service.evaluation.closed_loop import LoopSpec, adsb_reports, fly_equipped
from daa_service.evaluation.encounters import Aircraft, Encounter, generate
from daa_service.model import OwnshipState, VehicleStatus
from daa_service.pipeline import Autopilot, Pipeline
from daa_service.sim import scenario as sc
from daa_service.sim.encounter import fly
from daa_service.sim.trajectories import SensorSpec

from conftest import FIXTURES

# The scripted scenarios are scaled to the 150 m / 40 m cylinder baseline, level flight (the status bus has its
# own tests).
CFG = config_mod.replace(Config(), status={"enabled": False}, detection={"alerter": "cylinder"},
                         resolution={"law": "perpendicular", "vertical": "off"})
EXACT_SENSOR = SensorSpec(rate_hz=2.0, pos_sigma_m=0.0, alt_sigma_m=0.0, vel_sigma_mps=0.0, vs_sigma_mps=0.0,
                          dropout=0.0, latency_s=0.0)  # the fake vehicle's scripted intruder: 2 Hz, exact


def _encounter_from(trace, vehicle: sc.VehicleSpec, emitter_type: int, cruise_mps: float) -> Encounter:
    """The fake vehicle's unequipped flight as a closed-loop encounter, from when it is up to its cruise speed
    (the closed loop's AUTO follows the mission path at its nominal speed: it cannot start from rest) to the
    mission's first waypoint (the closed loop's waypoint is its path's end: both resume toward the same one)."""
    start = next(k for k, r in enumerate(trace) if np.linalg.norm(r.vel) > 0.98 * cruise_mps)
    trace = trace[start:]
    t = np.array([r.t_s for r in trace])
    own = np.array([r.pos for r in trace])
    own_v = np.array([r.vel for r in trace])
    wp = np.array([vehicle.mission[0][0], vehicle.mission[0][1], -vehicle.mission[0][2]])
    t = np.append(t, t[-1] + np.linalg.norm(wp - own[-1]) / cruise_mps)
    own, own_v = np.vstack([own, wp]), np.vstack([own_v, own_v[-1]])
    other = np.array([r.intruders[0] for r in trace])
    v, p0 = np.polyfit(t[:-1], other, 1)  # the scripted intruder flies straight and level: its exact velocity
    return Encounter("fake-vehicle head-on", Aircraft("ownship", t, own, own_v),
                     (Aircraft("intruder", t, p0 + np.outer(t, v), np.tile(v, (len(t), 1)), emitter_type),),
                     geo.Anchor(vehicle.home_lat_deg, vehicle.home_lon_deg, vehicle.home_alt_msl_m))


@pytest.mark.e2e
def test_the_service_and_the_closed_loop_take_over_escape_and_hand_back_alike():
    s = sc.load(FIXTURES / "scenarios" / "headon.toml")
    # Meeting at 60 s: the take-over (about 22 s) comes long after the vehicle is up to speed (about 4 s).
    s = dataclasses.replace(s, duration_s=90.0, intruders=(dataclasses.replace(s.intruders[0], encounter_time_s=60.0),))
    unequipped = run_virtual(fly(s, None, virtual=True))  # simulated time over the real sockets
    boot = {}

    async def note_boot(vehicle, service, clock):
        boot["t0"] = vehicle.t0

    served = run_virtual(fly(s, CFG, virtual=True, hook=note_boot))
    enc = _encounter_from(unequipped.trace, s.vehicle, s.intruders[0].emitter_type, s.vehicle.wp_speed_mps)
    spec = LoopSpec(tick_hz=CFG.service.tick_hz, dynamics_dt_s=0.1, mode_delay_s=0.0, sensor=EXACT_SENSOR)
    flown = fly_equipped(enc, CFG, spec, np.random.default_rng(0))

    def times(events, kind, t0=0.0):
        return [e.t_s - t0 for e in events if e.kind == kind]

    svc_take, loop_take = times(served.events, "takeover", boot["t0"]), times(flown.events, "takeover")
    svc_back, loop_back = times(served.events, "handback", boot["t0"]), times(flown.events, "handback")
    assert len(svc_take) == len(loop_take) == 1 and len(svc_back) == len(loop_back) == 1
    # Same tick within the service's timing: its tick and the vehicle's streams run at their own phases, and
    # ownship/ADS-B reach it through the link a few tens of milliseconds late.
    assert abs(svc_take[0] - loop_take[0]) <= 0.25, (svc_take, loop_take)
    assert abs(svc_back[0] - loop_back[0]) <= 1.0, (svc_back, loop_back)
    for events in (served.events, flown.events):  # the same detector's verdict
        assert "predicted inside the 150 m / 40 m cylinder" in next(e.reason for e in events if e.kind == "takeover")
    # The same escape: the vehicle's velocity through the avoidance (same law, same setpoints, same dynamics).
    t_svc = np.array([r.t_s for r in served.trace])
    v_svc = np.array([r.vel for r in served.trace])
    window = (flown.t_s > loop_take[0] + 1.0) & (flown.t_s < loop_back[0] - 0.5)
    assert window.sum() > 30
    v_at = np.column_stack([np.interp(flown.t_s[window], t_svc, v_svc[:, k]) for k in range(3)])
    err = np.linalg.norm(v_at - flown.vel_mps[window], axis=1)
    assert np.sqrt(np.mean(err ** 2)) < 0.3 and np.linalg.norm(flown.vel_mps[window][:, :2] - enc.ownship.at(
        flown.t_s[window])[1][:, :2], axis=1).max() > 3.0  # it really turned away, both ways alike


def same(a, b) -> bool:
    """Equal, floats to 1e-9 relative: a batch of vehicles and one vehicle alone go through BLAS kernels of
    different sizes, which may round the last bit differently on some CPUs; every discrete field is exact."""
    if isinstance(a, float) and isinstance(b, float):
        return a == b or math.isclose(a, b, rel_tol=1e-9, abs_tol=1e-9)
    if dataclasses.is_dataclass(a) and not isinstance(a, type):
        return type(a) is type(b) and all(same(getattr(a, f.name), getattr(b, f.name))
                                          for f in dataclasses.fields(a))
    if isinstance(a, (list, tuple)) or isinstance(a, Sequence) and not isinstance(a, str):
        return len(a) == len(b) and all(same(x, y) for x, y in zip(a, b))
    if isinstance(a, np.ndarray):
        return a.shape == b.shape and np.allclose(a, b, rtol=1e-9, atol=1e-9)
    return a == b


@pytest.mark.parametrize("alerter", ["sUAS", "cylinder"])
def test_the_batched_backend_answers_what_each_pipeline_would_alone(alerter):
    """The same pipelines stepped one by one (``Pipeline.step``) and together (``run_ticks``): the same decisions
    and commands, tick by tick, through take-overs, avoidance and hand-backs."""
    cfg = config_mod.replace(CFG, detection={"alerter": alerter}, resolution={"required_miss_m": 700.0})
    encs = generate(4, 7)
    alone = [Pipeline(cfg) for _ in encs]
    bank = AlertFilterBank(make_detector(cfg.detection).cfg, sample_s=cfg.detection.alert_sample_s) \
        if alerter != "cylinder" else None
    together = [Pipeline(cfg, detector=make_detector(cfg.detection, bank.scope(i) if bank else None))
                for i in range(len(encs))]  # the alert filters in one shared bank, as in fast time
    reports = [adsb_reports(e, SensorSpec(), np.random.default_rng(i)) for i, e in enumerate(encs)]
    nxt = [0] * len(encs)
    engaged = 0
    for k in range(int(min(e.t1_s - e.t0_s for e in encs) * 2)):
        inputs = []
        for i, e in enumerate(encs):
            t = e.t0_s + 0.5 * k
            batch = []
            while nxt[i] < len(reports[i]) and reports[i][nxt[i]][0] <= t:
                batch.append(reports[i][nxt[i]][1])
                nxt[i] += 1
            p, v = e.ownship.at(t)
            lat, lon, alt = geo.from_ned(e.origin, p[0], p[1], p[2])
            mode = "GUIDED" if alone[i].commander.in_control else "AUTO"
            inputs.append((t, batch, OwnshipState(t, float(lat), float(lon), float(alt), -p[2], *v.tolist(), None),
                           Autopilot(VehicleStatus(t, 1, mode, 0, True, 3, 2))))
        one = [p.step(*x) for p, x in zip(alone, inputs)]
        many = run_ticks([p.tick(*x) for p, x in zip(together, inputs)])
        for a, b in zip(one, many):
            assert same(a.commands, b.commands)
            assert (a.decision is None) == (b.decision is None)
            if a.decision is not None:
                assert same(a.decision, b.decision), (a.decision, b.decision)
            engaged += a.decision is not None and a.decision.avoiding
    assert engaged > 0  # the comparison went through avoidance, not only "clear"
