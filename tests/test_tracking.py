"""Intruder tracking: filters, track life, frames."""

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from daa_service import geo
from daa_service.config import TrackingConfig
from daa_service.model import AltitudeType, OwnshipState, TrafficReport, TrafficSource
from daa_service.tracking.manager import Status, TrackManager
from daa_service.tracking.models import TrackFilter, ct_transition, measurement

ANCHOR = geo.Anchor(51.5, -0.1, 100.0)


def own(t, lat=51.5, lon=-0.1):
    return OwnshipState(t, lat, lon, 100.0, 30.0, 0.0, 0.0, 0.0, None)


def report(t, ned, vel=(40.0, 0.0, 0.0), key="icao:AA0001", callsign="TEST1", emitter=3, anchor=ANCHOR):
    lat, lon, alt = geo.from_ned(anchor, *ned)
    v = (None, None, None) if vel is None else vel
    return TrafficReport(t, key, TrafficSource.ADSB, 0xAA0001 if key else None, callsign, float(lat), float(lon),
                         float(alt), AltitudeType.GEOMETRIC, *v, emitter_type=emitter)


def fly(tm, times, start=(1000.0, 0.0, -200.0), vel=(40.0, 0.0, 0.0), **kw):
    for t in times:
        pos = np.array(start) + np.array(vel) * t
        tm.step(t, [report(t, pos, vel, **kw)], own(t))


# -- frames and filters ----------------------------------------------------------------------------------------
@given(st.floats(-60, 60), st.floats(-179, 179), st.floats(-20000, 20000), st.floats(-20000, 20000),
       st.floats(-2000, 2000))
def test_frame_round_trip(lat0, lon0, n, e, d):
    a = geo.Anchor(lat0, lon0, 50.0)
    lat, lon, alt = geo.from_ned(a, n, e, d)
    back = np.array(geo.to_ned(a, lat, lon, alt), dtype=float)
    np.testing.assert_allclose(back, [n, e, d], atol=1e-5)


@given(st.floats(-60, 60), st.floats(-179, 179), st.floats(-0.5, 0.5), st.floats(-0.5, 0.5))
def test_frame_rotation_is_a_rotation_close_to_identity_nearby(lat0, lon0, dlat, dlon):
    old, new = geo.Anchor(lat0, lon0, 0.0), geo.Anchor(lat0 + dlat, lon0 + dlon, 0.0)
    r = geo.frame_rotation(old, new)
    np.testing.assert_allclose(r @ r.T, np.eye(3), atol=1e-9)
    assert np.linalg.det(r) == pytest.approx(1.0)
    assert np.allclose(r, np.eye(3), atol=0.02)


@settings(max_examples=50, deadline=None)
@given(st.floats(0.1, 10), st.booleans())
def test_predict_grows_and_update_shrinks_the_covariance(dt, imm):
    cfg = TrackingConfig()
    f = TrackFilter(np.array([0, 0, 0, 30.0, 5.0, 0]), np.diag([100.0] * 3 + [9.0] * 3), 0.0, cfg, imm)
    p0 = f.P.copy()
    f.predict_to(dt)
    fx = ct_transition(dt, 0.0)
    assert np.all(np.linalg.eigvalsh(f.P - fx @ p0 @ fx.T) > -1e-6)  # process noise only adds uncertainty
    assert np.all(np.diag(f.P) >= np.diag(p0))
    p1 = f.P.copy()
    z, h, r = measurement(cfg, report(dt, (30.0 * dt, 5.0 * dt, 0.0)), np.array([30.0 * dt, 5.0 * dt, 0.0]),
                          np.array([30.0, 5.0, 0.0]))
    f.update(z, h, r)
    assert np.all(np.linalg.eigvalsh(p1 - f.P) > -1e-9)  # an update never adds uncertainty


