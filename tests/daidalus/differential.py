"""`daa-service alerting` against NASA's DaidalusAlerting on fresh scenarios, side by side (not in the suite: it
needs a DAIDALUS binary, see make_expected.sh for building one).

    python tests/daidalus/differential.py --daidalus PATH/DaidalusAlerting DIR [DIR ...] [--count N] [--merge K]
    python tests/daidalus/differential.py --batch PATH/DaidalusBatch --confs A.conf,B.conf DIR [...] [--count N]

Every ``.daa`` file of each DIR (the first N) × every configuration in tests/daidalus/configs, with and without
hysteresis: DaidalusAlerting's CSV and ours (the command's own function, in-process) compared as the golden tests
compare them — keys and alert level identical, times to volume within 0.1 s, every other column to the printed
precision. ``--merge K``: also each run of K consecutive files flown as one scenario (the first file's ownship,
every file's traffic, renamed), for several intruders per time step. Prints one JSON line of totals and the
cases that differ. Encounters from ``daa-service encounters generate`` are in DAIDALUS's format.

``--batch``: `daa-service bands` against DaidalusBatch instead, judged as tests/test_daidalus_bands.py judges
the goldens (regions identical, bands and resolutions within one step, preferred direction, recovery); kinematic
configurations only (``--confs``, default DO_365A_no_SUM: CD3D and TCAS3D ask for instantaneous bands).
"""

from __future__ import annotations

import argparse
import json
import math
import subprocess
import tempfile
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

from daa_service.detection.daidalus_alerting import alerting_command

CONFS = sorted((Path(__file__).parent / "configs").glob("*.conf"))


def _num(x: str) -> float:
    return math.inf if x == "infty" else float(x)


def _rows(p: Path) -> tuple[list[list[str]], str]:
    lines = p.read_text().splitlines()
    return [[c.strip() for c in ln.split(",")] for ln in lines[2:]], lines[0]


def differences(want_path: Path, got_path: Path) -> dict[str, int]:
    """Rows missing or extra; rows whose keys or level differ; times to volume beyond 0.1 s; other cells beyond
    the printed precision (text cells, as the DTA's, exactly). Columns are found by the header's names."""
    want, head = _rows(want_path)
    got, got_head = _rows(got_path)
    d = {"rows": 0, "level": 0, "time_to_volume": 0, "other": 0}
    names, got_names = [c.strip() for c in head.split(",")], [c.strip() for c in got_head.split(",")]
    if names != got_names:
        d["other"] = max(len(want), 1)  # a different layout: every row differs
        return d
    if len(want) != len(got):
        return {**d, "rows": abs(len(want) - len(got))}
    ttv = [k for k, n in enumerate(names) if n.startswith("Time to Volume")]
    for a, b in zip(want, got):
        d["level"] += a[:5] != b[:5]
        d["time_to_volume"] += sum(not (_num(a[k]) == _num(b[k]) == math.inf or abs(_num(a[k]) - _num(b[k])) <= 0.1)
                                   for k in ttv)
        for k in range(5, len(a)):
            if k in ttv:
                continue
            if a[k] == "" or b[k] == "" or not _numeric(a[k]):
                d["other"] += a[k] != b[k]
            else:
                x, y = _num(a[k]), _num(b[k])
                d["other"] += not (x == y or abs(x - y) <= max(2e-6, 1e-5 * abs(x)))
    return d


def _numeric(x: str) -> bool:
    try:
        _num(x)
    except ValueError:
        return False
    return True


