"""``daa-service`` command line."""

from __future__ import annotations

import argparse
import contextlib
import faulthandler
import logging
import math
import sys

from . import allocator
from .config_base import CONFIG_ENV, ConfigError
from .detection.daidalus import DaidalusFormatError

# The service's settings, asyncio and the laws are imported by the commands that use them: the file commands
# (alerting, bands) start in a fraction of the time.


def _whole(low: int, high: int | None = None):
    """An argparse type: a whole number from ``low`` (to ``high``)."""
    def parse(text: str) -> int:
        try:
            n = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
        if n < low:
            raise argparse.ArgumentTypeError(f"at least {low}, got {n}")
        if high is not None and n > high:
            raise argparse.ArgumentTypeError(f"at most {high}, got {n}")
        return n
    return parse


_at_least_one = _whole(1)
_non_negative = _whole(0)  # seeds: numpy's generators take none below 0
_port = _whole(0, 65535)


def _real(text: str) -> float:
    """The number ``text`` says, NaN if it says none (the callers refuse NaN with their own message)."""
    try:
        return float(text)
    except ValueError:
        return math.nan


def _finite(text: str) -> float:
    x = _real(text)
    if not math.isfinite(x):
        raise argparse.ArgumentTypeError(f"expected a finite number (metres), got {text!r}")
    return x


def _positive(text: str) -> float:
    """A finite number above 0 (a time scale, a rate, a duration)."""
    x = _real(text)
    if not (math.isfinite(x) and x > 0):
        raise argparse.ArgumentTypeError(f"expected a finite number above 0, got {text!r}")
    return x


def _connection(text: str) -> str:
    """A MAVProxy-style connection string, checked here so a typo is a usage error, not a traceback."""
    from .link.connstr import ConnectionStringError, parse_connection_string

    try:
        parse_connection_string(text)
    except ConnectionStringError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    return text


def _zenoh_endpoint(text: str) -> str:
    from .config import zenoh_endpoint_problem

    problem = zenoh_endpoint_problem(text)
    if problem:
        raise argparse.ArgumentTypeError(f"{text!r}: {problem}")
    return text


def _os_error(exc: OSError) -> str:
    """A file or socket the command could not use: what, and why."""
    what = exc.filename if exc.filename is not None else ""
    why = exc.strerror or str(exc)
    return f"{what}: {why}" if what else why


def _config(args: argparse.Namespace):
    from . import settings

    cfg = settings.load(args.config)
    if getattr(args, "law", None):
        cfg = settings.replace(cfg, resolution={"law": args.law})
    return cfg


def _logging(level: str) -> None:
    logging.basicConfig(level=getattr(logging, level.upper(), logging.INFO),
                        format="%(asctime)s %(levelname)s %(name)s: %(message)s")


def cmd_run(args: argparse.Namespace) -> int:
    import asyncio

    from .service import Service

    cfg = _config(args)
    _logging(args.log_level or cfg.service.log_level)
    # a fatal signal (an abort in a native library, a hang killed by systemd's watchdog) leaves every thread's
    # Python stack in the journal
    faulthandler.enable()
    asyncio.run(Service(cfg).run())
    return 0


def cmd_demo(args: argparse.Namespace) -> int:
    from .sim import demo
    from .sim import scenario as sc

    cfg = _config(args)
    _logging(args.log_level or "ERROR")
    scen = sc.load(args.scenario) if args.scenario else None
    time_scale = args.time_scale
    if args.autopilot == "px4":
        from . import settings
        from .config import AUTOPILOT_MODES

        cfg = settings.replace(cfg, links={"autopilot_kind": "px4"},
                               commander={"takeover_from_modes": AUTOPILOT_MODES["px4"].takeover_default})
        if time_scale is None:  # MAVSDK's threads keep real time: no simulated clock to jump
            time_scale = 10.0
            print("PX4 through MAVSDK: flown in real time ×10 (MAVSDK's own threads keep real time, so the "
                  "simulated clock cannot jump)")
    return demo.run(cfg, scen, out_dir=args.out, time_scale=time_scale, as_json=args.json, seed=args.seed)


