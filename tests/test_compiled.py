"""The compiled kernels (daa_service/compiled.py) against the numpy they replaced, float for float, and compiled
once at import: no decision tick ever waits for the compiler.

The references below are the numpy formulations the velocity bands and the cylinder test used before they were
compiled (git history of detection/cpa.py and detection/velocity_bands.py), kept here as the oracle; the
DAIDALUS bands' CD3D interval test's is in reference_cd3d.py."""

import math

import numba
import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

import reference_cd3d
from daa_service.detection import cpa, daidalus_bands, dg, wcv_sum, wcv_sum_rows, wellclear, wellclear_rows
from daa_service.detection import velocity_bands as vb


def reference_cylinder_interval(p, v, radius_m, half_height_m):
    qa = v[..., 0] ** 2 + v[..., 1] ** 2
    qb = 2 * (p[..., 0] * v[..., 0] + p[..., 1] * v[..., 1])
    qc = p[..., 0] ** 2 + p[..., 1] ** 2 - radius_m * radius_m
    disc = qb * qb - 4 * qa * qc
    still = qa < 1e-12
    root = np.sqrt(np.maximum(disc, 0.0))
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        h_lo = np.where(still, np.where(qc < 0, -np.inf, np.inf), (-qb - root) / (2 * qa))
        h_hi = np.where(still, np.where(qc < 0, np.inf, -np.inf), (-qb + root) / (2 * qa))
        h_lo = np.where(~still & (disc <= 0), np.inf, h_lo)
        z0, dz = p[..., 2], v[..., 2]
        flat = np.abs(dz) < 1e-12
        e1, e2 = (-half_height_m - z0) / dz, (half_height_m - z0) / dz
    inside_slab = np.abs(z0) < half_height_m
    v_lo = np.where(flat, np.where(inside_slab, -np.inf, np.inf), np.minimum(e1, e2))
    v_hi = np.where(flat, np.where(inside_slab, np.inf, -np.inf), np.maximum(e1, e2))
    return np.maximum(h_lo, v_lo), np.minimum(h_hi, v_hi)


def reference_entry(p, v, t0, t1, r_m, h_m):
    lo, hi = reference_cylinder_interval(p, v, r_m, h_m)
    lo, hi = np.maximum(lo, t0), np.minimum(hi, t1)
    return np.where(lo < hi, lo, np.inf)


def reference_pieces(v0, candidates, kin, room_up_m=np.inf, room_down_m=np.inf):
    c = len(candidates)
    d, tm = kin.response_s, vb.manoeuvre_time_s(v0, candidates, kin)
    frac = np.arange(vb._RAMP_PIECES + 1) / vb._RAMP_PIECES
    times = np.concatenate([np.zeros((1, c)), d + frac[:, None] * tm[None, :]])
    dv = candidates - v0
    mid = (frac[:-1] + frac[1:]) / 2
    vel = np.concatenate([np.broadcast_to(v0, (1, c, 3)), v0 + mid[:, None, None] * dv[None], candidates[None]])
    z_hold = np.sum(vel[:-1, :, 2] * (times[1:] - times[:-1]), axis=0)
    vz = candidates[:, 2]
    room = np.where(vz < 0, room_up_m + z_hold, room_down_m - z_hold)
    with np.errstate(divide="ignore", invalid="ignore"):
        hold_s = np.where(np.abs(vz) > 1e-9, np.maximum(room, 0.0) / np.abs(vz), np.inf)
    t_stop = np.minimum(times[-1] + hold_s, 1e9)
    level = candidates.copy()
    level[:, 2] = np.where(t_stop < 1e9, 0.0, vz)
    times = np.concatenate([times, t_stop[None], np.full((1, c), np.inf)])
    vel = np.concatenate([vel, level[None]])
    t0, t1 = times[:-1], times[1:]
    steps = vel[:-1] * np.minimum(t1[:-1] - t0[:-1], 1e9)[..., None]
    pos = np.concatenate([np.zeros((1, c, 3)), np.cumsum(steps, axis=0)])
    return pos - vel * t0[..., None], vel, t0, t1


