"""Configuration: TOML files loaded into frozen dataclasses of plain data.

Units live in key names (``lookahead_s``, ``max_speed_mps``). The dataclass defaults are the embedded default
configuration; ``configs/default.toml`` spells the same values out for people to copy and edit. A bad file stops
start-up with a :class:`ConfigError` that names the key, the value and the expected type and unit. This module
checks types and ranges; the keys that name a registry's entry (laws, alerters, connection strings) are checked
by their registries — ``settings.load`` runs both, and imports nothing of this package but what it checks.
"""

from __future__ import annotations

import dataclasses
import math
import os
import tomllib
import types
import typing
from dataclasses import dataclass, field
from pathlib import Path

from .config_base import CONFIG_ENV, ConfigError  # noqa: F401  (re-exported: both are this module's API)

_UNITS = {
    "_m": "metres",
    "_s": "seconds",
    "_ms": "milliseconds",
    "_hz": "hertz",
    "_mps": "metres per second",
    "_mps2": "metres per second squared",
    "_mps3": "metres per second cubed",
    "_deg": "degrees",
    "_degps": "degrees per second",
    "_ft": "feet",
}


def unit_of(key: str) -> str | None:
    for suffix in sorted(_UNITS, key=len, reverse=True):
        if key.endswith(suffix):
            return _UNITS[suffix]
    return None


@dataclass(frozen=True, slots=True)
class ServiceConfig:
    vehicle_id: str = "uav1"
    tick_hz: float = 10.0  # the pipeline's tick; GUIDED setpoints go out with it
    log_level: str = "INFO"
    health_period_s: float = 10.0
    # Fast-time factor for tests and demos: 1.0 is real time. Every process in a run must use the same factor.
    time_scale: float = 1.0
    # Where the control record lives while we hold the vehicle (a restart hands it back to the recorded mode);
    # empty: systemd's $STATE_DIRECTORY, else nothing is persisted
    state_dir: str = ""


@dataclass(frozen=True, slots=True)
class AutopilotModes:
    """The modes the commander names, in one autopilot's vocabulary (``link.mav`` maps them to custom modes)."""

    control: str  # the mode our setpoints fly in
    mission: str  # the mission mode: its waypoint is what a hand-back resumes
    hold: str  # where a hand-back goes when the origin mode is unknown
    takeover_default: tuple[str, ...]  # ``commander.takeover_from_modes`` when the config does not name them
    setpoints_before_control: bool  # PX4: OFFBOARD is refused unless setpoints already stream


AUTOPILOT_MODES: dict[str, AutopilotModes] = {
    "ardupilot": AutopilotModes("GUIDED", "AUTO", "LOITER", ("AUTO", "GUIDED", "LOITER"), False),
    "px4": AutopilotModes("OFFBOARD", "AUTO.MISSION", "AUTO.LOITER", ("AUTO.MISSION", "AUTO.LOITER"), True),
}


@dataclass(frozen=True, slots=True)
class LinksConfig:
    # MAVProxy-style connection strings. The default talks to `daa-service fake-vehicle` on loopback, which
    # listens where ArduPilot SITL's SERIAL0 does.
    autopilot: str = "tcp:127.0.0.1:5760"
    # "ardupilot" (pymavlink; GUIDED) or "px4" (MAVSDK; OFFBOARD, autopilot e.g. "udpin:127.0.0.1:14540")
    autopilot_kind: str = "ardupilot"
    adsb: str = ""  # separate ADS-B receiver; empty: traffic arrives on the autopilot link
    gcs: str = ""  # optional ground-station forward (COLLISION messages, copies of our traffic)
    reconnect_initial_s: float = 0.5
    reconnect_max_s: float = 10.0


