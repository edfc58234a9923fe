"""Condense DaidalusBatch's printed bands (the shared reference/daidalus/bands/*.txt) into the golden files here.

Run from the repository root: ``python tests/daidalus/bands/make_goldens.py ../shared/reference/daidalus/bands``.
Each output line is one time step: ``{"time": s, "hdir"|"hs"|"vs"|"alt": {"value", "region", "bands":
[[lo, hi, region], ...], "res": [up/right, down/left], "preferred_up", "recovery": [time, h, v, nfactor]}}``,
in the units DaidalusBatch printed (deg, knot, fpm, ft; recovery h in nmi, v in ft). NaN and ±infinity are JSON's
``NaN``/``Infinity`` (Python reads them).
"""

from __future__ import annotations

import gzip
import json
import re
import sys
from pathlib import Path

DIMS = {"Horizontal Direction": "hdir", "Horizontal Speed": "hs", "Vertical Speed": "vs", "Altitude": "alt"}
_NUM = r"(-?infty|NaN|-?[0-9.]+(?:E-?[0-9]+)?)"


def _num(text: str) -> float:
    return {"infty": float("inf"), "-infty": float("-inf"), "NaN": float("nan")}.get(text, None) or float(text)


def parse(path: Path) -> list[dict]:
    steps: list[dict] = []
    dim = None
    for line in path.read_text().splitlines():
        if m := re.match(r"Time: " + _NUM, line):
            steps.append({"time": _num(m[1])})
            continue
        if not steps:
            continue
        step = steps[-1]
        if m := re.match(r"Ownship (Horizontal Direction|Horizontal Speed|Vertical Speed|Altitude): " + _NUM, line):
            dim = DIMS[m[1]]
            step[dim] = {"value": _num(m[2]), "bands": [], "res": [None, None], "recovery": [None] * 4}
        elif dim is None:
            continue
        elif m := re.match(r"Region of Current .*: (\w+)", line):
            step[dim]["region"] = m[1]
        elif m := re.match(r"  \[" + _NUM + r" \[[^]]*\], " + _NUM + r" \[[^]]*\]\] (\w+)", line):
            step[dim]["bands"].append([_num(m[1]), _num(m[2]), m[3]])
        elif m := re.match(r".* Resolution \((right|up)\): " + _NUM, line):
            step[dim]["res"][0] = _num(m[2])
        elif m := re.match(r".* Resolution \((left|down)\): " + _NUM, line):
            step[dim]["res"][1] = _num(m[2])
        elif m := re.match(r"Preferred .*: (\w+)", line):
            step[dim]["preferred_up"] = m[1] in ("right", "up")
        elif m := re.match(r"  Time to Recovery: " + _NUM, line):
            step[dim]["recovery"][0] = _num(m[1])
        elif m := re.match(r"  Recovery Horizontal Distance: " + _NUM, line):
            step[dim]["recovery"][1] = _num(m[1])
        elif m := re.match(r"  Recovery Vertical Distance: " + _NUM, line):
            step[dim]["recovery"][2] = _num(m[1])
        elif m := re.match(r"  Recovery N Factor: (-?\d+)", line):
            step[dim]["recovery"][3] = int(m[1])
    return steps


def main(src: str) -> None:
    here = Path(__file__).parent
    for txt in sorted(Path(src).glob("*.txt")):
        out = here / (txt.stem + ".jsonl.gz")
        with gzip.open(out, "wt", compresslevel=9) as f:
            f.writelines(json.dumps(s) + "\n" for s in parse(txt))
        print(out.name, out.stat().st_size)


if __name__ == "__main__":
    main(sys.argv[1])
