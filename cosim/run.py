"""Run a scenario end to end: FMUs, network, master, results, summary, plots.

Whatever happens (FMU failure, network timeout, Ctrl-C, bad input found late), the rows
already computed stay on disk and summary.json says how the run ended.
"""
from __future__ import annotations

import json
import os
import secrets
import signal
import sys
import threading
import time
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

try:  # numba imported inside an FMU first makes process exit fragile (DESIGN.md)
    import numba  # noqa: F401
except ImportError:
    pass

from fmus.build import build_all
from network.emulator import InProcessNetwork
from theory.results import TheoryResult

from .fmu import load_model
from .engine.master import Master, MasterOptions
from .engine.recorder import NetworkLog, ResultsRecorder
from .scenario import Catalog, build_system, load_scenario
from .summary import summarize


def default_build_dir() -> Path:
    return Path(os.environ.get("CPF_BUILD_DIR", Path.home() / ".cache" / "cpf-cosim" / "build"))


@dataclass(frozen=True)
class DistributedRun:
    """Where the instances live: vehicles round-robin over `nodes` node processes."""
    nodes: int
    spawn_local: bool = True                  # start the nodes here, else wait for them
    listen: str | None = None                 # master endpoint; default tcp/127.0.0.1:<free port>
    step_timeout: float = 10.0                # s a node may take for one step
    join_timeout: float = 60.0                # s to wait for every node
    zenoh_config: Path | None = None          # a Zenoh config file (TLS, authentication, ACL)
    deployment: Path | None = None            # node -> vehicles / instances file; default round-robin
    window: int = 32                          # steps commanded ahead (1 = wait for every step)


@dataclass(frozen=True)
class RunOptions:
    out_dir: Path
    build_dir: Path
    overrides: tuple[str, ...] = ()
    progress: bool = True
    plots: bool = True
    run_id: str | None = None
    distributed: DistributedRun | None = None
    network_sessions: str = "shared"          # in-process: see network.emulator.InProcessNetwork


@dataclass(frozen=True)
class RunOutcome:
    summary: dict
    out_dir: Path
    error: BaseException | None