@dataclass(frozen=True, slots=True)
class MavlinkConfig:
    system_id: int = 1
    component_id: int = 191  # MAV_COMP_ID_ONBOARD_COMPUTER
    target_system: int = 1
    target_component: int = 1
    heartbeat_hz: float = 1.0
    # Streams asked for with SET_MESSAGE_INTERVAL: ArduPilot streams nothing on a companion port by default.
    position_rate_hz: float = 10.0
    attitude_rate_hz: float = 10.0
    target_rate_hz: float = 2.0  # POSITION_TARGET_LOCAL_NED: a GUIDED flight's target, resumed on hand-back
    adsb_rate_hz: float = 2.0
    request_streams_every_s: float = 15.0
    # MAVLink 2 signing on the autopilot link: a 32-byte key (raw or 64 hex digits) in a file only we can read;
    # then everything we send is signed and the autopilot's frames must be signed with it. Empty: no signing
    signing_key_file: str = ""


@dataclass(frozen=True, slots=True)
class IngestConfig:
    own_icao: int = 0  # 0: we carry no transponder; reports with this address are our own reflection
    # Who may send ADSB_VEHICLE: "system:component" or "system:*". Empty: the autopilot's system, and anyone
    # on the adsb link (a receiver of its own)
    adsb_sources: tuple[str, ...] = ()
    max_traffic_range_m: float = 50_000.0
    max_report_age_s: float = 5.0
    max_horizontal_speed_mps: float = 350.0
    max_vertical_speed_mps: float = 50.0
    min_alt_msl_m: float = -500.0
    max_alt_msl_m: float = 20_000.0
    traffic_timeout_s: float = 10.0


@dataclass(frozen=True, slots=True)
class TrackingConfig:
    enabled: bool = True  # false: dead-reckon the latest report of each intruder instead
    accel_density_m2ps3: float = 0.1  # horizontal white-noise acceleration spectral density (bench-consistent)
    vertical_accel_density_m2ps3: float = 0.03
    # ADSB_VEHICLE carries no accuracy fields: noise per source is configuration.
    adsb_pos_sigma_m: float = 15.0
    adsb_alt_sigma_m: float = 10.0
    adsb_vel_sigma_mps: float = 1.5
    adsb_vs_sigma_mps: float = 1.0
    mavlink_pos_sigma_m: float = 3.0
    mavlink_alt_sigma_m: float = 3.0
    mavlink_vel_sigma_mps: float = 0.5
    mavlink_vs_sigma_mps: float = 0.5
    unknown_speed_sigma_mps: float = 60.0  # initial velocity uncertainty when a report has none
    turn_rate_degps: float = 3.0  # the IMM's coordinated-turn models
    # ADS-B emitter types tracked with the IMM (no category given, light, small, highly manoeuvrable, rotorcraft,
    # glider, ultralight, UAV); others with constant velocity. An aircraft that does not say what it is may be one
    # that turns: many light aircraft's transponders send no category, and a .daa file carries none.
    imm_emitter_types: tuple[int, ...] = (0, 1, 2, 6, 7, 9, 12, 14)
    confirm_reports: int = 2
    coast_after_s: float = 3.0
    delete_after_s: float = 10.0
    gate_probability: float = 0.9999
    reinit_after_outliers: int = 3
    max_tracks: int = 1000
    # New tracks started per tracker step at most (nearest reports first; the others are counted and wait for
    # their next report): a flood of new addresses cannot stall the tick
    max_initiations_per_step: int = 20
    reanchor_distance_m: float = 20_000.0


@dataclass(frozen=True, slots=True)
class DetectionConfig:
    # "cylinder" (straight-line CPA into the protection cylinder below), an alerting preset ("sUAS",
    # "DO_365A", "DO_365B") or the path of a DAIDALUS .conf file.
    alerter: str = "sUAS"
    avoid_at_level: int = 0  # alert level that starts avoidance; 0: the alerter's corrective level
    lookahead_s: float = 30.0
    horizontal_protection_m: float = 150.0
    vertical_protection_m: float = 40.0
    # Alerters: DAIDALUS's WCV_TAUMOD_SUM geometry with each track's position/velocity covariance as the errors
    # (DO-365 sensor uncertainty mitigation, the alerter's z-scores; detection/wcv_sum.py)
    sensor_uncertainty: bool = True
    # Traffic screen: while not avoiding, a tick whose every track's straight-line horizontal closest approach
    # within the lookahead stays this far beyond the detector's reach is not assessed (nothing could alert; the
    # margin covers tracking error, sensor-uncertainty growth and the ownship's own manoeuvres)
    screen_margin_m: float = 300.0
    # The alert filters (the alerter's M-of-N and persistence, which count samples) sample a track at most this
    # often, whatever the tick's rate: fed every 10 Hz tick, DAIDALUS's 2 of 4 spanned 0.4 s, not the 2 s it
    # spans at the evaluation's 2 Hz decision tick, and the service alerted more (docs/EVALUATION.md)
    alert_sample_s: float = 0.5


