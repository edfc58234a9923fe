"""tests/sitl/bound.py lays the SITL encounters out as the SITL flies them (no SITL needed)."""

import sys

import numpy as np
import pytest

from conftest import ROOT

sys.path.insert(0, str(ROOT / "tests" / "sitl"))
import bound  # noqa: E402
import encounters  # noqa: E402


@pytest.mark.parametrize("name", list(encounters.ENCOUNTERS))
def test_each_intruder_meets_the_ownship_as_scripted(name):
    enc = bound.layout(name)
    for spec, ac in zip(encounters.ENCOUNTERS[name], enc.intruders):
        own_p = np.ravel(enc.ownship.at(spec.t_cpa_s)[0])
        p, v = (np.ravel(x) for x in ac.at(spec.t_cpa_s))
        np.testing.assert_allclose(p, own_p + [0.0, 0.0, -spec.dz_m], atol=1e-6)  # zero miss at its CPA
        assert np.hypot(v[0], v[1]) == pytest.approx(spec.speed_mps)
        assert -v[2] == pytest.approx(spec.climb_mps)


def test_the_bound_tells_an_escapable_crossing_from_the_overtake():
    from daa_service import config
    from daa_service.sim.dynamics import Response

    cfg, r = config.Config(), Response.recorded()
    crossing = bound.latest_escape_s(bound.layout("crossing-left"), cfg, r)
    assert crossing is not None and 10.0 < crossing < encounters.LEAD_S
    assert bound.latest_escape_s(bound.layout("overtaking"), cfg, r) is None
