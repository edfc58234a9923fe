"""Closed-loop evaluation: metrics with known answers, the generator, .daa round trips, risk ratios, the eval
command on a process pool and on a Dask LocalCluster."""

from __future__ import annotations

import csv
import io
import json
import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from daa_service import config as config_mod
from daa_service.cli import main
from daa_service.decision import TRIGGERS
from daa_service.evaluation import encounters as E
from daa_service.evaluation import evaluate, metrics
from daa_service.evaluation.closed_loop import LoopSpec, fly_equipped

HERE = Path(__file__).parent


# -- metrics on hand-made geometry ----------------------------------------------------------------------------
def test_a_fast_crossing_between_two_samples_is_still_an_nmac():
    # 2 km in one step, straight through the ownship: the samples never come near, the segment does.
    rel = np.array([[1000.0, 5.0, 0.0], [-1000.0, 5.0, 0.0]])
    h, v, _ = metrics.min_horizontal(rel)
    assert h == pytest.approx(5.0) and v == 0.0
    assert metrics.cylinder_violated(rel, metrics.NMAC)
    assert metrics.cylinder_violated(rel, metrics.SUAS_WELL_CLEAR)


@pytest.mark.parametrize("offset, vertical, nmac, lowc", [
    ([0, 200, 0], 0.0, False, True),  # 200 m abeam: outside 500 ft, inside 2000 ft
    ([0, 100, 0], 0.0, True, True),
    ([0, 0, 0], 40.0, False, True),  # overhead 40 m: outside 100 ft, inside 250 ft
    ([0, 0, 0], 80.0, False, False),  # 80 m above: outside 250 ft
    ([0, 700, 0], 0.0, False, False),
])
def test_cylinders_on_straight_passes(offset, vertical, nmac, lowc):
    t = np.linspace(-30, 30, 61)
    rel = np.column_stack([-40.0 * t, np.zeros_like(t), np.full_like(t, -vertical)]) + np.array(offset, float)
    assert metrics.cylinder_violated(rel, metrics.NMAC) is nmac
    assert metrics.cylinder_violated(rel, metrics.SUAS_WELL_CLEAR) is lowc
    h, v, _ = metrics.min_horizontal(rel)
    assert h == pytest.approx(np.hypot(*offset[:2]), abs=1e-9) and v == pytest.approx(vertical)


def test_dwc_is_the_do365_taumod_test():
    # 1.5 nmi away closing head-on at 100 m/s: modified tau = (DTHR² − r²)/(s·v) ≈ 23 s < 35 s → violation.
    rel = np.array([[2778.0, 0.0, 0.0]])
    assert metrics.dwc_violated(rel, np.array([[-100.0, 0.0, 0.0]]))
    assert not metrics.dwc_violated(rel, np.array([[100.0, 0.0, 0.0]]))  # opening
    assert not metrics.dwc_violated(rel + [0, 0, 200.0], np.array([[-100.0, 0.0, 0.0]]))  # 200 m > 450 ft below


def test_manoeuvre_cost():
    path = np.array([[0.0, 0, 0], [1000.0, 0, 0]])
    flown = np.array([[0.0, 0, 0], [500.0, 50.0, 0], [1000.0, 0, 0]])
    assert metrics.lateral_deviation(flown, path).max() == pytest.approx(50.0)
    assert metrics.extra_path_m(flown, path) == pytest.approx(2 * math.hypot(500, 50) - 1000)
    assert metrics.extra_path_m(path, path) == 0.0


def test_weighted_risk_ratio_and_its_interval_on_a_toy_set():
    rng = np.random.default_rng(0)
    w = np.array([1.0, 1.0, 2.0, 4.0])
    un = np.array([1, 1, 1, 0])
    eq = np.array([0, 0, 1, 0])
    rr = metrics.risk_ratio(eq, un, w, rng)
    assert rr.value == pytest.approx(2.0 / 4.0)  # weights count: the one failure weighs half of all unequipped risk
    assert rr.low <= rr.value <= rr.high and rr.high <= 1.0
    assert math.isnan(metrics.risk_ratio(eq, np.zeros(4), w, rng).value)  # no unequipped risk: undefined


# -- generator and files --------------------------------------------------------------------------------------
def test_generated_sets_are_reproducible_and_fly_their_declared_geometry():
    a, b = E.generate(30, 7), E.generate(30, 7)
    for x, y in zip(a, b):
        assert x.params == y.params and x.weight == y.weight
        np.testing.assert_array_equal(x.intruders[0].pos_m, y.intruders[0].pos_m)
    assert E.generate(31, 7)[30].params != a[0].params  # extendable: encounter i depends on (seed, i) only
    for enc in a:
        p = enc.params
        intr, own = enc.intruders[0], enc.ownship
        straight = own.t_s >= p["manoeuvre_end_s"]  # after its manoeuvre the intruder flies the declared CPA
        rel = (intr.pos_m - own.pos_m)[straight]
        h, v, _ = metrics.min_horizontal(rel)
        assert h == pytest.approx(p["hmd_m"], abs=0.5)
        assert v == pytest.approx(abs(p["vmd_m"]), abs=0.5)
        own_speed = np.hypot(*own.vel_mps[0, :2])
        assert 10 <= own_speed <= 30
        lo, hi = (40, 80) if p["class"] == "ga" else (10, 30)
        assert lo <= np.linalg.norm(intr.vel_mps[-1]) <= hi