@dataclass(frozen=True, slots=True)
class ResolutionConfig:
    law: str = "dg"  # seed 000's evasion, flown through the bands arbiter (docs/EVALUATION.md: why this one)
    avoid_speed_mps: float = 10.0  # ArduPilot flies its perpendicular escape at WPNAV_SPEED
    # The vertical part of every law's escape: "escape" climb away from an intruder below (descend from one
    # above) at the climb/descent limit; "mdp" seed 002's MDP (resolution/mdp/); "off" level.
    vertical: str = "escape"
    mdp_table: str = ""  # the MDP's Q table (.npz from `daa-service mdp build`); empty: the one that ships
    mdp_fusion: str = "sum"  # several threats: "sum" their Q, or "worst" (the lowest Q per action)
    climb_speed_mps: float = 2.5
    descent_speed_mps: float = 1.5
    min_alt_rel_m: float = 10.0
    max_alt_rel_m: float = 120.0
    # De-escalate only after the conflict has stayed clear this long (asymmetric hysteresis).
    clear_hold_s: float = 3.0
    required_miss_m: float = 0.0  # 0: aim at the volume plus margins (resolution/aim.py); more raises the aim
    aim_z_score: float = 2.0  # the aim's margin: this many σ of the threat track's position at closest approach
    response_time_s: float = 0.57  # GUIDED response: the fitted model's dead time + velocity time constant
    dg_gain_per_s: float = 1.0  # K of the DG Lyapunov heading law
    dg_course: str = "arc"  # "arc": the AC constant-curvature evasion (seed 000 §4–5); "straight": the CAD course
    max_bank_deg: float = 35.0  # coordinated-turn limit: κmax = g·tan φmax / V²
    cone_gain_per_s: float = 1.5  # k of the collision-cone NDI and ADRC laws
    max_speed_mps: float = 10.0  # vehicle limit for avoidance setpoints (ArduCopter WPNAV_SPEED)
    # "bands": fly the law's request when it keeps every intruder out of the volume, else the nearest velocity
    # that does (detection/velocity_bands.py), else the least penetrating; "candidates": the law's request, or
    # with a vertical escape, whichever leaves the other intruders the least conflict.
    arbiter: str = "bands"
    # Which conflict-free velocity the bands arbiter prefers when the law's is not free: "law" the nearest to the
    # law's; "seed002" seed 002's rule — within 1 mi and 500 ft of the threat climb or descend on course, closer
    # (¾ mi and 400 ft) turn — then the nearest to the law's; "vertical" a climb or descent on course whenever
    # one keeps clear with room, before the law's velocity (docs/EVALUATION.md measures the three).
    preference: str = "route"
    # Take over before the corrective alert: when waiting for it would leave nothing free with room, or when a
    # turning intruder flown on along its turn meets the volume within its alerting time (the hand-back waits
    # for such a turn either way).
    early_takeover: bool = True
    max_accel_mps2: float = 2.4  # the vehicle's horizontal acceleration (the fitted GUIDED model's 2.39)
    vertical_accel_mps2: float = 1.0  # and vertical (fitted 1.06)


