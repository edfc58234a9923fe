"""Detectors in the decision tick: the cylinder baseline and alerters from presets, with their filters."""

import dataclasses

import numpy as np
import pytest

from daa_service import settings
from daa_service.config import ConfigError, DetectionConfig, ResolutionConfig
from daa_service.decision import Decider, Snapshot
from daa_service.pipeline import decide
from daa_service.detection.alerting import AlertFilterBank, load_conf, seed_threat_levels
from daa_service.detection.detector import AlerterDetector, CylinderDetector, alerter_path, make_detector
from daa_service.model import OwnshipState, ThreatLevel

SUAS = DetectionConfig(alerter="sUAS")


def snap(t, rel, v_int, key="icao:A", vn=10.0):
    own = OwnshipState(t, 51.5, -0.1, 80.0, 30.0, vn, 0.0, 0.0, None)
    return Snapshot(t, own, (key,), (0xA,), np.array([rel], float), np.array([v_int], float))


def test_make_detector_from_config():
    assert isinstance(make_detector(DetectionConfig(alerter="cylinder")), CylinderDetector)
    assert make_detector(DetectionConfig()).name == "sUAS"  # the default: the small-UAS well clear
    det = make_detector(SUAS)
    assert isinstance(det, AlerterDetector) and det.name == "sUAS" and det.avoid_level == 2
    assert make_detector(DetectionConfig(alerter="DO_365A", avoid_at_level=3)).avoid_level == 3


def test_bad_alerter_in_config_names_the_key(tmp_path):
    p = tmp_path / "c.toml"
    p.write_text('[detection]\nalerter = "DO_999"\n')
    with pytest.raises(ConfigError, match="detection.alerter.*DO_999.*sUAS"):
        settings.load(p)
    p.write_text(f'[detection]\nalerter = "{alerter_path("sUAS")}"\navoid_at_level = -1\n')
    with pytest.raises(ConfigError, match="avoid_at_level"):
        settings.load(p)


def test_suas_alerter_escalates_at_its_corrective_time_and_says_why():
    # (without the early take-over: a 10 m/s drone waiting 8 s for this alert keeps no escape with room, and
    # takes over at the preventive one — test_decision's subject)
    d = Decider(SUAS, ResolutionConfig(early_takeover=False))
    # Head-on, closing at 30 m/s; sUAS corrective (level 2) at 30 s before the 2000 ft cylinder.
    far = 610 + 30 * 30 + 250  # ~8 s before the corrective alerting time, inside the preventive one
    dec = decide(d, snap(0.0, [far, 0, 0], [-20, 0, 0]))
    assert dec.advisory is None and dec.threats[0].alert_level == 1  # preventive (40 s) already
    near = 610 + 30 * 29
    dec1 = decide(d, snap(0.5, [near, 0, 0], [-20, 0, 0]))
    assert dec1.advisory is None  # M-of-N: one sample at level 2 is not yet two of four
    dec2 = decide(d, snap(1.0, [near - 15, 0, 0], [-20, 0, 0]))  # the next sample (detection.alert_sample_s)
    assert dec2.advisory is not None
    t = dec2.advisory.threat
    assert t.alert_level == 2 and t.level == ThreatLevel.HIGH
    assert t.time_to_volume_s == pytest.approx((near - 15 - 2000 * 0.3048) / 30, abs=0.05)
    assert "sUAS level 2" in dec2.advisory.reason and "sUAS level 2" in t.reason


def test_alert_filters_hold_a_level_for_the_persistence_time():
    cfg = load_conf(alerter_path("DO_365A"))
    bank = AlertFilterBank(cfg)
    seq = [(0, 0), (1, 0), (2, 3), (3, 3), (4, 0), (5, 0), (6, 0), (7, 0), (8, 0), (9, 0)]
    out = [int(bank.update(["x"], np.array([lvl]), float(t))[0]) for t, lvl in seq]
    # 2 of 4 to raise (at t=3), persistence 4 s holds it until t=7, M-of-N drops it as zeros fill the window.
    assert out[:3] == [0, 0, 0] and out[3] == 3
    assert out[4:7] == [3, 3, 3] and out[-1] == 0