def test_the_airspace_profile_manoeuvres_anywhere_within_its_envelope():
    a, b = E.generate(60, 9, E.AIRSPACE), E.generate(60, 9, E.AIRSPACE)
    for x, y in zip(a, b):
        np.testing.assert_array_equal(x.intruders[0].pos_m, y.intruders[0].pos_m)  # reproducible
    kinds = {e.params["manoeuvre"] for e in a}
    assert kinds == {"straight", "turn", "climb", "combined"}
    starts = [e.params["manoeuvre_start_s"] - e.params["t_cpa_s"] for e in a if e.params["manoeuvre"] != "straight"]
    assert min(starts) < -30 and max(starts) > 0  # long before CPA, and through or after it
    for enc in a:
        p, intr, own = enc.params, enc.intruders[0], enc.ownship
        assert 10 <= np.hypot(*own.vel_mps[0, :2]) <= 25 and 100 <= -own.pos_m[0, 2] <= 120
        gs = np.hypot(intr.vel_mps[:, 0], intr.vel_mps[:, 1])
        assert gs.min() >= 10 - 1e-9 and gs.max() <= 110 + 1e-9
        assert np.abs(intr.vel_mps[:, 2]).max() <= 1500 * 0.3048 / 60 + 1e-9  # ≤ 1500 ft/min
        turn = np.abs(np.diff(np.unwrap(np.arctan2(intr.vel_mps[:, 1], intr.vel_mps[:, 0]))))
        assert np.degrees(turn.max()) <= 3.0 * 1.0 + 1e-6  # ≤ 3°/s at the 1 s step
        if p["manoeuvre"] == "straight" or p["manoeuvre_start_s"] >= p["t_cpa_s"] + 1:
            until = own.t_s <= (p["manoeuvre_start_s"] if p["manoeuvre"] != "straight" else np.inf)
            h, _, _ = metrics.min_horizontal((intr.pos_m - own.pos_m)[until])
            assert h == pytest.approx(p["hmd_m"], abs=0.5)  # untouched through CPA: the designed miss


def test_every_generated_encounter_begins_with_time_before_the_well_clear():
    """Flown on their first velocities, no pair of either profile comes inside the small-UAS well clear sooner
    than the lead after the start (slow overtakes begin earlier); a moved encounter is the drawn one, begun
    earlier along its first velocities, its times shifted with it."""
    from daa_service.detection.cpa import cylinder_interval

    for spec in (E.STANDARD, E.AIRSPACE, E.CLOSE):
        encs = E.generate(400, 1, spec)
        moved = [e for e in encs if e.params["start_moved_s"] > 0]
        assert len(moved) < len(encs) // 10
        assert moved or spec is E.CLOSE  # its GA alone, none drawn so close to the start that it moves
        for e in encs:
            own, intr = e.ownship, e.intruders[0]
            lo, hi = cylinder_interval(intr.pos_m[0] - own.pos_m[0], intr.vel_mps[0] - own.vel_mps[0],
                                       metrics.SUAS_WELL_CLEAR.horizontal_m, metrics.SUAS_WELL_CLEAR.vertical_m)
            assert not (lo < hi and hi > 0 and lo < E.START_LEAD_S - 1e-6), e.name
            assert e.t0_s == 0.0
        for e in moved:
            drawn = E._drawn(np.random.default_rng([1, int(e.name[3:])]), spec, e.name)
            move = e.params["start_moved_s"]
            k = int(round(move / spec.step_s))
            np.testing.assert_allclose(e.intruders[0].pos_m[k:], drawn.intruders[0].pos_m)
            np.testing.assert_allclose(e.ownship.t_s[k:], drawn.ownship.t_s + move)
            assert e.params["t_cpa_s"] == pytest.approx(drawn.params["t_cpa_s"] + move, abs=1e-3)
            np.testing.assert_allclose(np.diff(e.intruders[0].pos_m[:k + 1], axis=0), np.tile(
                e.intruders[0].vel_mps[0] * spec.step_s, (k, 1)), atol=1e-9)  # straight, at its first velocity


def test_importance_weights_are_unbiased():
    w = np.array([e.weight for e in E.generate(600, 3)])
    assert np.mean(w) == pytest.approx(1.0, abs=0.1)  # E[nominal/proposal] = 1
    assert w.min() >= 0