def merged(files: list[Path], out: Path) -> Path:
    """One scenario: the first file's ownship and every file's traffic (renamed), grouped by time."""
    def parse(p: Path):
        lines = [ln for ln in p.read_text().splitlines() if ln.strip() and not ln.lstrip().startswith("#")]
        cols = [c.strip().lower() for c in lines[0].split(",")]
        return lines[0], lines[1], [ln.split(",") for ln in lines[2:]], cols.index("time"), cols.index("name")
    head, units, _, t_col, n_col = parse(files[0])
    by_t: dict[float, list[list[str]]] = {}
    for j, f in enumerate(files):
        _, _, rows, tc, nc = parse(f)
        owner = rows[0][nc].strip()
        for r in rows:
            if j and r[nc].strip() == owner:
                continue
            if j:
                r = list(r)
                r[nc] = f"f{j}_{r[nc].strip()}"
            by_t.setdefault(float(r[tc]), []).append(r)
    owner = parse(files[0])[2][0][n_col].strip()
    with open(out, "w") as fh:
        fh.write(f"{head}\n{units}\n")
        for t in sorted(by_t):
            rows = sorted(by_t[t], key=lambda r: r[n_col].strip() != owner)
            if rows[0][n_col].strip() == owner:
                fh.write("".join(",".join(r) + "\n" for r in rows))
    return out


STEP = {"hdir": 1.0, "hs": 5.0, "vs": 100.0, "alt": 100.0}  # the configurations' steps, in the printed units


def _value(x) -> float:
    return {None: math.nan, "inf": math.inf, "-inf": -math.inf}.get(x, x) if not isinstance(x, float) else x


def _close(got: float, want: float, tol: float) -> bool:
    if math.isfinite(got) and math.isfinite(want):
        return abs(got - want) <= tol
    return (math.isnan(got) and math.isnan(want)) or got == want


def step_disagreements(ref: dict, ours: dict) -> list[tuple[str, str]]:
    """One time step of DaidalusBatch's bands (``make_goldens`` format) against ours (``ours``: our JSON rows by
    (time, dimension)): (kind, detail) per disagreement — the region of the current value, the bands within one
    step, the resolutions within one step, the preferred direction, the recovery N factor and time (1 ms)."""
    why = []
    for dim, tol in STEP.items():
        if dim not in ref:
            continue
        got, want, tol = ours[(ref["time"], dim)], ref[dim], tol * 1.0001
        if got["region"] != want.get("region"):
            why.append((f"{dim} region", f"{got['region']} ≠ {want.get('region')}"))
        gb, wb = got["bands"], want["bands"]
        if len(gb) != len(wb) or any(g[2] != w[2] or abs(g[0] - w[0]) > tol or abs(g[1] - w[1]) > tol
                                     for g, w in zip(gb, wb)):
            why.append((f"{dim} bands", f"{gb} ≠ {wb}"))
        for key, w in zip(("resolution_up", "resolution_down"), want["res"]):
            if not _close(_value(got[key]), _value(w), tol):
                why.append((f"{dim} {key}", f"{got[key]} ≠ {w}"))
        if (got["preferred"] in ("up", "right")) != want.get("preferred_up"):
            why.append((f"{dim} preferred", got["preferred"]))
        if got["recovery"]["nfactor"] != want["recovery"][3] or \
                not _close(_value(got["recovery"]["time_s"]), _value(want["recovery"][0]), 1e-3):
            why.append((f"{dim} recovery", f"{got['recovery']} ≠ {want['recovery']}"))
    return why


def our_bands(jsonl: Path) -> dict[tuple[float, str], dict]:
    """`daa-service bands` output by (time, dimension)."""
    rows = (json.loads(line) for line in jsonl.read_text().splitlines())
    return {(r["time_s"], r["dimension"]): r for r in rows}


def bands_disagreements(batch_txt: Path, ours_jsonl: Path) -> dict[str, int]:
    """Per kind of disagreement, the time steps that have it (DaidalusBatch's printout against ours)."""
    import sys

    sys.path.insert(0, str(Path(__file__).parent / "bands"))
    from make_goldens import parse

    ours = our_bands(ours_jsonl)
    kinds: dict[str, int] = {"steps": 0, "steps_disagreeing": 0}
    for ref in parse(batch_txt):
        why = {kind for kind, _ in step_disagreements(ref, ours)}
        kinds["steps"] += 1
        kinds["steps_disagreeing"] += bool(why)
        for w in why:
            kinds[w] = kinds.get(w, 0) + 1
    return kinds