def cmd_fake_vehicle(args: argparse.Namespace) -> int:
    import asyncio

    from .clock import Clock
    from .sim import scenario as sc
    from .sim.demo import default_scenario
    from .sim.fake_vehicle import FakeVehicle

    _logging(args.log_level or "INFO")
    scen = sc.load(args.scenario) if args.scenario else default_scenario()
    if args.no_traffic:
        scen = sc.Scenario(scen.name, scen.duration_s, scen.vehicle, ())
    clock = Clock(args.time_scale)
    if args.fleet > 1:
        from .sim.fleet import FLEET_ICAO, fleet_endpoints, fleet_scenarios

        try:
            ends = fleet_endpoints(args.listen, args.fleet)
        except ValueError:
            raise ConfigError(f"--listen {args.listen!r}: expected kind:host:port for a fleet") from None
        vehicles = [FakeVehicle(s, end, clock, autopilot=args.autopilot)
                    for s, end in zip(fleet_scenarios(scen, args.fleet), ends)]
        for v in vehicles:
            for k, other in enumerate(vehicles):
                if other is not v:
                    v.add_peer(other, FLEET_ICAO + k)
        print(f"fleet of {args.fleet} fake vehicles on {', '.join(ends)} (each hears the others as ADS-B "
              f"{FLEET_ICAO:06X}+k)", flush=True)

        async def run_all() -> None:
            async with asyncio.TaskGroup() as tg:
                for k, v in enumerate(vehicles):
                    tg.create_task(v.run(), name=f"fake-vehicle-{k + 1}")

        with contextlib.suppress(KeyboardInterrupt):
            asyncio.run(run_all())
        return 0
    vehicle = FakeVehicle(scen, args.listen, clock, replay=args.replay, record=args.record,
                          autopilot=args.autopilot)
    try:
        asyncio.run(vehicle.run())
    except KeyboardInterrupt:
        pass
    return 0


def cmd_alerting(args: argparse.Namespace) -> int:
    from pathlib import Path

    from .detection.daidalus_alerting import alerting_command

    out = args.output or f"{Path(args.daa).stem}_{Path(args.conf).stem}{'_nohys' if args.nohys else ''}.csv"
    res = alerting_command(args.conf, args.daa, out, args.nohys, args.ownship)
    print(f"{res.rows} rows ({res.traffic_aircraft} traffic aircraft), {res.alerts} with an alert; wrote {out}")
    return 0


def _laws() -> str:
    from .resolution import LAWS

    return ", ".join(sorted(LAWS))


class _Laws:
    """The laws for a ``%(laws)s`` in a help text, looked up only when help is printed: the file commands
    (alerting, bands) then never import the laws."""

    def __str__(self) -> str:
        return _laws()


def _law_option(p: argparse.ArgumentParser, help_text: str) -> None:
    p.add_argument("--law", help=help_text).laws = _Laws()


class _Version(argparse.Action):
    """--version, the installed version looked up only when asked (importlib.metadata costs start-up time)."""

    def __init__(self, option_strings, dest=argparse.SUPPRESS, default=argparse.SUPPRESS, help=None) -> None:
        super().__init__(option_strings, dest, nargs=0, default=default, help="show the version and exit")

    def __call__(self, parser, namespace, values, option_string=None) -> None:
        print(f"{parser.prog} {_version()}")  # on stdout, as argparse's own version action
        parser.exit()


def _dimensions(text: str) -> str:
    from .detection.daidalus_bands import DIMENSIONS

    dims = [d.strip() for d in text.split(",") if d.strip()]
    unknown = [d for d in dims if d not in DIMENSIONS]
    if not dims or unknown:
        raise argparse.ArgumentTypeError(f"unknown dimension(s) {', '.join(unknown) or '(none)'}; "
                                         f"choose from {', '.join(DIMENSIONS)}")
    return ",".join(dims)


