"""``daa-service reproduce dg``: the DG paper's encounter, flown with the DG law in pure kinematics.

Seed 000's case: an intruder at 30 m/s crossing the path of a UAV at 50 m/s, required miss distance 25 m, initial
range 200 m. The UAV is a constant-speed point turning at the commanded curvature (limited by the bank angle);
the intruder flies straight. Prints and writes the closest approach, the curvature history and V = ½θε².
"""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import numpy as np

from .. import figures
from ..angles import direction
from ..geo import G
from ..resolution.dg import AcEvasion, DgGuidance


def dg_case(v_uav: float = 50.0, v_int: float = 30.0, range_m: float = 200.0, miss_m: float = 25.0,
            gain: float = 1.0, max_bank_deg: float = 60.0, dt: float = 0.01, duration_s: float = 10.0,
            design_curvature_per_m: float | None = 0.001) -> dict:
    """``design_curvature_per_m``: the evasion's κu, fixed as in the paper, so the heading starts off the AC
    solution and the Lyapunov law brings it on; None chooses the just-enough κu, on the solution from the start."""
    # Collision geometry: the UAV flies north from the origin; the intruder flies west and would meet it at T.
    t_meet = range_m / math.hypot(v_uav, v_int)
    p_u = np.array([0.0, 0.0])  # (north, east)
    p_a = np.array([v_uav * t_meet, v_int * t_meet])
    v_a = np.array([0.0, -v_int])
    heading = 0.0  # north
    evasion = AcEvasion(DgGuidance(gain, G * math.tan(math.radians(max_bank_deg)) / v_uav ** 2),
                        design_kappa_per_m=design_curvature_per_m)
    rows = []
    active = True
    for k in range(int(duration_s / dt) + 1):
        t = k * dt
        r_vec = p_a - p_u
        dist = float(np.hypot(*r_vec))
        v_u = v_uav * direction(heading)
        closing = float(r_vec @ (v_a - v_u)) < 0
        kappa = err = 0.0
        if active and dist < 1.05 * miss_m:
            active = False  # at the grazing point: the arc is flown, and M coming round to U is singular
        if active:
            # aim 1 % wide: the heading law tracks its moving target with a small lag
            out = evasion.curvature(t, r_vec, v_a, heading, v_uav, 1.01 * miss_m)
            if out is not None:
                kappa, err = out
            if not closing:
                active = False  # past closest approach: resume (hold heading here)
        rows.append({"t_s": round(t, 3), "uav_n_m": p_u[0], "uav_e_m": p_u[1], "int_n_m": p_a[0], "int_e_m": p_a[1],
                     "distance_m": dist, "curvature_per_m": kappa, "lyapunov": 0.5 * err * err,
                     "heading_error_rad": err})
        heading += kappa * v_uav * dt
        p_u = p_u + v_u * dt
        p_a = p_a + v_a * dt
    d = np.array([r["distance_m"] for r in rows])
    lyap = np.array([r["lyapunov"] for r in rows])
    active_rows = [r for r in rows if r["curvature_per_m"] != 0.0]
    t_settle = next((r["t_s"] for r in rows if r["lyapunov"] < 1e-4 and r["t_s"] > 0), None)
    return {"case": "seed 000: intruder 30 m/s crossing a 50 m/s UAV, 200 m range",
            "required_miss_m": miss_m, "min_distance_m": round(float(d.min()), 2),
            "t_min_distance_s": rows[int(d.argmin())]["t_s"],
            "max_abs_curvature_per_m": round(max((abs(r["curvature_per_m"]) for r in active_rows), default=0.0), 5),
            "lyapunov_initial": round(float(lyap[0]), 5), "lyapunov_final": round(float(lyap[-1]), 8),
            "lyapunov_below_1e-4_at_s": t_settle, "side": evasion.side,
            "design_curvature_per_m": round(evasion.kappa_u, 6), "rows": rows}


