"""`cpf`: build FMUs, run scenarios, plot results."""
from __future__ import annotations

import argparse
import dataclasses
import sys
import traceback
import time
from pathlib import Path
from typing import Sequence


def _default(options_class, name: str):
    """A default as its option dataclass defines it (the one place it is written)."""
    return next(f.default for f in dataclasses.fields(options_class) if f.name == name)


def _cmd_build(args) -> int:
    from fmus.build import build_all, precompile
    for name, path in build_all(args.build_dir, force=args.force).items():
        print(f"{name}: {path}")
    precompile(progress=lambda line: print(line, file=sys.stderr, flush=True))
    if args.examples:  # the third-party-style C vehicle and C coordination law (need gcc)
        from fmus.external.build_c import build_c_vehicle
        from fmus.external.build_claw import EXAMPLES, example_law
        for kind in ("cs", "me"):
            print(f"example {kind}: {build_c_vehicle(Path(args.build_dir) / 'external', kind)}")
        for name in EXAMPLES:
            print(f"{name}: {example_law(name, Path(args.build_dir))}")
    return 0


def _shipped_hint(name: str, kind: str) -> str:
    """``"; did you mean ..."`` with the nearest shipped names of `kind` ("" if none is near)."""
    from .shipped import catalog
    from .suggest import did_you_mean
    try:
        names = [s.name for s in catalog() if s.kind == kind]
    except FileNotFoundError:
        return ""
    return did_you_mean(Path(name).with_suffix("").as_posix() if name.endswith(".toml") else name, names)


def _cmd_run(args) -> int:
    from .check import fmu_error_line
    from .engine.distributed import DistributedOptions
    from .fmi import FmuError
    from .run import RunOptions, run_scenario
    from .scenario import ScenarioError
    from .shipped import resolve
    scenario = resolve(args.scenario)   # a file, or a shipped scenario's name (cpf scenarios)
    if not scenario.exists():
        print(f"cpf run: {args.scenario}: no such scenario file, nor a shipped scenario of that name"
              f"{_shipped_hint(args.scenario, 'scenario')} (`cpf scenarios` lists them)", file=sys.stderr)
        return 2
    out = Path(args.out) if args.out else Path("out") / scenario.stem
    distributed = None
    if args.distributed:
        spawn = args.spawn_local is not None
        if args.deployment is None and (spawn == bool(args.nodes) or args.spawn_local == -1):
            print("cpf run: --distributed needs --spawn-local N, --nodes N or --deployment FILE", file=sys.stderr)
            return 2
        if args.window < 1:
            print(f"cpf run: --window must be >= 1 step, got {args.window}", file=sys.stderr)
            return 2
        distributed = DistributedOptions(nodes=max(args.spawn_local or 0, args.nodes), spawn_local=spawn,
                                     listen=args.listen, step_timeout=args.step_timeout,
                                     join_timeout=args.join_timeout, zenoh_config=args.zenoh_config,
                                     window=args.window)
    try:
        live, real_time = _watch_options(args)
        outcome = run_scenario(scenario, RunOptions(out, args.build_dir, tuple(args.set),
                                                    progress=not args.no_progress, plots=not args.no_plots,
                                                    run_id=args.run_id, distributed=distributed,
                                                    deployment=args.deployment if args.distributed else None,
                                                    network_sessions=args.network_sessions,
                                                    mcap=args.mcap, live=live, real_time=real_time))
    except (ScenarioError, FileNotFoundError, ValueError, KeyError) as exc:
        print(f"cpf run: {exc}", file=sys.stderr)   # bad input: rejected before the output folder exists
        return 2
    except FmuError as exc:   # an FMU refusing the scenario's values before the run (its initial position)
        print(f"cpf run: {scenario}: {fmu_error_line(exc)} (FMU instance '{exc.instance}', before the run)",
              file=sys.stderr)
        return 2
    s = outcome.summary
    print(f"{s['status']}: {s['steps']} steps, {s.get('simulated_time', 0):.6g} s simulated "
          f"in {s['wall_time']:.2f} s wall; results in {outcome.out_dir}")
    if "final_gamma_dot" in s:
        print("final gamma_dot: " + ", ".join(f"{v} {x:.6f}" for v, x in s["final_gamma_dot"].items())
              + f" (v_L* = {s['v_L_star']:.6f})")
        first = s["vehicles"][0]
        pairs = {p: x for p, x in s["final_coordination_errors"].items() if p.startswith(first + "-")}
        print("final coordination errors: " + ", ".join(f"{p} {x:.3e}" for p, x in pairs.items())
              + f" (max over all pairs {s['max_final_coordination_error']:.3e})")
    if "terminated" in s:
        ended = s["terminated"]
        print(f"terminated by FMU instance '{ended['instance']}' at t = {ended['time']:.9g} s: {ended['reason']}")
    if args.animate and outcome.error is None:   # animation.gif in the run folder
        from .animate import animate_run
        print(f"animation: {animate_run(outcome.out_dir)}")
    if outcome.error is not None:
        print(f"cpf run: {s['status']}: {outcome.error}", file=sys.stderr)
        return 130 if s["status"] == "interrupted" else 1
    return 0