def cmd_bands(args: argparse.Namespace) -> int:
    import time
    from pathlib import Path

    from .detection.daidalus_bands import bands_command

    out = args.output or f"{Path(args.daa).stem}_{Path(args.conf).stem}{'_nohys' if args.nohys else ''}.bands.jsonl"
    t0 = time.perf_counter()
    steps = bands_command(args.conf, args.daa, out, args.nohys, args.ownship, tuple(args.dimensions.split(",")))
    print(f"{steps} time steps × {len(args.dimensions.split(','))} dimensions in {time.perf_counter() - t0:.1f} s; "
          f"wrote {out}")
    return 0


def cmd_dashboard(args: argparse.Namespace) -> int:
    import asyncio

    from .status.dashboard import Dashboard

    _logging(args.log_level or "WARNING")
    dash = Dashboard(args.connect, args.mode, "127.0.0.1", args.http_port, terminal=not args.no_terminal,
                     tls_root_ca_file=args.tls_root_ca or "", access_control_file=args.access_control or "",
                     allow=tuple(args.vehicles or ()))
    with contextlib.suppress(KeyboardInterrupt):
        asyncio.run(dash.run(args.duration))
    return 0


def cmd_atc(args: argparse.Namespace) -> int:
    import asyncio

    from .atc.agent import Agent
    from .status.traffic_agent import AgentRunner

    _logging(args.log_level or "INFO")
    agent = Agent(args.name, timeout_s=args.timeout)
    runner = AgentRunner(agent, args.connect, mode=args.mode, tls_root_ca_file=args.tls_root_ca or "")
    with contextlib.suppress(KeyboardInterrupt):
        asyncio.run(runner.run(args.duration))
    print(f"traffic agent {agent.name}: {len(agent.history)} clearances, landed {agent.landed}, "
          f"dropped {agent.dropped}, refused {len(agent.refused)}, rejected {runner.rejected}")
    return 0


def cmd_zenoh_router(args: argparse.Namespace) -> int:
    import asyncio

    from .status.dashboard import run_router

    _logging(args.log_level or "INFO")
    with contextlib.suppress(KeyboardInterrupt):
        asyncio.run(run_router(args.listen, args.duration))
    return 0


def cmd_reproduce(args: argparse.Namespace) -> int:
    from .evaluation import reproduce

    return reproduce.run_dg(args.out, args.json) if args.what == "dg" else reproduce.run_adrc(args.out, args.json)


def cmd_encounters(args: argparse.Namespace) -> int:
    from pathlib import Path

    from .evaluation import encounters
    from .evaluation.evaluate import writable_dir

    out = Path(args.out)
    writable_dir(out)
    for enc in encounters.generate(args.count, args.seed, encounters.PROFILES[args.profile]):
        encounters.save(enc, out / f"{enc.name}.daa")
    print(f"wrote {args.count} {args.profile} encounters (seed {args.seed}) to {out}/")
    return 0


