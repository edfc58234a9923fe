"""`daa-service bands` against what NASA DAIDALUS's DaidalusBatch printed for the public scenarios.

Goldens: tests/daidalus/bands/*.jsonl.gz, condensed from the shared reference/daidalus/bands/*.txt by
tests/daidalus/bands/make_goldens.py (its docstring gives the format). For every time step and each of the four
dimensions: the region of the ownship's value identical, the same bands with every boundary within one
configured step, resolutions within one step (or both absent / both infinite), the same preferred direction and
recovery N factor, recovery time within a millisecond — on every time step of every file, with and without
hysteresis (the issue asked for 99 %; every step agrees). The files run two at a time (they are independent
and the suite is otherwise serial).
"""

from __future__ import annotations

import gzip
import json
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import pytest

from daa_service.detection import daidalus_bands as bands
from daa_service.detection.daidalus import DaidalusFormatError
from daidalus.differential import our_bands, step_disagreements  # tests/daidalus/: the one comparison

HERE = Path(__file__).parent / "daidalus"


def _with_sum(conf: str) -> bool:  # the SUM bands golden waits for SUM in the bands (the alerting has it)
    return conf.endswith("_SUM") and not conf.endswith("no_SUM")


GOLDENS = sorted(p for p in (HERE / "bands").glob("*.jsonl.gz")
                 if (HERE / "configs" / (p.name.removesuffix(".jsonl.gz").split("__")[1] + ".conf")).exists()
                 and not _with_sum(p.name.removesuffix(".jsonl.gz").split("__")[1]))


def disagreements(golden: Path, tmp: Path, scenario_file: Path | None = None) -> tuple[int, list[str]]:
    """Run the command on the golden's scenario (or ``scenario_file``) and config; the time steps (with a
    reason) that disagree."""
    scenario, conf, *rest = golden.name.removesuffix(".jsonl.gz").split("__")
    out = tmp / (golden.name + ".out.jsonl")
    steps = bands.bands_command(str(HERE / "configs" / f"{conf}.conf"),
                                str(scenario_file or HERE / "scenarios" / f"{scenario}.daa"),
                                str(out), nohys=rest == ["nohys"], ownship=None)
    ours = our_bands(out)
    reference = [json.loads(line) for line in gzip.open(golden, "rt")]
    assert steps == len(reference), f"{steps} time steps, DaidalusBatch printed {len(reference)}"
    bad = []
    for ref in reference:
        why = step_disagreements(ref, ours)
        if why:
            bad.append(f"t={ref['time']}: " + "; ".join(f"{kind} {detail}" for kind, detail in why))
    return len(reference), bad


def test_every_public_scenario_agrees_with_daidalus_batch(tmp_path):
    assert len(GOLDENS) >= 13, "the golden files are missing"
    with ProcessPoolExecutor(2) as pool:
        results = list(pool.map(disagreements, GOLDENS, [tmp_path] * len(GOLDENS)))
    failures = []
    for golden, (n, bad) in zip(GOLDENS, results):
        if bad:
            failures.append(f"{golden.name}: {len(bad)} of {n} time steps disagree, first: {bad[:3]}")
    assert not failures, "\n".join(failures)


def test_the_comparison_fails_when_the_encounter_changes(tmp_path):
    """Shift the intruder 0.01° west (≈ 0.45 nmi closer) and the bands no longer match DaidalusBatch's."""
    golden = HERE / "bands" / "H0_0_120__DO_365A_no_SUM__nohys.jsonl.gz"
    lines = (HERE / "scenarios" / "H0_0_120.daa").read_text().splitlines()
    for i, line in enumerate(lines):
        cells = [c.strip() for c in line.split(",")]
        if cells[0] == "Intruder":
            cells[2] = f"{float(cells[2]) - 0.01:.6f}"
            lines[i] = ", ".join(cells)
    moved = tmp_path / "H0_moved.daa"
    moved.write_text("\n".join(lines) + "\n")
    n, bad = disagreements(golden, tmp_path, moved)
    assert len(bad) > 0.05 * n


def test_configs_it_cannot_honour_are_refused_naming_the_line(tmp_path):
    conf = (HERE / "configs" / "DO_365A_no_SUM.conf").read_text()
    bad = tmp_path / "crit.conf"
    bad.write_text(conf.replace("conflict_crit = false", "conflict_crit = true"))
    with pytest.raises(DaidalusFormatError, match=r"crit.conf:\d+: conflict_crit = true"):
        bands.load_bands_conf(bad)
    inst = tmp_path / "inst.conf"
    inst.write_text(conf.replace("turn_rate = 3.0 [deg/s]", "turn_rate = 0.0 [deg/s]"))
    with pytest.raises(DaidalusFormatError, match="instantaneous bands"):
        bands.load_bands_conf(inst)
    sum_ = tmp_path / "sum.conf"
    sum_.write_text(conf.replace("ACCoRD.WCV_TAUMOD\n", "ACCoRD.WCV_TAUMOD_SUM\n", 1))
    with pytest.raises(DaidalusFormatError, match=r"sum.conf:\d+: .*sensor-uncertainty mitigation is not applied"):
        bands.load_bands_conf(sum_)
    nan = tmp_path / "nan.conf"
    nan.write_text(conf.replace("step_hdir = 1.0 [deg]", "step_hdir = NaN [deg]"))
    with pytest.raises(DaidalusFormatError, match=r"nan.conf:\d+: step_hdir"):
        bands.load_bands_conf(nan)


def test_the_command_writes_one_documented_row_per_step_and_dimension(tmp_path):
    from daa_service.cli import main

    out = tmp_path / "h1.jsonl"
    assert main(["bands", "--conf", str(HERE / "configs" / "DO_365A_no_SUM.conf"), "--dimensions", "hdir,vs",
                 str(HERE / "scenarios" / "C1_0_120.daa"), "-o", str(out)]) == 0
    rows = [json.loads(line) for line in out.read_text().splitlines()]
    assert len(rows) == 2 * 121
    assert {r["dimension"] for r in rows} == {"hdir", "vs"}
    first = rows[0]
    assert set(first) == {"time_s", "ownship", "dimension", "unit", "value", "region", "bands", "resolution_up",
                          "resolution_down", "preferred", "recovery"}
    assert first["unit"] == "deg" and first["bands"][0][0] == 0.0 and first["bands"][-1][1] == 360.0
    assert set(first["recovery"]) == {"time_s", "horizontal_nmi", "vertical_ft", "nfactor"}