def _watch_options(args):
    """(LiveOptions or None, PacingOptions or None) of --live... and --real-time; ValueError: bad values."""
    from .pacing import PacingOptions
    live = None
    if args.live:
        from .foxglove.options import LiveOptions
        live = LiveOptions(host=args.live_host, port=args.live_port, wait=args.live_wait)
    real_time = getattr(args, "real_time", None)
    return live, None if real_time is None else PacingOptions(factor=real_time)


def _cmd_export(args) -> int:
    if not args.mcap:
        print("cpf export: say what to write: --mcap (run.mcap, for Foxglove)", file=sys.stderr)
        return 2
    from .foxglove.export import export_mcap
    try:
        path, counts = export_mcap(Path(args.run_dir), Path(args.out) if args.out else None)
    except (FileNotFoundError, ValueError) as exc:
        print(f"cpf export: {exc}", file=sys.stderr)
        return 2
    print(f"{path}: {sum(counts.values())} messages on {len(counts)} topics")
    return 0


def _cmd_replay(args) -> int:
    if not args.live:
        print("cpf replay: say where to: --live (a Foxglove WebSocket server)", file=sys.stderr)
        return 2
    from .foxglove.live import replay
    from .pacing import PacingOptions
    try:
        PacingOptions(factor=args.speed)   # checked before the server starts
        live, _ = _watch_options(args)
        sent = replay(Path(args.run_dir), live, speed=args.speed)
    except (FileNotFoundError, ValueError) as exc:
        print(f"cpf replay: {exc}", file=sys.stderr)
        return 2
    rt = sent["real_time"]
    print(f"replayed {sent['rows']} rows ({sent['messages']} messages) on {sent['url']} at x{args.speed:g}; "
          f"lag mean {rt['mean_lag'] * 1e3:.3g} ms, max {rt['max_lag'] * 1e3:.3g} ms, {rt['steps_late']} rows late")
    return 0


def _add_live_arguments(p) -> None:
    from .foxglove.options import LiveOptions
    p.add_argument("--live", action="store_true", help="serve the run on a Foxglove WebSocket server as it goes "
                                                       "(docs/foxglove.md)")
    p.add_argument("--live-port", type=int, default=_default(LiveOptions, "port"), metavar="P",
                   help="its port (0: any free one, said on stderr and in run.json; default: %(default)s)")
    p.add_argument("--live-host", default=_default(LiveOptions, "host"), metavar="ADDRESS",
                   help="the address it listens on (default: %(default)s, this machine only)")
    p.add_argument("--live-wait", type=float, default=_default(LiveOptions, "wait"), metavar="S",
                   help="wait up to S seconds for a viewer to subscribe before the first step (default: %(default)s)")


def _add_export_parser(sub) -> None:
    e = sub.add_parser("export", help="convert a finished run folder: --mcap writes run.mcap for Foxglove")
    e.add_argument("run_dir")
    e.add_argument("--mcap", action="store_true", help="write run.mcap (docs/foxglove.md)")
    e.add_argument("--out", help="the file to write (default RUN_DIR/run.mcap)")
    e.set_defaults(fn=_cmd_export)