@dataclass(frozen=True, slots=True)
class CommanderConfig:
    ownship_max_age_s: float = 1.0
    # No autopilot heartbeat for this long: its mode is unknown — no take-over, and no mode change is judged
    # until a heartbeat newer than our last request arrives (a link cut is not the pilot's override)
    heartbeat_timeout_s: float = 3.0
    mode_confirm_timeout_s: float = 2.0
    mode_retries: int = 3
    # ArduPilot's; with links.autopilot_kind = "px4" and the key not given: ("AUTO.MISSION", "AUTO.LOITER")
    takeover_from_modes: tuple[str, ...] = ("AUTO", "GUIDED", "LOITER")
    stay_out_until_rearmed: bool = True
    collision_report_hz: float = 1.0


@dataclass(frozen=True, slots=True)
class CooperativeConfig:
    """Cooperative avoidance with equipped peers (seed 002's sector manoeuvres, docs/COOPERATIVE.md); needs
    ``ingest.own_icao`` (our address is how peers match our intent to their track of us)."""

    enabled: bool = True
    intent_timeout_s: float = 2.0  # a peer not heard for this long is not equipped
    answer_timeout_s: float = 1.5  # each step of the negotiation waits this long for the peer
    max_disagreement_m: float = 500.0  # a peer's intent this far from where we track it is ignored
    last_resort_s: float = 10.0  # a committed pair, as both fly now, this close to 0.9× its separation: our own
    min_speed_mps: float = 1.0  # the slowest a speed manoeuvre flies us
    offset_gain_per_s: float = 0.05  # an offset eases onto its line over the last 1/gain metres


@dataclass(frozen=True, slots=True)
class AtcConfig:
    """The fleet's traffic agent (seed 002's ATC, docs/ATC.md): this vehicle's side — its landing requests, the
    clearances it takes — and the pad it lands at. Off unless enabled (and a pad is given to land)."""

    enabled: bool = False
    pad_lat_deg: float = 0.0
    pad_lon_deg: float = 0.0
    pad_alt_msl_m: float = 0.0  # the ground at the pad
    final_course_deg: float = 0.0  # the course flown on final, towards the pad
    speed_mps: float = 8.0  # the approach's and the holding's speed
    status_hz: float = 1.0  # daa/<vehicle_id>/landing while a landing is requested


@dataclass(frozen=True, slots=True)
class StatusConfig:
    """The Zenoh status bus. The default is a peer listening on loopback only, with multicast scouting off."""

    enabled: bool = True
    mode: str = "peer"  # "peer" or "client"
    listen: tuple[str, ...] = ("tcp/127.0.0.1:7447",)
    connect: tuple[str, ...] = ()
    multicast_scouting: bool = False
    status_hz: float = 2.0
    tracks_hz: float = 1.0
    alerts_hz: float = 2.0
    advisory_hz: float = 2.0
    health_hz: float = 0.5
    bands_hz: float = 1.0
    queue_size: int = 64
    # TLS (endpoints "tls/host:port"): the CA that signed the peers' certificates, and — to listen on TLS — our
    # certificate and its private key (PEM files). Empty: no TLS settings
    tls_root_ca_file: str = ""
    tls_certificate_file: str = ""
    tls_private_key_file: str = ""
    # Zenoh access control: a JSON5 file holding Zenoh's "access_control" object (rules, subjects, policies), e.g.
    # to take puts only on the fleet's own keys. Empty: none
    access_control_file: str = ""


@dataclass(frozen=True, slots=True)
class Config:
    service: ServiceConfig = field(default_factory=ServiceConfig)
    links: LinksConfig = field(default_factory=LinksConfig)
    mavlink: MavlinkConfig = field(default_factory=MavlinkConfig)
    ingest: IngestConfig = field(default_factory=IngestConfig)
    tracking: TrackingConfig = field(default_factory=TrackingConfig)
    detection: DetectionConfig = field(default_factory=DetectionConfig)
    resolution: ResolutionConfig = field(default_factory=ResolutionConfig)
    commander: CommanderConfig = field(default_factory=CommanderConfig)
    cooperative: CooperativeConfig = field(default_factory=CooperativeConfig)
    atc: AtcConfig = field(default_factory=AtcConfig)
    status: StatusConfig = field(default_factory=StatusConfig)


