"""Golden tests: `daa-service alerting` against what NASA DAIDALUS itself printed (tests/daidalus/)."""

import subprocess
import sys
from pathlib import Path

import pytest

from conftest import ROOT
from daa_service.detection.daidalus_alerting import alerting_command

REF = ROOT / "tests" / "daidalus"
CASES = sorted(p.stem for p in (REF / "expected").glob("*.csv"))


def rows(path: Path):
    lines = path.read_text().splitlines()
    return [[c.strip() for c in ln.split(",")] for ln in lines[2:]], lines[:2]


def as_number(x: str) -> float:
    return float("inf") if x == "infty" else float(x)


def compare(want_path: Path, got_path: Path) -> None:
    """Every row's keys and alert level identical, every time to volume within 0.1 s (both infinite alike),
    every text cell (the DTA's) identical, every other column within DAIDALUS's printed precision."""
    want, want_head = rows(want_path)
    got, got_head = rows(got_path)
    names = [c.strip() for c in want_head[0].split(",")]
    assert [c.strip() for c in got_head[0].split(",")] == names
    assert got_head[1].replace(" ", "") == want_head[1].replace(" ", "")  # the units line
    assert len(got) == len(want)
    ttv = {k for k, n in enumerate(names) if n.startswith("Time to Volume")}
    for a, b in zip(want, got):
        assert a[:5] == b[:5], (a[:5], b[:5])  # time, ownship, traffic, alerter, alert level
        for k in range(5, len(a)):
            if k in ttv:
                x, y = as_number(a[k]), as_number(b[k])
                assert (x == y == float("inf")) or abs(x - y) <= 0.1, (a[0], k, a[k], b[k])
            elif a[k] == "" or b[k] == "" or a[k] in ("true", "false") or a[k].isalpha():
                assert a[k] == b[k], (a[0], names[k], a[k], b[k])
            else:  # separations and projected CPA columns agree to DAIDALUS's printed precision
                assert as_number(b[k]) == pytest.approx(as_number(a[k]), rel=1e-5, abs=2e-6), (a[0], names[k])


@pytest.mark.parametrize("case", CASES)
def test_alerting_matches_daidalus(case, tmp_path):
    """Every public scenario × every configuration DAIDALUS ships, with and without hysteresis (in-process:
    the command's own function, the same bytes it writes)."""
    nohys = case.endswith("__nohys")
    scenario, conf = case.removesuffix("__nohys").split("__")
    out = tmp_path / "out.csv"
    alerting_command(str(REF / "configs" / f"{conf}.conf"), str(REF / "scenarios" / f"{scenario}.daa"), str(out),
                     nohys, None)
    compare(REF / "expected" / f"{case}.csv", out)


DTA_CASES = sorted(p.stem for p in (REF / "dta" / "expected").glob("*.csv"))


@pytest.mark.parametrize("case", DTA_CASES)
def test_the_dta_matches_daidalus_columns_and_all(case, tmp_path):
    """DAIDALUS's terminal area (dta_logic ±1, intruder- and ownship-centric, over H1's closest approach and
    around our M3 scenario's ownship): the alerter each aircraft gets, its levels and DaidalusAlerting's DTA
    Active / DTA Guidance / Distance to DTA columns."""
    nohys = case.endswith("__nohys")
    scenario, conf = case.removesuffix("__nohys").split("__")
    out = tmp_path / "out.csv"
    alerting_command(str(REF / "dta" / f"{conf}.conf"), str(REF / "scenarios" / f"{scenario}.daa"), str(out),
                     nohys, None)
    compare(REF / "dta" / "expected" / f"{case}.csv", out)


def test_every_scenario_and_configuration_has_its_daidalus_output():
    """The goldens cover the whole cross product (tests/daidalus/SOURCE.md says how they were made)."""
    scenarios = sorted(p.stem for p in (REF / "scenarios").glob("*.daa"))
    confs = sorted(p.stem for p in (REF / "configs").glob("*.conf"))
    want = sorted(f"{s}__{c}{h}" for s in scenarios for c in confs for h in ("", "__nohys"))
    assert CASES == want and len(confs) == 8


def test_the_command_line_writes_what_daidalus_wrote(tmp_path):
    out = tmp_path / "out.csv"
    cmd = [sys.executable, "-m", "daa_service", "alerting", "--conf", str(REF / "configs" / "DO_365A_SUM.conf"),
           str(REF / "scenarios" / "H1_SUM.daa"), "-o", str(out), "--nohys"]
    run = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stderr
    compare(REF / "expected" / "H1_SUM__DO_365A_SUM__nohys.csv", out)


def test_hysteresis_changes_something_the_golden_files_see():
    """The with/without hysteresis files differ, so the tests above really exercise both paths."""
    with_h, _ = rows(REF / "expected" / "H1__DO_365A_no_SUM.csv")
    without, _ = rows(REF / "expected" / "H1__DO_365A_no_SUM__nohys.csv")
    assert [r[4] for r in with_h] != [r[4] for r in without]