def _add_replay_parser(sub) -> None:
    r = sub.add_parser("replay", help="stream a finished run folder to Foxglove (--live) at its simulated pace")
    r.add_argument("run_dir")
    r.add_argument("--speed", type=float, default=1.0, metavar="X",
                   help="simulated seconds per wall second (default: %(default)s)")
    _add_live_arguments(r)
    r.set_defaults(fn=_cmd_replay)


def _cmd_plot(args) -> int:
    from .plots import plot_run
    try:
        for path in plot_run(Path(args.out_dir)):
            print(path)
    except FileNotFoundError as exc:
        print(f"cpf plot: {exc}", file=sys.stderr)
        return 2
    return 0


def _cmd_animate(args) -> int:
    from .animate import AnimateOptions, animate_run
    try:
        options = AnimateOptions(out=Path(args.out) if args.out else None, fps=args.fps, every=args.every,
                                 view=args.view)
        print(animate_run(Path(args.run_dir), options))
    except (FileNotFoundError, ValueError) as exc:
        print(f"cpf animate: {exc}", file=sys.stderr)
        return 2
    return 0


def _cmd_check_fmu(args) -> int:
    from .check import check_fmu, format_report, load_mapping, scenario_vehicle, vehicle_fmu_path
    from .config.errors import ConfigError
    mapping, start = {}, {}
    try:
        if (args.scenario is None) != (args.vehicle is None):
            raise ValueError("--scenario and --vehicle go together (the vehicle of that scenario)")
        if args.scenario is not None and args.map is not None:
            raise ValueError("give --map or --scenario/--vehicle, not both")
        if args.role == "coordination":   # a law FMU against docs/coordination-contract.md
            from .check_coordination import cli_check
            return cli_check(args)
        fmu = Path(args.fmu) if args.fmu else None
        if args.scenario is not None:
            sv = scenario_vehicle(Path(args.scenario), args.vehicle, tuple(args.set))
            mapping, start = dict(sv.mapping), dict(sv.start)
            fmu = fmu or vehicle_fmu_path(sv, Path(args.build_dir))
        elif args.map is not None:
            mapping, start = load_mapping(args.map)
        if fmu is None:
            raise ValueError("give the FMU file, or --scenario S --vehicle NAME")
        if fmu.suffix == ".ssp":   # a vehicle made of several FMUs
            from .ssp import SspError
            from .vehicle_system import check_system
            try:
                ok, text = check_system(fmu, mapping, Path(args.build_dir) / "extracted", start)
            except SspError as exc:
                raise ValueError(str(exc)) from None
            print(text)
            return 0 if ok else 1
        # A start value of the wrong type is the file's mistake: named there, as cpf run names it.
        where = (args.map, "start") if args.map is not None else (args.scenario,
                                                                  f"vehicles.{args.vehicle}.vehicle_parameters")
        try:
            report = check_fmu(fmu, role=None if args.role == "none" else args.role,
                               mapping=mapping, start=start, kind=args.kind,
                               extract_dir=Path(args.build_dir) / "extracted", start_key=where[1])
        except ConfigError as exc:
            raise exc if where[0] is None else exc.located(where[0]) from None
    except (FileNotFoundError, ValueError) as exc:
        print(f"cpf check-fmu: {exc}", file=sys.stderr)
        return 2
    print(format_report(report))
    return 0 if report.ok else 1


def _cmd_schema(args) -> int:
    from .config.schema import schema_text
    print(schema_text(args.file), end="")
    return 0


class _BadScenario(Exception):
    """Said on stderr already: the command exits 2."""