def _describe(tp: object, key: str) -> str:
    name = {int: "an integer", float: "a number", str: "a string", bool: "true or false"}.get(tp)  # type: ignore[arg-type]
    if name is None and typing.get_origin(tp) is tuple:
        name = "a list of " + {int: "integers", str: "strings"}.get(typing.get_args(tp)[0], "values")
    unit = unit_of(key)
    return f"{name or tp}" + (f" in {unit}" if unit else "")


def _coerce(value: object, tp: object, where: str, key: str) -> object:
    def fail() -> typing.NoReturn:
        raise ConfigError(f"{where}: got {value!r}, expected {_describe(tp, key)}")

    if tp is bool:
        if not isinstance(value, bool):
            fail()
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            fail()
        return value
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            fail()
        return float(value)
    if tp is str:
        if not isinstance(value, str):
            fail()
        return value
    if typing.get_origin(tp) is tuple:
        item = typing.get_args(tp)[0]
        if not isinstance(value, list) or not all(isinstance(v, item) and not isinstance(v, bool) for v in value):
            fail()
        return tuple(value)
    raise TypeError(f"unsupported config type {tp!r} at {where}")  # a programming error, not a user one


# Keys that were renamed, and what to write instead.
RENAMED = {"resolution.vertical_escape": 'use resolution.vertical = "escape" (was true) or "off" (was false), '
                                        'or "mdp" for seed 002\'s MDP'}


def build_dataclass(cls: type, data: dict, prefix: str, source: str) -> object:
    hints = typing.get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls)}
    for key in data:
        if f"{prefix}{key}" in RENAMED:
            raise ConfigError(f"{source}: key '{prefix}{key}' is gone: {RENAMED[f'{prefix}{key}']}")
        if key not in names:
            raise ConfigError(f"{source}: unknown key '{prefix}{key}' (known: {', '.join(sorted(names))})")
    kwargs = {}
    for f in dataclasses.fields(cls):
        if f.name not in data:
            continue
        tp = hints[f.name]
        where = f"{source}: key '{prefix}{f.name}'"
        value = data[f.name]
        if dataclasses.is_dataclass(tp):
            if not isinstance(value, dict):
                raise ConfigError(f"{where}: expected a [{prefix}{f.name}] table, got {value!r}")
            kwargs[f.name] = build_dataclass(tp, value, f"{prefix}{f.name}.", source)
        else:
            if isinstance(tp, types.UnionType):
                raise TypeError("optional config fields are not supported")
            kwargs[f.name] = _coerce(value, tp, where, f.name)
    return cls(**kwargs)