def test_daa_round_trip(tmp_path):
    enc = E.generate(3, 11)[2]
    E.save(enc, tmp_path / "e.daa")
    back = E.load(tmp_path / "e.daa")
    assert back.name == "e" and back.weight == enc.weight and back.params.keys() == enc.params.keys()
    assert back.intruders[0].emitter_type == enc.intruders[0].emitter_type
    for x, y in ((back.ownship, enc.ownship), (back.intruders[0], enc.intruders[0])):
        np.testing.assert_allclose(x.t_s, y.t_s)
        np.testing.assert_allclose(x.pos_m, y.pos_m, atol=1e-3)
        np.testing.assert_allclose(x.vel_mps, y.vel_mps, atol=1e-4)


def test_any_daidalus_file_is_an_encounter():
    enc = E.load(HERE / "daidalus" / "scenarios" / "H1.daa")
    assert enc.ownship.name.lower() == "ownship" and enc.intruders
    assert enc.weight == 1.0
    # the ownship starts at the frame origin; speeds are the file's, in m/s
    np.testing.assert_allclose(enc.ownship.pos_m[0, :2], 0.0, atol=1e-6)
    assert 20 < np.linalg.norm(enc.ownship.vel_mps[0]) < 400


def test_a_malformed_weight_is_named(tmp_path):
    enc = E.generate(1, 1)[0]
    E.save(enc, tmp_path / "e.daa")
    text = (tmp_path / "e.daa").read_text().replace(f"# weight = {enc.weight!r}", "# weight = -2")
    (tmp_path / "e.daa").write_text(text)
    with pytest.raises(E.daidalus.DaidalusFormatError, match="weight"):
        E.load(tmp_path / "e.daa")


# -- closed loop ----------------------------------------------------------------------------------------------
def _head_on(hmd=0.0, speed=60.0) -> E.Encounter:
    t = np.arange(0.0, 200.0, 1.0)  # long enough after the CPA to rejoin the path
    own = E.Aircraft("ownship", t, np.column_stack([20.0 * t, 0 * t, -80 + 0 * t]),
                     np.tile([20.0, 0, 0], (len(t), 1)))
    start = 20.0 * 70 + speed * 70  # meet at t = 70 s
    intr = E.Aircraft("ga", t, np.column_stack([start - speed * t, hmd + 0 * t, -80 + 0 * t]),
                      np.tile([-speed, 0, 0], (len(t), 1)), 1)
    return E.Encounter("head-on", own, (intr,), E.HOME)


@pytest.fixture(scope="module")
def cfg():
    return config_mod.replace(config_mod.load(), status={"enabled": False})  # the evaluation's: the default


AVOID_LEVEL = 2  # the sUAS alerter's corrective level, where the default starts avoiding


def test_the_evaluation_avoids_at_the_alerters_corrective_level(cfg):
    from daa_service.detection.detector import make_detector

    assert make_detector(cfg.detection).avoid_level == AVOID_LEVEL


@pytest.mark.parametrize("law", ["perpendicular", "dg"])
def test_a_head_on_is_resolved_and_the_mission_resumes(cfg, law):
    enc = _head_on()
    law_cfg = config_mod.replace(cfg, resolution={"law": law})
    flight = fly_equipped(enc, law_cfg, LoopSpec(), np.random.default_rng(1))
    row = evaluate.flight_row(enc, law, flight, AVOID_LEVEL, evaluate.unequipped_metrics(enc))
    assert row["unequipped_nmac"] and row["unequipped_lowc_suas"]
    assert not row["nmac"] and row["min_horizontal_m"] > 300
    assert flight.takeovers == 1 and row["alerted"] and not row["unnecessary_alert"]
    kinds = [e.kind for e in flight.events]
    assert kinds.index("takeover") < kinds.index("handback") < kinds.index("handback_confirmed")
    # Handed back, AUTO resumes its item as ArduPilot does: straight from where it is to the waypoint.
    after = flight.t_s > flight.handback_t_s + 20.0  # mode change, turn and speed settled
    to_wp = enc.ownship.pos_m[-1] - flight.pos_m[after]
    cos = np.einsum("ij,ij->i", to_wp[:, :2], flight.vel_mps[after, :2]) / (
        np.linalg.norm(to_wp[:, :2], axis=1) * np.linalg.norm(flight.vel_mps[after, :2], axis=1))
    assert after.sum() > 10 and cos.min() > math.cos(math.radians(5.0))
    assert row["max_lateral_deviation_m"] > 100 and row["extra_path_m"] > 0


def _flown(enc: E.Encounter, east_offset_m: float):
    """A hand-made flight: the nominal path shifted sideways (what an escape would leave)."""
    from daa_service.evaluation.closed_loop import Flight

    own = enc.ownship
    pos = own.pos_m + np.array([0.0, east_offset_m, 0.0])
    k = len(own.t_s)
    return Flight(own.t_s, pos, own.vel_mps, np.zeros(k, bool), np.full(k, AVOID_LEVEL), 1, None, None, [])