def test_a_level_is_held_while_its_conflict_stays_within_its_early_alerting_time():
    """DAIDALUS (DaidalusCore.check_alerting_thresholds): a key at level L is judged against L's early alerting
    time (sUAS level 3: 30 s, not 20 s). A head-on at 30 m/s closing: 25 s from the 2000 ft volume it is level 2
    afresh, but a track already at level 3 stays there; at 35 s it drops (M-of-N and persistence off here)."""
    det = make_detector(DetectionConfig(alerter="sUAS"))
    cfg = dataclasses.replace(load_conf(alerter_path("sUAS")), alerting_m=0, alerting_n=0, persistence_time_s=0.0)
    bank = AlertFilterBank(cfg)
    vol = 2000 * 0.3048
    rel_v = np.array([[-30.0, 0.0, 0.0]])

    def step(key, t, seconds_out):
        g = det.geometry(np.array([[vol + 30.0 * seconds_out, 0.0, 0.0]]), rel_v)
        return int(g.levels[0]), int(bank.update([key], g.levels, t, g.early)[0])

    assert step("held", 0.0, 15.0) == (3, 3)
    assert step("held", 1.0, 25.0) == (2, 3)  # raw 2 (outside 20 s), held: within the early 30 s
    assert step("fresh", 1.0, 25.0) == (2, 2)
    assert step("held", 2.0, 35.0) == (1, 1)  # past level 3's early time: the raw level (level 1's 40 s)


@pytest.mark.parametrize("hz", [1.0, 2.0, 5.0, 10.0, 20.0])
def test_sampled_alert_filters_filter_the_same_time_at_any_tick_rate(hz):
    """A raw level-3 spike 0.3 s long, and later a conflict that stays: fed at every tick, 2 of 4 samples at
    10 Hz span 0.4 s and the spike alerts (the service at 10 Hz alerted more than the evaluation at 2 Hz);
    sampled every 0.5 s the filters see what they see at 2 Hz, whatever the tick."""
    cfg = load_conf(alerter_path("DO_365A"))

    def raw(t: float) -> int:
        return 3 if 4.0 <= t < 4.3 or t >= 12.0 else 0

    def run(bank: AlertFilterBank, rate: float) -> dict[float, int]:
        n = int(20 * rate)
        return {round(k / rate, 6): int(bank.update(["x"], np.array([raw(k / rate)]), k / rate)[0])
                for k in range(n)}

    sampled = run(AlertFilterBank(cfg, sample_s=0.5), hz)
    reference = run(AlertFilterBank(cfg), 2.0)
    if hz in (2.0, 10.0, 20.0):  # ticks on the half seconds: there, the answers of the 2 Hz filters
        assert {t: v for t, v in sampled.items() if t in reference} == reference
    assert max(v for t, v in sampled.items() if t < 8.0) == 0  # the spike never alerts
    assert sampled[max(sampled)] == 3  # the conflict that stays does
    if hz == 10.0:
        unsampled = run(AlertFilterBank(cfg), hz)
        assert max(v for t, v in unsampled.items() if t < 8.0) == 3  # what every tick alerted


def test_sampled_alert_filters_take_a_batch_with_each_key_at_its_own_time():
    """Fast time updates every vehicle's keys at once, each at its own clock (``run_ticks``): the same answers
    as each key alone."""
    cfg = load_conf(alerter_path("DO_365A"))
    together, alone = AlertFilterBank(cfg, sample_s=0.5), [AlertFilterBank(cfg, sample_s=0.5) for _ in range(3)]
    idx = together.slots(["a", "b", "c"])
    rng = np.random.default_rng(3)
    for k in range(60):
        now = np.array([0.1 * k, 0.1 * k + 0.03, 0.1 * k + 0.07])
        raw = rng.integers(0, 4, 3)
        got = together.update_slots(idx, raw, now)
        want = [int(b.update(["x"], raw[i:i + 1], float(now[i]))[0]) for i, b in enumerate(alone)]
        assert got.tolist() == want


def test_alert_filters_restart_after_a_gap():
    bank = AlertFilterBank(load_conf(alerter_path("DO_365A")))
    bank.update(["x"], np.array([0]), 0.0)
    assert bank.update(["x"], np.array([2]), 100.0)[0] == 2  # gap > hysteresis time: fresh start, at once


def test_seed_threat_levels_and_fractional_priority():
    mi, ft = 1609.344, 0.3048
    level, prio = seed_threat_levels(np.array([1.32 * mi, 0.4 * mi, 3 * mi]),
                                     np.array([950 * ft, 250 * ft, 0.0]), np.array([True, False, True]))
    assert level.tolist() == [1, 4, 0]
    assert prio[0] == pytest.approx(2.4, abs=0.05)  # the seed's example: 1.32 mi / 950 ft closing → 2.4
    assert prio[2] == 0.0


