"""The dashboard's direction bands (detection/live_bands.py): the tracker's NED picture in DAIDALUS's frame."""

import numpy as np

from daa_service.detection.live_bands import LiveBands


def region_at(bands, heading_deg: float) -> str:
    return next(r for lo, hi, r in bands.bands if lo <= heading_deg % 360.0 <= hi)


def test_traffic_to_the_east_closes_the_eastern_headings_not_the_western_ones():
    """Flying north at 15 m/s with an intruder 2 km east coming west at 30 m/s: turning toward it (east,
    south-east) is in conflict, away from it (west) is not, nor is flying on; the bands cover every heading."""
    b = LiveBands("sUAS").step(0.0, ("a",), np.array([[0.0, 2000.0, 0.0]]), np.array([[0.0, -30.0, 0.0]]),
                               np.array([15.0, 0.0, 0.0]), 120.0, {"a": 0})
    assert b.track_deg == 0.0 and b.region == "NONE" and b.traffic == 1
    assert region_at(b, 90.0) in ("MID", "NEAR") and region_at(b, 135.0) in ("MID", "NEAR")
    assert region_at(b, 270.0) == "NONE" and region_at(b, 225.0) == "NONE"
    assert abs(sum(hi - lo for lo, hi, _ in b.bands) - 360.0) < 1e-6


def test_far_or_no_traffic_leaves_every_heading_free_and_only_the_nearest_count():
    lb = LiveBands("sUAS", max_traffic=3)
    far = lb.step(0.0, ("a",), np.array([[0.0, 20000.0, 0.0]]), np.array([[0.0, -30.0, 0.0]]),
                  np.array([15.0, 0.0, 0.0]), 120.0, {})
    assert far.bands == ((0.0, 360.0, "NONE"),)
    assert lb.step(1.0, (), np.zeros((0, 3)), np.zeros((0, 3)), np.array([15.0, 0.0, 0.0]), 120.0, {}).traffic == 0
    keys = tuple(f"k{i}" for i in range(6))
    rel = np.array([[0.0, 30000.0 - 1000.0 * i, 0.0] for i in range(6)])
    many = lb.step(2.0, keys, rel, np.tile([0.0, -30.0, 0.0], (6, 1)), np.array([15.0, 0.0, 0.0]), 120.0, {})
    assert many.traffic == 3