def _load_scenario(verb: str, args, load):
    """`load(scenario, build_dir, overrides)`, or exit 2 with the reason (bad input, an FMU
    refusing the scenario's values)."""
    from .check import fmu_error_line
    from .fmi import FmuError
    from .scenario import ScenarioError
    from .shipped import resolve
    try:
        return load(resolve(args.scenario), args.build_dir, tuple(args.set))
    except (ScenarioError, FileNotFoundError, ValueError, KeyError) as exc:
        print(f"cpf {verb}: {exc}", file=sys.stderr)
    except FmuError as exc:
        print(f"cpf {verb}: {args.scenario}: {fmu_error_line(exc)} (FMU instance '{exc.instance}')", file=sys.stderr)
    raise _BadScenario()


def _cmd_theory(args) -> int:
    import json
    from theory import format_report
    from .run import load_run, theory_of
    try:
        _, _, scn, _ = _load_scenario("theory", args, load_run)
    except _BadScenario:
        return 2
    try:
        result = theory_of(scn)
    except ArithmeticError as exc:   # values the analysis cannot take (coordination.k = 1e300)
        print(f"cpf theory: {args.scenario}: the analysis cannot be computed for these values "
              f"({type(exc).__name__}: {exc})", file=sys.stderr)
        return 2
    print(format_report(result))
    for check in result.propeller:   # the propeller cannot give the speed the law may ask for
        if check.warning():
            print(f"cpf theory: warning: {check.warning()}", file=sys.stderr)
    if args.json:
        Path(args.json).write_text(json.dumps(result.to_json(), indent=2) + "\n")
    return 0


def _cmd_export_ssp(args) -> int:
    from .peers.direct import scenario_direct_system
    from .ssp import DIRECT_NOTE, write_ssp
    try:
        system, _ = _load_scenario("export-ssp", args, scenario_direct_system)
    except _BadScenario:
        return 2
    out = write_ssp(system, Path(args.out))
    print(f"cpf export-ssp: {out}: {len(system.instances)} FMU instances, {len(system.connections)} connections; "
          f"{DIRECT_NOTE}; communication step {system.step!r} s", file=sys.stderr)
    return 0


def _cmd_node(args) -> int:
    from .engine.node import NodeOptions, serve
    return serve(NodeOptions(tuple(args.connect), args.run_id, args.name, args.build_dir, listen=tuple(args.listen),
                             wait=args.wait, zenoh_config=args.zenoh_config))


def _cmd_monitor(args) -> int:
    import json
    from network.monitor import watch
    endpoint, run_id = args.connect, args.run_id
    if args.run_dir:
        meta_path = Path(args.run_dir) / "run.json"
        deadline = time.monotonic() + args.wait
        while not meta_path.is_file() or "zenoh_endpoint" not in meta_path.read_text():
            if time.monotonic() > deadline:
                print(f"cpf monitor: {meta_path}: no running run found within {args.wait} s", file=sys.stderr)
                return 2
            time.sleep(0.1)
        meta = json.loads(meta_path.read_text())
        endpoint, run_id = endpoint or meta["zenoh_endpoint"], run_id or meta["run_id"]
    if not endpoint or not run_id:
        print("cpf monitor: give a run folder, or --connect ENDPOINT and --run-id ID", file=sys.stderr)
        return 2
    try:
        watch(endpoint, run_id, idle=args.idle, duration=args.duration, out=sys.stdout, raw=args.raw)
    except TimeoutError as exc:
        print(f"cpf monitor: {exc}", file=sys.stderr)
        return 1
    return 0


def _cmd_sweep(args) -> int:
    from .sweep.runner import SweepOptions, run_sweep
    from .sweep.spec import SweepError
    from .scenario import ScenarioError
    from .shipped import resolve
    sweep = resolve(args.sweep)   # a file, or a shipped sweep's name (sweeps/paper-outage-delay)
    out = Path(args.out) if args.out else Path("out") / sweep.stem
    options = SweepOptions(out, args.build_dir, workers=args.workers, scheduler=args.scheduler,
                           progress=not args.no_progress)
    try:
        outcome = run_sweep(sweep, options)
    except (SweepError, ScenarioError, ValueError) as exc:
        print(f"cpf sweep: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"cpf sweep: interrupted; completed cases are kept in {out} (run the same command to go on)",
              file=sys.stderr)
        return 130
    print(f"{outcome.completed} case(s) completed, {outcome.failed} not completed, {outcome.skipped} "
          f"already done; tables in {outcome.out_dir}")
    return 0 if outcome.ok else 1


