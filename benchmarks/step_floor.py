"""Where one co-simulation step of a scenario goes, and the floor of this stack (a benchmark part).

Each figure is a run of the whole scenario's steps in this process, timed in the same run as the
others (machines of this kind differ several-fold between sessions, so only the ratios travel):

- FMI calls: the master's own getters, setters and doSteps of a step, called in its order with
  the values of its first step, and nothing else (no master bookkeeping, network or recording);
- master without network and recording: `Master.run` with the exchange answered by an empty
  dict and rows dropped;
- recording: the scenario's rows (its columns, real values from the monolithic reference)
  appended to a ResultsRecorder writing results.csv;
- as run: `cosim.run.run_scenario` itself (Zenoh, network.csv, summary), with `Master.step_once`
  and `InProcessNetwork.exchange` wrapped in timers for this measurement only: the master loop's
  steps, and within them the exchange with its log (network.csv) and its observers.

The floor of a co-simulation step is FMI calls + recording: what remains with a free master
and a free network; the monolithic reference writes the same results.csv.

    .venv/bin/python benchmarks/step_floor.py [--scenario scenarios/paper-fig5.toml] [--build-dir DIR]
"""
from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from cosim.exit import before_loading_fmus, hard_exit  # noqa: E402

before_loading_fmus()

from cosim.engine.master import Master, MasterOptions  # noqa: E402
from cosim.engine.recorder import ResultsRecorder  # noqa: E402
from cosim.reference import run_reference  # noqa: E402
from cosim.run import RunOptions, load_run, run_scenario  # noqa: E402
from network.inprocess import InProcessNetwork  # noqa: E402


class _Silent:
    """A network that delivers nothing at once, and a recorder that keeps nothing."""

    def exchange(self, step, values, positions=None):
        return {}

    def append(self, row) -> None:
        pass


def silent_master(system, scn, build_dir: Path, models) -> Master:
    """The scenario's Master, set up, with a network that delivers nothing and rows dropped."""
    master = Master(system, MasterOptions(step=scn.step, stop_time=scn.stop_time,
                                          extract_dir=build_dir / "extracted", progress=False),
                    _Silent(), _Silent(), models)
    master.setup()
    return master


def fmi_calls(master: Master) -> float:
    """Seconds for every step's FMI calls alone, as the master makes them (values of step 0)."""
    master.step_once(0)   # real values in its slots
    vals = master._vals
    reads = [getter for _, _, getter, _, _ in master._reads + list(master._ft_reads.values())]
    sets = [(setter, pick(vals) + master._received[name]) for name, (pick, setter, _) in master._inputs.items()]
    steps = [do_step for _, do_step in master._do_steps]
    h = master.options.step
    started = time.perf_counter()
    for k in range(1, master.n_steps):
        t = k * h
        for get in reads:
            get()
        for set_, values in sets:
            set_(values)
        for do_step in steps:
            do_step(t, h)
    return time.perf_counter() - started


def measure(scenario: Path, build_dir: Path, repeat: int = 3) -> dict:
    """Each part's fastest of `repeat` runs, in seconds for the whole run."""
    runs = [_measure_once(scenario, build_dir) for _ in range(repeat)]
    return {k: (min(r[k] for r in runs) if isinstance(v, float) else v) for k, v in runs[0].items()}


