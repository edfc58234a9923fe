"""The vectorised numpy formulation of the DAIDALUS bands' CD3D interval test and of ``Detector.conflict``, as they
were before they were compiled (git history of daa_service/detection/daidalus_bands.py, session 28): the oracle
tests/test_compiled.py compares the kernels with, float for float."""

import numpy as np


def _aless_v(a, b):
    """Util.almost_less at the default precision."""
    return (a < b) & (b - a > 3.6e-12 * np.maximum(np.abs(a), np.abs(b)))


def _aeq_v(a, b):
    """Util.almost_equals at the default precision (1e-13 absolute next to zero)."""
    diff = np.abs(a - b)
    return (diff <= 3.6e-12 * np.maximum(np.abs(a), np.abs(b))) | (diff < 1e-13) & ((a == 0) | (b == 0))


def _dot(a, b):
    return np.einsum("ij,ij->i", a, b)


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
    """daidalus_bands.Detector.conflict around the detector's own interval test."""
    n = len(s)
    b = np.broadcast_to(np.asarray(b, float), (n,))
    t = np.broadcast_to(np.asarray(t, float), (n,))
    point = _aeq_v(b, t)
    t_in, t_out = detector._interval(s, vo, vi, b, np.where(point, b + 1.0, t))
    hit = _aless_v(t_in, t_out)
    hit = np.where(point, hit & _aeq_v(t_in, b), hit)
    return hit & ~(~point & (b > t))
