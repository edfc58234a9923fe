"""One figure style for every plan view the project draws (the demo, the evaluation's samples, `reproduce`):
each track with its start (●) and end (■) and arrows for the way it flies, the ownship blue (unequipped: a wide
pale band under it, so both show when they coincide), intruders red and dotted, north up, metres, equal aspect.
matplotlib only, imported by the caller (Agg)."""

from __future__ import annotations

import numpy as np

OWNSHIP = "tab:blue"
UNEQUIPPED = "tab:gray"
INTRUDER = "tab:red"
LAW_COLOURS = ("tab:blue", "tab:green", "tab:orange", "tab:purple", "tab:brown", "tab:olive", "tab:cyan")


def track(ax, ne: np.ndarray, color: str, label: str, style: str = "-", lw: float = 2.0, band: bool = False,
          zorder: int = 3) -> None:
    """A track of (north, east) rows: its line, start and end markers, two direction arrows."""
    ne = np.asarray(ne, dtype=float)
    if band:
        ax.plot(ne[:, 1], ne[:, 0], "-", color=color, lw=7, alpha=0.35, solid_capstyle="round", label=label,
                zorder=zorder)
    else:
        ax.plot(ne[:, 1], ne[:, 0], style, color=color, lw=lw, label=label, zorder=zorder)
    if len(ne) == 0:
        return
    ax.plot(ne[0, 1], ne[0, 0], "o", color=color, ms=7, zorder=zorder + 1)
    ax.plot(ne[-1, 1], ne[-1, 0], "s", color=color, ms=6, zorder=zorder + 1)
    for f in (0.3, 0.7):
        i = min(int(f * (len(ne) - 1)), max(len(ne) - 2, 0))
        d = ne[min(i + max(len(ne) // 50, 1), len(ne) - 1)] - ne[i]
        if np.hypot(d[0], d[1]) > 1e-6:
            ax.annotate("", xy=(ne[i, 1] + d[1], ne[i, 0] + d[0]), xytext=(ne[i, 1], ne[i, 0]),
                        arrowprops={"arrowstyle": "-|>", "color": color, "lw": 1.5}, zorder=zorder + 1)


def plan_axes(ax, title: str, legend_size: int = 8) -> None:
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("east (m)")
    ax.set_ylabel("north (m)")
    ax.set_title(f"{title} (● start, ■ end)", fontsize=10)
    ax.legend(loc="best", fontsize=legend_size)
