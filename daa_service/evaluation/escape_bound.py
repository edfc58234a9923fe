"""How far any resolution can go on an encounter set: a perfect-knowledge bound for the default's losses of
well clear.

For every encounter whose unequipped flight loses small-UAS well clear: from the moment the configured law takes
over (flown as the evaluation flies it), the ownship flies one constant velocity command — every 10° of heading,
stopped, at cruise or at its top speed, level, climbing or descending, ceiling and floor kept — through the same
fitted GUIDED response as the closed loop (dead time, acceleration and jerk limits), knowing the intruders'
true futures; the loss is counted only if every one of those 324 commands loses well clear too. Not a true upper
bound on every strategy (a command that changes midway could do better), but it says how much of what is left
no timely manoeuvre of this vehicle can prevent after that take-over.

    python -m daa_service.evaluation.escape_bound ENCOUNTERS_DIR [--config FILE] [--speed world|service] [--json]

``--speed``: the top speed the commands may fly — "world" (the default), the evaluation vehicle's (1.2× the
mission's cruise, or ``max_speed_mps``); "service", what the service itself commands at most (``max_speed_mps``
or the cruise): a loss escapable only faster than that is out of the service's reach as configured.
"""

from __future__ import annotations

import argparse
import json
import math

import numpy as np

from ..sim.dynamics import Response, accelerate, limit_command
from .bounds import arguments, reflown, weighted_share
from .closed_loop import cruise_mps, top_speed_mps
from .evaluate import _pair_rows

DT_S = 0.1
HEADINGS_DEG = np.arange(0.0, 360.0, 10.0)


def commands(v_now: np.ndarray, top_speed_mps: float, climb_mps: float, descent_mps: float) -> np.ndarray:
    """(K, 3) NED velocity commands: headings × {stop, cruise, top speed} × {level, climb, descend}."""
    cruise = max(float(np.hypot(v_now[0], v_now[1])), 1.0)
    heading = math.atan2(v_now[1], v_now[0])
    out = []
    for speed in (0.0, cruise, top_speed_mps):
        for d in (0.0, -climb_mps, descent_mps):
            for h in np.radians(HEADINGS_DEG) + heading if speed > 0 else [heading]:
                out.append((speed * math.cos(h), speed * math.sin(h), d))
    return np.array(out)


def service_top_speed_mps(cfg, enc) -> float:
    """The fastest the service commands on this encounter: its configured limit, or the mission's cruise."""
    return max(cfg.resolution.max_speed_mps, cruise_mps(enc))


def escapes(enc, t_takeover_s: float, cfg, r: Response, top_mps: float | None = None) -> bool:
    """Whether some constant command from ``t_takeover_s`` keeps well clear of every intruder, flying at most
    ``top_mps`` (default: the evaluation vehicle's top speed)."""
    t = np.arange(enc.t0_s, enc.t1_s + 1e-9, DT_S)
    nominal_p, nominal_v = enc.ownship.at(t)
    k0 = int(np.searchsorted(t, t_takeover_s))
    res = cfg.resolution
    top = top_speed_mps(cfg, enc) if top_mps is None else top_mps
    cmd = limit_command(commands(nominal_v[k0], top, res.climb_speed_mps, res.descent_speed_mps), r, top)
    m = len(cmd)
    pos = np.repeat(nominal_p[k0][None], m, axis=0)
    vel = np.repeat(nominal_v[k0][None], m, axis=0)
    acc = np.zeros((m, 3))
    traj_p = np.repeat(nominal_p[None], m, axis=0)  # (M, T, 3): nominal until the take-over
    traj_v = np.repeat(nominal_v[None], m, axis=0)
    dead = int(round(r.dead_time_s / DT_S))
    floor, ceiling = res.min_alt_rel_m, res.max_alt_rel_m
    for k in range(k0 + 1, len(t)):
        target = cmd if k - k0 > dead else vel
        # the ceiling and floor: a climb (descent) stops where it can brake before them
        height = -pos[:, 2]
        brake = np.sqrt(2 * r.max_vertical_accel_mps2 * np.maximum(ceiling - height, 0.0))
        sink = np.sqrt(2 * r.max_vertical_accel_mps2 * np.maximum(height - floor, 0.0))
        target = target.copy()
        target[:, 2] = np.clip(target[:, 2], -brake, sink)
        pos, vel, acc = accelerate(pos, vel, acc, target, r, DT_S)
        traj_p[:, k], traj_v[:, k] = pos, vel
    return any(not _pair_rows(enc, t, traj_p[j], traj_v[j]).lowc_suas for j in range(m))


def main(argv: list[str] | None = None) -> int:
    pre = argparse.ArgumentParser(add_help=False)
    pre.add_argument("--speed", choices=("world", "service"), default="world",
                     help="the top speed the escapes may fly: the evaluation vehicle's, or the service's own")
    cfg, encs, as_json = arguments(__doc__, argv, (pre,))
    known, _ = pre.parse_known_args(argv)
    law, r = cfg.resolution.law, Response.recorded()
    flown = reflown(encs, "lowc_suas", law, cfg)
    service = known.speed == "service"
    left = [f.takeover_s is None or not escapes(f.enc, f.takeover_s, cfg, r,
                                                service_top_speed_mps(cfg, f.enc) if service else None)
            for f in flown]
    no_takeover = sum(f.takeover_s is None for f in flown)
    out = {"law": law, "speed": known.speed, "unequipped_lowc": len(flown), "bound_lowc": sum(left),
           "bound_risk_ratio_lowc": weighted_share(flown, left), "never_taken_over": no_takeover,
           "law_lowc": sum(f.law_event for f in flown),
           "law_risk_ratio_lowc": weighted_share(flown, [f.law_event for f in flown]),
           "unavoidable": [f.enc.name for f, x in zip(flown, left) if x]}
    if as_json:
        print(json.dumps(out))
    else:
        print(f"{len(flown)} unequipped losses of well clear; a constant escape from the {law} law's take-over with "
              f"perfect knowledge, at the {known.speed}'s top speed, leaves {out['bound_lowc']} "
              f"(LoWC risk ratio {out['bound_risk_ratio_lowc']:.3f}; "
              f"{no_takeover} never taken over); the {law} law: {out['law_lowc']} "
              f"({out['law_risk_ratio_lowc']:.3f})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
