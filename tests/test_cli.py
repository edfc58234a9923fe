"""The command line as a user meets it: subprocesses, real sockets, signals."""

import json
import signal
import socket
import subprocess
import sys
import threading
import time

import pytest

from conftest import ROOT

CLI = [sys.executable, "-m", "daa_service"]


def free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_malformed_config_stops_start_up_with_key_value_and_unit(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[commander]\nownship_max_age_s = \"one\"\n")
    out = subprocess.run(CLI + ["run", "--config", str(bad)], capture_output=True, text=True, timeout=60)
    assert out.returncode == 2
    assert "commander.ownship_max_age_s" in out.stderr and "'one'" in out.stderr and "seconds" in out.stderr


def test_run_talks_to_a_fake_vehicle_on_loopback_and_stops_on_sigterm(tmp_path):
    port = free_port()
    cfg = tmp_path / "c.toml"
    text = (ROOT / "configs" / "default.toml").read_text().replace("tcp:127.0.0.1:5760", f"tcp:127.0.0.1:{port}")
    text = text.replace("tcp/127.0.0.1:7447", f"tcp/127.0.0.1:{free_port()}")  # the suite runs two at a time
    cfg.write_text(text.replace("health_period_s = 10.0", "health_period_s = 1.0"))
    vehicle = subprocess.Popen(CLI + ["fake-vehicle", "--listen", f"tcpin:127.0.0.1:{port}", "--no-traffic"],
                               stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        service = subprocess.Popen(CLI + ["run", "--config", str(cfg)], stdout=subprocess.PIPE,
                                   stderr=subprocess.STDOUT, text=True)
        lines: list[str] = []
        reader = threading.Thread(target=lambda: lines.extend(service.stdout), daemon=True)
        reader.start()
        deadline = time.monotonic() + 60
        # Wait for the condition, not a fixed time: a health line that has heard the vehicle in AUTO.
        while not any("health {" in ln and "'mode': 'AUTO'" in ln and "'connected': True" in ln for ln in lines):
            assert time.monotonic() < deadline and service.poll() is None, "".join(lines)
            time.sleep(0.05)
        service.send_signal(signal.SIGTERM)
        service.wait(timeout=20)
        reader.join(timeout=10)
        out = "".join(lines)
        assert service.returncode == 0, out
        assert "daa-service uav1 running" in out and "daa-service stopped" in out
        health = [ln for ln in out.splitlines() if "health {" in ln]
        assert health and "'mode': 'AUTO'" in health[-1] and "'connected': True" in health[-1]
    finally:
        vehicle.terminate()
        vehicle.wait(timeout=10)


def test_bench_ingest_json_has_the_promised_keys():
    out = subprocess.run(CLI + ["bench", "ingest", "--json", "--frames", "3000", "--quick"], capture_output=True,
                         text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    result = json.loads(out.stdout)
    assert result["frames_per_s"] > 0 and set(result["tick_ms"]) == {"1", "20", "200"}
    assert result["bad_crc"] == 15 and result["decoded"] == 3000 - 15  # every corrupted frame counted, rest kept


def test_demo_resolves_its_encounter_and_writes_a_plot(tmp_path):
    """The newcomer's command, twice: the same numbers both times (simulated time over real loopback sockets)."""
    procs = [subprocess.Popen(CLI + ["demo", "--json", "--out", str(tmp_path / str(i))], stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True) for i in range(2)]  # side by side: two cores
    runs = []
    for proc in procs:
        stdout, stderr = proc.communicate(timeout=300)
        runs.append(subprocess.CompletedProcess(proc.args, proc.returncode, stdout, stderr))
    for out in runs:
        assert out.returncode == 0, out.stdout + out.stderr
    first, second = (json.loads(out.stdout) for out in runs)
    assert {k: v for k, v in first.items() if k != "plot"} == {k: v for k, v in second.items() if k != "plot"}
    assert first["clock"] == "simulated" and first["seed"] == 1
    summary = first
    assert summary["resolved"] and summary["mission_resumed"]
    # resolved: never inside the avoided volume (the sUAS well clear: 2000 ft or 250 ft apart at every moment)
    assert summary["min_separation_unequipped_m"] < 50 and summary["protection_m"] > 600
    # One take-over and one hand-back: the hand-back is judged on the way AUTO resumes to its waypoint (the route
    # target the vehicle reports), so the return to the mission does not fly back into the encounter.
    assert len(summary["takeover_s"]) == 1 and len(summary["handback_s"]) == 1
    assert (tmp_path / "0" / "demo_encounter.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_bench_alerting_json_has_the_promised_keys(tmp_path):
    from daa_service.bench import synthetic_daa

    daa = tmp_path / "small.daa"
    synthetic_daa(daa, intruders=10, steps=20)
    out = subprocess.run(CLI + ["bench", "alerting", str(daa), "--json"], capture_output=True, text=True,
                         timeout=120)
    assert out.returncode == 0, out.stderr
    result = json.loads(out.stdout)
    assert result["intruders"] == 10 and result["steps"] == 20 and result["us_per_intruder_step"] > 0
    assert result["process_seconds"] > 0 and 20 < result["peak_rss_mb"] < 1000  # the fresh process's own peak
    assert "daidalus_cpp_us_per_intruder_step" not in result  # DAIDALUS's figure only as a quoted one


def test_bench_alerting_measures_a_given_daidalus_on_the_same_file(tmp_path):
    """--daidalus: the other tool run on the same file and .conf, timed and its memory read, ratios printed (a
    stand-in program here: the suite has no DAIDALUS build; it sleeps 0.2 s and writes what DaidalusAlerting
    would be asked to)."""
    from daa_service.bench import bench_alerting, synthetic_daa

    daa = tmp_path / "small.daa"
    synthetic_daa(daa, intruders=10, steps=20)
    fake = tmp_path / "DaidalusAlerting"
    fake.write_text("#!/bin/sh\nsleep 0.2\nwhile [ $# -gt 1 ]; do [ \"$1\" = --output ] && : > \"$2\"; shift; done\n")
    fake.chmod(0o755)
    r = bench_alerting(str(daa), None, repeats=1, daidalus=str(fake))
    assert r["daidalus_process_seconds"] >= 0.2 and "quoted_daidalus_cpp_us_per_intruder_step" not in r
    per_step = r["daidalus_process_seconds"] / r["rows"] * 1e6
    assert r["daidalus_us_per_intruder_step"] == pytest.approx(per_step, rel=0.01)
    assert r["speedup_per_intruder_step"] == pytest.approx(r["daidalus_us_per_intruder_step"]
                                                           / r["us_per_intruder_step"], rel=0.01)
    assert r["process_ratio"] == pytest.approx(r["process_seconds"] / r["daidalus_process_seconds"], rel=0.01)


def test_bench_tracking_json_has_the_promised_keys():
    out = subprocess.run(CLI + ["bench", "tracking", "--json", "--quick"], capture_output=True, text=True,
                         timeout=300)
    assert out.returncode == 0, out.stderr
    r = json.loads(out.stdout)
    for key in ("pos_rmse_ratio", "vel_rmse_ratio", "anees", "anees_bounds", "updates_per_s",
                "core_fraction_1000_tracks_2hz"):
        assert key in r
    assert 0 < r["pos_rmse_ratio"] < 1 and len(r["anees_bounds"]) == 2


def test_reproduce_dg_json_and_files(tmp_path):
    out = subprocess.run(CLI + ["reproduce", "dg", "--json", "--out", str(tmp_path)], capture_output=True, text=True,
                         timeout=120)
    assert out.returncode == 0, out.stderr
    r = json.loads(out.stdout)
    assert r["min_distance_m"] >= r["required_miss_m"] == 25.0
    assert (tmp_path / "reproduce_dg.csv").read_text().startswith("t_s,")
    assert (tmp_path / "reproduce_dg.png").read_bytes()[:4] == b"\x89PNG"


def test_bench_decide_json_has_tick_ms_by_intruder_count():
    out = subprocess.run(CLI + ["bench", "decide", "--json", "--law", "dg", "--rounds", "1"], capture_output=True,
                         text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    r = json.loads(out.stdout)
    assert set(r["tick_ms"]) == {"1", "20", "200"} and all(v > 0 for v in r["tick_ms"].values())
    assert r["rounds"] == 1 and all(r["tick_ms_rounds"][n] == [ms] for n, ms in r["tick_ms"].items())
    assert set(r["bands_ms"]) == set(r["tick_ms"]) and r["arbiter"] == "bands"
    # measured inside the timed ticks: a share of them, and the bands run in every avoiding tick
    assert all(0 < r["bands_ms"][n] < r["tick_ms"][n] for n in r["tick_ms"]), r
    assert all(r["avoiding"][n] > 0.5 for n in ("1", "20", "200"))  # the ticks the bands run in
    # the ticks carry the intruders they are named for (the tracker starts 20 tracks a step at most: until
    # 2026-12-24 "200" timed 20–40)
    assert r["tracks"] == {"1": 1.0, "20": 20.0, "200": 200.0}
    assert set(r["mdp_us_per_threat"]) == {"1", "20", "200"} and all(v > 0 for v in r["mdp_us_per_threat"].values())


def test_bench_rounds_must_be_at_least_one():
    out = subprocess.run(CLI + ["bench", "decide", "--rounds", "0"], capture_output=True, text=True, timeout=60)
    assert out.returncode == 2 and "--rounds: at least 1, got 0" in out.stderr and "Traceback" not in out.stderr


def test_reproduce_adrc_json_table(tmp_path):
    out = subprocess.run(CLI + ["reproduce", "adrc", "--json", "--out", str(tmp_path)], capture_output=True,
                         text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    cases = json.loads(out.stdout)["cases"]
    assert {c["law"] for c in cases} == {"ndi", "adrc"} and len(cases) == 8
    for c in cases:
        assert {"name", "law", "min_distance_m", "lateral_range_m", "avoided"} <= set(c)
    assert all(c["avoided"] for c in cases if c["law"] == "adrc")
    assert (tmp_path / "reproduce_adrc.png").exists()


def test_every_subcommand_and_option_says_what_it_takes():
    """Walks the whole command line: every subcommand has a help line, every option a help text."""
    import argparse

    from daa_service.cli import build_parser

    missing = []

    def walk(parser, path):
        for action in parser._actions:
            if isinstance(action, argparse._SubParsersAction):
                helped = {a.dest for a in action._choices_actions if a.help}
                for name, sub in action.choices.items():
                    if name not in helped:
                        missing.append(" ".join(path + [name]) + " (the subcommand)")
                    walk(sub, path + [name])
            elif not isinstance(action, (argparse._HelpAction, argparse._VersionAction)) and not action.help:
                missing.append(" ".join(path) + " " + ("/".join(action.option_strings) or action.dest))

    walk(build_parser(), ["daa-service"])
    assert not missing, missing


def test_version():
    out = subprocess.run(CLI + ["--version"], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0 and out.stdout.startswith("daa-service ") and out.stdout.split()[1][0].isdigit()


def test_the_alerting_command_imports_only_what_it_needs(tmp_path):
    """Start-up is most of a small file's time: no laws, no pandas below its threshold, no scipy, plots, bus,
    MAVLink, pymap3d, numpy.ma or the service's configuration for `daa-service alerting`."""
    from conftest import ROOT

    ref = ROOT / "tests" / "daidalus"
    code = ("import sys; from daa_service.cli import main; main(sys.argv[1:]); "
            "print(sorted({m.split('.')[0] if not m.startswith('daa_service') else m for m in sys.modules "
            "if m.split('.')[0] in ('pandas', 'scipy', 'matplotlib', 'zenoh', 'pymavlink', 'mavsdk', 'filterpy', "
            "'pymap3d', 'tomllib') or m in ('numpy.ma', 'daa_service.config') "
            "or m.startswith(('daa_service.resolution', 'daa_service.status', 'daa_service.link'))}))")
    conf, daa = ref / "configs" / "DO_365A_no_SUM.conf", ref / "scenarios" / "H1.daa"
    out = subprocess.run([sys.executable, "-c", code, "alerting", "--conf", str(conf), str(daa), "-o",
                          str(tmp_path / "o.csv")], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip().splitlines()[-1] == "[]", out.stdout


def test_fake_vehicle_fleet_serves_each_vehicle_on_its_own_port_each_hearing_the_others():
    """``fake-vehicle --fleet 3``: three autopilots on consecutive ports, homes apart, each streaming the other
    two as ADS-B traffic."""
    from pymavlink import mavutil

    ports = [free_port()]
    while len(ports) < 3:  # three consecutive free ports
        base = free_port()
        ports = [base, base + 1, base + 2]
        try:
            for p in ports[1:]:
                with socket.socket() as s:
                    s.bind(("127.0.0.1", p))
        except OSError:
            ports = [base]
    proc = subprocess.Popen(CLI + ["fake-vehicle", "--fleet", "3", "--listen", f"tcpin:127.0.0.1:{ports[0]}"],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        seen = {}
        for p in ports:
            deadline = time.monotonic() + 30
            while True:
                try:
                    link = mavutil.mavlink_connection(f"tcp:127.0.0.1:{p}", source_system=200)
                    break
                except OSError:
                    assert time.monotonic() < deadline and proc.poll() is None
                    time.sleep(0.1)
            icaos, pos = set(), None
            while (len(icaos) < 2 or pos is None) and time.monotonic() < deadline:
                m = link.recv_match(type=["ADSB_VEHICLE", "GLOBAL_POSITION_INT"], blocking=True, timeout=1)
                if m is not None and m.get_type() == "ADSB_VEHICLE":
                    icaos.add(m.ICAO_address)
                elif m is not None:
                    pos = (m.lat, m.lon)
            link.close()
            seen[p] = (icaos, pos)
        assert all(len(icaos) == 2 for icaos, _ in seen.values()), seen
        assert len({pos for _, pos in seen.values()}) == 3  # three vehicles, three places
        assert len(set().union(*(icaos for icaos, _ in seen.values()))) == 3  # each heard by the other two
    finally:
        proc.terminate()
        proc.wait(timeout=10)


def test_no_numeric_option_takes_any_number():
    """Every number on the command line goes through a validator (a count ≥ 1, a seed ≥ 0, a port, a scale > 0):
    a bare int or float let -1 workers, a 0 time scale or port 99999 through to a traceback deep inside."""
    import argparse

    from daa_service.cli import build_parser

    bare = []

    def walk(parser, path):
        for action in parser._actions:
            if isinstance(action, argparse._SubParsersAction):
                for name, sub in action.choices.items():
                    walk(sub, path + [name])
            elif action.type in (int, float):
                bare.append(" ".join(path) + " " + "/".join(action.option_strings))

    walk(build_parser(), ["daa-service"])
    assert not bare, bare


def _single_sample_daa(path):
    path.write_text("NAME lat lon alt trk gs vs time\n[none] [deg] [deg] [ft] [deg] [knot] [fpm] [s]\n"
                    "own -35.36 149.16 1500 90 40 0 0\nintruder -35.37 149.16 1500 0 90 0 0\n")
    return path


BAD_INPUT = [  # (arguments, what the one-line message must say); {tmp} is the test's directory
    (["eval", "{tmp}/one.daa", "--out", "{tmp}/out"], "the ownship 'own' has 1 time step(s)"),
    (["eval", "{good}", "--out", "{tmp}/notes.txt"], "notes.txt: not a directory"),
    (["eval", "{tmp}/one.daa", "--workers", "0"], "--workers: at least 1, got 0"),
    (["eval", "{tmp}/one.daa", "--tick-hz", "0"], "--tick-hz: expected a finite number above 0"),
    (["eval", "{tmp}/one.daa", "--seed", "-1"], "--seed: at least 0, got -1"),
    (["encounters", "generate", "--count", "-1", "--out", "{tmp}/set"], "--count: at least 1, got -1"),
    (["encounters", "generate", "--count", "1", "--out", "{tmp}/one.daa"], "one.daa: not a directory"),
    (["mdp", "build", "--out", "{tmp}/one.daa/table.npz"], "one.daa"),
    (["alerting", "--conf", "{conf}", "{tmp}/one.daa", "-o", "{tmp}/no/such/dir/out.csv"], "no/such/dir/out.csv"),
    (["demo", "--time-scale", "0"], "--time-scale: expected a finite number above 0, got '0'"),
    (["demo", "--seed", "-1"], "--seed: at least 0, got -1"),
    (["fake-vehicle", "--listen", "garbage"], "--listen: 'garbage': no scheme"),
    (["fake-vehicle", "--fleet", "0"], "--fleet: at least 1, got 0"),
    (["dashboard", "--http-port", "99999"], "--http-port: at most 65535, got 99999"),
    (["atc", "--duration", "-1"], "--duration: expected a finite number above 0"),
    (["dashboard", "--connect", "garbage"], "--connect: 'garbage': expected PROTOCOL/ADDRESS"),
    (["zenoh-router", "--listen", "tcp/127.0.0.1"], "--listen: 'tcp/127.0.0.1': a tcp endpoint's address is HOST:PORT"),
    (["bench", "soak", "--intruders", "-5"], "--intruders: at least 1, got -5"),
    (["bench", "ingest", "--frames", "-1"], "--frames: at least 1, got -1"),
]


def _case(argv: list[str]) -> str:
    """'eval --workers', 'mdp build --out': the command and the option refused."""
    words = [a for a in argv if "{" not in a]
    option = next((a for a in reversed(words) if a.startswith("-")), "")
    return " ".join(w for w in words[:2] if not w.startswith("-")) + " " + option


@pytest.mark.parametrize("argv,says", BAD_INPUT, ids=[_case(a) for a, _ in BAD_INPUT])
def test_bad_input_is_one_line_naming_it_never_a_traceback(tmp_path, capsys, argv, says):
    """In process (argparse's usage errors exit 2; the commands' own errors return 2): the message names the
    option or the file. eval makes its --out before the first flight, and mdp build its directory before the
    value iteration: a run of minutes is not lost at its end."""
    from daa_service.cli import main
    from daa_service.evaluation import encounters as E

    _single_sample_daa(tmp_path / "one.daa")
    conf = ROOT / "configs" / "alerting" / "DO_365A.conf"
    (tmp_path / "notes.txt").write_text("a file, not a directory\n")
    good = tmp_path / "good.daa"
    E.save(E.generate(1, 1)[0], good)
    args = [a.format(tmp=tmp_path, conf=conf, good=good) for a in argv]
    try:
        rc = main(args)
    except SystemExit as exc:
        rc = exc.code
    err = capsys.readouterr().err
    assert rc == 2, err
    assert says in err and "Traceback" not in err, err
    assert not (tmp_path / "set").exists()  # nothing written where the arguments were refused

