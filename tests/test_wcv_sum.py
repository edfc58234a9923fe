"""The vectorised WCV_TAUMOD_SUM (detection/wcv_sum.py) equals, row for row, the scalar restatement of ACCoRD that
the DAIDALUS goldens validated (tests/sum_reference.py), on random pairs and the branches' edge cases."""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from daa_service.detection.wcv_sum import WcvTaumodSum
from daa_service.detection.wellclear import WcvTaumod
from sum_reference import WcvTaumodSum as ScalarSum

DETS = (WcvTaumod(609.6, 76.2, 0.0, 0.0), WcvTaumod(1219.2, 137.16, 35.0, 0.0), WcvTaumod(1219.2, 228.6, 35.0, 20.0))

coord = st.floats(-6000, 6000)
speed = st.floats(-120, 120)
small = st.one_of(st.just(0.0), st.floats(0.0, 300.0))
row = st.tuples(coord, coord, st.floats(-400, 400), speed, speed, st.floats(-15, 15), small, st.floats(0, 60),
                st.one_of(st.just(0.0), st.floats(0, 40)), st.floats(0, 5))


def check(det, rows, b=0.0, t=60.0):
    a = np.array(rows, dtype=float)
    s, v, e = a[:, :3], a[:, 3:6], a[:, 6:10]
    lo, hi = WcvTaumodSum(det).intervals(s, v, b, t, e)
    ref = ScalarSum(det)
    for k in range(len(a)):
        rlo, rhi = ref.interval(s[k], v[k], b, t, tuple(e[k]))
        if rlo > rhi or rlo == rhi:  # no violation: only that it is none matters
            assert not lo[k] < hi[k], (k, rows[k])
        else:
            np.testing.assert_allclose([lo[k], hi[k]], [rlo, rhi], rtol=1e-9, atol=1e-9, err_msg=str(rows[k]))


@settings(max_examples=300, deadline=None)
@given(st.sampled_from(DETS), st.lists(row, min_size=1, max_size=12))
def test_vectorised_sum_equals_the_scalar_one(det, rows):
    check(det, rows)


def test_the_edge_cases_of_each_branch():
    """Inside the grown volume now, a relative velocity inside its own error disc (slow), a position on the
    error circle (tangent lines degenerate), zero errors (the plain detector), level and vertical-only motion."""
    rows = [(100, 0, 0, -50, 0, 0, 300, 30, 10, 1),  # inside now
            (3000, 0, 0, -5, 0, 0, 50, 30, 10, 1),  # slow: |v| below v_err
            (3000, 0, 0, 0, 0, 0, 50, 30, 10, 1),  # still
            (609.6, 0, 0, -40, 10, 0, 0.0, 0, 0, 0),  # no errors
            (0, 0, 500, 0, 0, -20, 30, 10, 5, 1),  # vertical only
            (2000, 2000, 0, -50, -50, 0, 2828.4271247461903 - 0.0, 20, 5, 1),  # on the position disc
            (5000, -300, 80, -90, 5, -2, 100, 40, 20, 3)]
    for det in DETS:
        check(det, rows)