def _cmd_scenarios(args) -> int:
    from . import shipped
    try:
        if args.copy is None:
            if args.dest is not None:
                print(f"cpf scenarios: {args.dest}: a folder goes with --copy NAME", file=sys.stderr)
                return 2
            listed = shipped.catalog()
            width = max(len(s.name) for s in listed)
            for s in listed:
                print(f"{s.name:{width}}  {s.about}")
            return 0
        for path in shipped.copy(args.copy, Path(args.dest or ".")):
            print(path)
    except (KeyError, FileNotFoundError, FileExistsError, ValueError) as exc:
        print(f"cpf scenarios: {exc.args[0] if isinstance(exc, KeyError) else exc}", file=sys.stderr)
        return 2
    return 0


def _add_scenarios_parser(sub) -> None:
    s = sub.add_parser("scenarios", help="list the shipped scenarios and sweeps (cpf run NAME runs one), or copy one out")
    s.add_argument("--copy", metavar="NAME", help="copy this one (and the files it names) into DEST")
    s.add_argument("dest", nargs="?", help="with --copy: the folder to copy into (default: here)")
    s.set_defaults(fn=_cmd_scenarios)


def _add_build_parser(sub) -> None:
    b = sub.add_parser("build", help="build the FMUs (only those missing or stale unless --force)")
    b.add_argument("--force", action="store_true")
    b.add_argument("--examples", action="store_true", help="also build the example FMUs in C: vehicle and coordination law (gcc)")
    b.set_defaults(fn=_cmd_build)


def _add_run_parser(sub) -> None:
    from .engine.distributed import DistributedOptions as D
    from .run import RunOptions
    r = sub.add_parser("run", help="run a scenario file")
    r.add_argument("scenario", help="a scenario file, or the name of a shipped one (cpf scenarios)")
    r.add_argument("--out", help="output folder (default: out/<scenario name>)")
    r.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a scenario value, e.g. --set network.delay=2.0 (repeatable)")
    r.add_argument("--no-progress", action="store_true", help="no progress bar")
    r.add_argument("--no-plots", action="store_true", help="skip trajectories.png and coordination.png")
    r.add_argument("--animate", action="store_true", help="also write animation.gif of the fleet (cpf animate)")
    r.add_argument("--run-id", help="key-space name of this run (default: scenario name + random)")
    r.add_argument("--network-sessions", choices=["shared", "per-port"],
                   default=_default(RunOptions, "network_sessions"),
                   help="in-process runs: ports on the emulator's Zenoh session (shared) or one session "
                        "each, every message over TCP loopback (default: %(default)s)")
    r.add_argument("--distributed", action="store_true", help="host the FMUs in `cpf node` processes")
    r.add_argument("--spawn-local", type=int, nargs="?", const=-1, default=None, metavar="N",
                   help="start the nodes on this machine (N of them, or those of --deployment)")
    r.add_argument("--deployment", type=Path,
                   help='TOML file: [nodes] node1 = ["auv1", "auv2_vehicle"], ...: the vehicles or FMU '
                        "instances of each node (default: round-robin by vehicle)")
    r.add_argument("--nodes", type=int, default=0, metavar="N",
                   help="wait for N nodes named node1..nodeN started by hand (see `cpf node`)")
    r.add_argument("--listen", help="master endpoint for nodes, e.g. tcp/0.0.0.0:7447 (default tcp/127.0.0.1:<free>)")
    r.add_argument("--zenoh-config", type=Path, help="Zenoh configuration file (TLS, authentication, access control)")
    r.add_argument("--step-timeout", type=float, default=_default(D, "step_timeout"),
                   help="s a node may take for one step (default: %(default)s)")
    r.add_argument("--window", type=int, default=_default(D, "window"), metavar="N",
                   help="distributed: steps the master commands ahead of the last complete one, capped at "
                        "the network's minimum delay (1 = wait for every node at every step; default: %(default)s)")
    r.add_argument("--join-timeout", type=float, default=_default(D, "join_timeout"),
                   help="s to wait for every node to join and get ready (default: %(default)s)")
    r.add_argument("--mcap", action="store_true", help="also write run.mcap, the run for Foxglove (docs/foxglove.md)")
    _add_live_arguments(r)
    r.add_argument("--real-time", type=float, nargs="?", const=1.0, default=None, metavar="FACTOR",
                   help="pace the steps to the wall clock, FACTOR times faster (default 1: wall-clock time)")
    r.set_defaults(fn=_cmd_run)