def test_coordinated_turn_rotates_velocity_and_keeps_speed():
    f = ct_transition(10.0, math.radians(3.0))
    x = f @ np.array([0, 0, 0, 50.0, 0, 0])
    assert math.hypot(x[3], x[4]) == pytest.approx(50.0)
    assert math.degrees(math.atan2(x[4], x[3])) == pytest.approx(30.0)  # heading +30° (clockwise)
    radius = 50.0 / math.radians(3.0)
    assert math.hypot(x[0], x[1] - radius) == pytest.approx(radius, rel=1e-9)


# -- track life ------------------------------------------------------------------------------------------------
def test_tentative_then_confirmed_then_coasting_then_deleted():
    tm = TrackManager(TrackingConfig(confirm_reports=3))
    fly(tm, [0.0, 1.0])
    assert tm.tracks["icao:AA0001"].status is Status.TENTATIVE
    assert tm.predict_all(1.0, own(1.0)).keys == ()  # tentative tracks are not for decisions
    fly(tm, [2.0])
    assert tm.tracks["icao:AA0001"].status is Status.CONFIRMED
    tm.step(6.0, [], own(6.0))
    assert tm.tracks["icao:AA0001"].status is Status.COASTING
    view = tm.predict_all(6.0, own(6.0))
    assert view.coasting.tolist() == [True]
    assert view.rel_position_m[0, 0] == pytest.approx(1000 + 40 * 6, abs=15)  # coasts on its velocity
    tm.step(12.5, [], own(12.5))
    assert tm.tracks == {} and "icao:AA0001" in tm.deleted


def test_covariance_grows_while_coasting_through_dropouts():
    tm = TrackManager(TrackingConfig())
    fly(tm, [float(t) for t in range(10)])
    traces = [np.trace(tm.predict_all(t, own(t)).position_cov[0]) for t in (9.0, 11.0, 14.0, 18.0)]
    assert all(b > a for a, b in zip(traces, traces[1:]))  # uncertainty only grows without reports
    assert traces[-1] > 3 * traces[0]


@pytest.mark.parametrize("emitter, imm", [(0, True), (1, True), (14, True), (3, False), (5, False)])
def test_an_aircraft_that_gives_no_category_is_tracked_as_one_that_may_turn(emitter, imm):
    """No emitter category (0: many light aircraft's transponders, and every .daa file) gets the IMM's turn
    modes, as light aircraft and drones do; large and heavy aircraft a constant-velocity filter."""
    tm = TrackManager(TrackingConfig())
    fly(tm, [0.0, 1.0], emitter=emitter)
    assert tm.tracks["icao:AA0001"].filter.is_imm == imm


@pytest.mark.parametrize("emitter", [3, 1])  # a constant-velocity track and an IMM track
def test_a_single_spoofed_jump_is_rejected(emitter):
    tm = TrackManager(TrackingConfig())
    fly(tm, [float(t) for t in range(6)], emitter=emitter)
    assert tm.tracks["icao:AA0001"].filter.is_imm == (emitter == 1)
    before = tm.tracks["icao:AA0001"].filter.x.copy()
    tm.step(6.0, [report(6.0, (6000.0, 3000.0, -200.0), emitter=emitter)], own(6.0))  # 5 km off its track
    assert tm.rejected["gate"] == 1
    np.testing.assert_array_equal(tm.tracks["icao:AA0001"].filter.x, before)  # the rejected report left no trace
    fly(tm, [7.0, 8.0], emitter=emitter)
    x = tm.tracks["icao:AA0001"].filter.x
    assert x[0] == pytest.approx(1000 + 40 * 8, abs=30) and tm.counts.get("reinitiated", 0) == 0


def test_consistent_outliers_reinitiate_the_track_icao_reuse():
    tm = TrackManager(TrackingConfig(reinit_after_outliers=3))
    fly(tm, [float(t) for t in range(6)])
    # The same address now belongs to another aircraft 8 km away, flying west, with another callsign.
    fly(tm, [6.0, 7.0, 8.0], start=(-3000.0, 8000.0, -400.0), vel=(0.0, -50.0, 0.0), callsign="OTHER")
    assert tm.counts["reinitiated"] == 1
    fly(tm, [9.0, 10.0], start=(-3000.0, 8000.0, -400.0), vel=(0.0, -50.0, 0.0), callsign="OTHER")
    t = tm.tracks["icao:AA0001"]
    assert t.filter.x[1] == pytest.approx(8000 - 50 * 10, abs=40) and t.callsign == "OTHER"


