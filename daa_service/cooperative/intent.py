"""What an equipped drone tells its peers: ``Intent``, and its wire form (``daa/<vehicle_id>/intent``, JSON,
schema ``daa.intent/1``, docs/COOPERATIVE.md). Pure: plain data in, a checked ``Intent`` or an ``IntentError``
naming the key out."""

from __future__ import annotations

import math
from dataclasses import dataclass

from .negotiation import PHASES, Offer
from .sectors import KINDS, Plan, Role

SCHEMA = "daa.intent/1"


class IntentError(ValueError):
    """A peer's message that does not follow the schema (the key and what was wrong)."""


@dataclass(frozen=True, slots=True)
class Intent:
    vehicle_id: str
    icao: int
    seq: int  # increases with every message; an older one is ignored
    t_s: float  # the sender's clock (seconds)
    lat_deg: float
    lon_deg: float
    alt_msl_m: float
    vn_mps: float
    ve_mps: float
    vd_mps: float
    protection_radius_m: float  # half the separation the sender keeps (seed 002: the sum of both is kept)
    min_speed_mps: float  # the sender's speed limits for a speed manoeuvre
    max_speed_mps: float
    commanded: tuple[float, float, float] | None = None  # the velocity it flies while avoiding (NED m/s)
    resume: tuple[float, float, float] | None = None  # and the one it will fly once it hands back
    manoeuvre: str = ""  # the role it flies ("" none; or "noncooperative")
    offers: tuple[Offer, ...] = ()  # its side of each negotiation


def _plan_to_wire(p: Plan) -> dict:
    return {"sector": p.sector, "computing": p.computing, "intercept_deg": round(math.degrees(p.intercept_rad), 3),
            "roles": [{"icao": a, "kind": r.kind, "course_deg": round(math.degrees(r.course_rad), 4),
                       "speed_mps": round(r.speed_mps, 3), "offset_m": round(r.offset_m, 2)} for a, r in p.roles]}


def to_wire(i: Intent) -> dict:
    return {
        "schema": SCHEMA, "vehicle_id": i.vehicle_id, "icao": i.icao, "seq": i.seq, "t_s": round(i.t_s, 3),
        "lat_deg": round(i.lat_deg, 7), "lon_deg": round(i.lon_deg, 7), "alt_msl_m": round(i.alt_msl_m, 2),
        "velocity_mps": [round(i.vn_mps, 3), round(i.ve_mps, 3), round(i.vd_mps, 3)],
        "protection_radius_m": round(i.protection_radius_m, 1),
        "speed_limits_mps": [round(i.min_speed_mps, 2), round(i.max_speed_mps, 2)],
        "commanded_mps": None if i.commanded is None else [round(x, 3) for x in i.commanded],
        "resume_mps": None if i.resume is None else [round(x, 3) for x in i.resume],
        "manoeuvre": i.manoeuvre,
        "offers": [{"to": o.to, "proposer": o.proposer, "number": o.number, "phase": o.phase,
                    "plan": None if o.plan is None else _plan_to_wire(o.plan), "reason": o.reason}
                   for o in i.offers],
    }


def _get(d: dict, key: str, kind: type, where: str, *, finite: bool = True, low: float | None = None,
         high: float | None = None):
    if not isinstance(d, dict) or key not in d:
        raise IntentError(f"key '{where}{key}': missing")
    v = d[key]
    if kind is float and isinstance(v, int) and not isinstance(v, bool):
        v = float(v)
    if kind is int and isinstance(v, bool) or not isinstance(v, kind):
        raise IntentError(f"key '{where}{key}': got {v!r}, expected {kind.__name__}")
    if kind is float and finite and not math.isfinite(v):
        raise IntentError(f"key '{where}{key}': got {v!r}, expected a finite number")
    if low is not None and v < low or high is not None and v > high:
        raise IntentError(f"key '{where}{key}': got {v!r}, expected {low:g} to {high:g}")
    return v