def test_events_are_told_apart_as_induced_or_unresolved():
    collision, clear = _head_on(), _head_on(hmd=1000.0)
    unresolved = evaluate.flight_row(collision, "x", _flown(collision, 0.0), AVOID_LEVEL,
                                     evaluate.unequipped_metrics(collision))
    assert unresolved["nmac"] and unresolved["nmac_unresolved"] and not unresolved["nmac_induced"]
    assert not unresolved["lowc_induced"]
    induced = evaluate.flight_row(clear, "x", _flown(clear, 1000.0), AVOID_LEVEL, evaluate.unequipped_metrics(clear))
    assert induced["nmac_induced"] and induced["lowc_induced"] and not induced["nmac_unresolved"]
    assert induced["unnecessary_alert"]
    summary = evaluate.summarise([unresolved, induced], "x")
    assert (summary["nmac_induced"], summary["nmac_unresolved"], summary["lowc_induced"]) == (1, 1, 1)
    assert summary["unnecessary_alert_rate"] == 1.0  # the one encounter kept clear unequipped was alerted


def test_traffic_that_never_comes_near_leaves_the_mission_alone(cfg):
    enc = _head_on(hmd=5000.0)
    flight = fly_equipped(enc, cfg, LoopSpec(), np.random.default_rng(1))
    assert flight.takeovers == 0 and flight.max_level.max() == 0  # nothing alerted
    assert metrics.lateral_deviation(flight.pos_m, enc.ownship.pos_m).max() < 1.0


# -- the command ----------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def encounter_dir(tmp_path_factory):
    d = tmp_path_factory.mktemp("encounters")
    assert main(["encounters", "generate", "--count", "6", "--seed", "5", "--out", str(d)]) == 0
    return d


@pytest.mark.parametrize("vertical", ["law", "with dg"])
def test_the_mdp_resolves_a_co_altitude_head_on_by_climbing_or_descending(cfg, vertical):
    """Seed 002's MDP alone (on course, vertical only) and under dg: no NMAC where the unequipped flight has
    one, and the vertical excursion is in the row."""
    enc = _head_on()
    res = {"law": "mdp"} if vertical == "law" else {"law": "dg", "vertical": "mdp"}
    flight = fly_equipped(enc, config_mod.replace(cfg, resolution=res), LoopSpec(), np.random.default_rng(1))
    row = evaluate.flight_row(enc, res["law"], flight, AVOID_LEVEL, evaluate.unequipped_metrics(enc))
    assert row["unequipped_nmac"] and not row["nmac"]
    if vertical == "law":  # under dg the bands may keep a free turn they chose over the MDP's climb
        assert row["max_vertical_excursion_m"] > 30.48  # an NMAC's height at least
        assert row["max_lateral_deviation_m"] < 5.0 and abs(row["vertical_at_min_m"]) > 30.48
    assert flight.takeovers == 1