# Every number's range: (low, high, low excluded). A reason (_WHY) says why a bound is where it is where it helps.
_RANGES: dict[str, tuple[float, float, bool]] = {
    "service.tick_hz": (5.0, 200.0, False), "service.health_period_s": (0.0, 86_400.0, True),
    "service.time_scale": (0.0, 1000.0, True),
    "links.reconnect_initial_s": (0.0, 60.0, True), "links.reconnect_max_s": (0.0, 3600.0, True),
    "mavlink.system_id": (1, 255, False), "mavlink.component_id": (1, 255, False),
    "mavlink.target_system": (1, 255, False), "mavlink.target_component": (0, 255, False),
    "mavlink.heartbeat_hz": (0.0, 50.0, True), "mavlink.position_rate_hz": (0.0, 400.0, True),
    "mavlink.attitude_rate_hz": (0.0, 400.0, True), "mavlink.target_rate_hz": (0.0, 400.0, True),
    "mavlink.adsb_rate_hz": (0.0, 400.0, True), "mavlink.request_streams_every_s": (0.0, 3600.0, True),
    "ingest.own_icao": (0, 0xFFFFFF, False), "ingest.max_traffic_range_m": (0.0, 1e6, True),
    "ingest.max_report_age_s": (0.0, 600.0, True), "ingest.max_horizontal_speed_mps": (0.0, 1000.0, True),
    "ingest.max_vertical_speed_mps": (0.0, 300.0, True), "ingest.min_alt_msl_m": (-1000.0, 100_000.0, False),
    "ingest.max_alt_msl_m": (-1000.0, 100_000.0, False), "ingest.traffic_timeout_s": (0.0, 600.0, True),
    "tracking.accel_density_m2ps3": (0.0, 1e4, True), "tracking.vertical_accel_density_m2ps3": (0.0, 1e4, True),
    "tracking.adsb_pos_sigma_m": (0.0, 1e4, True), "tracking.adsb_alt_sigma_m": (0.0, 1e4, True),
    "tracking.adsb_vel_sigma_mps": (0.0, 1e3, True), "tracking.adsb_vs_sigma_mps": (0.0, 1e3, True),
    "tracking.mavlink_pos_sigma_m": (0.0, 1e4, True), "tracking.mavlink_alt_sigma_m": (0.0, 1e4, True),
    "tracking.mavlink_vel_sigma_mps": (0.0, 1e3, True), "tracking.mavlink_vs_sigma_mps": (0.0, 1e3, True),
    "tracking.unknown_speed_sigma_mps": (0.0, 1e3, True), "tracking.turn_rate_degps": (0.0, 90.0, True),
    "tracking.confirm_reports": (1, 100, False), "tracking.coast_after_s": (0.0, 600.0, True),
    "tracking.delete_after_s": (0.0, 600.0, True), "tracking.gate_probability": (0.0, 1.0, True),
    "tracking.reinit_after_outliers": (2, 100, False), "tracking.max_tracks": (1, 100_000, False),
    "tracking.max_initiations_per_step": (1, 100_000, False),
    "tracking.reanchor_distance_m": (0.0, 1e6, True),
    "detection.avoid_at_level": (0, 10, False), "detection.lookahead_s": (0.0, 600.0, True),
    "detection.horizontal_protection_m": (0.0, 1e5, True), "detection.vertical_protection_m": (0.0, 1e5, True),
    "detection.screen_margin_m": (0.0, 1e5, False), "detection.alert_sample_s": (0.0, 10.0, False),
    "resolution.avoid_speed_mps": (0.0, 400.0, True), "resolution.climb_speed_mps": (0.0, 100.0, True),
    "resolution.descent_speed_mps": (0.0, 100.0, True), "resolution.min_alt_rel_m": (-1000.0, 100_000.0, False),
    "resolution.max_alt_rel_m": (-1000.0, 100_000.0, False), "resolution.clear_hold_s": (0.0, 600.0, False),
    "resolution.required_miss_m": (0.0, 1e5, False), "resolution.aim_z_score": (0.0, 10.0, False),
    "resolution.response_time_s": (0.0, 30.0, False), "resolution.dg_gain_per_s": (0.0, 100.0, True),
    "resolution.max_bank_deg": (0.0, 80.0, True), "resolution.cone_gain_per_s": (0.0, 100.0, True),
    "resolution.max_speed_mps": (0.0, 400.0, True), "resolution.max_accel_mps2": (0.0, 100.0, True),
    "resolution.vertical_accel_mps2": (0.0, 100.0, True),
    "cooperative.intent_timeout_s": (0.0, 60.0, True), "cooperative.answer_timeout_s": (0.0, 60.0, True),
    "cooperative.max_disagreement_m": (0.0, 50000.0, True), "cooperative.last_resort_s": (0.0, 300.0, False),
    "cooperative.min_speed_mps": (0.0, 400.0, False), "cooperative.offset_gain_per_s": (0.0, 10.0, True),
    "atc.pad_lat_deg": (-90.0, 90.0, False), "atc.pad_lon_deg": (-180.0, 180.0, False),
    "atc.pad_alt_msl_m": (-500.0, 10000.0, False), "atc.final_course_deg": (0.0, 360.0, False),
    "atc.speed_mps": (0.0, 100.0, True), "atc.status_hz": (0.0, 50.0, True),
    "commander.ownship_max_age_s": (0.0, 60.0, True), "commander.heartbeat_timeout_s": (0.0, 60.0, True),
    "commander.mode_confirm_timeout_s": (0.0, 60.0, True), "commander.mode_retries": (0, 100, False),
    "commander.collision_report_hz": (0.0, 50.0, True),
    "status.status_hz": (0.0, 100.0, True), "status.tracks_hz": (0.0, 100.0, True),
    "status.alerts_hz": (0.0, 100.0, True), "status.advisory_hz": (0.0, 100.0, True),
    "status.health_hz": (0.0, 100.0, True), "status.bands_hz": (0.0, 100.0, False),
    "status.queue_size": (1, 100_000, False),
}
_STRICT_HIGH = {"tracking.gate_probability"}  # a probability below 1: a gate that takes everything is no gate
_WHY = {"service.tick_hz": " (setpoints go out with the tick, and ArduCopter needs a steady GUIDED setpoint stream)",
        "mavlink.system_id": " (a MAVLink id is one byte, 0 is broadcast)",
        "mavlink.component_id": " (a MAVLink id is one byte, 0 is broadcast)",
        "mavlink.target_system": " (a MAVLink id is one byte, 0 is broadcast)",
        "tracking.reinit_after_outliers": " (a straight line needs at least two)"}
