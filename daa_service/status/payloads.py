"""The status bus's key plan and JSON payloads. Pure: plain data in, dicts out.

Keys: ``daa/<vehicle_id>/{status,tracks,alerts,advisory,health}``, the liveliness token ``daa/<vehicle_id>/alive``
and the queryable ``daa/<vehicle_id>/config``. Every payload carries ``schema`` (this module's
``SCHEMA_VERSION``), ``vehicle_id`` and ``t_s`` (service clock) and ``wall_time`` (UNIX seconds, for people).
Documented in docs/STATUS.md.
"""

from __future__ import annotations

import math

import numpy as np

from .. import geo

SCHEMA_VERSION = 1
TOPICS = ("status", "tracks", "alerts", "advisory", "health", "bands")


def key(vehicle_id: str, topic: str) -> str:
    return f"daa/{vehicle_id}/{topic}"


def alive_key(vehicle_id: str) -> str:
    return f"daa/{vehicle_id}/alive"


def config_key(vehicle_id: str) -> str:
    return f"daa/{vehicle_id}/config"


def _num(x, digits: int = 3):
    if x is None:
        return None
    x = float(x)
    return round(x, digits) if math.isfinite(x) else None


def jsonable(obj):
    """Plain JSON: non-finite numbers become null, tuples lists, numpy scalars Python numbers."""
    if isinstance(obj, dict):
        return {str(k): jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [jsonable(v) for v in obj]
    if isinstance(obj, (bool, str)) or obj is None:
        return obj
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        return float(obj) if math.isfinite(obj) else None
    return str(obj)


def envelope(vehicle_id: str, t_s: float, wall_time: float, **body) -> dict:
    return {"schema": SCHEMA_VERSION, "vehicle_id": vehicle_id, "t_s": _num(t_s), "wall_time": _num(wall_time),
            **jsonable(body)}


CONTROL_HISTORY = 10  # the last take-overs, hand-backs, overrides… each status carries


def status(vehicle_id, t_s, wall_time, vehicle, ownship, commander_state, law, detector,
           protection: tuple[float, float] | None = None, avoid_level: int | None = None,
           control_events=()) -> dict:
    """``protection``: the avoid level's (horizontal, vertical) volume in metres; ``control_events``: the
    commander's events (take-over, hand-back, override… with reasons), the last ``CONTROL_HISTORY`` sent."""
    own = None
    if ownship is not None:
        own = {"lat_deg": _num(ownship.lat_deg, 7), "lon_deg": _num(ownship.lon_deg, 7),
               "alt_msl_m": _num(ownship.alt_msl_m, 2), "alt_rel_m": _num(ownship.alt_rel_m, 2),
               "vn_mps": _num(ownship.vn_mps, 2), "ve_mps": _num(ownship.ve_mps, 2), "vd_mps": _num(ownship.vd_mps, 2),
               "age_s": _num(t_s - ownship.t_s)}
    control = [{"t_s": _num(e.t_s), "kind": e.kind, "reason": e.reason, "mode": e.mode}
               for e in list(control_events)[-CONTROL_HISTORY:]]
    return envelope(vehicle_id, t_s, wall_time, mode=vehicle.mode if vehicle else None,
                    armed=vehicle.armed if vehicle else None, commander=commander_state, law=law, detector=detector,
                    ownship=own, protection_m=_num(protection[0], 1) if protection else None,
                    protection_vertical_m=_num(protection[1], 1) if protection else None, avoid_level=avoid_level,
                    control=control)


def tracks(vehicle_id, t_s, wall_time, ownship, view, alert_levels: dict[str, int], avoided: str | None = None,
           avoid_level: int = 0) -> dict:
    """Tracks with absolute positions (for maps) and positions relative to the ownship (for plan views).

    The track the service is avoiding (``avoided``) is shown at least at the avoid level until the hand-back,
    whatever its detector level now (``detector_level``): a straight-line detector clears it as soon as the
    escape starts, and the operator must still see what the vehicle is flying away from."""
    items = []
    if ownship is not None and view is not None and len(view.keys):
        anchor = geo.Anchor(ownship.lat_deg, ownship.lon_deg, ownship.alt_msl_m)
        rel = view.rel_position_m
        lat, lon, alt = geo.from_ned(anchor, rel[:, 0], rel[:, 1], rel[:, 2])
        lat, lon, alt = (np.atleast_1d(a).astype(float).tolist() for a in (lat, lon, alt))
        for i, k in enumerate(view.keys):
            pos_sigma = math.sqrt(max(0.0, float(view.position_cov[i][0][0] + view.position_cov[i][1][1]) / 2))
            items.append({
                "key": k, "icao": view.icaos[i], "lat_deg": _num(lat[i], 7), "lon_deg": _num(lon[i], 7),
                "alt_m": _num(alt[i], 1), "north_m": _num(rel[i, 0], 1), "east_m": _num(rel[i, 1], 1),
                "down_m": _num(rel[i, 2], 1), "vn_mps": _num(view.velocity_mps[i, 0], 2),
                "ve_mps": _num(view.velocity_mps[i, 1], 2), "vd_mps": _num(view.velocity_mps[i, 2], 2),
                "pos_sigma_m": _num(pos_sigma, 1), "coasting": bool(view.coasting[i]),
                "alert_level": max(int(alert_levels.get(k, 0)), avoid_level if k == avoided else 0),
                "detector_level": int(alert_levels.get(k, 0)), "avoided": k == avoided,
            })
    return envelope(vehicle_id, t_s, wall_time, tracks=items)


def alerts(vehicle_id, t_s, wall_time, decision) -> dict:
    items = []
    if decision is not None:
        for th in decision.threats:
            if th.alert_level > 0:
                items.append({"key": th.key, "icao": th.icao, "alert_level": th.alert_level,
                              "mavlink_threat_level": int(th.level), "volume": th.volume,
                              "time_to_volume_s": _num(th.time_to_volume_s), "time_to_cpa_s": _num(th.time_to_cpa_s),
                              "horizontal_miss_m": _num(th.horizontal_miss_m, 1),
                              "vertical_miss_m": _num(th.vertical_miss_m, 1), "range_m": _num(th.range_m, 1),
                              "reason": th.reason})
    return envelope(vehicle_id, t_s, wall_time, alerts=items)


def advisory(vehicle_id, t_s, wall_time, decision, commander_state) -> dict:
    adv = decision.advisory if decision is not None else None
    body = None
    if adv is not None:
        sp = adv.setpoint
        body = {"law": adv.law, "threat": adv.threat.key if adv.threat is not None else None, "reason": adv.reason,
                "trigger": adv.trigger or None,
                "setpoint": {"vn_mps": _num(sp.vn_mps, 2), "ve_mps": _num(sp.ve_mps, 2), "vd_mps": _num(sp.vd_mps, 2),
                             "yaw_rad": _num(sp.yaw_rad)}}
    return envelope(vehicle_id, t_s, wall_time, advisory=body, commander=commander_state,
                    flying=commander_state in ("taking_over", "avoiding"))


def bands(vehicle_id, t_s, wall_time, direction) -> dict:
    """DAIDALUS direction bands at the ownship's speed (``detection.live_bands``), or null without an alerter
    or an ownship: each band (from, to, region), degrees clockwise from north, the region of the current track."""
    body = None
    if direction is not None:
        body = {"track_deg": direction.track_deg, "region": direction.region, "preferred": direction.preferred,
                "traffic": direction.traffic,
                "bands": [{"from_deg": lo, "to_deg": hi, "region": r} for lo, hi, r in direction.bands]}
    return envelope(vehicle_id, t_s, wall_time, direction=body)


def health(vehicle_id, t_s, wall_time, summary: dict) -> dict:
    return envelope(vehicle_id, t_s, wall_time, health=summary)
