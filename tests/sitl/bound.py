"""How much well clear each SITL encounter allows at all (the "fewest losses the geometry allows" of issue 20):

    python tests/sitl/bound.py [--config FILE] [--json]

Each encounter of ``encounters.ENCOUNTERS`` is laid out as the SITL flies it — the ownship on a straight
10 m/s leg at 100 m, each intruder placed by ``harness.place`` — and handed to the evaluation's perfect-knowledge
escape bound (``daa_service.evaluation.escape_bound.escapes``: 324 constant velocity commands flown through the
GUIDED response fitted to this SITL, ceiling and floor kept). Printed per encounter: whether any of them keeps
small-UAS well clear from the moment the intruder appears, and the latest take-over time (seconds after it
appears, to 0.5 s) from which one still does. A service that takes over later than that, or an encounter with
none even at once, loses well clear whatever it flies; the measured take-over times are in docs/SITL.md.
Needs no SITL.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import encounters  # noqa: E402
import harness as h  # noqa: E402

from daa_service import config as config_mod  # noqa: E402
from daa_service.evaluation import encounters as E  # noqa: E402
from daa_service.evaluation.escape_bound import escapes  # noqa: E402
from daa_service.sim.dynamics import Response  # noqa: E402

OWN_SPEED_MPS = 10.0  # ArduCopter's WPNAV_SPEED, the racetrack's cruise
AFTER_CPA_S = 40.0  # flown on past the closest approach (an escape must not lose it on the way back either)


def layout(name: str) -> E.Encounter:
    """The encounter in the evaluation's frame: t = 0 when the intruders are placed."""
    specs = encounters.ENCOUNTERS[name]
    t = np.arange(0.0, max(s.t_cpa_s for s in specs) + AFTER_CPA_S, 0.5)
    own_v = np.array([OWN_SPEED_MPS, 0.0, 0.0])
    own = E.Aircraft("ownship", t, np.column_stack([OWN_SPEED_MPS * t, 0 * t, -encounters.ALT_M + 0 * t]),
                     np.tile(own_v, (len(t), 1)))
    here = h.Sample(0.0, 0.0, 0.0, encounters.ALT_M, OWN_SPEED_MPS, 0.0, 0.0)
    intruders = []
    for s in specs:
        f = h.place(s, 0.0, here)
        intruders.append(E.Aircraft(s.callsign, t, f.start + np.outer(t, f.vel), np.tile(f.vel, (len(t), 1)), 1))
    return E.Encounter(name, own, tuple(intruders), E.HOME)


def latest_escape_s(enc: E.Encounter, cfg, r: Response, step_s: float = 0.5) -> float | None:
    """The latest take-over (after the intruders appear) from which a constant escape keeps well clear; None if
    none does even at once. Escapability only shrinks with a later start here (straight-line traffic), so a
    bisection over the take-over time finds it."""
    if not escapes(enc, 0.0, cfg, r):
        return None
    lo, hi = 0.0, float(min(s.t_cpa_s for s in encounters.ENCOUNTERS[enc.name]))
    while hi - lo > step_s:
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if escapes(enc, mid, cfg, r) else (lo, mid)
    return lo


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", help="the service's config (default: the embedded default)")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    cfg, r = config_mod.load(args.config), Response.recorded()
    rows = {name: latest_escape_s(layout(name), cfg, r) for name in encounters.ENCOUNTERS}
    if args.json:
        print(json.dumps(rows))
        return 0
    print("| encounter | any escape from its appearance | latest take-over that still escapes |")
    print("|---|---|---|")
    for name, t in rows.items():
        print(f"| {name} | {'yes' if t is not None else 'no'} | {'—' if t is None else f'{t:.1f} s'} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
