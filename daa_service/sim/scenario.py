"""Scenarios for the fake vehicle: where it starts, its mission, and scripted intruders. TOML in sitl_fixtures/.

Intruders are given either explicitly (start position, course, speed) or as an *encounter* against the
ownship's nominal flight along its first mission leg: the time of closest approach, the intruder's course
relative to ours (180 head-on, 90 crossing from our left, 0 overtaking) and the miss distance. That keeps
scenario files short and makes "a collision course" exact whatever the mission.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..config import ConfigError, build_dataclass  # one loader for all our TOML: same key/unit messages


# The flight model's modes (ArduCopter's names; the PX4 personality maps them to its own)
MODES_ACCEPTED = frozenset({"STABILIZE", "ALT_HOLD", "AUTO", "GUIDED", "LOITER", "RTL", "LAND", "BRAKE", "POSHOLD",
                            "AVOID_ADSB", "SMART_RTL"})


@dataclass(frozen=True, slots=True)
class IntruderSpec:
    icao: int = 0xA00001
    callsign: str = "INTRUDR"
    emitter_type: int = 14  # ADSB_EMITTER_TYPE_UAV
    speed_mps: float = 15.0
    # Encounter form (used when encounter_time_s > 0)
    encounter_time_s: float = 0.0
    relative_course_deg: float = 180.0
    miss_distance_m: float = 0.0
    vertical_offset_m: float = 0.0
    # Explicit form
    start_n_m: float = 0.0
    start_e_m: float = 0.0
    start_alt_rel_m: float = 30.0
    course_deg: float = 0.0
    # Manoeuvres and sensor effects
    climb_mps: float = 0.0
    turn_rate_degps: float = 0.0
    manoeuvre_start_s: float = 0.0
    report_hz: float = 1.0
    position_noise_m: float = 0.0
    velocity_noise_mps: float = 0.0
    dropout_probability: float = 0.0
    latency_s: float = 0.0
    appears_s: float = 0.0


@dataclass(frozen=True, slots=True)
class VehicleSpec:
    home_lat_deg: float = 51.5
    home_lon_deg: float = -0.1
    home_alt_msl_m: float = 50.0
    airborne: bool = True  # start armed and flying at the first waypoint's altitude
    start_mode: str = "AUTO"
    start_alt_rel_m: float = 30.0
    wp_speed_mps: float = 5.0
    # Mission as local offsets from home: [[north_m, east_m, alt_rel_m], ...]
    mission: tuple[tuple[float, float, float], ...] = ((600.0, 0.0, 30.0), (600.0, 300.0, 30.0))
    # Starting in GUIDED: the position target a ground station gave it, [north_m, east_m, alt_rel_m]
    guided_target: tuple[float, float, float] | None = None
    # Streams start at 10 Hz, or stay quiet until SET_MESSAGE_INTERVAL (ArduPilot's companion ports)
    quiet_until_asked: bool = False
    seed: int = 1


@dataclass(frozen=True, slots=True)
class Scenario:
    name: str = "default"
    duration_s: float = 120.0
    vehicle: VehicleSpec = field(default_factory=VehicleSpec)
    intruders: tuple[IntruderSpec, ...] = ()


# Every number's range (low, high, low excluded): a scenario's mistake is named at load, not met as a NaN position
# or a divide by zero inside the fake vehicle. A new field without a range fails its test at once.
_RANGES: dict[str, tuple[float, float, bool]] = {
    "duration_s": (0.0, 86_400.0, True),
    "vehicle.home_lat_deg": (-90.0, 90.0, False), "vehicle.home_lon_deg": (-180.0, 180.0, False),
    "vehicle.home_alt_msl_m": (-500.0, 9_000.0, False), "vehicle.start_alt_rel_m": (-100.0, 10_000.0, False),
    "vehicle.wp_speed_mps": (0.0, 100.0, False), "vehicle.seed": (0, 2**32 - 1, False),
    "intruder.icao": (0, 0xFFFFFF, False), "intruder.emitter_type": (0, 255, False),
    "intruder.speed_mps": (0.0, 350.0, False), "intruder.encounter_time_s": (0.0, 86_400.0, False),
    "intruder.relative_course_deg": (-360.0, 360.0, False), "intruder.miss_distance_m": (-100_000.0, 100_000.0, False),
    "intruder.vertical_offset_m": (-10_000.0, 10_000.0, False),
    "intruder.start_n_m": (-1e6, 1e6, False), "intruder.start_e_m": (-1e6, 1e6, False),
    "intruder.start_alt_rel_m": (-1_000.0, 20_000.0, False), "intruder.course_deg": (-360.0, 360.0, False),
    "intruder.climb_mps": (-100.0, 100.0, False), "intruder.turn_rate_degps": (-30.0, 30.0, False),
    "intruder.manoeuvre_start_s": (0.0, 86_400.0, False), "intruder.report_hz": (0.0, 100.0, True),
    "intruder.position_noise_m": (0.0, 10_000.0, False), "intruder.velocity_noise_mps": (0.0, 100.0, False),
    "intruder.dropout_probability": (0.0, 1.0, False), "intruder.latency_s": (0.0, 60.0, False),
    "intruder.appears_s": (0.0, 86_400.0, False),
}


def _check_ranges(obj: object, prefix: str, where: str, source: str) -> None:
    for f in dataclasses.fields(obj):
        value = getattr(obj, f.name)
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            continue
        low, high, low_excluded = _RANGES[prefix + f.name]
        if not (math.isfinite(value) and (value > low if low_excluded else value >= low) and value <= high):
            bound = f"above {_plain(low)}" if low_excluded else f"from {_plain(low)}"
            raise ConfigError(f"{source}: key '{where}{f.name}': got {value!r}, expected a number {bound} to "
                              f"{_plain(high)}")


def _plain(x: float) -> str:
    return str(int(x)) if float(x).is_integer() and abs(x) < 1e12 else f"{x:g}"


def _check_points(points, key: str, source: str) -> None:
    for wp in points:
        if not all(math.isfinite(x) and abs(x) <= 1e6 for x in wp):
            raise ConfigError(f"{source}: key '{key}': got {list(wp)!r}, expected finite metres within 1000 km")


def load(path: str | Path) -> Scenario:
    p = Path(path)
    try:
        data = tomllib.loads(p.read_text(encoding="utf-8"))
    except (OSError, tomllib.TOMLDecodeError) as exc:
        raise ConfigError(f"{p}: cannot read scenario: {exc}") from None
    intruders = data.pop("intruder", [])
    vehicle = data.pop("vehicle", {})
    if "mission" in vehicle:
        try:
            vehicle["mission"] = [tuple(float(x) for x in wp) for wp in vehicle["mission"]]
            assert all(len(wp) == 3 for wp in vehicle["mission"])
        except (TypeError, ValueError, AssertionError):
            raise ConfigError(f"{p}: key 'vehicle.mission': expected a list of [north_m, east_m, alt_rel_m]") from None
        mission = tuple(vehicle.pop("mission"))
    else:
        mission = VehicleSpec().mission
    target = vehicle.pop("guided_target", None)
    if target is not None:
        try:
            target = tuple(float(x) for x in target)
            assert len(target) == 3
        except (TypeError, ValueError, AssertionError):
            raise ConfigError(f"{p}: key 'vehicle.guided_target': expected [north_m, east_m, alt_rel_m]") from None
    v = build_dataclass(VehicleSpec, vehicle, "vehicle.", str(p))
    v = dataclasses.replace(v, mission=mission, guided_target=target)
    specs = tuple(build_dataclass(IntruderSpec, d, f"intruder[{i}].", str(p)) for i, d in enumerate(intruders))
    top = build_dataclass(Scenario, {k: data[k] for k in data if k in ("name", "duration_s")}, "", str(p))
    unknown = set(data) - {"name", "duration_s"}
    if unknown:
        raise ConfigError(f"{p}: unknown key(s) {sorted(unknown)}")
    _check_ranges(top, "", "", str(p))
    _check_ranges(v, "vehicle.", "vehicle.", str(p))
    for i, spec in enumerate(specs):
        _check_ranges(spec, "intruder.", f"intruder[{i}].", str(p))
    _check_points(mission, "vehicle.mission", str(p))
    _check_points([target] if target is not None else [], "vehicle.guided_target", str(p))
    if v.start_mode not in MODES_ACCEPTED:
        raise ConfigError(f"{p}: key 'vehicle.start_mode': got {v.start_mode!r}, expected one of "
                          f"{', '.join(sorted(MODES_ACCEPTED))}")
    if v.start_mode == "AUTO" and not mission:
        raise ConfigError(f"{p}: key 'vehicle.mission': starting in AUTO needs at least one waypoint")
    return Scenario(top.name, top.duration_s, v, specs)


def nominal_start(v: VehicleSpec) -> tuple[np.ndarray, np.ndarray]:
    """Ownship start position (NED from home) and its nominal velocity along the first mission leg (or toward
    its GUIDED target, when it starts in GUIDED with one)."""
    start = np.array([0.0, 0.0, -v.start_alt_rel_m])
    first = v.guided_target if v.start_mode == "GUIDED" and v.guided_target is not None else \
        (v.mission[0] if v.mission else None)
    if first is None:
        return start, np.zeros(3)
    n, e, alt = first
    leg = np.array([n, e, -alt]) - start
    leg[2] = 0.0
    norm = float(np.linalg.norm(leg))
    return start, (leg / norm * v.wp_speed_mps if norm > 0 else np.zeros(3))


@dataclass(slots=True)
class IntruderState:
    pos: np.ndarray  # NED from home
    course_rad: float
    speed_mps: float
    climb_mps: float = 0.0


def initial_state(spec: IntruderSpec, v: VehicleSpec) -> IntruderState:
    if spec.encounter_time_s <= 0:
        return IntruderState(np.array([spec.start_n_m, spec.start_e_m, -spec.start_alt_rel_m]),
                             math.radians(spec.course_deg), spec.speed_mps)
    start, v_own = nominal_start(v)
    own_course = math.atan2(v_own[1], v_own[0]) if np.any(v_own[:2]) else 0.0
    course = own_course + math.radians(spec.relative_course_deg)
    v_int = spec.speed_mps * np.array([math.cos(course), math.sin(course), 0.0])
    t = spec.encounter_time_s
    meet = start + v_own * t
    rel_v = v_int - v_own
    # Offset the meeting point perpendicular to the relative velocity: that offset is the miss distance.
    perp = np.array([-rel_v[1], rel_v[0], 0.0])
    perp = perp / np.linalg.norm(perp) if np.linalg.norm(perp) > 1e-9 else np.array([0.0, 1.0, 0.0])
    at_cpa = meet + perp * spec.miss_distance_m + np.array([0.0, 0.0, -spec.vertical_offset_m])
    return IntruderState(at_cpa - v_int * t, course, spec.speed_mps)


def step_intruder(s: IntruderState, spec: IntruderSpec, t_s: float, dt: float) -> None:
    """Advance one intruder by ``dt`` at scenario time ``t_s`` (manoeuvres start at manoeuvre_start_s)."""
    manoeuvring = t_s >= spec.manoeuvre_start_s
    if manoeuvring:
        s.course_rad += math.radians(spec.turn_rate_degps) * dt
        s.climb_mps = spec.climb_mps
    s.pos = s.pos + dt * np.array([s.speed_mps * math.cos(s.course_rad), s.speed_mps * math.sin(s.course_rad),
                                   -s.climb_mps])


def velocity(s: IntruderState) -> np.ndarray:
    return np.array([s.speed_mps * math.cos(s.course_rad), s.speed_mps * math.sin(s.course_rad), -s.climb_mps])
