"""How far vertical-only resolution can go on an encounter set: a perfect-knowledge bound for the ``mdp`` law.

For every encounter whose unequipped flight has an NMAC: from the moment the ``mdp`` law takes over (flown with
the configuration, as the evaluation flies it), the ownship keeps its nominal horizontal path and climbs, or
descends, as hard as the vehicle can — its vertical acceleration up to the climb (descent) limit after the
response time, braking to stop at the ceiling (floor) — knowing the intruder's true future. The better of the
two senses is the bound's flight; an NMAC left in both is one no vertical-only law resolves from that take-over.
Not a true upper bound on every strategy (a reversal could beat one sense against an intruder that changes its
vertical speed), but close for these vehicles, and measured on the same encounters as the law.

    python -m daa_service.evaluation.vertical_bound ENCOUNTERS_DIR [--config FILE] [--json]
"""

from __future__ import annotations

import json
import math

import numpy as np

from ..detection.wellclear import NMAC
from .bounds import arguments, reflown, weighted_share

DT_S = 0.05


def best_separation_m(enc, t_takeover_s: float, res) -> float:
    """The larger, over climbing and descending from ``t_takeover_s``, of the least vertical separation while
    horizontally inside the NMAC radius (inf: never inside)."""
    t = np.arange(enc.t0_s, enc.t1_s, DT_S)
    own, _ = enc.ownship.at(t)
    intr, _ = enc.intruders[0].at(t)
    near = np.hypot(*(intr[:, :2] - own[:, :2]).T) < NMAC.horizontal_m
    if not near.any():
        return math.inf
    best = 0.0
    for sign, v_max in ((1.0, res.climb_speed_mps), (-1.0, res.descent_speed_mps)):
        offset, v, dz = 0.0, 0.0, np.zeros(len(t))
        for k in range(len(t)):
            if t[k] >= t_takeover_s + res.response_time_s:
                height = -own[k, 2] + offset
                room = (res.max_alt_rel_m - height) if sign > 0 else (height - res.min_alt_rel_m)
                target = min(v_max, math.sqrt(2 * res.vertical_accel_mps2 * max(room, 0.0)))
                v = min(v + res.vertical_accel_mps2 * DT_S, target) if v < target else \
                    max(v - res.vertical_accel_mps2 * DT_S, target)
                offset += sign * v * DT_S
            dz[k] = offset
        sep = np.abs(-intr[:, 2] - (-own[:, 2] + dz))[near].min()
        best = max(best, float(sep))
    return best


def main(argv: list[str] | None = None) -> int:
    cfg, encs, as_json = arguments(__doc__, argv)
    flown = reflown(encs, "nmac", "mdp", cfg)
    left = [f.takeover_s is None or best_separation_m(f.enc, f.takeover_s, cfg.resolution) < NMAC.vertical_m
            for f in flown]
    unresolvable = [f.enc.name for f, x in zip(flown, left) if x]
    out = {"unequipped_nmac": len(flown), "bound_nmac": len(unresolvable),
           "bound_risk_ratio_nmac": weighted_share(flown, left),
           "mdp_nmac": sum(f.law_event for f in flown),
           "mdp_risk_ratio_nmac": weighted_share(flown, [f.law_event for f in flown]), "unresolvable": unresolvable}
    if as_json:
        print(json.dumps(out))
    else:
        print(f"{len(flown)} unequipped NMACs; vertical-only from the mdp law's take-over with perfect knowledge: "
              f"{out['bound_nmac']} left (NMAC risk ratio {out['bound_risk_ratio_nmac']:.3f}); the mdp law: "
              f"{out['mdp_nmac']} ({out['mdp_risk_ratio_nmac']:.3f}). Unresolvable: {', '.join(unresolvable)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