_ZENOH_KEY_FORBIDDEN = set("/*$#?") | {" "}


_IP_LINKS = {"tcp", "udp", "tls", "quic", "ws"}  # Zenoh's links whose address is HOST:PORT


def zenoh_endpoint_problem(endpoint: str) -> str | None:
    """What is wrong with a Zenoh endpoint, ``PROTOCOL/ADDRESS[?metadata][#config]`` (None if nothing): checked
    at start-up, where Zenoh itself would only refuse the session later, inside the status task."""
    protocol, slash, rest = endpoint.partition("/")
    address = rest.split("?", 1)[0].split("#", 1)[0]
    if not slash or not protocol or not address or not protocol.replace("-", "").isalnum():
        return "expected PROTOCOL/ADDRESS, e.g. tcp/127.0.0.1:7447"
    if protocol in _IP_LINKS:
        host, colon, port = address.rpartition(":")
        if not colon or not host or not port.isdigit() or int(port) > 65535:
            return f"a {protocol} endpoint's address is HOST:PORT (port 0–65535), e.g. {protocol}/127.0.0.1:7447"
    return None


def _numbers(cfg: Config):
    for sec in dataclasses.fields(cfg):
        section = getattr(cfg, sec.name)
        for f in dataclasses.fields(section):
            value = getattr(section, f.name)
            if isinstance(value, (int, float)) and not isinstance(value, bool):
                yield f"{sec.name}.{f.name}", value