def cmd_eval(args: argparse.Namespace) -> int:
    import json
    from pathlib import Path

    from .resolution import LAWS, OUR_LAWS
    from .resolution.bluesky_mvp import LAW_NAME as BLUESKY, available
    from .evaluation import encounters, evaluate
    from .evaluation.closed_loop import LoopSpec
    from . import settings

    # A config file is taken as it is; without one, the embedded default, exactly as the service ships it.
    cfg = settings.load(args.config)
    from . import config as config_mod

    cfg = config_mod.replace(cfg, status={"enabled": False})
    if args.vertical:
        cfg = config_mod.replace(cfg, resolution={"vertical": args.vertical})
    if args.law is None:
        laws = [cfg.resolution.law]
    elif args.law == "all":  # every law of ours, and BlueSky's MVP as a reference row when it is installed
        laws = list(OUR_LAWS) + ([BLUESKY] if available() else [])
    else:
        laws = [x.strip() for x in args.law.split(",") if x.strip()]
    unknown = [x for x in laws if x not in LAWS]
    if unknown:
        print(f"daa-service: unknown law(s) {', '.join(unknown)} (known: {', '.join(LAWS)}, all)", file=sys.stderr)
        return 2
    paths = encounters.expand(args.encounters)
    if not paths:
        print("daa-service: no .daa encounter files given", file=sys.stderr)
        return 2
    loop = LoopSpec(tick_hz=args.tick_hz) if args.tick_hz else LoopSpec()
    if args.equipped == "both" and len(laws) != 1:
        print("daa-service: --equipped both flies one law (both aircraft alike)", file=sys.stderr)
        return 2
    report = evaluate.evaluate(paths, laws, cfg, Path(args.out), loop, workers=args.workers,
                               scheduler=args.scheduler, seed=args.seed, progress=not args.json,
                               plots=not args.no_plots and args.equipped != "both", equipped=args.equipped,
                               own_start_alt_rel_m=args.own_start_alt_rel_m)
    if args.equipped == "both" and not report.summary["encounters"]:
        print("daa-service: no drone-vs-drone encounters in the set (--equipped both)", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps(report.summary))
    else:
        print(evaluate.table(report.summary))
        print(f"wrote {args.out}/summary.json, {args.out}/encounters.csv" + ("" if args.no_plots else " and plots"))
    return 0


def cmd_mdp(args: argparse.Namespace) -> int:
    import json
    from pathlib import Path

    from .resolution.mdp import solve
    from .resolution.mdp.policy import default_table_path

    out = Path(args.out) if args.out else default_table_path()
    out.parent.mkdir(parents=True, exist_ok=True)  # before the build: its minutes are not lost to a bad path
    tables = solve.build()
    solve.save(tables, out)
    full = tables["full"]
    facts = {"out": str(out), "digest": tables.params.digest(), "states": int(full.q[..., 0].size),
             "actions": tables.params.n_actions, "build_s": round(tables.build_s, 2),
             "residual_tol": tables.params.residual_tol, "table_bytes": out.stat().st_size,
             "variants": {name: {"states": int(t.q[..., 0].size), "sweeps": t.sweeps, "bellman_residual": t.residual}
                          for name, t in tables.tables.items()}}
    if args.json:
        print(json.dumps(facts))
    else:
        print(f"MDP tables {facts['digest']}: {facts['states']} states × {facts['actions']} actions "
              f"({len(tables.tables)} variants: {', '.join(tables.tables)}) in {tables.build_s:.1f} s")
        for name, t in tables.tables.items():
            print(f"  {name:<11}{t.q[..., 0].size:>7} states  {t.sweeps:>4} sweeps  Bellman residual "
                  f"{t.residual:.4f} (< {tables.params.residual_tol:g})")
        print(f"wrote {out} ({facts['table_bytes'] / 1e6:.2f} MB)")
    return 0


def cmd_bench(args: argparse.Namespace) -> int:
    from . import bench

    return bench.main(args)