def _measure_once(scenario: Path, build_dir: Path) -> dict:
    fmus, models_by_name, scn, system = load_run(scenario, build_dir)
    models = {fmus[name]: model for name, model in models_by_name.items()}
    figures = {}
    with tempfile.TemporaryDirectory(prefix="cpf-floor-") as tmp:
        started = time.perf_counter()
        run_reference(scn, Path(tmp) / "reference.csv")
        figures["reference"] = time.perf_counter() - started
        rows = np.loadtxt(Path(tmp) / "reference.csv", delimiter=",", skiprows=1, ndmin=2).tolist()
        master = silent_master(system, scn, build_dir, models)
        try:
            figures["fmi_calls"] = fmi_calls(master)
            figures["calls_per_step"] = (len(master._reads) + len(master._ft_reads) + len(master._inputs)
                                         + len(master._do_steps))
        finally:
            master.close()
        master = silent_master(system, scn, build_dir, models)
        try:
            started = time.perf_counter()
            master.run()
            figures["master_no_network_no_recording"] = time.perf_counter() - started
        finally:
            master.close()
        columns = [f"{i}.{v}" for i, v in system.record]
        recorder = ResultsRecorder(Path(tmp) / "results.csv", columns, keep=())
        started = time.perf_counter()
        for row in rows:
            recorder.append(row)
        recorder.close()
        figures["recording"] = time.perf_counter() - started
        figures.update(as_run(scenario, build_dir, Path(tmp)))
    figures["steps"] = len(rows)
    return figures


def as_run(scenario: Path, build_dir: Path, tmp: Path) -> dict:
    """Seconds in the master loop's steps and in the exchange of a whole `cpf run` of `scenario`."""
    spent = {"loop_as_run": 0.0, "exchange_as_run": 0.0}
    step_once, exchange, clock = Master.step_once, InProcessNetwork.exchange, time.perf_counter

    def timed_step(self, k):
        t = clock()
        step_once(self, k)
        spent["loop_as_run"] += clock() - t

    def timed_exchange(self, *args, **kwargs):
        t = clock()
        got = exchange(self, *args, **kwargs)
        spent["exchange_as_run"] += clock() - t
        return got

    Master.step_once, InProcessNetwork.exchange = timed_step, timed_exchange
    try:
        outcome = run_scenario(scenario, RunOptions(out_dir=tmp / "as-run", build_dir=build_dir, progress=False,
                                                    plots=False))
    finally:
        Master.step_once, InProcessNetwork.exchange = step_once, exchange
    if outcome.error is not None:
        raise outcome.error
    return spent


def report(figures: dict, cosim_wall: float | None = None, say=print) -> None:
    n = figures["steps"]
    us = {k: v / n * 1e6 for k, v in figures.items() if isinstance(v, float)}
    floor = us["fmi_calls"] + us["recording"]
    say(f"where a step goes ({n} steps, us per step, this run):")
    if cosim_wall is not None:
        say(f"  co-simulation, run_scenario's wall      {cosim_wall / n * 1e6:7.1f}  (set-up and the end included)")
    loop, exchange = us["loop_as_run"], us["exchange_as_run"]
    say(f"  co-simulation as run: the master loop   {loop:7.1f}")
    say(f"    of which the exchange and its log     {exchange:7.1f}  ({exchange / loop:.0%})")
    say(f"  master without network and recording    {us['master_no_network_no_recording']:7.1f}"
        f"  (of which FMI calls {us['fmi_calls']:.1f}: {figures['calls_per_step']} calls)")
    say(f"  recording results.csv alone             {us['recording']:7.1f}")
    rest = loop - exchange - us["master_no_network_no_recording"] - us["recording"]
    say(f"  the rest (as run - the parts above)     {rest:7.1f}  (the same work in a loop that also runs Zenoh "
        "and the log: caches)")
    say(f"  monolithic reference                    {us['reference']:7.1f}")
    say(f"  ratio: master loop as run / reference   {loop / us['reference']:7.2f}")
    say(f"  floor: FMI calls + recording = {floor:.1f} us, {floor / us['reference']:.2f}x the reference "
        "(a free master and a free network could not go below it)")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--scenario", type=Path, default=ROOT / "scenarios" / "paper-fig5.toml")
    ap.add_argument("--build-dir", type=Path, default=ROOT / "build")
    args = ap.parse_args()
    _measure_once(args.scenario, args.build_dir.resolve())   # warm: compiled code and FMUs loaded
    report(measure(args.scenario, args.build_dir.resolve()))


if __name__ == "__main__":
    try:
        main()
    finally:
        sys.stdout.flush()
        hard_exit(0)