def reference_paths(rel_pos, intruder_vel, v0, candidates, kin, lookahead_s, room_up_m, room_down_m, turn_radps):
    start, vel, t0, t1 = reference_pieces(v0, candidates, kin, room_up_m, room_down_m)
    i_start, i_vel, s0, s1 = vb.intruder_paths(rel_pos, intruder_vel, turn_radps, lookahead_s)
    p = i_start[None, None] - start[:, :, None]
    w = i_vel[None, None] - vel[:, :, None]
    hp, hw = p[-1], w[-1]
    ww = np.einsum("cni,cni->cn", hw[..., :2], hw[..., :2])
    with np.errstate(divide="ignore", invalid="ignore"):
        t_cpa = np.where(ww > 1e-9, -np.einsum("cni,cni->cn", hp[..., :2], hw[..., :2]) / ww, 0.0)
    t_cpa = np.where(np.isinf(s1), t_cpa, 0.0)
    horizon = np.maximum(t_cpa, lookahead_s)[None]
    t0 = np.minimum(np.maximum(t0[..., None], s0), horizon)
    t1 = np.minimum(np.minimum(t1[..., None], s1), horizon)
    return p, w, t0, t1, np.maximum(t_cpa, 0.0).max(axis=1)


def same(a, b) -> bool:
    return np.array_equal(a, b, equal_nan=True)


coord = st.floats(-3000, 3000)
speed = st.floats(-80, 80)
special = st.sampled_from([0.0, 1e-13, -1e-13, 600.0, -600.0, 75.0])  # the branches' edges


@settings(max_examples=300, deadline=None)
@given(st.lists(st.tuples(*(st.one_of(x, special) for x in (coord, coord, st.floats(-200, 200), speed, speed,
                                                              st.floats(-6, 6)))),
                min_size=1, max_size=20).map(np.array),
       st.floats(1.0, 2000.0), st.floats(1.0, 300.0))
def test_the_compiled_cylinder_test_is_numpy_s_float_for_float(rows, radius_m, half_height_m):
    p, v = rows[:, :3], rows[:, 3:]
    lo, hi = cpa.cylinder_interval(p, v, radius_m, half_height_m)
    ref_lo, ref_hi = reference_cylinder_interval(p, v, radius_m, half_height_m)
    assert same(lo, ref_lo) and same(hi, ref_hi)
    assert np.shape(cpa.cylinder_interval(p[0], v[0], radius_m, half_height_m)[0]) == ()  # one pair: scalars


def test_the_compiled_bands_paths_and_entries_are_numpy_s_float_for_float():
    rng = np.random.default_rng(7)
    for trial in range(80):
        kin = vb.Kinematics(float(rng.uniform(0.5, 4)), float(rng.uniform(0.3, 2)), float(rng.uniform(0.0, 2)))
        v0 = rng.normal(0, 8, 3)
        v0[2] = rng.normal(0, 1) if trial % 7 else 0.0
        cands = vb.candidates(v0, 15.0, 2.5, 1.5, trial % 3 != 0, trial % 4 != 0)
        m = int(rng.integers(1, 6))
        rel = rng.normal(0, 1500, (m, 3))
        rel[:, 2] = rng.normal(0, 60, m)
        vel = rng.normal(0, 50, (m, 3))
        vel[:, 2] = rng.normal(0, 2, m) if trial % 5 else 0.0
        turn = rng.choice([0.0, 0.03, -0.05], m) if trial % 2 else None
        up, down = (float(rng.uniform(0, 100)), float(rng.uniform(0, 100))) if trial % 5 else (np.inf, np.inf)
        got = vb.paths(rel, vel, v0, cands, kin, 60.0, up, down, turn)
        ref = reference_paths(rel, vel, v0, cands, kin, 60.0, up, down, turn)
        for name, r in zip(("p", "w", "t0", "t1", "diverging"), ref):
            assert same(getattr(got, name), r), (trial, name)
        for radius_m in (150.0, 600.0, 1200.0):
            want = reference_entry(got.p, got.w, got.t0, got.t1, radius_m, 76.0)
            assert same(vb._entry(got.p, got.w, got.t0, got.t1, radius_m, 76.0), want), trial
            every = np.ones(len(cands), dtype=bool)
            first = want.min(axis=(0, 2))
            assert same(vb._first_entry(got.p, got.w, got.t0, got.t1, every, radius_m, 76.0), first), trial
            assert same(vb._free_of(got.p, got.w, got.t0, got.t1, every, radius_m, 76.0), np.isinf(first)), trial
            some = rng.random(len(cands)) < 0.5
            assert same(vb._first_entry(got.p, got.w, got.t0, got.t1, some, radius_m, 76.0),
                        np.where(some, first, np.nan)), trial
            assert same(vb._free_of(got.p, got.w, got.t0, got.t1, some, radius_m, 76.0), some & np.isinf(first)), trial