def _version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("daa-service")
    except PackageNotFoundError:  # run from a source tree that is not installed
        return "unknown"


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="daa-service", description="Detect-and-avoid companion service for drones.")
    ap.add_argument("--version", action=_Version)
    sub = ap.add_subparsers(dest="command", required=True)

    def with_config(p: argparse.ArgumentParser) -> None:
        p.add_argument("--config", help=f"TOML config file (default: ${CONFIG_ENV} or the embedded default)")
        p.add_argument("--log-level", help="DEBUG, INFO, WARNING, ERROR")

    p = sub.add_parser("run", help="run the service (default config: the fake vehicle on loopback)")
    with_config(p)
    p.set_defaults(func=cmd_run)

    p = sub.add_parser("demo", help="fly an encounter against the fake vehicle with and without the service")
    with_config(p)
    _law_option(p, "resolution law, one of %(laws)s (overrides the config)")
    p.add_argument("--scenario", help="scenario TOML (default: the embedded head-on encounter)")
    p.add_argument("--out", default="out", help="directory for the plot")
    p.add_argument("--time-scale", type=_positive,
                   help="fly in real time sped up this much, to watch it on the dashboard (default: simulated "
                        "time, as fast as the machine goes and the same numbers every run)")
    p.add_argument("--seed", type=_non_negative,
                   help="the scripted traffic's noise seed (default: the scenario's; printed)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--autopilot", choices=("ardupilot", "px4"), default="ardupilot",
                   help="the fake vehicle's personality and the service's backend (px4: through MAVSDK, "
                        "OFFBOARD; real time ×10 unless --time-scale)")
    p.set_defaults(func=cmd_demo)

    p = sub.add_parser("fake-vehicle", help="an ArduCopter-like (or PX4-like) MAVLink endpoint with scripted "
                                            "traffic")
    p.add_argument("--listen", default="tcpin:127.0.0.1:5760", type=_connection,
                   help="connection string (default tcpin:127.0.0.1:5760)")
    p.add_argument("--scenario", help="scenario TOML (default: the demo's head-on encounter)")
    p.add_argument("--no-traffic", action="store_true", help="no scripted intruders")
    p.add_argument("--replay", help="replay this .tlog's autopilot stream until commanded")
    p.add_argument("--record", help="record the session to this .tlog")
    p.add_argument("--autopilot", choices=("ardupilot", "px4"), default="ardupilot",
                   help="ArduCopter's modes and rules (default) or PX4's (docs/PX4.md)")
    p.add_argument("--time-scale", type=_positive, default=1.0,
                   help="clock speed-up (default 1); a service flying it needs the same [service] time_scale")
    p.add_argument("--fleet", type=_at_least_one, default=1, metavar="N",
                   help="N vehicles on consecutive ports from --listen's, homes on a 900 m circle round the "
                        "scenario's, each hearing the others as ADS-B (no scripted intruders)")
    p.add_argument("--log-level", help="DEBUG, INFO, WARNING, ERROR")
    p.set_defaults(func=cmd_fake_vehicle)

    p = sub.add_parser("alerting", help="DAIDALUS-compatible alerting on a .daa file (DaidalusAlerting's columns)")
    p.add_argument("--conf", required=True, help="DAIDALUS .conf file (configs/alerting/ has presets)")
    p.add_argument("daa", help="encounter file (.daa)")
    p.add_argument("-o", "--output", help="CSV to write (default: <scenario>_<conf>.csv)")
    p.add_argument("--nohys", action="store_true", help="hysteresis, persistence and M-of-N off")
    p.add_argument("--ownship", help="aircraft to use as ownship (default: the first of each time step)")
    p.set_defaults(func=cmd_alerting)

    p = sub.add_parser("bands", help="DAIDALUS-kind guidance bands on a .daa file (direction, horizontal speed, "
                       "vertical speed, altitude; JSON lines, docs/BANDS.md)")
    p.add_argument("--conf", required=True, help="DAIDALUS .conf file (its bands, kinematics and recovery keys)")
    p.add_argument("daa", help="encounter file (.daa)")
    p.add_argument("-o", "--output", help="JSON lines to write (default: <scenario>_<conf>.bands.jsonl)")
    p.add_argument("--nohys", action="store_true", help="hysteresis, persistence and M-of-N off")
    p.add_argument("--ownship", help="aircraft to use as ownship (default: the first of each time step)")
    p.add_argument("--dimensions", default="hdir,hs,vs,alt", type=_dimensions,
                   help="comma-separated subset of hdir,hs,vs,alt (default: all four)")
    p.set_defaults(func=cmd_bands)

    p = sub.add_parser("dashboard", help="live view of every vehicle on the status bus (terminal + web page)")
    p.add_argument("--connect", nargs="+", default=["tcp/127.0.0.1:7447"], type=_zenoh_endpoint,
                   help="Zenoh endpoints to connect to")
    p.add_argument("--mode", default="peer", choices=["peer", "client"],
                   help="Zenoh mode: peer (default) or client of a router")
    p.add_argument("--tls-root-ca", metavar="FILE", help="the CA (PEM) to trust for tls/ endpoints")
    p.add_argument("--access-control", metavar="FILE",
                   help="Zenoh access-control rules (JSON5), e.g. to take only the fleet's own vehicles "
                        "(docs/STATUS.md)")
    p.add_argument("--http-port", type=_port, default=8765, help="page on http://127.0.0.1:PORT/ (0: any free port)")
    p.add_argument("--vehicles", nargs="+", metavar="ID",
                   help="the fleet's vehicle ids: any other that appears is marked \"unknown vehicle\" (default: "
                        "every vehicle is taken as known)")
    p.add_argument("--no-terminal", action="store_true", help="no terminal view")
    p.add_argument("--duration", type=_positive, help="stop after this many seconds")
    p.add_argument("--log-level", help="DEBUG, INFO, WARNING, ERROR")
    p.set_defaults(func=cmd_dashboard)

    p = sub.add_parser("atc", help="the fleet's traffic agent: landing sequence, holding, collision queue "
                                   "(seed 002; docs/ATC.md)")
    p.add_argument("--connect", nargs="+", default=["tcp/127.0.0.1:7447"], type=_zenoh_endpoint,
                   help="Zenoh endpoints to connect to")
    p.add_argument("--mode", default="peer", choices=["peer", "client"],
                   help="Zenoh mode: peer (default) or client of a router")
    p.add_argument("--tls-root-ca", metavar="FILE", help="the CA (PEM) to trust for tls/ endpoints")
    p.add_argument("--name", default="atc", help="the agent's name in its clearances")
    p.add_argument("--timeout", type=_positive, default=5.0, help="a vehicle silent this long (s) leaves the queues")
    p.add_argument("--duration", type=_positive, help="stop after this many seconds")
    p.add_argument("--log-level", help="DEBUG, INFO, WARNING, ERROR")
    p.set_defaults(func=cmd_atc)

    p = sub.add_parser("zenoh-router", help="a Zenoh router, so a fleet can mesh across machines")
    p.add_argument("--listen", nargs="+", default=["tcp/127.0.0.1:7447"], type=_zenoh_endpoint,
                   help="endpoints (tcp/0.0.0.0:7447 to accept other machines)")
    p.add_argument("--duration", type=_positive, help="stop after this many seconds")
    p.add_argument("--log-level", help="DEBUG, INFO, WARNING, ERROR")
    p.set_defaults(func=cmd_zenoh_router)

    p = sub.add_parser("reproduce", help="reproduce a source paper's result (figures + CSV)")
    p.add_argument("what", choices=["dg", "adrc"], help="dg: seed 000's case; adrc: seed 001's cases")
    p.add_argument("--out", default="out", help="directory for the CSV and the figures (default out)")
    p.add_argument("--json", action="store_true", help="print the results table as one JSON object")
    p.set_defaults(func=cmd_reproduce)

    p = sub.add_parser("encounters", help="encounter sets (.daa files)")
    esub = p.add_subparsers(dest="action", required=True)
    g = esub.add_parser("generate", help="a seeded, reproducible small-UAS encounter set")
    g.add_argument("--count", type=_at_least_one, default=2000, help="how many encounters (default 2000)")
    g.add_argument("--seed", type=_non_negative, default=1,
                   help="random seed: encounter i depends only on it and i (default 1)")
    g.add_argument("--out", default="encounters", help="directory for the .daa files")
    g.add_argument("--profile", choices=["standard", "airspace", "close"], default="standard",
                   help="standard: manoeuvres end 5-25 s before CPA (the designed miss is flown); airspace: GA at "
                        "40-100 m/s turning, climbing and changing speed at any time, the drone at 10-25 m/s "
                        "near 120 m; close: the airspace's GA alone, every designed miss within 900 m and 100 m, "
                        "the drone at 115-122 m (docs/EVALUATION.md)")
    g.set_defaults(func=cmd_encounters)

    p = sub.add_parser("eval", help="closed-loop evaluation over encounters: risk ratios, CSV, plots")
    p.add_argument("encounters", nargs="+", help=".daa files or directories of them")
    _law_option(p, "a law (%(laws)s), a comma-separated list, or all (every law, and bluesky_mvp if BlueSky is "
                   "installed); default: the configuration's law")
    p.add_argument("--out", default="eval", help="directory for summary.json, encounters.csv and the plots")
    p.add_argument("--workers", type=_at_least_one, help="local processes (default: one per core)")
    p.add_argument("--scheduler", help="a Dask distributed scheduler, tcp://HOST:PORT")
    p.add_argument("--seed", type=_non_negative, default=0, help="sensor noise seed")
    p.add_argument("--tick-hz", type=_positive, help="decision tick in fast time (default 2)")
    p.add_argument("--no-plots", action="store_true", help="no PNG plots (summary and CSV only)")
    p.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    p.add_argument("--config", help=f"TOML config, used as it is (default: ${CONFIG_ENV} or the embedded "
                                    "default, configs/default.toml: what the service ships)")
    p.add_argument("--vertical", choices=["escape", "mdp", "off"],
                   help="override [resolution] vertical: the escape, seed 002's MDP, or level")
    p.add_argument("--own-start-alt-rel-m", type=_finite, metavar="H",
                   help="files without '# ground_alt_m' (MSL altitudes): the ownship H m above ground at its "
                        "first sample (default: the ground at 0 MSL)")
    p.add_argument("--equipped", choices=["ownship", "both"], default="ownship",
                   help="both: the set's drone-vs-drone encounters with both aircraft equipped, cooperative "
                        "against non-cooperative (docs/COOPERATIVE.md)")
    p.set_defaults(func=cmd_eval)

    p = sub.add_parser("mdp", help="seed 002's MDP vertical logic (docs/MDP.md)")
    msub = p.add_subparsers(dest="action", required=True)
    m = msub.add_parser("build", help="value iteration: write the Q table (reproducible .npz)")
    m.add_argument("--out", help="the .npz to write (default: the table the package ships)")
    m.add_argument("--json", action="store_true", help="print build time, size and residual as one JSON object")
    m.set_defaults(func=cmd_mdp)

    p = sub.add_parser("bench", help="benchmarks that print numbers")
    p.add_argument("what", choices=["ingest", "alerting", "tracking", "decide", "flood", "fuzz", "soak", "fidelity"],
                   help="which benchmark (README lists what each measures)")
    _law_option(p, "decide: the resolution law, one of %(laws)s (default: the configuration's)")
    p.add_argument("file", nargs="?", help="alerting: the .daa file (default: a synthetic 200-intruder file)")
    p.add_argument("--conf", help="alerting: the .conf (default: the DO-365A preset)")
    p.add_argument("--daidalus", help="alerting: NASA's DaidalusAlerting binary, run on the same file in the same "
                                      "run and measured (tests/daidalus/make_expected.sh builds one); without "
                                      "it the DAIDALUS figure printed is a labelled quote")
    p.add_argument("--quick", action="store_true", help="tracking, ingest: a small run (for smoke tests)")
    p.add_argument("--rounds", type=_at_least_one, default=3,
                   help="decide: rounds per figure, the least round's mean printed (default 3)")
    p.add_argument("--frames", type=_at_least_one, default=200_000,
                   help="ingest: frames in the mixed stream (default 200,000); fuzz: frames (default 1,000,000)")
    p.add_argument("--intruders", type=_at_least_one, default=500, help="soak: aircraft around (default 500)")
    p.add_argument("--minutes", type=_positive, default=30.0, help="soak: real minutes to run (default 30)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=cmd_bench)
    return ap


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    allocator.tune()  # before the first tick: the service, its benchmarks and the evaluation alike
    try:
        return args.func(args)
    except ConfigError as exc:
        print(f"daa-service: configuration error: {exc}", file=sys.stderr)
        return 2
    except DaidalusFormatError as exc:
        print(f"daa-service: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:  # a file to read or write, a port to bind: named, not a traceback
        print(f"daa-service: {_os_error(exc)}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