def plot_dg(result: dict, out: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = result["rows"]
    t = [r["t_s"] for r in rows]
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.5))
    ax = axes[0]
    figures.track(ax, np.array([[r["uav_n_m"], r["uav_e_m"]] for r in rows]), figures.OWNSHIP, "UAV (DG law)")
    figures.track(ax, np.array([[r["int_n_m"], r["int_e_m"]] for r in rows]), figures.INTRUDER, "intruder",
                  style=":")
    figures.plan_axes(ax, f"closest approach {result['min_distance_m']:.1f} m (required "
                          f"{result['required_miss_m']:g} m)")
    axes[1].plot(t, [r["curvature_per_m"] for r in rows], label="commanded κ")
    axes[1].axhline(result["design_curvature_per_m"], ls=":", color="grey", label="design κu (AC solution)")
    axes[1].legend()
    axes[1].set_xlabel("time (s)"), axes[1].set_ylabel("curvature κ (1/m)"), axes[1].set_title("curvature")
    axes[2].semilogy(t, [max(r["lyapunov"], 1e-12) for r in rows])
    axes[2].set_xlabel("time (s)"), axes[2].set_ylabel("V = ½ θε²"), axes[2].set_title("Lyapunov function")
    fig.tight_layout()
    path = out / "reproduce_dg.png"
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def run_dg(out_dir: str, as_json: bool) -> int:
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    result = dg_case()
    with open(out / "reproduce_dg.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(result["rows"][0]))
        w.writeheader()
        w.writerows(result["rows"])
    png = plot_dg(result, out)
    summary = {k: v for k, v in result.items() if k != "rows"} | {"csv": str(out / "reproduce_dg.csv"),
                                                                  "plot": str(png)}
    if as_json:
        print(json.dumps(summary))
    else:
        print(f"{summary['case']}: closest approach {summary['min_distance_m']} m at {summary['t_min_distance_s']} s "
              f"(required {summary['required_miss_m']} m), |κ| ≤ {summary['max_abs_curvature_per_m']} 1/m, "
              f"V from {summary['lyapunov_initial']} to {summary['lyapunov_final']} "
              f"(below 1e-4 at {summary['lyapunov_below_1e-4_at_s']} s); {png}")
    return 0 if summary["min_distance_m"] >= summary["required_miss_m"] - 0.5 else 1


# -- ADRC vs NDI (seed 001) ------------------------------------------------------------------------------------
ADRC_CASES = ("nominal", "sensor_noise", "weaving_intruder", "wind")


def cone_case(law_name: str, case: str, seed: int = 3, v_uav: float = 20.0, v_ob: float = 15.0,
              safety_m: float = 50.0, range_m: float = 600.0, dt: float = 0.02, duration_s: float = 60.0) -> dict:
    """One encounter: the UAV flies east, the obstacle comes from ahead and to the left on a collision course."""
    from ..config import ResolutionConfig
    from ..resolution.adrc import AdrcCone
    from ..resolution.ndi import NdiCone

    cfg = ResolutionConfig(required_miss_m=safety_m, max_bank_deg=45.0)
    law = AdrcCone(cfg) if law_name == "adrc" else NdiCone(cfg)
    rng = np.random.default_rng(seed)
    # Collision geometry: meet at t_meet on the UAV's straight path (north, east coordinates).
    psi_ob0 = math.radians(230.0)  # heading south-west: crossing from the north-east
    t_meet = range_m / 30.0
    meet = np.array([0.0, v_uav * t_meet])
    p_ob = meet - v_ob * np.array([math.cos(psi_ob0), math.sin(psi_ob0)]) * t_meet
    p_u, psi = np.array([0.0, 0.0]), math.radians(90.0)
    wind = np.array([4.0, 0.0]) if case == "wind" else np.zeros(2)  # 4 m/s from the south, unknown to the law
    rows, active = [], True
    for k in range(int(duration_s / dt)):
        t = k * dt
        psi_ob = psi_ob0 + (math.radians(30.0) * math.sin(2 * math.pi * t / 10.0) if case == "weaving_intruder" else 0.0)
        v_o = v_ob * np.array([math.cos(psi_ob), math.sin(psi_ob)])
        v_air = v_uav * np.array([math.cos(psi), math.sin(psi)])
        v_g = v_air + wind
        d_true = p_ob - p_u
        d_meas, v_meas = d_true.copy(), v_o.copy()
        if case == "sensor_noise":
            d_meas = d_meas + rng.normal(0, 5.0, 2)
            v_meas = v_meas + rng.normal(0, 0.5, 2)
        a = 0.0
        if active:
            if float(d_true @ (v_o - v_g)) >= 0 and float(np.hypot(*d_true)) > 2 * safety_m:
                active = False  # the obstacle has passed: the route resumes (heading held)
            else:
                a = law.lateral_accel(t, d_meas, v_g, v_meas, safety_m) if law_name == "adrc" else \
                    law.lateral_accel(d_meas, v_g, v_meas, safety_m)
        psi += a / v_uav * dt
        p_u = p_u + v_g * dt
        p_ob = p_ob + v_o * dt
        rows.append((t, p_u[0], p_u[1], p_ob[0], p_ob[1], float(np.hypot(*d_true)), a, float(active)))
    arr = np.array(rows)
    # lateral manoeuvre range: the spread of the UAV's cross-track position about its original (eastward) path
    # while the law flies (wind drift removed); afterwards the route resumes and is not the law's doing
    flying = arr[:, 7] > 0
    cross = (arr[:, 1] - wind[0] * arr[:, 0])[flying]
    return {"name": case, "law": law_name, "min_distance_m": round(float(arr[:, 5].min()), 2),
            "lateral_range_m": round(float(cross.max() - cross.min()), 2),
            "avoided": bool(arr[:, 5].min() >= 0.9 * safety_m), "safety_m": safety_m, "trace": arr}


def run_adrc(out_dir: str, as_json: bool) -> int:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    results = [cone_case(law, case) for case in ADRC_CASES for law in ("ndi", "adrc")]
    fig, axes = plt.subplots(2, 2, figsize=(12, 9))
    for ax, case in zip(axes.flat, ADRC_CASES):
        for r, colour in zip((x for x in results if x["name"] == case), figures.LAW_COLOURS):
            tr = r["trace"]
            figures.track(ax, tr[:, 1:3], colour, f"UAV, {r['law']} (min {r['min_distance_m']:.0f} m)")
        tr = next(x for x in results if x["name"] == case)["trace"]
        figures.track(ax, tr[:, 3:5], figures.INTRUDER, "obstacle", style=":")
        figures.plan_axes(ax, case.replace("_", " "))
    fig.tight_layout()
    png = out / "reproduce_adrc.png"
    fig.savefig(png, dpi=100)
    plt.close(fig)
    table = [{k: v for k, v in r.items() if k != "trace"} for r in results]
    with open(out / "reproduce_adrc.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(table[0]))
        w.writeheader()
        w.writerows(table)
    if as_json:
        print(json.dumps({"cases": table, "plot": str(png), "csv": str(out / "reproduce_adrc.csv")}))
    else:
        print(f"{'case':18s} {'law':5s} {'min distance':>13s} {'lateral range':>14s} avoided  (safety {table[0]['safety_m']:g} m)")
        for r in table:
            print(f"{r['name']:18s} {r['law']:5s} {r['min_distance_m']:11.1f} m {r['lateral_range_m']:12.1f} m {r['avoided']!s:>7s}")
        print(f"plot: {png}")
    return 0