def _pairs(rng, n: int, spread_m: float, height_m: float, speed_mps: float, climb_mps: float):
    """n random relative positions and velocities, (n, 3) each: horizontal and vertical spreads apart."""
    p = rng.normal(0, spread_m, (n, 3))
    p[:, 2] = rng.normal(0, height_m, n)
    v = rng.normal(0, speed_mps, (n, 3))
    v[:, 2] = rng.normal(0, climb_mps, n)
    return p, v


def test_any_free_answers_what_the_bands_answer_candidate_by_candidate():
    """``any_free`` builds and tests one candidate at a time and stops at the first free one: the same question
    as ``bands(…).free.any()``, asked of every kind of input (turns, room, sparse candidate sets, nothing free)."""
    rng = np.random.default_rng(5)
    answers = []
    for trial in range(600):
        m = int(rng.integers(1, 5))
        rel, vel = _pairs(rng, m, 1500, 60, 40, 2)
        v0 = rng.normal(0, 12, 3)
        turn = np.where(rng.random(m) < 0.3, rng.normal(0, 0.05, m), 0.0) if trial % 2 else None
        kin = vb.Kinematics(float(rng.uniform(0.5, 3)), float(rng.uniform(0.5, 2)), float(rng.uniform(0.2, 5)))
        cands = vb.candidates(v0, float(rng.uniform(5, 25)), 2.5, 1.5, trial % 5 != 0, trial % 7 != 0)
        if trial % 3 == 0:
            cands = cands[rng.random(len(cands)) < 0.1]
        r_m, h_m = float(rng.uniform(50, 2500)), float(rng.uniform(20, 300))
        up, down = float(rng.uniform(0, 100)), float(rng.uniform(0, 100))
        want = bool(vb.bands(rel, vel, v0, cands, kin, r_m, h_m, 60.0, room_up_m=up, room_down_m=down, rank=False,
                             turn_radps=turn, first_entry=False).free.any())
        assert vb.any_free(rel, vel, v0, cands, kin, r_m, h_m, 60.0, up, down, turn) == want, trial
        answers.append(want)
    assert 0.2 < np.mean(answers) < 0.8  # both answers asked often
    kin = vb.Kinematics(1.0, 1.0, 0.5)
    assert vb.any_free(np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(3), np.zeros((2, 3)), kin, 600.0, 76.0, 60.0)
    assert not vb.any_free(np.ones((1, 3)), np.zeros((1, 3)), np.zeros(3), np.zeros((0, 3)), kin, 600.0, 76.0, 60.0)


def _identical(a, b) -> bool:
    a, b = np.asarray(a), np.asarray(b)
    return a.shape == b.shape and same(a, b) and (a.dtype == bool or np.array_equal(np.signbit(a), np.signbit(b)))


