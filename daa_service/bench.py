"""``daa-service bench``: benchmarks that print numbers (targets live in issues, never in timed unit tests)."""

from __future__ import annotations

import argparse
import contextlib
import functools
import logging
import json
import os
import math
import subprocess
import sys
import time

import numpy as np

from .config import Config
from .decision import Decider, snapshot_from_tracks
from .link.codec import MavCodec
from .link.ingest import Ingest
from .link.mav import dialect as D
from .model import AltitudeType, OwnshipState, TrafficReport, TrafficSource

ADSB_FLAGS = D.ADSB_FLAGS_VALID_COORDS | D.ADSB_FLAGS_VALID_ALTITUDE | D.ADSB_FLAGS_VALID_HEADING | \
    D.ADSB_FLAGS_VALID_VELOCITY | D.ADSB_FLAGS_VALID_CALLSIGN


def mixed_stream(frames: int, intruders: int = 50, seed: int = 0) -> tuple[bytes, int]:
    """A companion link's mix: ownship telemetry at 10 Hz, ADS-B for many intruders, heartbeats, other traffic
    we ignore, and 0.5 % corrupted frames. Returns the bytes and how many frames they hold."""
    rng = np.random.default_rng(seed)
    ap = MavCodec(1, 1)
    mav = ap.mav
    out = []
    t_ms = 0
    while len(out) < frames:
        t_ms += 100
        batch = [
            mav.global_position_int_encode(t_ms, 515000000 + int(rng.integers(0, 1000)), -1000000, 80000, 30000,
                                           500, 0, 0, 0),
            mav.local_position_ned_encode(t_ms, 10.0, 0.0, -30.0, 5.0, 0.0, 0.0),
            mav.attitude_encode(t_ms, 0.01, 0.02, 0.5, 0, 0, 0),
            mav.vfr_hud_encode(5.0, 5.0, 90, 50, 80.0, 0.0),
        ]
        if t_ms % 1000 == 0:
            batch.append(mav.heartbeat_encode(2, 3, 0x81, 3, 4))
        for _ in range(intruders // 5):
            i = int(rng.integers(0, intruders))
            batch.append(mav.adsb_vehicle_encode(
                0xA00000 + i, 515000000 + int(rng.integers(-50000, 50000)), -1000000 + int(rng.integers(-80000, 80000)),
                1, 100000 + int(rng.integers(0, 50000)), int(rng.integers(0, 36000)), 2000, 0, b"TRAFFIC", 1,
                0, ADSB_FLAGS, 1200))
        out.extend(ap.encode(m) for m in batch)
    out = out[:frames]
    for k in range(0, frames, 200):  # corruption, counted and skipped by the codec
        bad = bytearray(out[k])
        bad[-1] ^= 0xFF
        out[k] = bytes(bad)
    return b"".join(out), len(out)


def bench_ingest(frames: int) -> dict:
    data, n = mixed_stream(frames)
    codec = MavCodec(1, 191)
    ingest = Ingest(Config().mavlink, Config().ingest)
    chunk = 2048  # roughly a busy serial/UDP read
    t0 = time.process_time()
    t = 0.0
    for i in range(0, len(data), chunk):
        t += 0.001
        for msg in codec.decode(data[i:i + chunk]):
            ingest.handle(msg, t)
    cpu = time.process_time() - t0
    c = codec.counters
    return {"frames": n, "frames_per_s": round(n / cpu), "decoded": c.frames, "bad_crc": c.bad_crc,
            "accepted": sum(ingest.accepted.values()), "rejected": sum(ingest.rejected.values())}


def bench_tick(intruders: int, repeats: int = 200) -> float:
    """Milliseconds of CPU per decision tick (snapshot + detection + resolution) with ``intruders`` reports."""
    rng = np.random.default_rng(1)
    own = OwnshipState(0.0, 51.5, -0.1, 80.0, 30.0, 5.0, 0.0, 0.0, 0.0)
    reports = []
    for i in range(intruders):
        brg, rng_m = rng.uniform(0, 2 * math.pi), rng.uniform(200, 8000)
        lat = 51.5 + rng_m * math.cos(brg) / 111_250
        lon = -0.1 + rng_m * math.sin(brg) / 69_300
        reports.append(TrafficReport(-0.5, f"icao:{i:06X}", TrafficSource.ADSB, i, "", lat, lon, 80.0,
                                     AltitudeType.GEOMETRIC, -15 * math.cos(brg), -15 * math.sin(brg), 0.0))
    from .pipeline import decide
    from .tracking.dead_reckoning import DeadReckoning

    cfg = Config()
    decider = Decider(cfg.detection, cfg.resolution)
    latest = DeadReckoning(cfg.ingest.traffic_timeout_s)
    latest.step(0.0, reports, own)
    t0 = time.process_time()
    for k in range(repeats):
        decide(decider, snapshot_from_tracks(latest.predict_all(0.1 * k, own), own))
    return (time.process_time() - t0) / repeats * 1000


def _ms(seconds: list[float]) -> str:
    return "/".join(f"{x * 1000:.0f}" for x in seconds)


def main(args: argparse.Namespace) -> int:
    if args.what == "alerting":
        result = bench_alerting(args.file, args.conf, daidalus=getattr(args, "daidalus", None))
        if args.json:
            print(json.dumps(result))
        else:
            if "daidalus_process_seconds" in result:
                theirs = (f"DaidalusAlerting (C++), measured in this run on the same file and .conf: "
                          f"{result['daidalus_us_per_intruder_step']:.2f} µs per intruder-step, "
                          f"{result['daidalus_process_seconds']:.2f} s as a process, peak "
                          f"{result['daidalus_peak_rss_mb']:.0f} MB (ours {result['speedup_per_intruder_step']:.1f}× "
                          f"faster per intruder-step, {result['process_ratio']:.2f}× its process time)")
            else:
                theirs = (f"DaidalusAlerting (C++) ≈ {result['quoted_daidalus_cpp_us_per_intruder_step']:g} µs "
                          "(quoted, not measured in this run: give --daidalus to measure it)")
            print(f"alerting: {result['us_per_intruder_step']:.2f} µs per intruder-step for the whole command "
                  f"({result['intruders']} intruders × {result['steps']} steps, read + alert + write CSV in "
                  f"{result['seconds']:.3f} s on {result['threads']} thread(s), {result['cpu_seconds']:.3f} s of CPU); "
                  f"{theirs}. As a fresh process, start-up included: "
                  f"{result['process_seconds']:.2f} s, peak memory {result['peak_rss_mb']:.0f} MB")
        return 0
    if args.what == "decide":
        r = bench_decide(args.law, rounds=args.rounds)
        if args.json:
            print(json.dumps(r))
        else:
            print(f"decision tick (tracks → {r['alerter']} alerting → {r['law']} → {r['arbiter']} arbiter): "
                  + ", ".join(f"{n} intruders {ms:.2f} ms ({r['avoiding'][n]:.0%} avoiding; bands "
                              f"{r['bands_ms'][n]:.2f} ms of it)" for n, ms in r["tick_ms"].items())
                  + f" (target ≤ {r['target_ms_200']:g} ms at 200; the least of {r['rounds']} rounds); "
                  + "MDP vertical choice "
                  + ", ".join(f"{n} threats {us:.1f} µs each" for n, us in r["mdp_us_per_threat"].items())
                  + f" (target ≤ {r['mdp_target_us']:g} µs per threat)")
        return 0
    if args.what == "fidelity":
        from .sim.fidelity import measure

        r = measure().as_dict()
        if args.json:
            print(json.dumps(r))
        else:
            print(f"fidelity: the fake vehicle's GUIDED velocity against real ArduCopter SITL on its recorded steps: "
                  f"RMSE {r['velocity_rmse_mps']:.3f} m/s over {r['samples']} samples, over loopback (target ≤ "
                  f"{r['velocity_target_mps']} m/s; the fitted model alone {r['model_rmse_mps']:.3f}); mode change "
                  f"to HEARTBEAT: SITL {_ms(r['sitl_mode_latency_s'])}, fake {_ms(r['fake_mode_latency_s'])} ms "
                  f"(gap of means {r['mode_latency_gap_s'] * 1000:.0f} ms, target ≤ "
                  f"{r['mode_latency_target_s'] * 1000:.0f}); AUTO, GUIDED spell, AUTO again: RMSE "
                  f"{r['auto_handover_rmse_mps']:.2f} m/s, {r['auto_resumed_rmse_mps']:.2f} on the resumed leg "
                  f"(no target yet: the fake's AUTO lacks ArduCopter's S-curves)")
        return 0 if (r["velocity_rmse_mps"] <= r["velocity_target_mps"]
                     and r["mode_latency_gap_s"] <= r["mode_latency_target_s"]) else 1
    if args.what == "fuzz":
        from .fuzz import bench_fuzz

        r = bench_fuzz(args.frames if args.frames != 200_000 else 1_000_000)
        if args.json:
            print(json.dumps(r))
        else:
            print(f"fuzz: {r['frames']:,} frames at {r['frames_per_s']:,}/s: {r['unhandled_exceptions']} unhandled "
                  f"exceptions, {r['commands_caused']} commands caused, RSS growth {r['rss_growth_mb']} MB "
                  f"(targets 0, 0, ≤ 20 MB); {r['decoded']:,} decoded, {r['bad_crc']:,} bad CRC, "
                  f"{r['bad_data']:,} bad data; rejected {r['rejected']}")
        return 0 if r["unhandled_exceptions"] == 0 and r["commands_caused"] == 0 else 1
    if args.what == "soak":
        from .fuzz import bench_soak

        r = bench_soak(args.intruders, args.minutes)
        if args.json:
            print(json.dumps(r))
        else:
            print(f"soak: {r['intruders']} intruders for {r['minutes']:g} min in real time: {r['ticks']:,} ticks, "
                  f"{r['tick_overruns']} overran ({r['overrun_fraction'] * 100:.3f}%, target < 0.1%), worst "
                  f"{r['tick_max_ms']} ms; RSS growth after the first minute {r['rss_growth_mb']} MB (target < 5)")
        return 0
    if args.what == "flood":
        r = bench_flood()
        if args.json:
            print(json.dumps(r))
        else:
            print(f"flood of {r['new_addresses_per_s']:,} new addresses/s for {r['seconds']:g} s: pipeline tick "
                  f"max {r['tick_max_ms']} ms, p99 {r['tick_p99_ms']} ms, mean {r['tick_mean_ms']} ms (target ≤ "
                  f"{r['target_ms']:g} ms); {r['tracks']} tracks kept, {r['waited']:,} reports over the initiation "
                  f"budget, the nearby intruder tracked: {r['near_intruder_tracked']}")
        return 0
    if args.what == "tracking":
        r = bench_tracking(runs_per_kind=1, n_tracks=100) if args.quick else bench_tracking()
        if args.json:
            print(json.dumps(r))
        else:
            print(f"tracking: position RMSE {r['pos_rmse_m']} m filtered vs {r['raw_pos_rmse_m']} m raw "
                  f"(ratio {r['pos_rmse_ratio']}, target ≤ 0.5); velocity {r['vel_rmse_mps']} vs "
                  f"{r['raw_vel_rmse_mps']} m/s (ratio {r['vel_rmse_ratio']})")
            print(f"  ANEES {r['anees']} (95% bounds {r['anees_bounds']}, {r['nees_samples']} samples); "
                  f"ANIS {r['anis']} (bounds {r['anis_bounds']})")
            print(f"  constant-velocity tracks: {r['updates_per_s_cv_only']:,} updates/s on one core (target ≥ 10,000); "
                  f"1000 tracks at 2 Hz use {r['core_fraction_1000_tracks_2hz_cv_only'] * 100:.1f}% of a core "
                  f"(target ≤ 20%)")
            print(f"  with {r['imm_share'] * 100:.0f}% of them IMM: {r['updates_per_s']:,} updates/s, "
                  f"{r['core_fraction_1000_tracks_2hz'] * 100:.1f}% of a core; all IMM: "
                  f"{r['updates_per_s_imm_only']:,} updates/s, {r['core_fraction_1000_tracks_2hz_imm_only'] * 100:.1f}%")
        return 0
    if args.what == "ingest":
        result = bench_ingest(args.frames)
        repeats = 10 if args.quick else 200
        result["tick_ms"] = {str(n): round(bench_tick(n, repeats), 3) for n in (1, 20, 200)}
        result["target_frames_per_s"] = 20_000
        if args.json:
            print(json.dumps(result))
        else:
            print(f"ingest: {result['frames_per_s']:,} decoded-and-validated frames/s on one core "
                  f"(target ≥ 20,000), {result['frames']:,} frames, {result['bad_crc']} corrupted and skipped")
            for n, ms in result["tick_ms"].items():
                print(f"decision tick with {n:>3} intruders: {ms:.3f} ms")
    return 0


def synthetic_daa(path, intruders: int = 200, steps: int = 121, seed: int = 7) -> None:
    """A .daa file with ``intruders`` straight-flying aircraft around a northbound ownship, 1 s steps."""
    from . import geo
    from .detection.daidalus import write_daa

    rng = np.random.default_rng(seed)
    lat0, lon0 = 40.0, -74.0
    own_v = np.array([0.0, 70.0, 0.0])  # east, north, up
    brg = rng.uniform(0, 2 * math.pi, intruders)
    rng_m = rng.uniform(2000, 30000, intruders)
    start_e, start_n = rng_m * np.sin(brg), rng_m * np.cos(brg)
    speed = rng.uniform(40, 120, intruders)
    # aim most of them near the ownship's position in a minute or so
    aim_t = rng.uniform(40, 150, intruders)
    target_e, target_n = own_v[0] * aim_t + rng.normal(0, 800, intruders), own_v[1] * aim_t + rng.normal(0, 800, intruders)
    course = np.arctan2(target_e - start_e, target_n - start_n)
    ve, vn = speed * np.sin(course), speed * np.cos(course)
    vu = rng.normal(0, 2, intruders)
    alt0 = 1500 + rng.normal(0, 150, intruders)
    names, t_col, lat, lon, alt, c_ve, c_vn, c_vu = [], [], [], [], [], [], [], []
    for k in range(steps):
        t = float(k)
        e = np.concatenate([[own_v[0] * t], start_e + ve * t])
        n = np.concatenate([[own_v[1] * t], start_n + vn * t])
        la, lo, _ = geo.from_ned(geo.Anchor(lat0, lon0, 0.0), n, e, 0.0)
        names += ["Ownship"] + [f"AC{i:03d}" for i in range(intruders)]
        t_col += [t] * (intruders + 1)
        lat += list(np.atleast_1d(la))
        lon += list(np.atleast_1d(lo))
        alt += [1500.0] + list(alt0 + vu * t)
        c_ve += [own_v[0]] + list(ve)
        c_vn += [own_v[1]] + list(vn)
        c_vu += [0.0] + list(vu)
    write_daa(path, names, t_col, lat, lon, alt, c_ve, c_vn, c_vu)


# `python -c` this with the command's arguments: the command, then its own peak RSS (kB) as stderr's last line.
# VmHWM, not ru_maxrss: Linux carries the forking parent's high-water mark across exec into ru_maxrss.
_PEAK_RSS_RUNNER = """
import resource, sys
from daa_service.cli import main
try:
    code = main(sys.argv[1:])
except SystemExit as exc:
    code = exc.code
try:
    peak = next(int(line.split()[1]) for line in open("/proc/self/status") if line.startswith("VmHWM:"))
except (OSError, StopIteration):
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
print(peak, file=sys.stderr)
sys.exit(code)
"""


def bench_alerting(daa_path: str | None, conf: str | None, repeats: int = 5, daidalus: str | None = None) -> dict:
    """The whole `daa-service alerting` command (read .daa, alert, write CSV) per intruder-step, best of N in
    this process (with the CPU time its threads used), and once as a fresh process for the fixed start-up cost.
    ``daidalus``: NASA's DaidalusAlerting, run on the same file and .conf as a fresh process (best of 3) and
    measured; without it its figure is the labelled quote of an earlier session's measurement."""
    import tempfile
    from importlib import resources
    from pathlib import Path

    from .detection.daidalus_alerting import alerting_command

    tmp = Path(tempfile.mkdtemp(prefix="daa-bench-"))
    if daa_path is None:
        daa_path = str(tmp / "synthetic_200.daa")
        synthetic_daa(daa_path)
    if conf is None:
        conf = str(resources.files("daa_service.presets").joinpath("alerting/DO_365A.conf"))
    best, best_cpu = math.inf, math.inf
    rows = 0
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        res = alerting_command(conf, daa_path, str(tmp / "out.csv"), False, None)
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        if wall < best:
            best, best_cpu = wall, cpu
        rows = res.rows
    # The same command as a fresh process, interpreter and imports included (a fixed cost, not per row), and
    # the most memory it held (its own rusage: the child alone, not this process).
    t0 = time.perf_counter()
    out = subprocess.run([sys.executable, "-c", _PEAK_RSS_RUNNER, "alerting", "--conf", conf, daa_path, "-o",
                          str(tmp / "out_process.csv")], capture_output=True, text=True)
    process_s = time.perf_counter() - t0
    if out.returncode != 0:
        raise RuntimeError(f"daa-service alerting exited {out.returncode} on {daa_path}: {out.stderr[-500:]}")
    peak_kb = int(out.stderr.strip().splitlines()[-1])
    from .detection import chunks

    result = {"file": daa_path, "intruders": res.traffic_aircraft, "steps": res.time_steps, "rows": rows,
              "parts": res.parts,
              "us_per_intruder_step": round(best / rows * 1e6, 3), "seconds": round(best, 4),
              "cpu_seconds": round(best_cpu, 4), "threads": chunks.workers(),
              "process_seconds": round(process_s, 3), "peak_rss_mb": round(peak_kb / 1024, 1)}
    if daidalus is None:
        # not measured here: DaidalusAlerting's (C++) figure on this machine in an earlier session, quoted
        return {**result, "quoted_daidalus_cpp_us_per_intruder_step": 33.0,
                "target_us_per_intruder_step": round(33.0 / 6, 2)}
    # Its peak memory through GNU time when there is one (a child forked from this process would carry this
    # process's resident set in its ru_maxrss); its time measured here, the wrapper's millisecond included.
    gnu_time = "/usr/bin/time" if os.access("/usr/bin/time", os.X_OK) else None
    theirs = []
    for _ in range(3):
        cmd = [daidalus, "--config", conf, "--output", str(tmp / "out_daidalus.csv"), daa_path]
        t0 = time.perf_counter()
        done = subprocess.run(([gnu_time, "-f", "%M"] if gnu_time else []) + cmd, stdout=subprocess.DEVNULL,
                              stderr=subprocess.PIPE, text=True)
        elapsed = time.perf_counter() - t0
        if done.returncode != 0:
            raise RuntimeError(f"{daidalus} exited {done.returncode}: {done.stderr[-500:]}")
        theirs.append((elapsed, int(done.stderr.strip().splitlines()[-1]) if gnu_time else math.nan))
    their_s, their_kb = min(theirs)
    their_us = their_s / rows * 1e6  # its whole process: a C++ program's start-up is a few milliseconds
    return {**result, "daidalus_process_seconds": round(their_s, 3),
            "daidalus_us_per_intruder_step": round(their_us, 3), "daidalus_peak_rss_mb": round(their_kb / 1024, 1),
            "speedup_per_intruder_step": round(their_us / result["us_per_intruder_step"], 2),
            "process_ratio": round(process_s / their_s, 3)}




def bench_tracking(runs_per_kind: int = 12, seed: int = 11, tracking=None, n_tracks: int = 1000) -> dict:
    """Accuracy and consistency on synthetic GA and drone trajectories, then throughput."""
    import dataclasses

    from scipy.stats import chi2

    from . import geo
    from .config import TrackingConfig
    from .model import AltitudeType, OwnshipState, TrafficReport, TrafficSource
    from .sim.trajectories import SensorSpec, random_truth, sense
    from .tracking.manager import TrackManager

    rng = np.random.default_rng(seed)
    anchor = geo.Anchor(51.5, -0.1, 0.0)
    own = OwnshipState(0.0, 51.5, -0.1, 0.0, 0.0, 0.0, 0.0, 0.0, None)
    kinds = ("ga_straight", "ga_turn", "ga_climb", "drone_straight", "drone_turn", "drone_climb")
    sq_f_pos, sq_r_pos, sq_f_vel, sq_r_vel, nees, nis = [], [], [], [], [], []
    for kind in kinds:
        for _ in range(runs_per_kind):
            truth = random_truth(rng, kind)
            spec = SensorSpec(pos_sigma_m=rng.uniform(10, 30), vel_sigma_mps=rng.uniform(1, 2))
            cfg = dataclasses.replace(tracking or TrackingConfig(), adsb_pos_sigma_m=spec.pos_sigma_m,
                                      adsb_alt_sigma_m=spec.alt_sigma_m, adsb_vel_sigma_mps=spec.vel_sigma_mps,
                                      adsb_vs_sigma_mps=spec.vs_sigma_mps)
            tm = TrackManager(cfg)
            arrival, t_s, pos, vel, idx = sense(truth, spec, rng)
            lat, lon, alt = geo.from_ned(anchor, pos[:, 0], pos[:, 1], pos[:, 2])
            order = np.argsort(arrival)
            for k in order:  # delivered in arrival order: latency, sometimes out of order
                r = TrafficReport(float(t_s[k]), "icao:B00001", TrafficSource.ADSB, 0xB00001, "", float(lat[k]),
                                  float(lon[k]), float(alt[k]), AltitudeType.GEOMETRIC, *map(float, vel[k]),
                                  emitter_type=truth.emitter_type)
                track = tm.tracks.get("icao:B00001")
                if track is not None and track.hits >= 3 and t_s[k] > track.filter.t_s:
                    x, p = track.filter.predicted(float(t_s[k]))
                    z, h, rr = tm._measure(r)
                    y = z - h @ x
                    nis.append(float(y @ np.linalg.solve(h @ p @ h.T + rr, y)))
                tm.step(float(arrival[k]), [r], own)
                track = tm.tracks.get("icao:B00001")
                if track is None or track.hits < 5 or track.filter.t_s != t_s[k]:
                    continue
                x, p = track.filter.x, track.filter.P
                err = x - np.concatenate([truth.pos[idx[k]], truth.vel[idx[k]]])
                nees.append(float(err @ np.linalg.solve(p, err)))
                sq_f_pos.append(float(err[:3] @ err[:3]))
                sq_f_vel.append(float(err[3:] @ err[3:]))
                e_raw = np.concatenate([pos[k] - truth.pos[idx[k]], vel[k] - truth.vel[idx[k]]])
                sq_r_pos.append(float(e_raw[:3] @ e_raw[:3]))
                sq_r_vel.append(float(e_raw[3:] @ e_raw[3:]))
    k_nees, k_nis = len(nees), len(nis)
    anees, anis = float(np.mean(nees)), float(np.mean(nis))
    bounds = [float(chi2.ppf(0.025, 6 * k_nees) / k_nees), float(chi2.ppf(0.975, 6 * k_nees) / k_nees)]
    nis_bounds = [float(chi2.ppf(0.025, 6 * k_nis) / k_nis), float(chi2.ppf(0.975, 6 * k_nis) / k_nis)]
    result = {
        "pos_rmse_m": round(math.sqrt(np.mean(sq_f_pos)), 2), "raw_pos_rmse_m": round(math.sqrt(np.mean(sq_r_pos)), 2),
        "vel_rmse_mps": round(math.sqrt(np.mean(sq_f_vel)), 3), "raw_vel_rmse_mps": round(math.sqrt(np.mean(sq_r_vel)), 3),
        "anees": round(anees, 3), "anees_bounds": [round(b, 3) for b in bounds], "nees_samples": k_nees,
        "anis": round(anis, 3), "anis_bounds": [round(b, 3) for b in nis_bounds],
    }
    result["pos_rmse_ratio"] = round(result["pos_rmse_m"] / result["raw_pos_rmse_m"], 3)
    result["vel_rmse_ratio"] = round(result["vel_rmse_mps"] / result["raw_vel_rmse_mps"], 3)
    mixed = _tracking_throughput(rng, anchor, own, 0.15, n_tracks)
    cv = _tracking_throughput(rng, anchor, own, 0.0, n_tracks)
    imm = _tracking_throughput(rng, anchor, own, 1.0, n_tracks)
    result.update(mixed)
    result["updates_per_s_cv_only"] = cv["updates_per_s"]
    result["core_fraction_1000_tracks_2hz_cv_only"] = cv["core_fraction_1000_tracks_2hz"]
    result["updates_per_s_imm_only"] = imm["updates_per_s"]
    result["core_fraction_1000_tracks_2hz_imm_only"] = imm["core_fraction_1000_tracks_2hz"]
    return result


def _steps_to_confirm(n_tracks: int, cfg) -> int:
    """Report rounds until ``n_tracks`` new addresses are all confirmed tracks: the tracker starts at most
    ``max_initiations_per_step`` a step, and each needs ``confirm_reports``."""
    return -(-n_tracks // cfg.max_initiations_per_step) + cfg.confirm_reports


def _tracking_throughput(rng, anchor, own, imm_share: float = 0.15, n_tracks: int = 1000) -> dict:
    """Updates per second of CPU for one track manager with ``n_tracks`` live tracks, and the CPU share of 1000
    tracks reported at 2 Hz. Every track is started before the timed steps: the tracker starts at most
    ``max_initiations_per_step`` a step, and until 2026-12-24 the ten timed seconds held 20–400 tracks (0.042
    of a core reported for 1000 tracks was the share of about 200)."""
    from . import geo
    from .config import TrackingConfig
    from .model import AltitudeType, TrafficReport, TrafficSource
    from .tracking.manager import TrackManager

    seconds, rate = 10, 2.0
    cfg = TrackingConfig()
    tm = TrackManager(cfg)
    start = rng.uniform(-20000, 20000, (n_tracks, 3)) * np.array([1, 1, 0.02]) - np.array([0, 0, 500])
    vel = rng.normal(0, 40, (n_tracks, 3)) * np.array([1, 1, 0.02])
    emitters = np.where(rng.random(n_tracks) < imm_share, 1, 3)  # manoeuvring light aircraft (IMM), rest CV
    warm = _steps_to_confirm(n_tracks, cfg)
    batches = []
    for step in range(-warm, int(seconds * rate)):
        t = step / rate
        p = start + vel * t + rng.normal(0, 1, (n_tracks, 3)) * np.array([15.0, 15.0, 10.0])  # ADS-B's noise
        lat, lon, alt = geo.from_ned(anchor, p[:, 0], p[:, 1], p[:, 2])
        batches.append((t, [TrafficReport(t, f"icao:{i:06X}", TrafficSource.ADSB, i, "", float(lat[i]),
                                          float(lon[i]), float(alt[i]), AltitudeType.GEOMETRIC,
                                          *map(float, vel[i]), emitter_type=int(emitters[i]))
                            for i in range(n_tracks)]))
    for t, reports in batches[:warm]:
        tm.step(t, reports, own)
    before = tm.counts["updates"] + tm.counts["initiated"]
    t0 = time.process_time()
    for t, reports in batches[warm:]:
        tm.step(t, reports, own)
        tm.predict_all(t, own)
    cpu = time.process_time() - t0
    updates = tm.counts["updates"] + tm.counts["initiated"] - before
    return {"updates_per_s": round(updates / cpu), "tracks": len(tm.live()), "gate_rejections": tm.rejected["gate"],
            "core_fraction_1000_tracks_2hz": round(cpu / seconds * 1000 / n_tracks, 3), "imm_share": imm_share}


def bench_flood(new_per_s: int = 1000, seconds: float = 13.0, tick_hz: float = 10.0) -> dict:
    """The service's pipeline tick (sUAS alerting) under a flood of new ICAO addresses, each reporting twice (so
    the ones tracked confirm), spread over 0.5–20 km, plus one real intruder 2 km ahead among them."""
    from . import config as config_mod
    from .config import Config
    from .model import VehicleStatus
    from .pipeline import Autopilot, Pipeline

    logging.getLogger("daa_service.commander").setLevel(logging.ERROR)
    cfg = config_mod.replace(Config(), status={"enabled": False}, detection={"alerter": "sUAS"})
    pipeline = Pipeline(cfg)
    from .service import freeze_startup_objects

    freeze_startup_objects()  # as the service does once it has started
    rng = np.random.default_rng(3)
    icao, previous, ticks = 0x100000, [], []
    per_tick = int(new_per_s / tick_hz)
    for k in range(int(seconds * tick_hz)):
        t = k / tick_hz
        own = OwnshipState(t, 51.5, -0.1, 80.0, 30.0, 5.0, 0.0, 0.0, None)
        fresh = []
        for _ in range(per_tick):
            icao += 1
            brg, dist = rng.uniform(0, 2 * math.pi), rng.uniform(500, 20_000)
            fresh.append((icao, 51.5 + dist * math.cos(brg) / 111_250, -0.1 + dist * math.sin(brg) / 69_300))
        real = (0xA0C001, 51.5 + (2000 - 20 * t) / 111_250, -0.1)
        reports = [TrafficReport(t, f"icao:{a:06X}", TrafficSource.ADSB, a, "", la, lo, 80.0, AltitudeType.GEOMETRIC,
                                 10.0, 0.0, 0.0, 1) for a, la, lo in previous + fresh]
        reports.append(TrafficReport(t, f"icao:{real[0]:06X}", TrafficSource.ADSB, real[0], "", real[1], real[2], 80.0,
                                     AltitudeType.GEOMETRIC, -15.0, 0.0, 0.0, 1))
        previous = fresh
        t0 = time.perf_counter()
        pipeline.step(t, reports, own, Autopilot(VehicleStatus(t, 1, "AUTO", 0, True, 3, 2)))
        ticks.append((time.perf_counter() - t0) * 1000)
    summary = pipeline.tracker.summary()
    return {"new_addresses_per_s": new_per_s, "seconds": seconds, "tick_max_ms": round(max(ticks), 2),
            "tick_p99_ms": round(float(np.percentile(ticks, 99)), 2), "tick_mean_ms": round(float(np.mean(ticks)), 2),
            "target_ms": 20.0, "tracks": sum(summary["tracks"].values()),
            "waited": summary["rejected"].get("initiation_budget", 0),
            "near_intruder_tracked": "icao:A0C001" in pipeline.tracker.tracks}


def bench_decide(law: str | None = None, alerter: str = "sUAS", repeats: int = 100,
                 counts: tuple[int, ...] = (1, 20, 200), rounds: int = 3) -> dict:
    """The service's whole pipeline tick at 10 Hz — the tick's ADS-B reports into the tracks (each intruder once
    a second, spread over the ticks), the tracks predicted to now, detection/alerting, the law, the bands
    arbiter, the commander — per intruder count, in CPU milliseconds. Every intruder is a confirmed track before
    the ticks are timed: the tracker starts at most ``max_initiations_per_step`` tracks a step (a flood of new
    addresses waits), so the traffic is flown in for as many seconds as that takes (until 2026-12-24 it was not,
    and "200 intruders" timed 20–40 tracks). The traffic converges on the ownship, so the ticks avoid and the
    bands run (``avoiding``); ``tracks``: the live (confirmed or coasting) tracks per timed tick. Each count is
    flown ``rounds`` times from the start, each with a pipeline of its own, and the least round's mean is the
    figure: on a shared machine other load only ever adds to a round (its spread is printed, ``tick_ms_rounds``)."""
    import dataclasses

    from . import config as config_mod
    from . import geo
    from .config import Config
    from .pipeline import Autopilot, Pipeline

    law = law or Config().resolution.law
    cfg = config_mod.replace(Config(), resolution={"law": law}, detection={"alerter": alerter})
    anchor = geo.Anchor(51.5, -0.1, 100.0)
    own = OwnshipState(0.0, 51.5, -0.1, 100.0, 30.0, 5.0, 0.0, 0.0, 0.0)
    logging.getLogger("daa_service.commander").setLevel(logging.ERROR)  # no autopilot here: it says so once
    hz, closing_mps = 10, 15.0

    def ticks(c: Config, n: int) -> tuple[list[float], float, float, float]:
        runs = [one_round(c, n) for _ in range(max(1, rounds))]
        best = min(runs, key=lambda r: r[0])
        return [r[0] for r in runs], runs[0][1], runs[0][2], best[3]  # every round flies the same ticks

    def one_round(c: Config, n: int) -> tuple[float, float, float, float]:
        rng = np.random.default_rng(n)
        brg = rng.uniform(0, 2 * math.pi, n)
        dist = rng.uniform(300, 6000, n)  # at the first timed tick
        dist[0] = 900.0  # the first from near, inside the alerting time: a single intruder's ticks avoid too
        phase = rng.integers(0, hz, n)  # the tick of each second an intruder's report arrives in

        def reports(k: int) -> list[TrafficReport]:
            t = k / hz
            due = np.flatnonzero(phase == k % hz)
            r = dist[due] - closing_mps * t
            lat, lon, alt = geo.from_ned(anchor, r * np.cos(brg[due]), r * np.sin(brg[due]), np.zeros(len(due)))
            return [TrafficReport(t, f"icao:{i:06X}", TrafficSource.ADSB, int(i), "", float(la), float(lo), float(al),
                                  AltitudeType.GEOMETRIC, float(-closing_mps * math.cos(brg[i])),
                                  float(-closing_mps * math.sin(brg[i])), 0.0, emitter_type=3)
                    for i, la, lo, al in zip(due.tolist(), lat.tolist(), lon.tolist(), alt.tolist())]

        pipeline = Pipeline(c)

        def step(k: int):
            now = k / hz
            return pipeline.step(now, reports(k), dataclasses.replace(own, t_s=now), Autopilot(None))

        rounds = _steps_to_confirm(n, c.tracking)
        for k in range(-rounds * hz, 0):  # flown in: every intruder a confirmed track
            step(k)
        t0, busy, tracks = time.process_time(), 0, 0
        with _timed_bands() as in_bands:
            for k in range(repeats):
                busy += step(k).decision.avoiding
                tracks += len(pipeline.tracker.live())
        return (round((time.process_time() - t0) / repeats * 1000, 3), busy / repeats, tracks / repeats,
                round(in_bands[0] / repeats * 1000, 3))

    out, spread, avoiding, bands, tracks = {}, {}, {}, {}, {}
    for n in counts:
        times, avoiding[str(n)], tracks[str(n)], bands[str(n)] = ticks(cfg, n)
        out[str(n)], spread[str(n)] = min(times), times
    return {"law": law, "alerter": alerter, "arbiter": cfg.resolution.arbiter, "tick_ms": out,
            "tick_ms_rounds": spread, "rounds": max(1, rounds), "bands_ms": bands, "avoiding": avoiding,
            "tracks": tracks, "target_ms_200": 20.0, "mdp_us_per_threat": bench_mdp_lookup(rounds=max(1, rounds)),
            "mdp_target_us": 20.0}


@contextlib.contextmanager
def _timed_bands():
    """CPU seconds spent in the velocity bands (``paths``, ``bands``, ``bands_of``) while inside, in a one-element
    list: the bands' share of the timed ticks, measured in them (until 2026-12-24 it was the difference from a
    run with the former arbiter — another flight, and at 20 intruders a negative "cost")."""
    from .detection import velocity_bands as vb

    spent, depth = [0.0], [0]
    names = ("paths", "bands", "bands_of")
    originals = {name: getattr(vb, name) for name in names}

    def timed(fn):
        @functools.wraps(fn)
        def call(*args, **kwargs):
            depth[0] += 1
            t0 = time.process_time()
            try:
                return fn(*args, **kwargs)
            finally:
                depth[0] -= 1
                if not depth[0]:  # ``bands`` calls the others: counted once
                    spent[0] += time.process_time() - t0
        return call

    for name in names:
        setattr(vb, name, timed(originals[name]))
    try:
        yield spent
    finally:
        for name, fn in originals.items():
            setattr(vb, name, fn)


def bench_mdp_lookup(repeats: int = 300, rounds: int = 3) -> dict:
    """Seed 002's MDP in the tick (``MdpVertical.choose``: the threats' states, the Q lookup by multilinear
    interpolation, the fusion, the action), CPU µs per threat at 1, 20 and 200 threats in its grid: the least of
    ``rounds`` rounds of ``repeats`` choices, after one untimed round (the first choice picks the manoeuvre's
    table; the tick's are lookups)."""
    from .config import ResolutionConfig
    from .resolution.mdp.policy import MdpVertical

    mdp = MdpVertical(ResolutionConfig(vertical="mdp"))
    rng = np.random.default_rng(0)
    out = {}
    for n in (1, 20, 200):
        rel = np.column_stack([rng.uniform(-500, 4000, n), rng.uniform(-200, 200, n), rng.uniform(-200, 200, n)])
        vel = np.column_stack([rng.uniform(-60, -20, n), rng.uniform(-5, 5, n), rng.uniform(-3, 3, n)])
        own = np.array([10.0, 0.0, 0.0])
        mdp.reset()
        best = math.inf
        for r in range(max(1, rounds) + 1):
            t0 = time.process_time()
            for k in range(repeats):
                mdp.choose(float(r * repeats + k), rel, vel, own, 60.0)  # one step apart: every call chooses anew
            if r:
                best = min(best, time.process_time() - t0)
        out[str(n)] = round(best / repeats / n * 1e6, 2)
    return out