def test_callsign_change_is_followed():
    tm = TrackManager(TrackingConfig())
    fly(tm, [0.0, 1.0, 2.0])
    fly(tm, [3.0], callsign="NEWCS")
    assert tm.tracks["icao:AA0001"].callsign == "NEWCS" and tm.counts["callsign_changes"] == 1


def test_reports_older_than_the_track_are_dropped_with_a_reason():
    tm = TrackManager(TrackingConfig())
    fly(tm, [0.0, 1.0, 2.0])
    tm.step(3.0, [report(1.5, (1060.0, 0.0, -200.0))], own(3.0))
    assert tm.rejected["older_than_track"] == 1


def test_unkeyed_reports_associate_by_nearest_neighbour():
    tm = TrackManager(TrackingConfig())
    for t in (0.0, 1.0, 2.0):
        tm.step(t, [report(t, (1000 + 40 * t, 0, -200), key=""), report(t, (0, 3000 - 30 * t, -300), (0, -30, 0),
                                                                         key="")], own(t))
    assert len(tm.tracks) == 2 and tm.counts["initiated"] == 2
    assert all(t.status is Status.CONFIRMED for t in tm.tracks.values())


def test_track_cap_evicts_the_farthest():
    tm = TrackManager(TrackingConfig(max_tracks=3))
    reps = [report(0.0, (1000.0 * (i + 1), 0, -200), key=f"icao:{i:06X}") for i in range(5)]
    tm.step(0.0, reps, own(0.0))
    assert sorted(tm.tracks) == ["icao:000000", "icao:000001", "icao:000002"]
    assert tm.counts["evicted_far"] == 2


def test_reanchoring_keeps_every_track_where_it_was():
    tm = TrackManager(TrackingConfig(reanchor_distance_m=20_000.0))
    fly(tm, [0.0, 1.0, 2.0])
    before = tm.predict_all(3.0, own(3.0))
    abs_before = geo.from_ned(tm.anchor, *(before.rel_position_m[0] + np.array(geo.to_ned(tm.anchor, 51.5, -0.1, 100.0))))
    moved = own(3.0, lat=51.5 + 25_000 / 111_250)  # ownship 25 km north
    tm.step(3.0, [], moved)
    assert tm.counts["reanchored"] == 1 and tm.anchor.lat_deg == pytest.approx(moved.lat_deg)
    after = tm.predict_all(3.0, moved)
    abs_after = geo.from_ned(tm.anchor, *(after.rel_position_m[0] + np.array(geo.to_ned(tm.anchor, moved.lat_deg, moved.lon_deg, 100.0))))
    np.testing.assert_allclose(np.array(abs_after[:2], float), np.array(abs_before[:2], float), atol=1e-7)
    # Velocity turns with the tangent plane: 25 km is a 0.2° tilt, 0.16 m/s of a 40 m/s track into the vertical.
    np.testing.assert_allclose(after.velocity_mps[0, :2], before.velocity_mps[0, :2], atol=0.05)
    assert abs(after.velocity_mps[0, 2] - before.velocity_mps[0, 2]) < 40.0 * 25_000 / 6.37e6 * 1.1
    fly(tm, [4.0, 5.0])  # and it keeps tracking in the new frame
    assert tm.tracks["icao:AA0001"].hits >= 5 and tm.rejected.get("gate", 0) == 0