def test_the_compiled_well_clear_interval_is_the_vectorised_one_float_for_float():
    """``wellclear_rows.interval`` (the DAIDALUS bands') against ``WcvTaumod.interval`` (numpy: the alerting
    command's), WCV_TAUMOD and CD3D, on pairs that take every branch: level, not moving horizontally, inside, a
    vertical speed that puts the window at infinity, a window of one instant, NaN; b and t scalars and per row."""
    rng = np.random.default_rng(11)
    for trial in range(600):
        n = int(rng.integers(1, 60))
        s, v = _pairs(rng, n, 4000, 200, 100, 5)
        pick = rng.random(n)
        v[pick < 0.15, 2] = 0.0
        v[(pick > 0.1) & (pick < 0.2), :2] = 0.0
        s[pick > 0.9, :2] *= 0.05
        v[(pick > 0.5) & (pick < 0.55), :2] *= 1e-7
        s[0, 0] = np.nan if trial % 50 == 0 else s[0, 0]
        v[0, 2] = 1e-310 if trial % 70 == 0 else v[0, 2]
        thresholds = [(1219.2, 137.16, 35.0, 0.0), (1219.2, 137.16, 0.0, 0.0), (1222.5, 137.2, 35.0, 20.0),
                      (609.6, 76.2, 15.0, 0.0)][trial % 4]
        b, t = [(0.0, 180.0), (5.0, 60.0), (0.0, 0.0)][trial % 3]
        if trial % 5 == 0:
            b, t = rng.choice([0.0, 5.0, 30.0], n), rng.choice([0.0, 30.0, 180.0], n)
        for det in (wellclear.WcvTaumod(*thresholds), wellclear.CdCylinder(*thresholds[:2])):
            with np.errstate(all="ignore"):
                want = det.interval(s, v, b, t)
            got = wellclear_rows.interval(det, s, v, b, t)
            assert all(_identical(x, y) for x, y in zip(got, want)), (trial, type(det).__name__)


def test_the_compiled_sum_interval_is_the_vectorised_one_float_for_float():
    """``wcv_sum_rows.intervals`` (the service's detector's) against ``WcvTaumodSum.intervals`` (numpy: the
    alerting command's, which matches DAIDALUS on its own files), on pairs that take every branch: exact (no
    error), errors below the floor, the relative velocity inside its error disc (slow), inside the volume
    grown by the position error, each tangent case, level and vertical-only windows, NaN; sUAS, DO-365 and CD3D
    thresholds."""
    rng = np.random.default_rng(13)
    branches = set()
    for trial in range(600):
        n = int(rng.integers(1, 40))
        s, v = _pairs(rng, n, 3000, 150, 60, 4)
        pick = rng.random(n)
        errors = np.abs(rng.normal(0, [40, 12, 4, 1.5], (n, 4)))
        errors[pick < 0.1] = 0.0  # exact
        errors[(pick > 0.1) & (pick < 0.15)] *= 1e-6  # below MIN_ERROR
        errors[(pick > 0.15) & (pick < 0.3), 2] = np.hypot(v[(pick > 0.15) & (pick < 0.3), 0],
                                                           v[(pick > 0.15) & (pick < 0.3), 1]) * 1.5  # slow
        s[(pick > 0.3) & (pick < 0.4), :2] *= 0.1  # inside
        v[(pick > 0.4) & (pick < 0.5), 2] = 0.0  # level
        s[(pick > 0.5) & (pick < 0.55), :2] = 0.0  # right above or below
        v[(pick > 0.55) & (pick < 0.6), :2] = 0.0  # not moving horizontally
        edge = (pick > 0.6) & (pick < 0.7)  # the velocity on its error disc's rim, to rounding: the tangent is it
        errors[edge, 2] = np.hypot(v[edge, 0], v[edge, 1]) * (1 - 4e-16 * rng.integers(-8, 9, edge.sum()))
        s[0, 0] = np.nan if trial % 60 == 0 else s[0, 0]
        thresholds = [(609.6, 76.2, 0.0, 0.0), (1219.2, 137.16, 35.0, 0.0), (1222.5, 137.2, 35.0, 20.0)][trial % 3]
        b, t = [(0.0, 60.0), (0.0, 20.0), (5.0, 75.0)][trial % 3]
        for det in (wellclear.WcvTaumod(*thresholds), wellclear.CdCylinder(*thresholds[:2])):
            with np.errstate(all="ignore"):
                want = wcv_sum.WcvTaumodSum(det).intervals(s, v, b, t, errors)
            got = wcv_sum_rows.intervals(det, s, v, b, t, errors)
            assert all(_identical(x, y) for x, y in zip(got, want)), (trial, type(det).__name__)
            branches |= {"conflict" if lo < hi else "none" for lo, hi in zip(*want)}
            branches |= {"from now" for lo in want[0] if lo == b}
    assert branches == {"conflict", "none", "from now"}


