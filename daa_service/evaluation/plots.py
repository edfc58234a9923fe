"""The evaluation's figures: minimum-separation histograms, and sample encounters flown with and without avoidance."""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

import numpy as np

from .. import figures
from ..config import Config
from ..detection.wellclear import NMAC, SUAS_WELL_CLEAR
from .closed_loop import LoopSpec, fly_laws
from .encounters import load

SAMPLES = 4


def plot_all(rows: list[dict], paths: Sequence[Path], laws: Sequence[str], cfg: Config, loop: LoopSpec, seed: int,
             out: Path) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    written = [_histogram(plt, rows, laws, out / "min_separation.png")]
    # The samples: the encounters that lost well clear unequipped and alerted, most dangerous first.
    first_law = [r for r in rows if r["law"] == laws[0]]
    conflicts = sorted((r for r in first_law if r["unequipped_lowc_suas"]),
                       key=lambda r: r["unequipped_min_horizontal_m"])
    picks = [r["encounter"] for r in conflicts[:: max(1, len(conflicts) // SAMPLES)][:SAMPLES]]
    by_name = {p.stem: (i, p) for i, p in enumerate(paths)}
    if picks:
        written.append(_samples(plt, [by_name[n] for n in picks if n in by_name], laws, cfg, loop, seed,
                                out / "sample_encounters.png"))
    return written


def _histogram(plt, rows: list[dict], laws: Sequence[str], path: Path) -> Path:
    fig, ax = plt.subplots(figsize=(8, 4.5))
    first = [r for r in rows if r["law"] == laws[0]]
    top = max([r["unequipped_min_horizontal_m"] for r in first] + [r["min_horizontal_m"] for r in rows] + [1.0])
    bins = np.linspace(0, min(top, 3000.0), 40)
    ax.hist([r["unequipped_min_horizontal_m"] for r in first], bins=bins, histtype="step", lw=2, color="k",
            label="unequipped")
    for law in laws:
        ax.hist([r["min_horizontal_m"] for r in rows if r["law"] == law], bins=bins, histtype="step", lw=1.5,
                label=law)
    for cyl, style in ((NMAC, ":"), (SUAS_WELL_CLEAR, "--")):
        ax.axvline(cyl.horizontal_m, color="r", ls=style, lw=1, label=cyl.name)
    ax.set_xlabel("minimum horizontal separation (m)")
    ax.set_ylabel("encounters")
    ax.set_title(f"{len(first)} encounters")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _samples(plt, picks: list[tuple[int, Path]], laws: Sequence[str], cfg: Config, loop: LoopSpec, seed: int,
             path: Path) -> Path:
    fig, axes = plt.subplots(1, len(picks), figsize=(4.5 * len(picks), 4.5), squeeze=False)
    for ax, (index, p) in zip(axes[0], picks):
        enc = load(p)
        rng = np.random.default_rng([seed, index])  # the sensor noise its rows were flown with
        flights = {law: f[0] for law, f in fly_laws([enc], cfg, list(laws), loop, [rng]).items()}
        figures.track(ax, enc.ownship.pos_m, figures.UNEQUIPPED, "ownship, unequipped", band=True, zorder=1)
        for k, ac in enumerate(enc.intruders):
            figures.track(ax, ac.pos_m, figures.INTRUDER, "intruder" if k == 0 else "_", style=":", lw=1.5, zorder=2)
        for (law, flight), colour in zip(flights.items(), figures.LAW_COLOURS):
            figures.track(ax, flight.pos_m, colour, f"ownship, {law}", lw=1.5)
        figures.plan_axes(ax, enc.name, legend_size=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
