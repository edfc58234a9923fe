"""The vectorised numpy formulations of the well-clear interval tests and of the bands' CD3D interval, as they
were before they were compiled (git history of daa_service/detection/wellclear.py and daidalus_bands.py, session
28): the oracle tests/test_compiled.py compares the kernels with, float for float."""

import numpy as np

from daa_service.detection.daidalus_bands import _aeq_v

_TINY = 1e-12


def _dot(a, b):
    return np.einsum("ij,ij->i", a, b)


def taumod_s(dthr, s2, v2, modified_tau=True):
    if not modified_tau:
        return np.full(len(s2), -1.0)
    sdotv, sqs = _dot(s2, v2), _dot(s2, s2)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        return np.where(sdotv < 0, (dthr ** 2 - sqs) / np.where(sdotv < 0, sdotv, -1.0), -1.0)


def tcpa_s(s2, v2):
    vv, sv = _dot(v2, v2), _dot(s2, v2)
    return np.where(vv > _TINY, -sv / np.where(vv > _TINY, vv, 1.0), 0.0)


def delta(s2, v2, d):
    det = s2[:, 0] * v2[:, 1] - s2[:, 1] * v2[:, 0]
    return d * d * _dot(v2, v2) - det * det


def theta_d(s2, v2, eps, d):
    vv, sv = _dot(v2, v2), _dot(s2, v2)
    with np.errstate(divide="ignore", invalid="ignore"):
        return (-sv + eps * np.sqrt(np.maximum(delta(s2, v2, d), 0.0))) / np.where(vv > 0, vv, 1.0)


def horizontal_violation(det, s2, v2, modified_tau=True):
    at = s2 + v2 * tcpa_s(s2, v2)[:, None]
    tau = taumod_s(det.dthr_m, s2, v2, modified_tau)
    return (np.hypot(s2[:, 0], s2[:, 1]) <= det.dthr_m) | (
        (np.hypot(at[:, 0], at[:, 1]) <= det.dthr_m) & (tau >= 0) & (tau <= det.tthr_s))


def vertical_interval(det, sz, vz, b, t):
    level = vz == 0
    inside = np.abs(sz) <= det.zthr_m
    safe_vz = np.where(level, 1.0, vz)
    act_h = np.maximum(det.zthr_m, np.abs(vz) * det.tcoa_s)
    sign = np.sign(safe_vz)
    with np.errstate(over="ignore", invalid="ignore"):
        entry = (-sign * act_h - sz) / safe_vz
        exit_ = (sign * det.zthr_m - sz) / safe_vz
    none = (t < entry) | (exit_ < b)
    lo = np.where(none, t, np.maximum(b, entry))
    hi = np.where(none, b, np.minimum(t, exit_))
    return np.where(level, np.where(inside, b, t), lo), np.where(level, np.where(inside, t, b), hi)


def horizontal_interval(det, horizon, s2, v2):
    sqs, sdotv, a = _dot(s2, s2), _dot(s2, v2), _dot(v2, v2)
    sq_d = det.dthr_m ** 2
    b = 2 * sdotv + det.tthr_s * a
    c = sqs + det.tthr_s * sdotv - sq_d
    theta_out = theta_d(s2, v2, +1, det.dthr_m)
    t_in = np.array(horizon, dtype=float, copy=True)
    t_out = np.zeros_like(t_in)
    static_inside = (a <= _TINY) & (sqs <= sq_d)
    inside = ~static_inside & (sqs <= sq_d)
    discr = b * b - 4 * a * c
    approaching = ~static_inside & ~inside & (a > _TINY) & (sdotv < 0) & (discr >= 0)
    with np.errstate(divide="ignore", invalid="ignore"):
        t_entry = (-b - np.sqrt(np.maximum(discr, 0.0))) / (2 * np.where(a > 0, a, 1.0))
    enters = approaching & (delta(s2, v2, det.dthr_m) >= 0) & (t_entry <= horizon)
    t_in = np.where(static_inside | inside, 0.0, np.where(enters, np.maximum(0.0, t_entry), t_in))
    t_out = np.where(static_inside, horizon, np.where(inside | enters, np.minimum(horizon, theta_out), t_out))
    return t_in, t_out


