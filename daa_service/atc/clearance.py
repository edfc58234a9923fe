"""The traffic agent's messages (docs/ATC.md), versioned like the status topics:

* ``daa/<vehicle_id>/clearance`` — ``daa.clearance/1``, the agent to one vehicle: what to do, a sequence
  number and a validity;
* ``daa/<vehicle_id>/clearance_ack`` — ``daa.clearance_ack/1``, the vehicle's answer: accepted or refused, why;
* ``daa/<vehicle_id>/landing`` — ``daa.landing/1``, the vehicle's landing request (priority) and the stage
  of its landing or holding, every second while it has one.

Every reader checks its input and names the key that is wrong; nothing malformed is flown.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

CLEARANCE, ACK, LANDING = "daa.clearance/1", "daa.clearance_ack/1", "daa.landing/1"
KINDS = ("clear_to_land", "enter_holding", "leave_holding", "avoid", "absorb_delay")
AVOID = ("turn_left", "turn_right", "climb", "descend")
STAGES = ("requested", "holding", "0", "1", "2", "3", "4", "landed")  # landing stages 0–4 (seed 002)


class MessageError(ValueError):
    pass


@dataclass(frozen=True, slots=True)
class Clearance:
    agent: str
    vehicle_id: str
    seq: int
    issued_wall_s: float  # the agent's wall clock (epoch s): the vehicle rejects one older than valid_s
    valid_s: float
    kind: str
    avoid: str = ""  # for "avoid": one of AVOID
    hold_slot: int = 0  # for "enter_holding": which of the pad's holding fixes (docs/ATC.md)
    reason: str = ""
    delay_s: float = 0.0  # for "absorb_delay": arrive this much later at the route's waypoint (a catalogue manoeuvre)


@dataclass(frozen=True, slots=True)
class Ack:
    vehicle_id: str
    seq: int
    accepted: bool
    reason: str


@dataclass(frozen=True, slots=True)
class LandingStatus:
    vehicle_id: str
    priority: int  # 0 normal … 4 emergency; -1: no request
    stage: str  # one of STAGES, "" without a request
    lat_deg: float
    lon_deg: float
    alt_msl_m: float
    vn_mps: float
    ve_mps: float
    vd_mps: float


def _get(d, key: str, kind, where: str, check=None, why: str = ""):
    if not isinstance(d, dict) or key not in d:
        raise MessageError(f"{where}: key '{key}' missing")
    v = d[key]
    ok = isinstance(v, kind) and not isinstance(v, bool) if kind in (int, float, (int, float)) else isinstance(v, kind)
    if ok and isinstance(v, float) and not math.isfinite(v):
        ok = False
    if not ok or (check is not None and not check(v)):
        raise MessageError(f"{where}: key '{key}': got {v!r}{', expected ' + why if why else ''}")
    return v


def _schema(d, want: str, where: str) -> None:
    if not isinstance(d, dict):
        raise MessageError(f"{where}: not a JSON object")
    if d.get("schema") != want:
        raise MessageError(f"{where}: key 'schema': got {d.get('schema')!r}, expected {want!r}")


def clearance_to_wire(c: Clearance) -> dict:
    return {"schema": CLEARANCE, "agent": c.agent, "vehicle_id": c.vehicle_id, "seq": c.seq,
            "issued_wall_s": round(c.issued_wall_s, 3), "valid_s": c.valid_s, "kind": c.kind, "avoid": c.avoid,
            "hold_slot": c.hold_slot, "reason": c.reason, "delay_s": c.delay_s}


def clearance_from_wire(d) -> Clearance:
    w = "clearance"
    _schema(d, CLEARANCE, w)
    kind = _get(d, "kind", str, w, lambda k: k in KINDS, f"one of {', '.join(KINDS)}")
    avoid = _get(d, "avoid", str, w, lambda a: a in AVOID if kind == "avoid" else a == "",
                 f"one of {', '.join(AVOID)}" if kind == "avoid" else "'' (only an avoid clearance has one)")
    return Clearance(_get(d, "agent", str, w, bool, "a name"), _get(d, "vehicle_id", str, w, bool, "an id"),
                     _get(d, "seq", int, w, lambda s: s >= 1, "≥ 1"),
                     float(_get(d, "issued_wall_s", (int, float), w, lambda t: t > 0, "> 0")),
                     float(_get(d, "valid_s", (int, float), w, lambda t: 0 < t <= 600, "in (0, 600]")),
                     kind, avoid, _get(d, "hold_slot", int, w, lambda s: 0 <= s < 16, "0 … 15"),
                     _get(d, "reason", str, w),
                     float(_get(d, "delay_s", (int, float), w,
                                (lambda t: 0 < t <= 600) if kind == "absorb_delay" else (lambda t: t == 0),
                                "in (0, 600]" if kind == "absorb_delay" else "0 (only absorb_delay has one)")))


def ack_to_wire(a: Ack) -> dict:
    return {"schema": ACK, "vehicle_id": a.vehicle_id, "seq": a.seq, "accepted": a.accepted, "reason": a.reason}


def ack_from_wire(d) -> Ack:
    w = "clearance_ack"
    _schema(d, ACK, w)
    return Ack(_get(d, "vehicle_id", str, w, bool, "an id"), _get(d, "seq", int, w, lambda s: s >= 1, "≥ 1"),
               _get(d, "accepted", bool, w), _get(d, "reason", str, w))


def landing_to_wire(s: LandingStatus) -> dict:
    return {"schema": LANDING, "vehicle_id": s.vehicle_id, "priority": s.priority, "stage": s.stage,
            "lat_deg": round(s.lat_deg, 7), "lon_deg": round(s.lon_deg, 7), "alt_msl_m": round(s.alt_msl_m, 2),
            "vn_mps": round(s.vn_mps, 2), "ve_mps": round(s.ve_mps, 2), "vd_mps": round(s.vd_mps, 2)}


def landing_from_wire(d) -> LandingStatus:
    w = "landing"
    _schema(d, LANDING, w)
    num = (int, float)
    return LandingStatus(
        _get(d, "vehicle_id", str, w, bool, "an id"), _get(d, "priority", int, w, lambda p: -1 <= p <= 4, "-1 … 4"),
        _get(d, "stage", str, w, lambda s: s in STAGES or s == "", f"one of {', '.join(STAGES)} or ''"),
        float(_get(d, "lat_deg", num, w, lambda x: -90 <= x <= 90, "−90 … 90")),
        float(_get(d, "lon_deg", num, w, lambda x: -180 <= x <= 180, "−180 … 180")),
        float(_get(d, "alt_msl_m", num, w, lambda x: -500 <= x <= 20000, "−500 … 20000")),
        *(float(_get(d, k, num, w, lambda x: abs(x) <= 200, "|v| ≤ 200")) for k in ("vn_mps", "ve_mps", "vd_mps")))