def test_the_compiled_cd3d_interval_and_conflict_are_numpy_s_float_for_float():
    """The DAIDALUS bands' CD3D interval and ``Detector.conflict`` (around it and around WCV_TAUMOD's) against
    their vectorised numpy formulation, on pairs that take every branch: the same horizontal velocity, level,
    inside, NaN; b and t scalars and per row, point windows (b = t) among them."""
    rng = np.random.default_rng(11)
    for trial in range(600):
        n = int(rng.integers(1, 60))
        s = rng.normal(0, 4000, (n, 3))
        s[:, 2] = rng.normal(0, 200, n)
        pick = rng.random(n)
        s[pick > 0.9, :2] *= 0.05
        s[0, 0] = np.nan if trial % 50 == 0 else s[0, 0]
        vo, vi = rng.normal(0, 100, (n, 3)), rng.normal(0, 100, (n, 3))
        vi[pick < 0.2, :2] = vo[pick < 0.2, :2]  # the same horizontal velocity
        vi[(pick > 0.15) & (pick < 0.4), 2] = vo[(pick > 0.15) & (pick < 0.4), 2]  # level
        d, h, tthr = [(1219.2, 137.16, 35.0), (609.6, 76.2, 15.0), (1500.0, 30.48, 0.0)][trial % 3]
        b, t = [(0.0, 180.0), (5.0, 60.0), (0.0, 0.0)][trial % 3]
        if trial % 5 == 0:
            b, t = rng.choice([0.0, 5.0, 30.0], n), rng.choice([0.0, 30.0, 180.0], n)
        cyl = daidalus_bands.Cylinder(d, h)
        assert all(_identical(x, y) for x, y in zip(cyl.interval(s, vo, vi, b, t),
                                                    reference_cd3d.cd3d_interval(d, h, s, vo, vi, b, t))), trial
        windows = (b, np.where(rng.random(n) < 0.3, b, t))
        for core in (cyl, wellclear.WcvTaumod(d, h, tthr)):
            det = daidalus_bands.Detector(core)
            assert _identical(det.conflict(s, vo, vi, *windows), reference_cd3d.conflict(det, s, vo, vi, *windows)), \
                trial


def test_every_kernel_is_compiled_at_import_and_never_again():
    kernels = [f for mod in (cpa, vb, wellclear_rows, wcv_sum_rows, daidalus_bands) for f in vars(mod).values()
               if isinstance(f, numba.core.registry.CPUDispatcher)]
    assert len(kernels) >= 8
    before = {k: len(k.signatures) for k in kernels}
    assert all(n == 1 for n in before.values()), before
    # read-only and non-contiguous inputs, the crowded and the ranked paths: each goes through the one signature
    rel = np.broadcast_to(np.array([900.0, 50.0, -10.0]), (40, 3))
    vel = np.broadcast_to(np.array([-40.0, 0.0, 0.5]), (40, 3))
    v0 = np.array([10.0, 0.0, 0.0])
    v0.flags.writeable = False
    cands = vb.candidates(v0, 12.0, 2.5, 1.5, True, True)
    kin = vb.Kinematics(2.0, 1.0, 0.8)
    for crowd in (1, 40):
        vb.bands(rel[:crowd], vel[:crowd], v0, cands, kin, 600.0, 76.0, 60.0, rank_all=True)
        vb.bands(rel[:crowd], vel[:crowd], v0, cands, kin, 600.0, 76.0, 60.0, rank=True, first_entry=False)
        vb.bands(rel[:crowd], vel[:crowd], v0, cands, kin, 600.0, 76.0, 60.0, rank=False, first_entry=False)
        vb.any_free(rel[:crowd], vel[:crowd], v0, cands, kin, 600.0, 76.0, 60.0)
    cpa.cylinder_interval(rel, vel, 600.0, 76.0)
    daidalus_bands.Cylinder(600.0, 76.0).interval(rel, vel, vel[::-1], np.zeros(40), 60.0)  # read-only broadcasts
    daidalus_bands.Detector(daidalus_bands.Cylinder(600.0, 76.0)).conflict(rel, vel, vel[::-1], 0.0, 60.0)
    wellclear_rows.interval(wellclear.WcvTaumod(), rel, vel, np.zeros(40), 60.0)
    wellclear_rows.interval(wellclear.CdCylinder(600.0, 76.0), rel[0], vel[0], 0.0, 60.0)  # one pair
    wcv_sum_rows.intervals(wellclear.WcvTaumod(), rel, vel, 0, 60, np.broadcast_to(np.ones(4), (40, 4)))
    wcv_sum_rows.intervals(wellclear.CdCylinder(600.0, 76.0), rel[0], vel[0], 0.0, 60.0, np.zeros(4))  # one pair
    assert {k: len(k.signatures) for k in kernels} == before