def _add_node_parser(sub) -> None:
    from .engine.node import NodeOptions
    n = sub.add_parser("node", help="host FMU instances of a distributed run")
    n.add_argument("--connect", action="append", default=[], required=True, metavar="ENDPOINT",
                   help="the master's endpoint, e.g. tcp/192.0.2.10:7447")
    n.add_argument("--listen", action="append", default=[], metavar="ENDPOINT")
    n.add_argument("--run-id", required=True)
    n.add_argument("--name", required=True, help="node name, node1..nodeN")
    n.add_argument("--zenoh-config", type=Path)
    n.add_argument("--wait", type=float, default=_default(NodeOptions, "wait"),
                   help="s to wait for the master before giving up (default: %(default)s)")
    n.set_defaults(fn=_cmd_node)


def _add_check_fmu_parser(sub) -> None:
    c = sub.add_parser("check-fmu", help="check an FMU: FMI kind, platforms, contract variables, a few steps")
    c.add_argument("fmu", nargs="?", help="the FMU file (default with --scenario: the vehicle's FMU)")
    c.add_argument("--role", default="vehicle", choices=["vehicle", "coordination", "none"],
                   help="the contract to check: vehicle (docs/vehicle-contract.md), coordination (a law FMU, "
                        "docs/coordination-contract.md) or none (default: %(default)s)")
    c.add_argument("--map", type=Path, metavar="MAPPING",
                   help='TOML: [mapping] contract_name = "fmu_variable" (a scenario\'s [vehicles.X.mapping] form; '
                        "--role coordination: [mapping] and [parameters], a scenario's [coordination.mapping] form)")
    c.add_argument("--scenario", type=Path, help="check what this scenario flies as --vehicle: its mapping and "
                                                 "parameters (--role coordination: the vehicle's law)")
    c.add_argument("--vehicle", metavar="NAME", help="the vehicle of --scenario")
    c.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override a scenario value")
    c.add_argument("--kind", choices=["cs", "me"], help="default: co-simulation when the FMU has it")
    c.set_defaults(fn=_cmd_check_fmu)


def _add_schema_parser(sub) -> None:
    sc = sub.add_parser("schema", help="print the JSON Schema of a configuration file format")
    sc.add_argument("file", nargs="?", default="scenario", choices=["scenario", "mapping", "deployment"])
    sc.set_defaults(fn=_cmd_schema)


def _add_export_ssp_parser(sub) -> None:
    e = sub.add_parser("export-ssp", help="write a scenario's FMUs and connections as an SSP 1.0 package "
                                          "(the network replaced by direct connections)")
    e.add_argument("scenario")
    e.add_argument("--out", required=True, help="the .ssp file to write")
    e.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    e.set_defaults(fn=_cmd_export_ssp)


def _add_theory_parser(sub) -> None:
    t = sub.add_parser("theory", help="what the paper's analysis says about a scenario (alpha, T0, UCM, theorems)")
    t.add_argument("scenario")
    t.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    t.add_argument("--json", help="also write the full analysis as JSON here")
    t.set_defaults(fn=_cmd_theory)


