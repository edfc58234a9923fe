"""The one plan-view style: every track with its start and end markers and the way it flies."""

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from daa_service import figures  # noqa: E402


def test_a_track_has_its_line_start_end_and_two_arrows_pointing_the_way_it_flies():
    fig, ax = plt.subplots()
    ne = np.column_stack([np.linspace(0, 1000, 200), np.zeros(200)])  # due north
    figures.track(ax, ne, figures.OWNSHIP, "ownship")
    figures.plan_axes(ax, "test")
    lines = ax.get_lines()
    assert [ln.get_marker() for ln in lines] == ["None", "o", "s"]
    assert (lines[1].get_ydata()[0], lines[2].get_ydata()[0]) == (0.0, 1000.0)  # start south, end north
    arrows = [c for c in ax.get_children() if isinstance(c, matplotlib.text.Annotation)]
    assert len(arrows) == 2 and all(a.xy[1] > a.xyann[1] for a in arrows)  # pointing north
    assert ax.get_xlabel() == "east (m)" and ax.get_aspect() == 1.0 and "● start" in ax.get_title()
    plt.close(fig)