@contextmanager
def _stop_on_sigint(master: Master):
    """Ctrl-C stops the master at a step boundary: a KeyboardInterrupt raised inside an
    FMU's Python code would surface as an FMU failure instead."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGINT, lambda signum, frame: master.request_stop())
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)


class _Driver:
    """Whichever master ran the steps (in-process or distributed), for the summary."""

    def __init__(self, master: Master):
        self.current = master


def _write_meta(meta: dict, out: Path, run_id: str, endpoint: str) -> None:
    # Where to watch the run live (cpf monitor, or any Zenoh subscriber).
    meta.update(run_id=run_id, zenoh_endpoint=endpoint)
    (out / "run.json").write_text(json.dumps(meta, indent=2) + "\n")


def _run_in_process(driver: _Driver, scn, netlog, run_id: str, meta: dict, out: Path, sessions: str) -> None:
    master = driver.current
    with _stop_on_sigint(master), InProcessNetwork(run_id, scn.plan, netlog, sessions=sessions) as network:
        meta["network_sessions"] = sessions
        _write_meta(meta, out, run_id, network.endpoint)
        master.network = network
        master.setup()
        try:
            master.run()
        except BaseException:
            try:  # log the messages already sent, but never mask the real error
                network.drain(master.last_exchanged, timeout=2.0)
            except Exception:
                pass
            raise
        network.drain(master.last_exchanged)


def _run_distributed(driver: _Driver, scn, system, fmus, recorder, netlog, run_id: str, meta: dict,
                     out: Path, options: "RunOptions") -> None:
    import zenoh

    from network.emulator import Emulator
    from network.zenoh_config import free_tcp_port, loopback_endpoint, session_config

    from .engine.distributed import DistributedMaster, DistributedOptions, reap, spawn_nodes

    dist = options.distributed
    endpoint = dist.listen or loopback_endpoint(free_tcp_port())
    vehicles, placement = _placement(scn, dist)
    procs = []
    if dist.zenoh_config is not None:
        config = zenoh.Config.from_file(str(dist.zenoh_config))
        config.insert_json5("listen/endpoints", json.dumps([endpoint]))
    else:   # a peer: it routes between its client nodes
        config = session_config("peer", listen=[endpoint])
    with zenoh.open(config) as session:
        emulator = Emulator(session, run_id, scn.plan, scn.plan.nodes, netlog)
        dmaster = DistributedMaster(session, run_id, system, placement, scn.plan, emulator, recorder,
                                    DistributedOptions(scn.step, scn.stop_time, dist.step_timeout, dist.join_timeout,
                                                       options.progress, dist.window),
                                    freshness_steps=scn.plan.freshness_steps)
        driver.current = dmaster
        _write_meta(meta, out, run_id, endpoint)
        meta["nodes"] = {n: list(v) for n, v in vehicles.items()}
        meta["instances"] = placement
        meta["window"] = dmaster.window
        (out / "run.json").write_text(json.dumps(meta, indent=2) + "\n")
        try:
            if dist.spawn_local:
                procs = spawn_nodes(list(placement), endpoint, run_id, options.build_dir, dist.zenoh_config)
            else:   # the user starts them: say how
                where = endpoint.replace("0.0.0.0", "<this host>").replace("[::]", "<this host>")
                print(f"cpf run: waiting up to {dist.join_timeout:g} s for node(s) {', '.join(placement)} of run "
                      f"'{run_id}'; start each with: cpf node --connect {where} --run-id {run_id} --name NODE",
                      file=sys.stderr, flush=True)
            with _stop_on_sigint(dmaster):
                dmaster.join()
                try:
                    dmaster.run()
                finally:
                    try:  # every sent message into network.csv
                        emulator.pump(until_step=dmaster.last_exchanged + scn.plan.min_delay_steps, timeout=2.0)
                    except Exception:
                        pass
        finally:
            dmaster.close()
            emulator.close()
            reap(procs)


def _placement(scn, dist: DistributedRun) -> tuple[dict[str, list[str]], dict[str, list[str]]]:
    """(what each node hosts as the deployment names it, the FMU instances of each node)."""
    from .engine.distributed import load_deployment, place_instances, placement_round_robin
    from .scenario import instances_of_vehicles
    of_vehicle = instances_of_vehicles(scn)
    entries = (load_deployment(dist.deployment, of_vehicle) if dist.deployment is not None
               else placement_round_robin(list(scn.vehicles), dist.nodes))
    return entries, place_instances(entries, of_vehicle)


def _initial_position(sv, extract_dir: Path) -> dict[str, float]:
    """NED position of a split vehicle at t = 0, read from its own FMU through the mapping
    (the path follower starts gamma at the closest path point)."""
    from .fmu import FmuInstance
    inst = FmuInstance(load_model(sv.fmu, extract_dir), "initial-position-probe")
    try:
        inst.set_start(sv.parameters)
        inst.initialize(0.0, 1.0)
        names = [sv.mapping[c].variable for c in ("x", "y", "z")]
        values = list(inst.real_getter(names)())
    finally:
        inst.close()
    return {f"init_{c}": sv.mapping[c].scale * v + sv.mapping[c].offset for c, v in zip(("x", "y", "z"), values)}


def load_run(scenario_path: Path, build_dir: Path, overrides=()):
    """Build what is missing, load the FMUs' descriptions, the scenario and its System."""
    fmus = build_all(build_dir)
    extract_dir = Path(build_dir) / "extracted"
    models = {name: load_model(path, extract_dir) for name, path in fmus.items()}
    def load_vehicle(path: Path):
        # "example:CVehicleCS" / "example:CVehicleME": the C vehicle of fmus/external, built here.
        name = Path(path).name
        if name.startswith("example:"):
            from fmus.external.build_c import build_c_vehicle
            kinds = {"CVehicleCS": "cs", "CVehicleME": "me"}
            if name[8:] not in kinds:
                raise ValueError(f"{name}: unknown example FMU (have {', '.join('example:' + k for k in kinds)})")
            path = build_c_vehicle(Path(build_dir) / "external", kinds[name[8:]])
        return load_model(path, extract_dir)

    catalog = Catalog(auv=models["CpfAuv"], path_follower=models["CpfPathFollower"], vehicle=models["CpfVehicle"],
                      load=load_vehicle)
    scn = load_scenario(scenario_path, catalog, overrides)
    for name, sv in scn.split.items():
        given = scn.vehicles[name]
        if given.get("init_gamma_closest", True) and not all(f"init_{c}" in given for c in "xyz"):
            scn.vehicles[name].update({**_initial_position(sv, extract_dir), **given})
    system = build_system(scn, fmus["CpfAuv"], fmus["CpfCoordination"], fmus["CpfPathFollower"])
    return fmus, models, scn, system


def theory_of(scn) -> TheoryResult:
    """What the paper's analysis says about this scenario (the theory package)."""
    from theory import analyze
    pf_types = {v: int(start.get("pf_type", 2)) for v, start in scn.vehicles.items()}
    return analyze(scn.plan, list(scn.vehicles), int(round(scn.stop_time / scn.step)), scn.step,
                   k=scn.k, v_L=scn.v_L, tau=scn.tau, law=scn.law, pf_types=pf_types)


def _warn_if_cold(models) -> None:
    """The first run after a build compiles the physics (numba): say so, or it looks hung."""
    import sys
    compiled = {"CpfAuv", "CpfVehicle", "CpfPathFollower"}  # those that run jitted kernels
    cold = [m.model_identifier for m in models if m.model_identifier in compiled
            and not any((m.unzip_dir / "resources" / "cpf_physics" / "__pycache__").glob("*.nbi"))]
    if cold:
        print(f"cpf: first run of {', '.join(sorted(cold))} since it was built: compiling its physics "
              "(numba, about 30 s each, cached afterwards)", file=sys.stderr, flush=True)