def _add_monitor_parser(sub) -> None:
    m = sub.add_parser("monitor", help="watch a run's network traffic live over Zenoh")
    m.add_argument("run_dir", nargs="?", help="the run's output folder (its run.json names endpoint and run id)")
    m.add_argument("--connect", help="Zenoh endpoint of the run, e.g. tcp/127.0.0.1:7447")
    m.add_argument("--run-id", help="run id (key space cpf/<run_id>/**)")
    m.add_argument("--raw", action="store_true", help="print every delivered message")
    m.add_argument("--idle", type=float, default=5.0, help="stop after this many seconds without traffic")
    m.add_argument("--duration", type=float, default=None, help="stop after this many seconds")
    m.add_argument("--wait", type=float, default=30.0, help="how long to wait for the run to start")
    m.set_defaults(fn=_cmd_monitor)


def _add_sweep_parser(sub) -> None:
    from .sweep.runner import SweepOptions
    sw = sub.add_parser("sweep", help="run a sweep file: a grid of scenario overrides x seeds, on Dask")
    sw.add_argument("sweep")
    sw.add_argument("--out", help="output folder (default: out/<sweep name>)")
    sw.add_argument("--workers", type=int, default=_default(SweepOptions, "workers"),
                    help="worker processes of the local Dask cluster (default: %(default)s)")
    sw.add_argument("--scheduler", metavar="ADDRESS", help="an existing Dask scheduler, e.g. tcp://HOST:8786")
    sw.add_argument("--no-progress", action="store_true", help="no progress bar")
    sw.set_defaults(fn=_cmd_sweep)


def _add_plot_parser(sub) -> None:
    pl = sub.add_parser("plot", help="draw trajectories.png and coordination.png of a run folder (and, for a "
                        "mission run, cross_track.png, formation.png, navigation.png)")
    pl.add_argument("out_dir")
    pl.set_defaults(fn=_cmd_plot)


def _add_animate_parser(sub) -> None:
    from .animate import VIEWS, AnimateOptions
    an = sub.add_parser("animate", help="animate a run folder: the fleet moving, its paths and links (GIF, or MP4)")
    an.add_argument("run_dir")
    an.add_argument("--out", help="output file, .gif (default RUN_DIR/animation.gif) or .mp4 (needs ffmpeg)")
    an.add_argument("--fps", type=int, default=_default(AnimateOptions, "fps"), help="frames per second (default: %(default)s)")
    an.add_argument("--every", type=int, default=None, metavar="N",
                    help=f"result rows per frame (default: at most {_default(AnimateOptions, 'max_frames')} frames)")
    an.add_argument("--view", choices=VIEWS, default=_default(AnimateOptions, "view"), help="default: %(default)s")
    an.set_defaults(fn=_cmd_animate)


# In the order `cpf --help` lists them.
_SUBCOMMANDS = (_add_build_parser, _add_run_parser, _add_node_parser, _add_check_fmu_parser, _add_schema_parser,
                _add_theory_parser, _add_export_ssp_parser, _add_monitor_parser, _add_sweep_parser, _add_plot_parser, _add_animate_parser,
                _add_scenarios_parser, _add_export_parser, _add_replay_parser)


def parser() -> argparse.ArgumentParser:
    from importlib.metadata import PackageNotFoundError, version
    from .run import default_build_dir
    try:
        release = version("cpf-cosim")
    except PackageNotFoundError:   # the source tree, not installed
        release = "unknown (not installed)"
    p = argparse.ArgumentParser(prog="cpf", description=__doc__)
    p.add_argument("--version", action="version", version=f"cpf-cosim {release}")
    p.add_argument("--build-dir", type=Path, default=default_build_dir(),
                   help="where FMUs are built and unpacked (default: $CPF_BUILD_DIR or ~/.cache/cpf-cosim/build)")
    sub = p.add_subparsers(dest="command", required=True)
    for add in _SUBCOMMANDS:
        add(sub)
    return p


def main(argv: Sequence[str] | None = None) -> None:
    from .exit import hard_exit
    args = parser().parse_args(argv)
    try:
        code = args.fn(args)
    except KeyboardInterrupt:
        code = 130
    except BrokenPipeError:  # the reader of our output went away; the work itself is done
        code = 0
    except Exception:   # a bug: say where, then exit as any failure (never through C finalisers)
        traceback.print_exc()
        code = 1
    hard_exit(code)


if __name__ == "__main__":
    main()
