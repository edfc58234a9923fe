"""Fly the SITL encounters once and print each one's closest approach (the table in docs/SITL.md):

    python tests/sitl/fly.py [--config FILE] [--speedup K]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import harness as h  # noqa: E402
import encounters  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", help="the service's config (default: the embedded default)")
    ap.add_argument("--speedup", type=float, default=h.speedup())
    ap.add_argument("--only", help="comma-separated encounter names")
    args = ap.parse_args()
    exe = h.binary()
    if exe is None:
        print("no SITL: set DAA_SITL_ARDUCOPTER", file=sys.stderr)
        return 2
    names = args.only.split(",") if args.only else list(encounters.ENCOUNTERS)
    base = Path(args.config).read_text() if args.config else ""
    t_wall = time.monotonic()
    with encounters.Flight(exe, 0, args.speedup, base) as flight:
        print(f"airborne in AUTO after {time.monotonic() - t_wall:.0f} s wall, SITL t {flight.gcs.t_s:.0f} s")
        print(h.ROW_HEADER)
        for name in names:
            out = flight.fly(name)
            print(out.row(), flush=True)
        print(f"wall {time.monotonic() - t_wall:.0f} s, SITL {flight.gcs.t_s:.0f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