def test_sensor_uncertainty_turns_a_near_miss_into_an_alert():
    """DAIDALUS's SUM geometry on the sUAS levels: a pass 650 m abeam (just outside 2000 ft) is no alert on the
    nominal states, and an alert with 30 m of position σ (1.5σ = 45 m of error)."""
    import dataclasses

    from daa_service.detection.alerting import SensorUncertainty, assess
    from daa_service.detection.wcv_sum import z_scored

    cfg = load_conf(alerter_path("sUAS"))
    alerter = cfg.alerters[0]
    s, v = np.array([[650.0, 600.0, 0.0]]), np.array([[0.0, -30.0, 0.0]])
    assert assess(alerter, s, v, cfg.lookahead_s).levels[0] == 0
    summed = dataclasses.replace(alerter, levels=tuple(dataclasses.replace(lvl, sum=True) for lvl in alerter.levels))
    errors = z_scored(SensorUncertainty(), np.array([900.0]), np.array([30.0]), np.array([5.0]), np.array([0.1]),
                      np.array([0.1]))
    assert errors[0, 0] == pytest.approx(45.0)
    assert assess(summed, s, v, cfg.lookahead_s, sum_errors=errors * 0).levels[0] == 0
    assert assess(summed, s, v, cfg.lookahead_s, sum_errors=errors).levels[0] >= 2


def test_a_copied_filter_state_goes_on_exactly_as_the_original():
    bank = AlertFilterBank(load_conf(alerter_path("DO_365A")), capacity=2)
    for t, lvl in [(0, 0), (1, 0), (2, 3), (3, 3)]:
        bank.update(["a"], np.array([lvl]), float(t))
    bank.copy([("a", "b"), ("never seen", "c")])
    rest = [(4, 0), (5, 0), (6, 1), (7, 0), (8, 0), (9, 0)]
    a = [int(bank.update(["a"], np.array([lvl]), float(t))[0]) for t, lvl in rest]
    b = [int(bank.update(["b"], np.array([lvl]), float(t))[0]) for t, lvl in rest]
    assert a == b and a[0] == 3  # the copy holds the raised level through the persistence time, as "a" does
    assert bank.update(["c"], np.array([0]), 10.0)[0] == 0  # an unknown source copies nothing: "c" starts fresh


def test_filter_bank_reuses_the_slots_of_forgotten_intruders():
    bank = AlertFilterBank(load_conf(alerter_path("DO_365A")), capacity=2)
    for i in range(50):
        bank.update([f"k{i}"], np.array([1]), float(i))
        bank.forget([f"k{i}"])
    assert len(bank._last) == 2  # never grew
    assert bank.update(["k3"], np.array([2]), 100.0)[0] == 2  # a returning key starts over


def _suas(sensor_uncertainty=True):
    return make_detector(DetectionConfig(alerter="sUAS", sensor_uncertainty=sensor_uncertainty))


def test_track_covariance_grows_the_well_clear_in_the_tick():
    """An intruder 640 m abeam, co-altitude, flying with us: outside the 2000 ft (609.6 m) well clear when its
    position is certain (σ 1 m, velocity σ 0.1 m/s: 6 m in the minute's lookahead); with a 30 m σ track,
    DAIDALUS's SUM geometry (1.5·30 m of position error) puts it inside."""
    rel, vel = np.array([[0.0, 640.0, 0.0]]), np.array([[20.0, 0.0, 0.0]])
    own = OwnshipState(0.0, 51.5, -0.1, 80.0, 50.0, 20.0, 0.0, 0.0, None)
    tight = np.diag([1.0, 1.0, 1.0])[None]
    still = np.diag([0.01, 0.01, 0.01])[None]
    loose = np.diag([900.0, 900.0, 100.0])[None]
    levels = {}
    for name, pos_cov in (("tight", tight), ("loose", loose)):
        snap = Snapshot(0.0, own, ("a",), (1,), rel, vel, pos_cov, still)
        levels[name] = max(t.alert_level for t in decide(Decider(DetectionConfig(alerter="sUAS"),
                                                                  ResolutionConfig()), snap).threats)
    assert levels["tight"] == 0 and levels["loose"] > 0
    det = _suas(sensor_uncertainty=False)  # switched off: the covariance is ignored
    assert det.geometry(rel, np.zeros((1, 3)), loose, still).levels[0] == 0
    assert _suas().geometry(rel, np.zeros((1, 3)), loose, still).levels[0] > 0
