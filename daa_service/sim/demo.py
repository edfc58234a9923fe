"""``daa-service demo``: one encounter flown with and without the service over loopback, reported and plotted."""

from __future__ import annotations

import asyncio
import dataclasses
import json
from importlib import resources
from pathlib import Path

from .. import figures
from ..clock import run_virtual
from ..config import Config
from ..detection.detector import make_detector
from . import scenario as sc
from .encounter import EncounterResult, fly
from .fake_vehicle import Px4Personality


def default_scenario() -> sc.Scenario:
    with resources.as_file(resources.files("daa_service.presets").joinpath("demo_headon.toml")) as path:
        return sc.load(path)


def plot(unequipped: EncounterResult, equipped: EncounterResult, cfg: Config, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    fig, (ax, bx) = plt.subplots(1, 2, figsize=(12, 5.5), gridspec_kw={"width_ratios": [1, 1.2]})
    volume_m = make_detector(cfg.detection).volume_horizontal_m
    own_u = np.array([r.pos for r in unequipped.trace])
    own_e = np.array([r.pos for r in equipped.trace])
    q = np.array([r.intruders[0] for r in equipped.trace])
    # The unequipped ownship flies the intruder's line in a head-on: a wide pale band under it, so both show.
    figures.track(ax, own_u, figures.UNEQUIPPED, "ownship, unequipped", band=True, zorder=1)
    figures.track(ax, own_e, figures.OWNSHIP, "ownship, with daa-service", zorder=3)
    figures.track(ax, q, figures.INTRUDER, "intruder", style=":", zorder=2)
    for kind, marker in (("takeover", "v"), ("handback", "^")):
        for t in equipped.event_times(kind):
            row = min(equipped.trace, key=lambda r: abs(r.t_s - t))
            ax.plot(row.pos[1], row.pos[0], marker, color="k", markersize=9, label=kind, zorder=5)
    sep = equipped.separation(volume_m, make_detector(cfg.detection).volume_vertical_m)
    row = min(range(len(equipped.trace)), key=lambda i: abs(equipped.trace[i].t_s - sep.t_min_s))
    a, b = own_e[row], q[row]
    ax.plot([a[1], b[1]], [a[0], b[0]], "-", color="tab:purple", lw=1, zorder=4,
            label=f"closest approach {sep.min_horizontal_m:.0f} m")
    # Limits fitted to the ownship's flights and the closest approach, with the volume as margin; equal aspect.
    pts = np.concatenate([own_u[:, :2], own_e[:, :2], b[None, :2]])
    lo, hi = pts.min(axis=0) - 0.6 * volume_m, pts.max(axis=0) + 0.6 * volume_m
    ax.set_xlim(lo[1], hi[1])
    ax.set_ylim(lo[0], hi[0])
    figures.plan_axes(ax, f"{equipped.scenario}: plan view")
    for res, style, color, label in ((unequipped, "--", "tab:gray", "unequipped"),
                                     (equipped, "-", "tab:blue", "with daa-service")):
        own = np.array([r.pos for r in res.trace])
        other = np.array([r.intruders[0] for r in res.trace])
        t = np.array([r.t_s for r in res.trace])
        bx.plot(t, np.hypot(*(other - own)[:, :2].T), style, color=color, label=label)
    bx.axhline(volume_m, color="tab:red", lw=0.8, label="horizontal volume")
    bx.set_xlabel("time (s)")
    bx.set_ylabel("horizontal separation (m)")
    bx.set_ylim(bottom=0)
    bx.legend(fontsize=8)
    bx.set_title("separation")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def run(cfg: Config, scenario: sc.Scenario | None = None, out_dir: str = "out", time_scale: float | None = None,
        as_json: bool = False, seed: int | None = None) -> int:
    """``time_scale``: fly in real time sped up that much (to watch on the dashboard); None: in simulated time
    (``clock.VirtualTimeLoop``), deterministic — the same numbers on every run for a given seed."""
    scenario = scenario or default_scenario()
    if seed is not None:
        scenario = dataclasses.replace(scenario, vehicle=dataclasses.replace(scenario.vehicle, seed=seed))
    det = make_detector(cfg.detection)  # judged against the volume the configuration avoids
    if time_scale is None:
        unequipped = run_virtual(fly(scenario, None, virtual=True))
        equipped = run_virtual(fly(scenario, cfg, virtual=True))
    else:
        unequipped = asyncio.run(fly(scenario, None, time_scale=max(time_scale, 20.0)))
        equipped = asyncio.run(fly(scenario, cfg, time_scale=time_scale))
    sep_u = unequipped.separation(det.volume_horizontal_m, det.volume_vertical_m)
    sep_e = equipped.separation(det.volume_horizontal_m, det.volume_vertical_m)
    takeovers = equipped.event_times("takeover")
    handbacks = equipped.event_times("handback_confirmed")
    start = scenario.vehicle.start_mode  # the flight model's name: PX4's personality names it its own way
    if cfg.links.autopilot_kind == "px4":
        start = Px4Personality().name(start)
    resumed = equipped.final_mode == start and bool(handbacks)
    resolved = not sep_e.lost and resumed
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    png = out / "demo_encounter.png"
    plot(unequipped, equipped, cfg, png)
    summary = {
        "scenario": scenario.name, "autopilot": cfg.links.autopilot_kind, "law": cfg.resolution.law,
        "seed": scenario.vehicle.seed,
        "clock": "simulated" if time_scale is None else f"real time ×{time_scale:g}",
        "min_separation_unequipped_m": round(sep_u.min_horizontal_m, 1),
        "min_separation_equipped_m": round(sep_e.min_horizontal_m, 1),
        "protection_m": det.volume_horizontal_m, "protection_vertical_m": det.volume_vertical_m,
        "min_vertical_at_closest_m": round(sep_e.min_vertical_m, 1),
        "takeover_s": [round(t, 2) for t in takeovers], "handback_s": [round(t, 2) for t in handbacks],
        "mission_resumed": resumed, "resolved": resolved, "plot": str(png),
    }
    if as_json:
        print(json.dumps(summary))
    else:
        print(f"encounter {scenario.name!r}, {cfg.links.autopilot_kind}, law {cfg.resolution.law}, seed "
              f"{scenario.vehicle.seed}, {summary['clock']} clock")
        print(f"  minimum horizontal separation without daa-service: {sep_u.min_horizontal_m:7.1f} m"
              f"{'  (loss of separation)' if sep_u.lost else ''}")
        print(f"  minimum horizontal separation with daa-service:    {sep_e.min_horizontal_m:7.1f} m"
              f"{'  (loss of separation)' if sep_e.lost else ''}  (volume {det.volume_horizontal_m:.0f} m / "
              f"{det.volume_vertical_m:.0f} m: {det.volume})")
        print(f"  takeover at {', '.join(f'{t:.1f} s' for t in takeovers) or 'never'}; hand-back confirmed at "
              f"{', '.join(f'{t:.1f} s' for t in handbacks) or 'never'}; final mode {equipped.final_mode}")
        print(f"  plot: {png}")
        print("  RESOLVED" if resolved else "  NOT RESOLVED")
    return 0 if resolved else 1