def test_eval_command_writes_summary_csv_and_plots(encounter_dir, tmp_path, capsys):
    out = tmp_path / "eval"
    assert main(["eval", str(encounter_dir), "--law", "perpendicular", "--out", str(out), "--workers", "2",
                 "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    for key in ("encounters", "law", "nmac_equipped", "nmac_unequipped", "lowc_equipped", "lowc_unequipped",
                "risk_ratio_nmac", "risk_ratio_lowc", "unnecessary_alerts", "mean_max_lateral_deviation_m",
                "mean_max_vertical_excursion_m",
                "encounters_per_s", "unnecessary_alert_rate", "nmac_induced", "nmac_unresolved", "lowc_induced"):
        assert key in summary
    assert summary["encounters"] == 6 and summary["law"] == "perpendicular" and summary["encounters_per_s"] > 0
    assert [r["law"] for r in summary["rows"]] == ["unequipped", "perpendicular"]
    assert json.loads((out / "summary.json").read_text())["encounters"] == 6
    lines = (out / "encounters.csv").read_text().splitlines()
    assert len(lines) == 1 + 6 and lines[0].startswith("encounter,weight,law,")
    assert (out / "min_separation.png").stat().st_size > 10_000
    # what started each take-over, per encounter, and the unnecessary alerts counted by it
    rows = list(csv.DictReader(io.StringIO("\n".join(lines))))
    assert any(int(r["takeovers"]) for r in rows)
    for r in rows:
        assert (r["takeover_trigger"] in TRIGGERS) if int(r["takeovers"]) else r["takeover_trigger"] == ""
    row = summary["rows"][1]
    assert sum(row["unnecessary_by_trigger"].values()) == row["unnecessary_alerts"]
    assert set(row["unnecessary_by_trigger"]) == {*TRIGGERS, "alert_only"}


def test_without_a_law_the_eval_flies_the_shipped_default(encounter_dir, tmp_path, capsys):
    from daa_service.config import Config

    assert main(["eval", str(encounter_dir), "--out", str(tmp_path / "e"), "--workers", "1", "--no-plots",
                 "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["law"] == Config().resolution.law and [r["law"] for r in summary["rows"]][1:] == [summary["law"]]


def test_an_encounter_begun_inside_the_volume_is_named_for_what_it_is(tmp_path, capsys):
    """A set not from our generator may begin a pair inside the small-UAS well clear: its loss is counted (as
    DAIDALUS-style metrics count it), flagged per encounter and in the summary, and said in the table."""
    enc_dir = tmp_path / "encs"
    enc_dir.mkdir()
    t = np.arange(0.0, 90.0, 1.0)
    own = E.Aircraft("ownship", t, np.column_stack([15.0 * t, 0 * t, -80 + 0 * t]), np.tile([15.0, 0, 0], (90, 1)))
    beside = E.Aircraft("drone", t, np.column_stack([15.0 * t, 300 + 0 * t, -80 + 0 * t]),
                        np.tile([15.0, 0, 0], (90, 1)), 14)  # 300 m abeam, same course and speed
    E.save(E.Encounter("beside", own, (beside,), E.HOME), enc_dir / "beside.daa")
    E.save(_head_on(hmd=2000.0), enc_dir / "far.daa")  # starts 8 km apart
    assert main(["eval", str(enc_dir), "--law", "perpendicular", "--workers", "1", "--no-plots",
                 "--out", str(tmp_path / "e")]) == 0
    assert "1 of the encounters lose well clear from their first sample" in capsys.readouterr().out
    summary = json.loads((tmp_path / "e" / "summary.json").read_text())
    assert summary["rows"][1]["lowc_starting_inside"] == 1 and summary["rows"][1]["lowc_equipped"] == 1
    rows = {r["encounter"]: r for r in csv.DictReader((tmp_path / "e" / "encounters.csv").open())}
    assert rows["beside"]["starts_inside"] == "True" and rows["far"]["starts_inside"] == "False"


def test_a_recorded_track_that_ends_early_or_begins_late_is_no_phantom(tmp_path):
    """Recorded traffic comes and goes: a GA track that ends (out of coverage) where the drone's route will be
    45 s later, and one that appears where the drone was 50 s before. Neither is there then — no ADS-B report
    showed it — so neither is a near mid-air collision (held at its ends, each would be, unequipped and
    equipped alike), and neither began inside the volume."""
    enc_dir = tmp_path / "encs"
    enc_dir.mkdir()
    t = np.arange(0.0, 200.0, 1.0)
    own = E.Aircraft("ownship", t, np.column_stack([20.0 * t, 0 * t, -80 + 0 * t]), np.tile([20.0, 0, 0], (200, 1)))
    early = t[t <= 30.0]  # flies west at 60 m/s onto the route, 1500 m north, and is gone at t = 30 s
    gone = E.Aircraft("ga", early, np.column_stack([1500 + 0 * early, 60.0 * (30.0 - early), -80 + 0 * early]),
                      np.tile([0.0, -60.0, 0], (len(early), 1)), 1)
    late = t[t >= 100.0]  # appears at t = 100 s at the route's 1000 m point, flying away east
    comes = E.Aircraft("ga", late, np.column_stack([1000 + 0 * late, 60.0 * (late - 100.0), -80 + 0 * late]),
                       np.tile([0.0, 60.0, 0], (len(late), 1)), 1)
    E.save(E.Encounter("gone", own, (gone,), E.HOME), enc_dir / "gone.daa")
    E.save(E.Encounter("comes", own, (comes,), E.HOME), enc_dir / "comes.daa")
    back = E.load(enc_dir / "gone.daa").intruders[0]
    assert back.t_s[0] == 0.0 and back.t_s[-1] == 30.0  # the file holds the track as recorded
    assert E.load(enc_dir / "comes.daa").intruders[0].t_s[0] == 100.0
    report = evaluate.evaluate(E.expand([enc_dir]), ["perpendicular"], config_mod.replace(
        config_mod.load(), status={"enabled": False}), None, workers=1, progress=False, plots=False)
    rows = {r["encounter"]: r for r in report.rows}
    assert set(rows) == {"gone", "comes"}
    for name, closest in (("gone", 900.0), ("comes", 1000.0)):  # the drone 900 m short at 30 s; 1000 m on at 100 s
        r = rows[name]
        assert r["unequipped_min_horizontal_m"] == pytest.approx(closest, abs=1.0), r
        assert not (r["unequipped_nmac"] or r["unequipped_lowc_suas"] or r["nmac"] or r["lowc_suas"]), r
        assert not r["starts_inside"]


def test_a_file_without_emitter_lines_flies_as_the_same_file_with_them(tmp_path):
    """A .daa file from elsewhere says nothing of what its aircraft are (emitter 0). Its traffic is tracked as
    light aircraft are, with the IMM's turns: a near miss with a GA that turns (the near-miss profile's sixth
    encounter, as `encounters generate --profile close` draws it) flies the same flight with or without our
    `# emitter` lines — and did not when category 0 was tracked at constant velocity."""
    enc = E.generate_one(np.random.default_rng([1, 5]), E.PROFILES["close"], "enc000005")
    assert enc.intruders[0].emitter_type == 1 and float(enc.params["turn_degps"]) != 0.0  # a GA that turns
    (tmp_path / "with").mkdir()
    (tmp_path / "without").mkdir()
    E.save(enc, tmp_path / "with" / "e.daa")
    text = (tmp_path / "with" / "e.daa").read_text().splitlines()
    (tmp_path / "without" / "e.daa").write_text("\n".join(x for x in text if not x.startswith("# emitter")) + "\n")
    plain = E.load(tmp_path / "without" / "e.daa")
    assert plain.intruders[0].emitter_type == 0
    cfg = config_mod.replace(config_mod.load(), status={"enabled": False})
    law = cfg.resolution.law

    def row(e, c):
        return evaluate.run_encounters([e], [5], [law], c, LoopSpec(), 0)[0][0]

    ours = row(E.load(tmp_path / "with" / "e.daa"), cfg)
    assert row(plain, cfg) == ours
    constant_velocity = config_mod.replace(cfg, tracking={"imm_emitter_types": (1, 2, 6, 7, 9, 12, 14)})
    assert row(plain, constant_velocity)["min_horizontal_m"] != ours["min_horizontal_m"]


def test_an_ownship_outside_the_altitude_limits_is_counted_and_said(tmp_path, capsys):
    """A .daa file without ``# ground_alt_m`` has its heights above 0 MSL: a drone 80 m above a 584 m home reads
    664 m above ground, over the 120 m ceiling, where no climb is possible. The evaluation says so — per row
    (``own_start_alt_rel_m``), in the summary and in the table — rather than silently flying it descent-only."""
    enc_dir = tmp_path / "encs"
    enc_dir.mkdir()
    E.save(_head_on(hmd=2000.0), enc_dir / "ground.daa")
    lines = (enc_dir / "ground.daa").read_text().splitlines()
    (enc_dir / "msl.daa").write_text("\n".join(x for x in lines if "ground_alt_m" not in x) + "\n")
    assert main(["eval", str(enc_dir), "--law", "perpendicular", "--workers", "1", "--no-plots",
                 "--out", str(tmp_path / "e")]) == 0
    out = capsys.readouterr().out
    assert "1 encounters begin with the ownship above the ceiling (120 m above ground: no climb there)" in out
    summary = json.loads((tmp_path / "e" / "summary.json").read_text())
    assert summary["ownship_outside_altitude_limits"] == {"floor_m": 10.0, "ceiling_m": 120.0, "below_floor": 0,
                                                          "above_ceiling": 1}
    rows = {r["encounter"]: r for r in csv.DictReader((tmp_path / "e" / "encounters.csv").open())}
    assert float(rows["ground"]["own_start_alt_rel_m"]) == pytest.approx(80.0, abs=1e-3)
    assert float(rows["msl"]["own_start_alt_rel_m"]) == pytest.approx(584.0 + 80.0, abs=1e-3)
    assert summary["ground"] == {"files_without_ground_alt_m": 1, "own_start_alt_rel_m": None}
    assert "1 files have no `# ground_alt_m`: flown with the ground at 0 MSL (--own-start-alt-rel-m H" in out

    # Told how high its drones fly, the set is flown as it was meant; a file's own ground still wins
    assert main(["eval", str(enc_dir), "--law", "perpendicular", "--workers", "1", "--no-plots",
                 "--own-start-alt-rel-m", "50", "--out", str(tmp_path / "h")]) == 0
    out = capsys.readouterr().out
    assert "above the ceiling" not in out
    assert "1 files have no `# ground_alt_m`: flown with the ownship 50 m above the ground at its first sample" in out
    told = {r["encounter"]: r for r in csv.DictReader((tmp_path / "h" / "encounters.csv").open())}
    assert float(told["msl"]["own_start_alt_rel_m"]) == pytest.approx(50.0, abs=1e-3)
    assert told["ground"] == rows["ground"]
    summary = json.loads((tmp_path / "h" / "summary.json").read_text())
    assert summary["ownship_outside_altitude_limits"]["above_ceiling"] == 0
    assert summary["ground"] == {"files_without_ground_alt_m": 1, "own_start_alt_rel_m": 50.0}


def test_a_bad_number_in_an_encounter_header_names_the_key_file_and_line(tmp_path, capsys):
    enc_dir = tmp_path / "encs"
    enc_dir.mkdir()
    E.save(_head_on(hmd=2000.0), enc_dir / "bad.daa")
    lines = (enc_dir / "bad.daa").read_text().splitlines()
    at = next(k for k, x in enumerate(lines) if "ground_alt_m" in x)
    lines[at] = "# ground_alt_m = high"
    (enc_dir / "bad.daa").write_text("\n".join(lines) + "\n")
    assert main(["eval", str(enc_dir), "--workers", "1", "--no-plots", "--out", str(tmp_path / "e")]) == 2
    err = capsys.readouterr().err
    assert f"bad.daa:{at + 1}: ground_alt_m must be a finite number, got 'high'" in err, err
    assert "Traceback" not in err


def test_unknown_law_is_refused(encounter_dir, capsys):
    assert main(["eval", str(encounter_dir), "--law", "magic", "--out", "/tmp/x"]) == 2
    assert "unknown law" in capsys.readouterr().err


def test_the_same_rows_locally_and_on_a_dask_cluster(encounter_dir, cfg):
    distributed = pytest.importorskip("distributed")
    paths = E.expand([encounter_dir])[:3]
    local = evaluate.evaluate(paths, ["perpendicular"], cfg, None, workers=1, progress=False)
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=True, dashboard_address=None,
                                  host="127.0.0.1") as cluster:
        remote = evaluate.evaluate(paths, ["perpendicular"], cfg, None, scheduler=cluster.scheduler_address,
                                   progress=False, chunk_size=1)
    assert remote.summary["scheduler"] == cluster.scheduler_address and remote.summary["workers"] == 1

    def strip(rows):
        return [{k: v for k, v in r.items() if not (isinstance(v, float) and math.isnan(v))} for r in rows]
    assert strip(remote.rows) == strip(local.rows)


def test_bluesky_mvp_row_resolves_a_head_on_with_blueskys_own_function(cfg):
    pytest.importorskip("bluesky")
    from daa_service.resolution import Encounter as LawEncounter, make_law
    from daa_service.resolution.bluesky_mvp import load_mvp

    law = make_law(config_mod.replace(cfg, resolution={"law": "bluesky_mvp"}).resolution)
    assert load_mvp().__module__ == "bluesky.traffic.asas.mvp"
    # 3 km ahead, closing head-on 20 m off the line: MVP pushes us sideways, away from the intruder's side
    sp = law.resolve(0.0, LawEncounter(np.array([3000.0, 20.0, 0.0]), np.array([-60.0, 0, 0]),
                                       np.array([20.0, 0, 0]), 80.0, 700.0))
    assert sp.ve_mps < -1.0 and sp.vd_mps == 0.0
    enc = _head_on(hmd=20.0)
    flight = fly_equipped(enc, config_mod.replace(cfg, resolution={"law": "bluesky_mvp"}), LoopSpec(),
                          np.random.default_rng(1))
    row = evaluate.flight_row(enc, "bluesky_mvp", flight, AVOID_LEVEL, evaluate.unequipped_metrics(enc))
    assert row["unequipped_nmac"] and not row["nmac"] and flight.takeovers >= 1


def test_a_malformed_encounter_file_is_named_and_nothing_is_written(tmp_path, capsys):
    enc_dir = tmp_path / "encs"
    enc_dir.mkdir()
    E.save(E.generate(1, 2)[0], enc_dir / "good.daa")
    lines = (enc_dir / "good.daa").read_text().splitlines()
    (enc_dir / "bad.daa").write_text("\n".join(lines[:20] + ["ownship, 1.0, 2.0, abc, 1, 2, 3, 4"]) + "\n")
    out = tmp_path / "eval"
    assert main(["eval", str(enc_dir), "--law", "perpendicular", "--out", str(out), "--workers", "1"]) == 2
    err = capsys.readouterr().err
    assert "bad.daa:21" in err and "column alt" in err and not out.exists()


def test_an_encounters_flight_does_not_depend_on_its_batch(cfg):
    from daa_service.evaluation.closed_loop import fly_many

    encs = E.generate(4, 21)
    alone = fly_equipped(encs[2], cfg, LoopSpec(), np.random.default_rng([0, 2]))
    together = fly_many(encs, cfg, LoopSpec(), [np.random.default_rng([0, i]) for i in range(4)])[2]
    np.testing.assert_array_equal(alone.t_s, together.t_s)
    np.testing.assert_allclose(alone.pos_m, together.pos_m, rtol=0, atol=1e-9)
    assert [(e.t_s, e.kind) for e in alone.events] == [(e.t_s, e.kind) for e in together.events]
    assert alone.takeovers == together.takeovers >= 1  # it avoided


@pytest.mark.parametrize("alerter", ["sUAS", "cylinder"])  # with the shared alert-filter bank, and without
def test_laws_flown_together_fly_exactly_as_each_alone(cfg, alerter):
    """The laws share an encounter's flight until one takes over, then fork: each law's flight must be the one it
    flies alone — the avoided head-on (a fork), a far pass (never forked), a generated pair, and three intruders
    at once (several tracks and filter rows copied at the fork)."""
    import dataclasses

    from daa_service.evaluation.closed_loop import fly_laws, fly_many

    # the law's preference: under the route's, the laws often fly the same slow-down on the line
    cfg = config_mod.replace(cfg, detection={"alerter": alerter}, resolution={"preference": "law"})
    gen = E.generate(3, 21)
    crowd = dataclasses.replace(gen[0], name="crowd", intruders=tuple(
        dataclasses.replace(g.intruders[0], name=f"i{k}") for k, g in enumerate(gen)))
    encs = [_head_on(), _head_on(hmd=5000.0)] + gen[1:] + [crowd]
    laws = ["dg", "perpendicular", "adrc"]
    rngs = lambda: [np.random.default_rng([3, i]) for i in range(len(encs))]  # noqa: E731
    together = fly_laws(encs, cfg, laws, LoopSpec(), rngs())
    for law in laws:
        alone = fly_many(encs, config_mod.replace(cfg, resolution={"law": law}), LoopSpec(), rngs())
        for a, b in zip(alone, together[law]):
            # to the last bits: one vehicle and a batch of them meet BLAS kernels of different sizes
            np.testing.assert_allclose(a.pos_m, b.pos_m, rtol=1e-12, atol=1e-9)
            np.testing.assert_array_equal(a.max_level, b.max_level)
            np.testing.assert_array_equal(a.avoiding, b.avoiding)
            assert (a.takeovers, a.handback_t_s, a.rejoin_t_s) == (b.takeovers, b.handback_t_s, b.rejoin_t_s)
            assert [(e.t_s, e.kind, e.reason) for e in a.events] == [(e.t_s, e.kind, e.reason) for e in b.events]
    assert together["dg"][0].takeovers == 1 and together["dg"][1].takeovers == 0
    if alerter == "sUAS":
        assert together["perpendicular"][-1].takeovers >= 1  # the crowd forks too (2000 ft well clear)
    # the laws really fly differently once forked (else this test could not tell a missed fork)
    assert not np.array_equal(together["dg"][0].pos_m, together["perpendicular"][0].pos_m)
    np.testing.assert_array_equal(together["dg"][1].pos_m, together["perpendicular"][1].pos_m)


@settings(max_examples=60, deadline=None)
@given(st.integers(2, 60), st.integers(1, 120), st.floats(0.0, 800.0), st.integers(0, 2 ** 32 - 1))
def test_max_lateral_deviation_is_exactly_the_all_pairs_maximum(n_path, n_pos, wander, seed):
    rng = np.random.default_rng(seed)
    path = np.cumsum(rng.normal(0, 30, (n_path, 3)), axis=0)  # a random polyline
    along = path[np.minimum(np.arange(n_pos) * n_path // n_pos, n_path - 1)]
    pos = along + rng.normal(0, 1, (n_pos, 3)) * rng.uniform(0, wander)  # flown near it, sometimes far off
    assert metrics.max_lateral_deviation(pos, path) == metrics.lateral_deviation(pos, path).max()


def test_the_escape_bound_finds_an_escape_when_time_allows_and_none_when_not(cfg):
    """evaluation/escape_bound.py: a co-altitude head-on at 60 m/s meeting at t = 70 s. Taken over 45 s
    before, some constant command (a turn away at top speed) keeps 2000 ft; 3 s before, none does."""
    from daa_service.evaluation.escape_bound import escapes
    from daa_service.sim.dynamics import Response

    enc, r = _head_on(), Response.recorded()
    assert escapes(enc, 25.0, cfg, r)
    assert not escapes(enc, 67.0, cfg, r)


def test_the_escape_bound_at_the_services_speed_is_the_services(cfg):
    """A drone overtaken on its own line by one 10 m/s faster from 800 m behind: the evaluation's vehicle
    (1.2× the 20 m/s cruise) can still fly out of the way, the service's top speed (the cruise) cannot."""
    from daa_service.evaluation.escape_bound import escapes, service_top_speed_mps
    from daa_service.sim.dynamics import Response

    t = np.arange(0.0, 200.0, 1.0)
    own = E.Aircraft("ownship", t, np.column_stack([20.0 * t, 0 * t, -80 + 0 * t]), np.tile([20.0, 0, 0], (200, 1)))
    behind = E.Aircraft("drone", t, np.column_stack([-800.0 + 30.0 * t, 0 * t, -80 + 0 * t]),
                        np.tile([30.0, 0, 0], (200, 1)), 14)
    enc, r = E.Encounter("overtaken", own, (behind,), E.HOME), Response.recorded()
    assert service_top_speed_mps(cfg, enc) == pytest.approx(20.0)
    assert escapes(enc, 0.0, cfg, r) and not escapes(enc, 0.0, cfg, r, service_top_speed_mps(cfg, enc))


def test_the_close_profile_is_the_airspaces_ga_at_near_misses():
    """Every intruder general aviation, every designed miss within 900 m and 100 m, the drone up to 400 ft."""
    encs = E.generate(80, 4, E.CLOSE)
    assert {e.params["class"] for e in encs} == {"ga"}
    assert {e.params["manoeuvre"] for e in encs} == {"straight", "turn", "climb", "combined"}
    assert max(e.params["hmd_m"] for e in encs) <= 900.0 and max(abs(e.params["vmd_m"]) for e in encs) <= 100.0
    heights = [-e.ownship.pos_m[0, 2] for e in encs]
    assert 115.0 <= min(heights) and max(heights) <= 122.0 and max(heights) > 120.0  # some above the ceiling
