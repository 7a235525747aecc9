"""How a step's cost grows with the fleet: per vehicle-step, 3 vehicles against 100 (a benchmark).

Each size is the ring fleet of benchmarks/fleet.py (stacked helices, ring topology, law 6.9,
delay 2 s, links down half of every 20 s), run in a child process of its own (its FMUs
instantiated there, numba / C kernels warm from a 10 s run first), in process with the default
shared Zenoh session. Timed: the master loop alone (`Master.step_once`, every step), and inside
it the network exchange; set-up (instantiating 2n FMUs) and the end (summary, plots off) are not
per-step costs and are left out. Then, in the same child, the monolithic reference of the same
fleet (cosim.reference: the same physics kernels and results.csv, no FMI, no network): how much
of the growth the physics has by itself. Sizes and repeats are interleaved, so a slow minute of a shared
machine hits every size alike; best of --repeat.

    .venv/bin/python benchmarks/scaling.py [--sizes 3 100] [--stop-time 60] [--repeat 2]
                                           [--build-dir DIR] [--json PATH]

Figure of merit: us per vehicle-step (loop time / (vehicles x steps)) of the largest fleet over
that of the smallest (target <= 1.1).
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

CHILD = r"""
import json, sys, time
from pathlib import Path
sys.path.insert(0, sys.argv[1])
from cosim.exit import before_loading_fmus, hard_exit
before_loading_fmus()
from cosim.run import RunOptions, run_scenario
import cosim.engine.master as master
from network.inprocess import InProcessNetwork

scenario, build, out = Path(sys.argv[2]), Path(sys.argv[3]), Path(sys.argv[4])
run_scenario(scenario, RunOptions(out_dir=out / "warm", build_dir=build, progress=False, plots=False,
                                  overrides=("run.stop_time=10",)))
clock = time.perf_counter
spent = {"loop": 0.0, "exchange": 0.0, "steps": 0}
step_once, exchange = master.Master.step_once, InProcessNetwork.exchange

def timed_step(self, k):
    t = clock(); step_once(self, k); spent["loop"] += clock() - t; spent["steps"] += 1

def timed_exchange(self, *args, **kwargs):
    t = clock(); got = exchange(self, *args, **kwargs); spent["exchange"] += clock() - t
    return got

master.Master.step_once, InProcessNetwork.exchange = timed_step, timed_exchange
outcome = run_scenario(scenario, RunOptions(out_dir=out / "run", build_dir=build, progress=False, plots=False))
assert outcome.error is None, outcome.error
from cosim.reference import run_reference
from cosim.run import load_run
scn = load_run(scenario, build)[2]
t = clock()
run_reference(scn, out / "reference.csv")
spent["reference"] = clock() - t
print(json.dumps(spent))
sys.stdout.flush()
hard_exit(0)
"""


def _run(n: int, stop_time: float, build_dir: Path, tmp: Path) -> dict:
    sys.path.insert(0, str(ROOT / "benchmarks"))
    from fleet import fleet_toml  # benchmarks/fleet.py
    scenario = tmp / f"ring-{n}.toml"
    scenario.write_text(fleet_toml(n, stop_time, empty=False), encoding="utf-8")
    out = Path(tempfile.mkdtemp(dir=tmp))
    proc = subprocess.run([sys.executable, "-c", CHILD, str(ROOT), str(scenario), str(build_dir), str(out)],
                          capture_output=True, text=True, timeout=3600)
    if proc.returncode != 0:
        raise SystemExit(f"ring-{n} failed:\n{proc.stderr[-3000:]}")
    return json.loads(proc.stdout.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[3, 100])
    ap.add_argument("--stop-time", type=float, default=60.0, help="s simulated per run")
    ap.add_argument("--repeat", type=int, default=2)
    ap.add_argument("--build-dir", type=Path, default=Path(os.environ.get("CPF_BUILD_DIR", str(ROOT / "build"))))
    ap.add_argument("--json", type=Path, default=None, help="write the figures as JSON here")
    args = ap.parse_args()
    best: dict[int, dict] = {}
    with tempfile.TemporaryDirectory() as tmp:
        for _ in range(args.repeat):
            for n in args.sizes:
                got = _run(n, args.stop_time, args.build_dir, Path(tmp))
                if n not in best or got["loop"] < best[n]["loop"]:
                    best[n] = got
    base = args.sizes[0]
    figures = {}
    print(f"ring fleets, {args.stop_time:g} s simulated, best of {args.repeat}, us per vehicle-step (this run):")
    print(f"{'vehicles':>9} {'steps':>6} {'loop':>8} {'exchange':>9} {'net share':>9} {'vs ' + str(base):>7} "
          f"{'reference':>9} {'vs ' + str(base):>7}")
    for n in args.sizes:
        b = best[n]
        per = b["loop"] / (n * b["steps"]) * 1e6
        ex = b["exchange"] / (n * b["steps"]) * 1e6
        ref = b["reference"] / (n * b["steps"]) * 1e6
        figures[n] = {"us_per_vehicle_step": per, "exchange_us_per_vehicle_step": ex, "steps": b["steps"],
                      "reference_us_per_vehicle_step": ref}
    for n in args.sizes:
        f = figures[n]
        ratio = f["us_per_vehicle_step"] / figures[base]["us_per_vehicle_step"]
        f["ratio"] = ratio
        f["reference_ratio"] = f["reference_us_per_vehicle_step"] / figures[base]["reference_us_per_vehicle_step"]
        print(f"{n:>9} {f['steps']:>6} {f['us_per_vehicle_step']:>8.1f} {f['exchange_us_per_vehicle_step']:>9.1f} "
              f"{f['exchange_us_per_vehicle_step'] / f['us_per_vehicle_step']:>9.1%} {ratio:>7.2f} "
              f"{f['reference_us_per_vehicle_step']:>9.1f} {f['reference_ratio']:>7.2f}")
    last = args.sizes[-1]
    print(f"{last} vs {base} vehicles per vehicle-step: {figures[last]['ratio']:.2f}x (target <= 1.1); the monolithic "
          f"reference alone {figures[last]['reference_ratio']:.2f}x; co-simulation over reference growth "
          f"{figures[last]['ratio'] / figures[last]['reference_ratio']:.2f}")
    if args.json:
        args.json.write_text(json.dumps(figures, indent=2) + "\n")


if __name__ == "__main__":
    main()