def run_bands(batch: str, confs: list[Path], scenarios: list[Path], tmp: Path) -> None:
    from daa_service.detection.daidalus_bands import bands_command

    jobs = [(s, c, nohys, tmp / f"{s.parent.name}_{s.stem}__{c.stem}{'__nohys' if nohys else ''}")
            for s in scenarios for c in confs for nohys in (False, True)]

    def theirs(job) -> None:
        s, c, nohys, out = job
        subprocess.run([batch, *(["--nohysteresis"] if nohys else []), "--config", str(c), "--out",
                        str(out.with_suffix(".txt")), str(s)], capture_output=True, check=True)

    with ThreadPoolExecutor(2) as ex:
        list(ex.map(theirs, jobs))
    totals: dict[str, int] = {"scenarios": len(scenarios), "pairs": 0}
    differing = []
    for s, c, nohys, out in jobs:
        bands_command(str(c), str(s), str(out.with_suffix(".jsonl")), nohys=nohys, ownship=None)
        kinds = bands_disagreements(out.with_suffix(".txt"), out.with_suffix(".jsonl"))
        totals["pairs"] += 1
        for k, n in kinds.items():
            totals[k] = totals.get(k, 0) + n
        if kinds["steps_disagreeing"]:
            differing.append({"case": out.name, **kinds})
    print(json.dumps(totals))
    for case in differing:
        print(json.dumps(case))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    tool = ap.add_mutually_exclusive_group(required=True)
    tool.add_argument("--daidalus", help="the DaidalusAlerting binary (alerting)")
    tool.add_argument("--batch", help="the DaidalusBatch binary (bands)")
    ap.add_argument("--confs", help="comma-separated .conf files (default: --daidalus every one in "
                                    "tests/daidalus/configs, --batch DO_365A_no_SUM)")
    ap.add_argument("dirs", nargs="+", type=Path)
    ap.add_argument("--count", type=int, default=100, help="files per directory (default 100)")
    ap.add_argument("--merge", type=int, default=0, help="also K consecutive files as one scenario")
    args = ap.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="daidalus-diff-"))
    scenarios = []
    for d in args.dirs:
        files = sorted(d.glob("*.daa"))[:args.count]
        scenarios += files
        if args.merge > 1:
            scenarios += [merged(files[i:i + args.merge], tmp / f"{d.name}_merged{i:04d}.daa")
                          for i in range(0, len(files) - args.merge + 1, args.merge)]
    def out_name(s: Path, c: Path, nohys: bool) -> str:
        return f"{s.stem if s.parent == tmp else s.parent.name + '_' + s.stem}__{c.stem}{'__nohys' if nohys else ''}"

    if args.batch:
        confs = [Path(c) for c in args.confs.split(",")] if args.confs else \
            [Path(__file__).parent / "configs" / "DO_365A_no_SUM.conf"]
        run_bands(args.batch, confs, scenarios, tmp)
        return
    confs = [Path(c) for c in args.confs.split(",")] if args.confs else CONFS
    jobs = [(s, c, nohys, tmp / f"{out_name(s, c, nohys)}.csv")
            for s in scenarios for c in confs for nohys in (False, True)]

    def theirs(job) -> None:
        s, c, nohys, out = job
        subprocess.run([args.daidalus, *(["--nohystereis"] if nohys else []), "--config", str(c), "--output",
                        str(out), str(s)], capture_output=True, check=True)

    with ThreadPoolExecutor(2) as ex:
        list(ex.map(theirs, jobs))
    totals = {"scenarios": len(scenarios), "pairs": 0, "rows": 0, "rows_differing": 0, "level": 0,
              "time_to_volume": 0, "other": 0}
    differing = []
    for s, c, nohys, out in jobs:
        ours = out.with_suffix(".ours.csv")
        alerting_command(str(c), str(s), str(ours), nohys, None)
        d = differences(out, ours)
        totals["pairs"] += 1
        totals["rows"] += len(_rows(out)[0])
        totals["rows_differing"] += d["rows"]
        for k in ("level", "time_to_volume", "other"):
            totals[k] += d[k]
        if any(d.values()):
            differing.append({"case": out.stem, **d})
    print(json.dumps(totals))
    for case in differing:
        print(json.dumps(case))


if __name__ == "__main__":
    main()