def test_imm_beats_constant_velocity_on_a_turning_aircraft():
    errors = {}
    for emitter, imm_types in ((1, (1,)), (1, ())):
        rng = np.random.default_rng(4)  # the same noise for both filters
        tm = TrackManager(dataclasses.replace(TrackingConfig(), imm_emitter_types=imm_types))
        err = []
        heading, speed, pos = 0.0, 50.0, np.array([0.0, 0.0, -300.0])
        for k in range(90):
            t = float(k)
            if 20 <= k < 60:
                heading += math.radians(3.0)
            vel = speed * np.array([math.cos(heading), math.sin(heading), 0.0])
            pos = pos + vel
            z = pos + rng.normal(0, [20, 20, 8])
            zv = vel + rng.normal(0, 1.5, 3)
            tm.step(t, [report(t, z, tuple(zv), emitter=emitter)], own(t))
            if k > 25:
                err.append(np.linalg.norm(tm.tracks["icao:AA0001"].filter.x[:2] - pos[:2]))
        errors[bool(imm_types)] = np.sqrt(np.mean(np.square(err)))
    assert errors[True] < errors[False]


def test_the_track_view_carries_the_turn_it_is_flying_and_none_on_a_straight_leg():
    """Reports of a 2°/s turn with ADS-B's noise: the view's turn rate is within 0.8°/s of 2°/s from a few seconds
    into the turn to its end, and 0 on the straight legs before and after (the resolution predicts along it)."""
    rng = np.random.default_rng(7)
    tm = TrackManager(TrackingConfig())
    heading, speed, pos = 0.0, 60.0, np.array([2000.0, 0.0, -300.0])
    seen = {}
    for k in range(80):
        t = float(k)
        if 20 <= k < 50:
            heading += math.radians(2.0)
        vel = speed * np.array([math.cos(heading), math.sin(heading), 0.0])
        pos = pos + vel
        tm.step(t, [report(t, pos + rng.normal(0, [15, 15, 10]), tuple(vel + rng.normal(0, 1.5, 3)), emitter=1)],
                own(t))
        view = tm.predict_all(t, own(t))
        if len(view.keys):  # confirmed
            seen[k] = math.degrees(view.turn_rate_radps[0])
    assert all(abs(seen[k] - 2.0) < 0.8 for k in range(25, 52))  # the IMM's output wanders ±0.7°/s about it
    assert all(seen[k] == 0.0 for k in range(2, 20)) and all(seen[k] == 0.0 for k in range(60, 80))