def test_a_kernel_without_a_writable_cache_is_compiled_in_memory():
    """numba refuses cache=True where no cache can be written (no file, a read-only install and no home: measured
    as an unprivileged user); the kernel is then compiled in memory, not an import error that stops the service."""
    from daa_service.compiled import f8, kernel

    namespace = {"kernel": kernel, "f8": f8}
    exec("@kernel(f8(f8))\ndef twice(x):\n    return 2.0 * x\n", namespace)  # no source file: no cache locator
    assert namespace["twice"](21.0) == 42.0
    assert len(namespace["twice"].signatures) == 1


# -- the DG law's AC search (detection/dg.py): the plain-float Python and scipy's brentq it was ----------------
# One deliberate difference: the squares. The Python wrote x ** 2, which is libm's pow — not always the correctly
# rounded square (an ulp off for about one value in a thousand); the kernel multiplies, as numpy's ** 2 does.
# The reference below multiplies too (test_the_squares_are_products_where_python_s_pow_is_an_ulp_off).
def reference_chord_factor(theta_cu):
    half = theta_cu / 2
    return 1.0 if abs(half) < 1e-9 else math.sin(half) / half


def reference_triangle(g, kappa_u, dm, theta_ms, tol=1e-12, max_iter=300):
    from daa_service.angles import wrap

    c, s = math.cos(theta_ms), math.sin(theta_ms)
    tsn, tse, tan, tae = float(g.t_s[0]), float(g.t_s[1]), float(g.t_a[0]), float(g.t_a[1])
    mn, me = -tsn * c + tse * s, -tsn * s - tse * c
    un, ue = g.r_m * tsn + dm * mn, g.r_m * tse + dm * me
    dr = math.sqrt(float(np.array([un, ue]).dot(np.array([un, ue]))))
    tdn, tde = un / dr, ue / dr
    theta_ad = wrap(math.atan2(tde, tdn) - math.atan2(tae, tan))
    sin2_ad = math.sin(theta_ad) * math.sin(theta_ad)
    theta, k = 0.0, math.nan
    for _ in range(max_iter):
        disc = (reference_chord_factor(theta) * g.gamma) * (reference_chord_factor(theta) * g.gamma) - sin2_ad
        if disc < 0:
            return None
        k = -math.cos(theta_ad) + math.sqrt(disc)
        if k <= 1e-12:
            return None
        new = g.gamma * kappa_u * dr / k
        if abs(new) > 2 * math.pi:
            return None
        done = abs(new - theta) < tol
        theta = new
        if done:
            break
    else:
        return None
    scale = g.gamma * reference_chord_factor(theta)
    ln, le = (k * tdn + tan) / scale, (k * tde + tae) / scale
    c, s = math.cos(theta / 2), math.sin(theta / 2)
    rn, re = ln * c - le * s - tan / g.gamma, ln * s + le * c - tae / g.gamma
    rel_len = math.sqrt(float(np.array([rn, re]).dot(np.array([rn, re]))))
    mt = rel_len * dm
    an, ae = dm * mn + mt * (rn / rel_len), dm * me + mt * (re / rel_len)
    return theta, k, ln, le, (an * an + ae * ae - dm * dm - mt * mt) / (2 * dm * mt)


class _Off(Exception):
    pass


