"""Golden tests: `daa-service alerting` against what NASA DAIDALUS itself printed (tests/daidalus/)."""

import subprocess
import sys
from pathlib import Path

import pytest

from conftest import ROOT

REF = ROOT / "tests" / "daidalus"
CASES = sorted(p.stem for p in (REF / "expected").glob("*.csv"))


def rows(path: Path):
    lines = path.read_text().splitlines()
    return [[c.strip() for c in ln.split(",")] for ln in lines[2:]], lines[:2]


def as_number(x: str) -> float:
    return float("inf") if x == "infty" else float(x)


@pytest.mark.parametrize("case", CASES)
def test_alerting_matches_daidalus(case, tmp_path):
    nohys = case.endswith("__nohys")
    scenario, conf = case.removesuffix("__nohys").split("__")
    out = tmp_path / "out.csv"
    cmd = [sys.executable, "-m", "daa_service", "alerting", "--conf", str(REF / "configs" / f"{conf}.conf"),
           str(REF / "scenarios" / f"{scenario}.daa"), "-o", str(out)] + (["--nohys"] if nohys else [])
    run = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stderr
    want, want_head = rows(REF / "expected" / f"{case}.csv")
    got, got_head = rows(out)
    assert [c.strip() for c in got_head[0].split(",")] == [c.strip() for c in want_head[0].split(",")]
    assert len(got) == len(want)
    levels_same = sum(a[4] == b[4] for a, b in zip(want, got)) / len(want)
    assert levels_same >= 0.995
    n_levels = sum(1 for c in want_head[0].split(",") if "Time to Volume" in c)
    for a, b in zip(want, got):
        assert a[:4] == b[:4]  # time, ownship, traffic, alerter
        for k in range(5, 5 + n_levels):
            x, y = as_number(a[k]), as_number(b[k])
            assert (x == y == float("inf")) or abs(x - y) <= 0.1, (a[0], k, a[k], b[k])
        # separations and projected CPA columns agree to DAIDALUS's printed precision
        for k in range(5 + n_levels, len(a)):
            if a[k] == "" or b[k] == "":
                assert a[k] == b[k], (a[0], k, a[k], b[k])
            else:
                assert as_number(b[k]) == pytest.approx(as_number(a[k]), rel=1e-5, abs=2e-6), (a[0], k)


def test_hysteresis_changes_something_the_golden_files_see():
    """The with/without hysteresis files differ, so the tests above really exercise both paths."""
    with_h, _ = rows(REF / "expected" / "H1__DO_365A_no_SUM.csv")
    without, _ = rows(REF / "expected" / "H1__DO_365A_no_SUM__nohys.csv")
    assert [r[4] for r in with_h] != [r[4] for r in without]