def test_stacked_imm_is_filterpys_imm_estimator():
    """The tracker's IMM does filterpy's IMMEstimator cycle with stacked modes: same estimates, step by step."""
    from filterpy.kalman import IMMEstimator, KalmanFilter

    from daa_service.tracking.models import (DIM, H_FULL, H_POS, StackedImm, TrackFilter, ct_transition,
                                             process_noise)

    rng = np.random.default_rng(4)
    x0, p0 = np.array([0, 0, -300, 40.0, 10.0, 0]), np.diag([200.0] * 3 + [25.0] * 3)
    omegas = (0.0, np.radians(3.0), -np.radians(3.0))
    kfs = []
    for _ in omegas:
        kf = KalmanFilter(DIM, DIM)
        kf.x, kf.P = x0.copy(), p0.copy()
        kfs.append(kf)
    mu, trans = np.array(TrackFilter.MODE_PROBABILITIES), np.array(TrackFilter.MODE_TRANSITIONS)
    ref = IMMEstimator(kfs, mu.copy(), trans)
    mine = StackedImm(x0, p0, mu, trans)
    truth = x0.copy()
    for step in range(40):
        dt = float(rng.uniform(0.5, 2.0))
        turn = ct_transition(dt, np.radians(2.5) if 10 <= step < 25 else 0.0)
        truth = turn @ truth
        q = process_noise(dt, 0.1, 0.03)
        fs = np.array([ct_transition(dt, w) for w in omegas])
        for kf, f in zip(kfs, fs):
            kf.F, kf.Q = f, q
        ref.predict()
        mine.predict(fs, q)
        h = H_POS if step % 3 == 0 else H_FULL  # reports with and without velocity
        r = np.diag([225.0, 225.0, 100.0, 2.25, 2.25, 1.0])[: len(h), : len(h)]
        z = h @ truth + rng.normal(0, 1, len(h)) * np.sqrt(np.diag(r))
        for kf in kfs:
            kf.H, kf.R, kf.dim_z = h, r, len(z)
        ref.update(z)
        d2 = mine.update(z, h, r)
        np.testing.assert_allclose(mine.x, ref.x, rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(mine.P, ref.P, rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(mine.mu, ref.mu, rtol=1e-9, atol=1e-12)
        # the gate's d²: the mode that explains the report best
        assert d2 == pytest.approx(min(float(kf.mahalanobis) ** 2 for kf in kfs), rel=1e-9)


@pytest.mark.parametrize("imm", [False, True])
def test_position_only_reports_update_the_track(imm):
    from daa_service.tracking.models import H_POS

    f = TrackFilter(np.array([0, 0, 0, 30.0, 0, 0]), np.diag([100.0] * 3 + [9.0] * 3), 0.0, TrackingConfig(), imm)
    before = np.trace(f.P[:3, :3])
    accepted, d2 = f.gated_update(1.0, np.array([31.0, 1.0, 0.0]), H_POS, np.diag([100.0, 100.0, 50.0]), 30.0)
    assert accepted and d2 < 30.0
    assert f.x[0] == pytest.approx(30.0, abs=2.0) and np.trace(f.P[:3, :3]) < before + 3 * 0.1


@pytest.mark.parametrize("imm", [True, False], ids=["imm", "constant_velocity"])
def test_batched_updates_equal_one_by_one(imm):
    """``imm_gated_updates`` / ``cv_gated_updates`` (every track of a step at once) against each filter's own
    ``gated_update`` (the constant-velocity one through filterpy's ``KalmanFilter``): the same gate decisions,
    states and covariances (to rounding), rejected tracks untouched; constant velocity with full and
    position-only reports."""
    import copy

    from daa_service.tracking.models import H_FULL, H_POS, cv_gated_updates, imm_gated_updates

    rng = np.random.default_rng(9 if imm else 10)
    cfg = TrackingConfig()
    filters = [TrackFilter(np.array([0, 0, -300, 40.0, 5.0 * k, 0]), np.diag([200.0] * 3 + [25.0] * 3), 0.0, cfg,
                           imm) for k in range(6)]
    for f in filters:  # give each its own history (and mode probabilities)
        for t in (1.0, 2.0, 3.0):
            f.gated_update(t + rng.uniform(0, 0.5), f.x + rng.normal(0, 5, 6), H_FULL, np.eye(6) * 25, 1e9)
    batched = imm_gated_updates if imm else cv_gated_updates
    for h, k in ((H_FULL, 6),) if imm else ((H_FULL, 6), (H_POS, 3)):
        singles = copy.deepcopy(filters)
        t = np.array([4.0, 4.5, 5.0, 4.2, filters[4].t_s, 6.0]) + (2.0 if k == 3 else 0.0)  # one at its own time
        z = np.array([(h @ f.predicted(tk)[0]) for f, tk in zip(filters, t)]) + rng.normal(0, 5, (6, k))
        z[3, :3] += 2000.0  # a spoofed jump: rejected, left untouched
        r = np.repeat((np.eye(k) * 25)[None], 6, axis=0)
        before = copy.deepcopy(filters[3])
        accepted, d2 = batched(filters, t, z, h, r, 30.0)
        for f, s, tk, zk, ok, dk in zip(filters, singles, t, z, accepted, d2):
            ok1, d1 = s.gated_update(float(tk), zk, h, np.eye(k) * 25, 30.0)
            assert ok == ok1 and dk == pytest.approx(d1, rel=1e-9)
            np.testing.assert_allclose(f.x, s.x, rtol=1e-9, atol=1e-9)
            np.testing.assert_allclose(f.P, s.P, rtol=1e-9, atol=1e-9)
            assert f.t_s == s.t_s
        assert list(accepted) == [True, True, True, False, True, True]
        np.testing.assert_array_equal(filters[3].x, before.x)


def test_tracks_whose_doubted_velocity_axes_differ_are_updated_with_their_own_models():
    """Two tracks in one step whose reports keep different rows (a doubted velocity axis left out) are
    updated each with its own measurement model, as one by one."""
    import copy

    from daa_service.tracking.manager import _update_many
    from daa_service.tracking.models import H_FULL

    cfg = TrackingConfig()
    tm = TrackManager(cfg)
    x0 = np.array([0, 0, -300, 40.0, 5.0, 0])
    for imm in (False, True):
        tracks = []
        for k, keep in enumerate(([0, 1, 2, 3, 5], [0, 1, 2, 4, 5])):  # north velocity doubted; east doubted
            f = TrackFilter(x0 + k, np.diag([200.0] * 3 + [25.0] * 3), 0.0, cfg, imm)
            z = (H_FULL @ f.predicted(1.0)[0] + np.array([5.0, -3.0, 2.0, 4.0, -4.0, 1.0]))[keep]
            tracks.append((f, z, H_FULL[keep], (np.eye(6) * 25)[np.ix_(keep, keep)]))
        singles = [copy.deepcopy(f) for f, *_ in tracks]
        items = [(tm, (type("T", (), {"filter": f, "key": str(i)})(), type("R", (), {"t_s": 1.0})(), z, h, r))
                 for i, (f, z, h, r) in enumerate(tracks)]
        calls = []
        tm._updated = lambda track, report, z, h, r, accepted: calls.append(accepted)
        _update_many(items)
        assert calls == [True, True]
        for (f, z, h, r), s in zip(tracks, singles):
            assert s.gated_update(1.0, z, h, r, 1e9)[0]
            np.testing.assert_allclose(f.x, s.x, rtol=1e-9, atol=1e-9)


class _SweepEveryTick(TrackManager):
    """The reference: the deleter consulted on every step, no shortcut."""

    def _sweep(self, now_s):
        self._quiet_until_s = -math.inf
        return super()._sweep(now_s)


@settings(max_examples=40, deadline=None)
@given(st.lists(st.tuples(st.sampled_from(["icao:A", "icao:B", "icao:C"]), st.floats(0.0, 2.5)), max_size=60),
       st.lists(st.floats(0.0, 6.0), min_size=60, max_size=60))
def test_the_sweep_shortcut_keeps_track_life_exactly(reports, gaps):
    """Tracks coast and go at the same ticks whether or not the deleter is skipped while nothing can be due —
    with late reports (latency up to 2.5 s) starting tracks, and silences long enough to coast and delete."""
    fast, ref = TrackManager(TrackingConfig()), _SweepEveryTick(TrackingConfig())
    t = 0.0
    for (key, latency), gap in zip(reports, gaps):
        t += gap
        rep = [report(t - latency, (1000.0 + 40 * (t - latency), 0.0, -200.0), key=key)]
        for now in (t, t + 0.5 * gap, t + gap):
            gone = (fast.step(now, rep, own(now)), ref.step(now, rep, own(now)))
            rep = []
            assert gone[0] == gone[1]
            assert {k: tr.status for k, tr in fast.tracks.items()} == {k: tr.status for k, tr in ref.tracks.items()}


def test_a_flood_of_new_addresses_starts_only_the_nearest_within_the_budget():
    """60 new addresses in one step with a budget of 20: the 20 nearest start tracks, the rest are counted and
    start when they report again (here they do, and the budget takes the next nearest)."""
    tm = TrackManager(TrackingConfig(max_initiations_per_step=20))
    ranges = np.linspace(500.0, 30_000.0, 60)[::-1]  # farthest first in the stream
    reports = lambda t: [report(t, (r, 0.0, -100.0), key=f"icao:{k:06X}") for k, r in enumerate(ranges)]  # noqa
    tm.step(0.0, reports(0.0), own(0.0))
    started = {int(k[5:], 16) for k in tm.tracks}
    assert started == set(range(40, 60))  # the 20 nearest
    assert tm.rejected["initiation_budget"] == 40
    tm.step(1.0, reports(1.0), own(1.0))
    assert len(tm.tracks) == 40 and {int(k[5:], 16) for k in tm.tracks} >= set(range(20, 60))


def test_a_reported_vertical_rate_the_positions_contradict_is_not_believed():
    """Descending at 2.5 m/s while its ADS-B says +2.5 m/s (climbing): the positions win, the track descends."""
    rng = np.random.default_rng(4)
    tm = TrackManager(TrackingConfig())
    for k in range(80):  # 40 s at 2 Hz
        t = 0.5 * k
        truth = np.array([3000.0 - 40.0 * t, 0.0, -300.0 + 2.5 * t])  # NED: down is positive
        noisy = truth + rng.normal(0.0, [15.0, 15.0, 10.0])
        tm.step(t, [report(t, noisy, vel=(-40.0 + rng.normal(0, 1.5), rng.normal(0, 1.5), -2.5), emitter=1)],
                own(t))
    track = tm.tracks["icao:AA0001"]
    assert tm.counts["velocity_doubted_vertical"] == 1 and "horizontal" not in track.velocity_check.doubted
    # it descends, as its positions say (believing the reports, the track climbs at 2.1 m/s)
    assert track.filter.x[5] == pytest.approx(2.5, abs=1.0)
    assert track.filter.x[3] == pytest.approx(-40.0, abs=1.5)  # and the horizontal velocity is still the reports'


def test_honest_noisy_reports_are_never_doubted():
    """The evaluation's sensor (15 m / 10 m / 1.5 m/s / 1 m/s noise) on turning, climbing aircraft."""
    rng = np.random.default_rng(5)
    tm = TrackManager(TrackingConfig())
    for k in range(40):
        key = f"icao:{k:06X}"
        turn, climb, speed = rng.uniform(-3, 3), rng.uniform(-5, 5), rng.uniform(20, 80)
        for j in range(80):
            t = 1.0 * j + 0.01 * k
            hdg = math.radians(turn * t)
            vel = np.array([speed * math.cos(hdg), speed * math.sin(hdg), -climb])
            pos = (np.array([speed / math.radians(turn) * math.sin(hdg), speed / math.radians(turn) *
                             (1 - math.cos(hdg)), -500.0 - climb * t]) if abs(turn) > 1e-3 else vel * t)
            tm.step(t, [report(t, pos + rng.normal(0, [15, 15, 10]), vel=tuple(vel + rng.normal(0, [1.5, 1.5, 1.0])),
                               key=key, emitter=1)], own(t))
    assert not any(k.startswith("velocity_doubted") for k in tm.counts), dict(tm.counts)


@pytest.mark.parametrize("rate_degps", [2.0, 3.0, -3.0])
def test_a_turns_first_reports_are_not_gated_out_and_the_track_is_kept(rate_degps):
    """GA at 75 m/s entering a standard-rate turn, ADS-B's noise: the IMM's turn modes explain the onset, so no
    report is gated and the track is never started over (gated on the constant-velocity mode alone, a 2.6°/s
    turn lost three reports and its turn history, and was seen turning 11 s after it began)."""
    for seed in range(5):
        rng = np.random.default_rng(seed)
        tm = TrackManager(TrackingConfig())
        heading, speed, pos = 0.0, 75.0, np.array([3000.0, 0.0, -300.0])
        for k in range(60):
            t = float(k)
            if k >= 20:
                heading += math.radians(rate_degps)
            vel = speed * np.array([math.cos(heading), math.sin(heading), 0.0])
            pos = pos + vel
            tm.step(t, [report(t, pos + rng.normal(0, [15, 15, 10]), tuple(vel + rng.normal(0, 1.5, 3)), emitter=1)],
                    own(t))
        assert tm.rejected.get("gate", 0) == 0 and tm.counts.get("reinitiated", 0) == 0, (seed, tm.rejected)