def reference_condition(g, kappa_u, dm, side, start_ms=None, tol_rad=1e-9, max_steps=400):
    from scipy.optimize import brentq

    if g.r_m <= dm:
        return None
    sense = -1.0 if side == "cw" else 1.0

    def tri(ms):
        return reference_triangle(g, kappa_u, dm, sense * ms)

    def cos_m(ms):
        t = tri(ms)
        if t is None:
            raise _Off
        return t[4]

    ms = math.pi / 2 - math.asin(dm / g.r_m) if start_ms is None else sense * start_ms
    t, evaluations = tri(ms), 1
    while t is None:
        ms -= 0.05
        if ms < -math.pi / 2:
            return None
        t, evaluations = tri(ms), evaluations + 1
    step = 0.05
    while abs(t[4]) >= tol_rad:
        if evaluations > max_steps:
            return None
        nxt = ms + (1.0 if t[4] < 0 else -1.0) * step
        if abs(nxt) >= math.pi:
            return None
        t_next, evaluations = tri(nxt), evaluations + 1
        if t_next is None:
            step /= 2
            if step < 1e-9:
                return None
            continue
        if (t_next[4] < 0) != (t[4] < 0):
            try:
                ms = brentq(cos_m, *sorted((ms, nxt)), xtol=1e-13)
            except _Off:
                return None
            t, evaluations = tri(ms), evaluations + 1
            break
        ms, t = nxt, t_next
    return sense * ms, t, evaluations


def encounters_for_the_ac_search(n: int):
    """Geometries the law meets (an aircraft converging from 0.5–5 km) and arbitrary ones, several κu and dm."""
    rng = np.random.default_rng(11)
    for i in range(n):
        r = rng.normal(0, 2000, 2) if i % 2 else rng.uniform(500, 5000) * dg.unit(rng.normal(0, 1, 2))
        va = rng.normal(0, 50, 2) if i % 2 else -r / np.linalg.norm(r) * rng.uniform(20, 90) + rng.normal(0, 15, 2)
        g = dg.geometry(r, va, float(rng.uniform(5, 30)))
        kappa = float(rng.choice([0.0, 1e-3, -1e-3, 4e-3, -4e-3, 0.02, rng.normal(0, 5e-3)]))
        yield g, kappa, float(rng.uniform(100, 1500)), ("cw", "acw")[i % 3 % 2], \
            None if i % 3 else float(rng.uniform(-1.5, 1.5)), float(rng.uniform(-3, 3))


def test_the_compiled_ac_search_is_the_python_and_scipy_brentq_it_replaced_float_for_float():
    solved = 0
    for g, kappa, dm, side, start, theta_ms in encounters_for_the_ac_search(2500):
        tri, want = dg.avoidance_triangle(g, kappa, dm, theta_ms), reference_triangle(g, kappa, dm, theta_ms)
        assert (tri is None) == (want is None)
        if tri is not None:
            assert (tri.theta_cu, tri.dr_over_sa, *tri.t_lu, tri.cos_theta_m) == want
        sol, want = dg.avoidance_condition(g, kappa, dm, side, start_ms=start), \
            reference_condition(g, kappa, dm, side, start_ms=start)
        assert (sol is None) == (want is None)
        if sol is not None:
            t = sol.triangle
            assert (sol.theta_ms, (t.theta_cu, t.dr_over_sa, *t.t_lu, t.cos_theta_m), sol.evaluations) == want
            solved += 1
    assert solved > 250  # the searches that end in Brent's bracket among them


def test_the_squares_are_products_where_python_s_pow_is_an_ulp_off():
    """Why the reference multiplies: the γ of an encounter from the generator's set (enc001744), whose square
    libm's pow rounds the other way — the old code's searches for it ended an ulp apart."""
    gamma = 0.30832999529908445
    assert gamma ** 2 != gamma * gamma
    g = dg.Geometry(1515.2259708513568, np.array([-0.9840400483942124, 0.17794713584746527]),
                    np.array([0.8787363183751936, -0.4773075347911556]), gamma, -2.8229044163980372)
    t = dg.avoidance_triangle(g, 0.0, 687.805921689471, 1.060006)
    assert (t.theta_cu, t.dr_over_sa, *t.t_lu, t.cos_theta_m) == reference_triangle(g, 0.0, 687.805921689471, 1.060006)


def test_every_module_with_kernels_is_built_with_the_cache():
    """The image builds the cache by importing ``KERNEL_MODULES``: a module that compiles kernels and is not in
    the list would compile at the service's first start instead."""
    from pathlib import Path

    from daa_service import compiled

    root = Path(compiled.__file__).parent
    defining = {"daa_service." + ".".join(p.relative_to(root).with_suffix("").parts)
                for p in root.rglob("*.py") if "@kernel(" in p.read_text()}
    assert defining == set(compiled.KERNEL_MODULES)