def _validate(cfg: Config, source: str) -> None:
    for key, value in _numbers(cfg):
        low, high, low_excluded = _RANGES[key]  # every number has its range: a new key without one fails at once
        high_excluded = key in _STRICT_HIGH
        if not (math.isfinite(value) and (value > low if low_excluded else value >= low)
                and (value < high if high_excluded else value <= high)):
            unit = f" {unit_of(key)}" if unit_of(key) else ""
            kind = "an integer" if isinstance(value, int) else "a number"
            top = f"below {high:g}" if high_excluded else f"up to {high:g}"
            want = f"a positive number {top}{unit}" if low_excluded and low == 0 else \
                f"{kind} from {low:g} to {high:g}{unit}"
            raise ConfigError(f"{source}: key '{key}': got {value!r}, expected {want}{_WHY.get(key, '')}")
    for entry in cfg.ingest.adsb_sources:
        sys_id, _, comp = entry.partition(":")
        if not (sys_id.isdigit() and 1 <= int(sys_id) <= 255 and (comp == "*" or comp.isdigit() and int(comp) <= 255)):
            raise ConfigError(f"{source}: key 'ingest.adsb_sources': got {entry!r}, expected \"system:component\" or "
                              "\"system:*\" (system 1–255, component 0–255)")
    if bool(cfg.status.tls_certificate_file) != bool(cfg.status.tls_private_key_file):
        raise ConfigError(f"{source}: key 'status.tls_private_key_file': a TLS listener needs both "
                          "status.tls_certificate_file and status.tls_private_key_file")
    vid = cfg.service.vehicle_id
    if not vid or set(vid) & _ZENOH_KEY_FORBIDDEN:
        raise ConfigError(f"{source}: key 'service.vehicle_id': got {vid!r}, expected one Zenoh key chunk: not empty, "
                          "no '/', '*', '$', '#', '?' or spaces")
    if cfg.resolution.min_alt_rel_m >= cfg.resolution.max_alt_rel_m:
        raise ConfigError(f"{source}: key 'resolution.min_alt_rel_m': got {cfg.resolution.min_alt_rel_m!r}, "
                          f"expected metres below resolution.max_alt_rel_m ({cfg.resolution.max_alt_rel_m})")
    if cfg.resolution.preference not in ("law", "seed002", "vertical", "route"):
        raise ConfigError(f"{source}: key 'resolution.preference': got {cfg.resolution.preference!r}, expected "
                          "\"law\", \"seed002\", \"vertical\" or \"route\"")
    for key in ("listen", "connect"):
        for endpoint in getattr(cfg.status, key):
            problem = zenoh_endpoint_problem(endpoint)
            if problem:
                raise ConfigError(f"{source}: key 'status.{key}': got {endpoint!r}: {problem}")
    if cfg.status.mode not in ("peer", "client"):
        raise ConfigError(f"{source}: key 'status.mode': got {cfg.status.mode!r}, expected \"peer\" or \"client\"")
    if cfg.links.autopilot_kind not in ("ardupilot", "px4"):
        raise ConfigError(f"{source}: key 'links.autopilot_kind': got {cfg.links.autopilot_kind!r}, expected "
                          "\"ardupilot\" or \"px4\"")


def from_dict(data: dict, source: str = "<dict>") -> Config:
    cfg = typing.cast(Config, build_dataclass(Config, data, "", source))
    _validate(cfg, source)
    commander = data.get("commander", {})
    if cfg.links.autopilot_kind != "ardupilot" and "takeover_from_modes" not in commander:
        cfg = dataclasses.replace(cfg, commander=dataclasses.replace(
            cfg.commander, takeover_from_modes=AUTOPILOT_MODES[cfg.links.autopilot_kind].takeover_default))
    return cfg


def read(path: str | os.PathLike | None = None) -> tuple[dict, str]:
    """The TOML of ``path``, else of $DAA_SERVICE_CONFIG, else nothing (the embedded default), and its source."""
    path = path or os.environ.get(CONFIG_ENV) or None
    if path is None:
        return {}, "<embedded default>"
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise ConfigError(f"{p}: cannot read config file: {exc.strerror}") from None
    except UnicodeDecodeError as exc:
        raise ConfigError(f"{p}: not UTF-8 text (byte {exc.start})") from None
    try:
        return tomllib.loads(text), str(p)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{p}: not valid TOML: {exc}") from None


def load(path: str | os.PathLike | None = None) -> Config:
    """Types and ranges checked (``settings.load`` checks the registries' keys as well)."""
    return from_dict(*read(path))


# Where a secret lives is not for the bus either.
_SECRETS = (("mavlink", "signing_key_file"), ("status", "tls_private_key_file"))


def to_dict(cfg: Config, redact: bool = True) -> dict:
    """Plain data, e.g. for the status bus's config queryable: secrets only as whether they are set."""
    out = dataclasses.asdict(cfg)
    if redact:
        for section, key in _SECRETS:
            out[section][key] = "<set>" if out[section][key] else ""
    return out


def replace(cfg: Config, **sections: dict) -> Config:
    """A copy with some keys of some sections changed: ``replace(cfg, service={"time_scale": 5.0})``."""
    changes = {name: dataclasses.replace(getattr(cfg, name), **values) for name, values in sections.items()}
    out = dataclasses.replace(cfg, **changes)
    _validate(out, "<override>")
    return out
