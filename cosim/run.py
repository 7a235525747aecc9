"""Run a scenario end to end: FMUs, network, master, results, summary, plots.

Whatever happens (FMU failure, network timeout, Ctrl-C, bad input found late), the rows
already computed stay on disk and summary.json says how the run ended.
"""
from __future__ import annotations

import json
import os
import secrets
import signal
import threading
import time
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

try:  # numba imported inside an FMU first makes process exit fragile (DESIGN.md)
    import numba  # noqa: F401
except ImportError:
    pass

from fmus.build import build_all
from network.emulator import InProcessNetwork

from .fmu import load_model
from .master import Master, MasterOptions
from .recorder import NetworkLog, ResultsRecorder
from .scenario import build_system, load_scenario
from .summary import summarize


def default_build_dir() -> Path:
    return Path(os.environ.get("CPF_BUILD_DIR", Path.home() / ".cache" / "cpf-cosim" / "build"))


@dataclass(frozen=True)
class RunOptions:
    out_dir: Path
    build_dir: Path
    overrides: tuple[str, ...] = ()
    progress: bool = True
    plots: bool = True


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


def run_scenario(scenario_path: Path, options: RunOptions) -> RunOutcome:
    fmus = build_all(options.build_dir)
    extract_dir = Path(options.build_dir) / "extracted"
    auv_model = load_model(fmus["CpfAuv"], extract_dir)
    coord_model = load_model(fmus["CpfCoordination"], extract_dir)
    scn = load_scenario(scenario_path, auv_model, options.overrides)
    system = build_system(scn, fmus["CpfAuv"], fmus["CpfCoordination"])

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
    run_id = f"{scn.name.replace('/', '_')}-{secrets.token_hex(4)}"
    models = {fmus["CpfAuv"]: auv_model, fmus["CpfCoordination"]: coord_model}
    master = Master(system, master_options, None, recorder, models)
    status, error, started = "completed", None, time.perf_counter()
    try:
        with _stop_on_sigint(master), InProcessNetwork(run_id, scn.plan, netlog) as network:
            # Where to watch the run live (cpf monitor, or any Zenoh subscriber).
            meta.update(run_id=run_id, zenoh_endpoint=network.endpoint)
            (out / "run.json").write_text(json.dumps(meta, indent=2) + "\n")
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
    except KeyboardInterrupt as exc:
        status, error = "interrupted", exc
    except Exception as exc:  # FMU failure, network timeout...: keep what we have
        status, error = "failed", exc
    finally:
        wall = time.perf_counter() - started
        if "run_id" not in meta:  # the network never came up: still say what was run
            (out / "run.json").write_text(json.dumps(meta, indent=2) + "\n")
        master.close()
        recorder.close()
        netlog.close()
    summary = summarize(recorder.columns, recorder.rows, list(scn.vehicles), k=scn.k, v_L=scn.v_L,
                        tau=scn.tau, law=scn.law, transient=scn.transient, plan=scn.plan, step=scn.step,
                        messages={"published": (master.last_exchanged + 1) * len(system.publications),
                                  "link_messages": netlog.sent, "delivered": netlog.delivered,
                                  "dropped": netlog.dropped},
                        wall_time=wall, steps=master.steps_done, status=status,
                        error=None if error is None else (str(error) or type(error).__name__))
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    if options.plots and recorder.count > 1:
        from .plots import plot_run
        plot_run(out)
    return RunOutcome(summary, out, error)