def interval(det, s, v, b, t, modified_tau=True):
    lo, hi = vertical_interval(det, s[:, 2], v[:, 2], b, t)
    s2, v2 = s[:, :2], v[:, :2]
    step = s2 + v2 * lo[:, None]
    with np.errstate(invalid="ignore"):
        h_in, h_out = horizontal_interval(det, hi - lo, step, v2)
        t_in, t_out = h_in + lo, h_out + lo
        point = np.abs(lo - hi) <= 2.2e-14 * np.abs(hi)
    point_hit = point & horizontal_violation(det, step, v2, modified_tau)
    t_in = np.where(point, np.where(point_hit, lo, t), t_in)
    t_out = np.where(point, np.where(point_hit, hi, b), t_out)
    empty = lo > hi
    return np.where(empty, t, t_in), np.where(empty, b, t_out)


def cd3d_interval(d, h, s, vo, vi, b, t):
    """daidalus_bands.Cylinder.interval."""
    n = len(s)
    b = np.broadcast_to(np.asarray(b, float), (n,))
    t = np.broadcast_to(np.asarray(t, float), (n,))
    t_in, t_out = t + 1.0, b.copy()
    s2, v2 = s[:, :2], vo[:, :2] - vi[:, :2]
    vz = vo[:, 2] - vi[:, 2]
    valid = (b >= 0) & (b < t)
    same_h = _aeq_v(vo[:, 0], vi[:, 0]) & _aeq_v(vo[:, 1], vi[:, 1])
    sq = _dot(s2, s2)
    h_los = ~_aeq_v(sq, np.full(n, d * d)) & (sq < d * d)
    level = _aeq_v(vo[:, 2], vi[:, 2])
    az = np.abs(s[:, 2])
    v_los = ~_aeq_v(az, np.full(n, h)) & (az < h)
    safe_vz = np.where(level, 1.0, vz)
    sign = np.sign(safe_vz)
    with np.errstate(all="ignore"):
        th_in = (-sign * h - s[:, 2]) / safe_vz
        th_out = (sign * h - s[:, 2]) / safe_vz
        a = same_h & h_los
        lo = np.where(level, np.where(v_los, b, t + 1.0), np.minimum(np.maximum(th_in, b), t))
        hi = np.where(level, np.where(v_los, t, b), np.maximum(np.minimum(th_out, t), b))
        t_in, t_out = np.where(a, lo, t_in), np.where(a, hi, t_out)
        vv = _dot(v2, v2)
        cross = s2[:, 0] * v2[:, 1] - s2[:, 1] * v2[:, 0]
        disc = d * d * vv - cross * cross
        m = ~same_h & (disc > 0)
        sv = _dot(s2, v2)
        root = np.sqrt(np.maximum(disc, 0.0))
        safe_vv = np.where(vv > 0, vv, 1.0)
        td1, td2 = (-sv - root) / safe_vv, (-sv + root) / safe_vv
        lo = np.where(level, np.where(v_los, np.minimum(np.maximum(td1, b), t), t + 1.0),
                      np.minimum(np.maximum(np.maximum(td1, th_in), b), t))
        hi = np.where(level, np.where(v_los, np.maximum(np.minimum(td2, t), b), b),
                      np.maximum(np.minimum(np.minimum(td2, th_out), t), b))
    t_in, t_out = np.where(m, lo, t_in), np.where(m, hi, t_out)
    return np.where(valid, t_in, t + 1.0), np.where(valid, t_out, b)


def conflict(detector, s, vo, vi, b, t):
    """daidalus_bands.Detector.conflict: ``interval`` is the detector's (compiled: compared above)."""
    from daa_service.detection.daidalus_bands import _aless_v

    n = len(s)
    b = np.broadcast_to(np.asarray(b, float), (n,))
    t = np.broadcast_to(np.asarray(t, float), (n,))
    point = _aeq_v(b, t)
    t_in, t_out = detector._interval(s, vo, vi, b, np.where(point, b + 1.0, t))
    hit = _aless_v(t_in, t_out)
    hit = np.where(point, hit & _aeq_v(t_in, b), hit)
    return hit & ~(~point & (b > t))
