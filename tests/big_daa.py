"""Issue 15's memory check, not part of the suite (minutes, and a gigabyte of disk): ``python tests/big_daa.py
[--gb 1] [--dir /tmp]`` writes a synthetic .daa of that size (200 intruders, time-ordered), runs ``daa-service
alerting`` on it and on a copy cut short mid-line, each as its own process, and prints rows, seconds and the
process's peak memory (its own VmHWM: the command alone). Target: ≤ 300 MB for any size; the cut file a one-line
error naming its last line, exit 2."""

from __future__ import annotations

import argparse
import subprocess
import sys
import time
from importlib import resources
from pathlib import Path

from daa_service.bench import _PEAK_RSS_RUNNER as _RUN  # the command, then its peak memory (VmHWM) on stderr
from daa_service.bench import synthetic_daa


def run(daa: Path, conf: str) -> dict:
    t0 = time.perf_counter()
    out = subprocess.run([sys.executable, "-c", _RUN, "alerting", "--conf", conf, str(daa), "-o", str(daa) + ".csv"],
                         capture_output=True, text=True)
    lines = out.stderr.strip().splitlines()
    return {"file": str(daa), "bytes": daa.stat().st_size, "exit": out.returncode,
            "seconds": round(time.perf_counter() - t0, 1), "peak_rss_mb": round(int(lines[-1]) / 1024, 1),
            "said": (out.stdout.strip() or (lines[-2] if len(lines) > 1 else "")).splitlines()[-1:]}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--gb", type=float, default=1.0)
    ap.add_argument("--dir", default="/tmp")
    args = ap.parse_args()
    big = Path(args.dir) / "daa_big.daa"
    steps = int(args.gb * 1e9 / (201 * 97))  # about 97 bytes a row
    synthetic_daa(big, intruders=200, steps=steps)
    cut = Path(args.dir) / "daa_big_cut.daa"
    with open(big, "rb") as src, open(cut, "wb") as dst:
        left = int(big.stat().st_size * 0.7)
        while left > 0:
            block = src.read(min(left, 1 << 24))
            dst.write(block)
            left -= len(block)
    conf = str(resources.files("daa_service.presets").joinpath("alerting/DO_365A.conf"))
    for daa in (big, cut):
        print(run(daa, conf))
    for p in (big, cut, Path(str(big) + ".csv"), Path(str(cut) + ".csv")):
        p.unlink(missing_ok=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
