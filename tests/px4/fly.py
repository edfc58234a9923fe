"""Fly the PX4 SITL encounters once and print each one's closest approach (the table in docs/PX4.md):

    python tests/px4/fly.py [--config FILE] [--speedup K]
"""

from __future__ import annotations

import argparse
import sys
import time
import tomllib
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import px4_harness as h  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", default=str(h.ROOT / "configs" / "px4-sitl.toml"),
                    help="the service's config (default: configs/px4-sitl.toml)")
    ap.add_argument("--speedup", type=float, default=5.0, help="PX4_SIM_SPEED_FACTOR (default 5)")
    ap.add_argument("--instance", type=int, default=6, help="PX4 instance (default 6)")
    args = ap.parse_args()
    dist = h.distribution()
    if dist is None:
        print("no PX4 SITL: set DAA_PX4_SITL or put one in shared/px4 beside the project", file=sys.stderr)
        return 2
    cfg = tomllib.loads(Path(args.config).read_text())
    t0 = time.monotonic()
    with h.Flight(dist, args.instance, args.speedup, cfg) as flight:
        print(h.ROW_HEADER, flush=True)
        for name in h.ENCOUNTERS:
            if name == "pilot hold":
                continue  # a fault, not an encounter to tabulate
            out = flight.fly(name)
            print(out.row(), flush=True)
    print(f"({time.monotonic() - t0:.0f} s wall, PX4 at {args.speedup:g}×, daa-service exited {flight.service_rc})",
          file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
