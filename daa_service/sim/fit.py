"""Fit the fake vehicle's GUIDED velocity response to a real ArduCopter SITL recording.

``python -m daa_service.sim.fit sitl_fixtures/arducopter_guided_velocity.tlog`` replays the recorded
SET_POSITION_TARGET_LOCAL_NED commands through :class:`VelocityLoop`, compares its velocity with the recorded
LOCAL_POSITION_NED, and minimises the RMSE over the loop constants (scipy Nelder–Mead). The result is written to
``daa_service/presets/guided_response.json`` with its provenance and residual.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..link import tlog
from .dynamics import CopterState, Response, VelocityLoop

FITTED = ("dead_time_s", "velocity_gain_per_s", "max_accel_mps2", "max_jerk_mps3", "vertical_gain_per_s",
          "max_vertical_accel_mps2", "max_vertical_jerk_mps3")
_VELOCITY_BITS = 0b111000  # type_mask bits that, when set, ignore vx, vy, vz


@dataclass(frozen=True, slots=True)
class Recording:
    command_t: np.ndarray  # (K,) seconds from the first sample
    command_v: np.ndarray  # (K, 3)
    sample_t: np.ndarray  # (M,)
    sample_v: np.ndarray  # (M, 3)


def load_recording(path: str | Path) -> Recording:
    cmd_t, cmd_v, t, v = [], [], [], []
    for stamp, msg in tlog.read(path):
        kind = msg.get_type()
        if kind == "SET_POSITION_TARGET_LOCAL_NED" and not msg.type_mask & _VELOCITY_BITS:
            cmd_t.append(stamp)
            cmd_v.append((msg.vx, msg.vy, msg.vz))
        elif kind == "LOCAL_POSITION_NED" and msg.get_srcComponent() == 1:
            t.append(stamp)
            v.append((msg.vx, msg.vy, msg.vz))
    if not cmd_t or not t:
        raise ValueError(f"{path}: no velocity setpoints or no LOCAL_POSITION_NED to fit against")
    t0 = min(cmd_t[0], t[0])
    return Recording(np.array(cmd_t) - t0, np.array(cmd_v), np.array(t) - t0, np.array(v))


def simulate(rec: Recording, response: Response, dt: float = 0.02) -> np.ndarray:
    """Velocity of the model at the recording's sample times, fed the recorded commands and GUIDED timeout."""
    first = int(np.searchsorted(rec.sample_t, rec.command_t[0]))
    loop = VelocityLoop(response, CopterState(vel=rec.sample_v[max(first - 1, 0)].astype(float).copy()))
    out = np.zeros_like(rec.sample_v)
    k, last_cmd, timed_out = 0, -np.inf, False
    t = rec.command_t[0]
    for j, ts in enumerate(rec.sample_t):
        while t < ts:
            while k < len(rec.command_t) and rec.command_t[k] <= t:
                loop.command(rec.command_t[k], rec.command_v[k])
                last_cmd, timed_out = rec.command_t[k], False
                k += 1
            if not timed_out and t - last_cmd > response.guided_timeout_s:
                loop.command(t, np.zeros(3))  # ArduCopter: no setpoint for 3 s → stop
                timed_out = True
            loop.step(t, dt)
            t += dt
        out[j] = loop.state.vel
    return out


def residual(rec: Recording, response: Response) -> float:
    mask = rec.sample_t >= rec.command_t[0]
    err = simulate(rec, response)[mask] - rec.sample_v[mask]
    return float(np.sqrt(np.mean(err ** 2)))


def fit(rec: Recording, start: Response | None = None) -> tuple[Response, float]:
    from scipy.optimize import minimize

    start = start or Response()
    x0 = np.array([getattr(start, k) for k in FITTED])

    def cost(x: np.ndarray) -> float:
        if np.any(x <= 0):
            return 1e9
        return residual(rec, dataclasses.replace(start, **dict(zip(FITTED, x.tolist()))))

    res = minimize(cost, x0, method="Nelder-Mead", options={"maxiter": 400, "xatol": 1e-3, "fatol": 1e-5})
    best = dataclasses.replace(start, **{k: round(float(v), 4) for k, v in zip(FITTED, res.x)})
    return best, residual(rec, best)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("tlog")
    ap.add_argument("-o", "--out", default=str(Path(__file__).parents[1] / "presets" / "guided_response.json"))
    args = ap.parse_args(argv)
    rec = load_recording(args.tlog)
    before = residual(rec, Response())
    best, after = fit(rec)
    doc = {
        "provenance": f"fitted by daa_service.sim.fit to {Path(args.tlog).name} (real ArduCopter V4.7.0-dev SITL, "
                      "copied from the project's shared sitl_recordings); velocity RMSE over all recorded steps",
        "rmse_mps": round(after, 4),
        "rmse_default_mps": round(before, 4),
        "constants": dataclasses.asdict(best),
    }
    Path(args.out).write_text(json.dumps(doc, indent=2) + "\n")
    print(json.dumps(doc, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