def _choice(d: dict, key: str, options: tuple[str, ...], where: str) -> str:
    v = _get(d, key, str, where)
    if v not in options:
        raise IntentError(f"key '{where}{key}': got {v!r}, expected one of {', '.join(options)}")
    return v


def _floats(d: dict, key: str, n: int, where: str) -> tuple[float, ...]:
    v = d.get(key) if isinstance(d, dict) else None
    if not isinstance(v, list) or len(v) != n:
        raise IntentError(f"key '{where}{key}': got {v!r}, expected a list of {n} numbers")
    return tuple(_get({"x": x}, "x", float, f"{where}{key}[{k}].") for k, x in enumerate(v))


def _plan_from_wire(d: dict, where: str) -> Plan:
    roles = d.get("roles") if isinstance(d, dict) else None
    if not isinstance(roles, list) or len(roles) != 2:
        raise IntentError(f"key '{where}roles': expected the pair's two roles")
    out = []
    for k, r in enumerate(roles):
        at = f"{where}roles[{k}]."
        kind = _choice(r, "kind", KINDS, at)
        out.append((_get(r, "icao", int, at, low=0, high=0xFFFFFF),
                    Role(kind, math.radians(_get(r, "course_deg", float, at, low=-360.0, high=360.0)),
                         _get(r, "speed_mps", float, at, low=0.0, high=400.0),
                         _get(r, "offset_m", float, at, low=-20000.0, high=20000.0))))
    sector = _choice(d, "sector", ("A", "B", "C", "D"), where)
    return Plan(sector, _get(d, "computing", int, where, low=0, high=0xFFFFFF), tuple(out),
                math.radians(_get(d, "intercept_deg", float, where, low=0.0, high=90.0)))


def from_wire(d: object) -> Intent:
    """The checked ``Intent`` of a decoded JSON message, or ``IntentError`` naming the first bad key."""
    if not isinstance(d, dict):
        raise IntentError(f"expected a JSON object, got {type(d).__name__}")
    if d.get("schema") != SCHEMA:
        raise IntentError(f"key 'schema': got {d.get('schema')!r}, expected {SCHEMA!r}")
    vel = _floats(d, "velocity_mps", 3, "")
    limits = _floats(d, "speed_limits_mps", 2, "")
    commanded = None if d.get("commanded_mps") is None else _floats(d, "commanded_mps", 3, "")
    resume = None if d.get("resume_mps") is None else _floats(d, "resume_mps", 3, "")
    offers = d.get("offers", [])
    if not isinstance(offers, list):
        raise IntentError(f"key 'offers': got {offers!r}, expected a list")
    parsed = []
    for k, o in enumerate(offers):
        at = f"offers[{k}]."
        phase = _choice(o, "phase", PHASES, at)
        plan = None if o.get("plan") is None else _plan_from_wire(o["plan"], f"{at}plan.")
        reason = o.get("reason", "")
        parsed.append(Offer(_get(o, "to", int, at, low=0, high=0xFFFFFF),
                            _get(o, "proposer", int, at, low=0, high=0xFFFFFF),
                            _get(o, "number", int, at, low=0), phase, plan, reason if isinstance(reason, str) else ""))
    manoeuvre = d.get("manoeuvre", "")
    return Intent(_get(d, "vehicle_id", str, ""), _get(d, "icao", int, "", low=1, high=0xFFFFFF),
                  _get(d, "seq", int, "", low=0), _get(d, "t_s", float, ""),
                  _get(d, "lat_deg", float, "", low=-90.0, high=90.0),
                  _get(d, "lon_deg", float, "", low=-180.0, high=180.0),
                  _get(d, "alt_msl_m", float, "", low=-500.0, high=20000.0), *vel,
                  _get(d, "protection_radius_m", float, "", low=0.0, high=20000.0), limits[0], limits[1],
                  commanded, resume, manoeuvre if isinstance(manoeuvre, str) else "", tuple(parsed))