def _warn_direct_feedthrough(scn) -> None:
    """A vehicle FMU declaring contract outputs that depend on its inputs at the same instant."""
    from .check import direct_feedthrough_warnings
    from .fmu import read_fmu
    from .mapping import CONTRACT_OUTPUTS
    for vehicle, sv in scn.split.items():
        outputs = {c: sv.mapping[c].variable for c in CONTRACT_OUTPUTS}
        for warning in direct_feedthrough_warnings(read_fmu(sv.fmu), outputs):
            print(f"cpf: warning: vehicle {vehicle}: {warning}", file=sys.stderr, flush=True)


def run_scenario(scenario_path: Path, options: RunOptions) -> RunOutcome:
    fmus, models_by_name, scn, system = load_run(scenario_path, options.build_dir, options.overrides)
    extract_dir = Path(options.build_dir) / "extracted"
    used = {Path(spec.fmu) for spec in system.instances}
    _warn_if_cold([m for m in models_by_name.values() if m.path in used])
    _warn_direct_feedthrough(scn)
    if options.distributed is not None and options.distributed.deployment is not None:
        from .engine.distributed import split_system
        try:   # bad input: before the run
            split_system(system, _placement(scn, options.distributed)[1])
        except ValueError as exc:
            deployment = str(options.distributed.deployment)
            raise ValueError(str(exc) if str(exc).startswith(deployment) else f"{deployment}: {exc}") from None

    out = Path(options.out_dir)
    out.mkdir(parents=True, exist_ok=True)
    meta = {"scenario": str(scn.source), "title": scn.name, "vehicles": list(scn.vehicles),
            "step": scn.step, "stop_time": scn.stop_time, "overrides": list(options.overrides),
            "paths": {v: {p: float(start[p]) for p in ("c1", "c2", "T", "phi_d", "z0") if p in start}
                      for v, start in scn.vehicles.items()}}

    master_options = MasterOptions(step=scn.step, stop_time=scn.stop_time, extract_dir=extract_dir,
                                   progress=options.progress)
    columns = [f"{i}.{v}" for i, v in system.record]
    n_rows = int(round(scn.stop_time / scn.step)) + 1
    recorder = ResultsRecorder(out / "results.csv", columns, n_rows)
    netlog = NetworkLog(out / "network.csv", scn.step)
    run_id = options.run_id or f"{scn.name.replace('/', '_')}-{secrets.token_hex(4)}"
    models = {fmus[name]: model for name, model in models_by_name.items()}
    master = Master(system, master_options, None, recorder, models)
    driver = _Driver(master)
    status, error, started = "completed", None, time.perf_counter()
    try:
        if options.distributed is not None:
            _run_distributed(driver, scn, system, fmus, recorder, netlog, run_id, meta, out, options)
        else:
            _run_in_process(driver, scn, netlog, run_id, meta, out, options.network_sessions)
    except KeyboardInterrupt as exc:
        status, error = "interrupted", exc
    except Exception as exc:  # FMU failure, network timeout, node failure...: keep what we have
        status, error = "failed", exc
    finally:
        wall = time.perf_counter() - started
        if "run_id" not in meta:  # the network never came up: still say what was run
            (out / "run.json").write_text(json.dumps(meta, indent=2) + "\n")
        master.close()
        recorder.close()
        netlog.close()
    master = driver.current
    summary = summarize(recorder.columns, recorder.rows, list(scn.vehicles), k=scn.k, v_L=scn.v_L,
                        tau=scn.tau, law=scn.law, transient=scn.transient, plan=scn.plan, step=scn.step,
                        messages={"published": sum(len(scn.plan.send_schedule(p.node).steps(0, master.last_exchanged + 1))
                                                   for p in system.publications),
                                  "link_messages": netlog.sent, "delivered": netlog.delivered,
                                  "dropped": netlog.dropped},
                        wall_time=wall, steps=master.steps_done, status=status,
                        error=None if error is None else (str(error) or type(error).__name__))
    try:  # the theory's guaranteed rate beside the measured one
        theory = theory_of(scn)
        summary["coordination_decay"]["guaranteed"] = theory.comparable_rate.to_json()
        summary["theory"] = {name: {"applies": t.applies.to_json(), "holds": t.holds}
                             for name, t in theory.theorems().items()}
        (out / "theory.json").write_text(json.dumps(theory.to_json(), indent=2) + "\n")
    except Exception as exc:  # never lose the run's own numbers over the analysis
        summary["theory"] = {"error": f"{type(exc).__name__}: {exc}"}
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    if options.plots and recorder.count > 1:
        from .plots import plot_run
        plot_run(out)
    return RunOutcome(summary, out, error)
