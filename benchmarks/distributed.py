"""Benchmark: the paper scenario in one process against master + emulator + 3 node processes.

Prints the wall time of both (best of --repeat), the ratio (target: distributed < 3x the
in-process run) and the per-step overhead of distributed stepping, with the master commanding
--window steps ahead (default 32) and, as a baseline in the same run, waiting for every step.
Then the same two kinds over --long-stop-time (3600 s): the difference of the two lengths is
what a step costs once the run is going (target: distributed <= 1.25x in-process), the rest is
start-up (three Python processes importing, loading and setting up their FMUs on two cores).
FMUs are built and the numba cache warmed first, so no run pays for compilation.

A second part runs a --fleet (30) vehicle ring (benchmarks/fleet.py, 100 s) in one process and
on --fleet-nodes (2) nodes: a large fleet spreads over the cores, with the same numbers.

    .venv/bin/python benchmarks/distributed.py [--repeat 2] [--stop-time 1200] [--fleet 30]
                                               [--build-dir DIR]
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def run(build_dir: Path, out: Path, stop_time: float, *extra: str,
        scenario: str = "scenarios/paper-fig5.toml") -> tuple[float, dict]:
    cmd = [sys.executable, "-m", "cosim.cli", "--build-dir", str(build_dir), "run", scenario,
           "--out", str(out), "--no-progress", "--no-plots", "--set", f"run.stop_time={stop_time}", *extra]
    started = time.perf_counter()
    proc = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True)
    wall = time.perf_counter() - started
    if proc.returncode != 0:
        raise SystemExit(f"run failed: {proc.stderr}")
    return wall, json.loads((out / "summary.json").read_text())


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--repeat", type=int, default=2)
    p.add_argument("--stop-time", type=float, default=1200.0)
    p.add_argument("--window", type=int, default=32, help="cpf run --window of the distributed run")
    p.add_argument("--fleet", type=int, default=30, help="vehicles of the large-fleet part (0: skip it)")
    p.add_argument("--fleet-stop-time", type=float, default=100.0)
    p.add_argument("--fleet-nodes", type=int, default=2)
    p.add_argument("--long-stop-time", type=float, default=3600.0,
                   help="a longer run of each kind: the difference of the two is the per-step cost, start-up "
                        "(node processes, FMUs) left out (0: skip)")
    p.add_argument("--build-dir", type=Path, default=Path(os.environ.get("CPF_BUILD_DIR", ROOT / "build")))
    args = p.parse_args()
    with tempfile.TemporaryDirectory(prefix="cpf_bench_") as tmp:
        tmp = Path(tmp)
        run(args.build_dir, tmp / "warm", 10.0)  # build + numba cache
        local, dist, strict = [], [], []
        for i in range(args.repeat):   # interleaved, so a slow spell of the machine hits all three
            w, s_local = run(args.build_dir, tmp / f"local{i}", args.stop_time)
            local.append((w, s_local["wall_time"]))
            w, s_dist = run(args.build_dir, tmp / f"dist{i}", args.stop_time, "--distributed", "--spawn-local", "3",
                            "--window", str(args.window))
            dist.append((w, s_dist["wall_time"]))
            w, s_strict = run(args.build_dir, tmp / f"strict{i}", args.stop_time, "--distributed", "--spawn-local",
                              "3", "--window", "1")
            strict.append((w, s_strict["wall_time"]))
            same = all((tmp / f"local{i}" / "results.csv").read_bytes() == (tmp / f"{d}{i}" / "results.csv").read_bytes()
                       for d in ("dist", "strict"))
            print(f"repeat {i + 1}: in-process {local[-1][1]:.2f} s, distributed {dist[-1][1]:.2f} s, "
                  f"window 1 {strict[-1][1]:.2f} s (process walls {local[-1][0]:.2f} / {dist[-1][0]:.2f} / "
                  f"{strict[-1][0]:.2f} s); results identical: {same}")
        steps = s_local["steps"]
        best_local, best_dist = min(x[1] for x in local), min(x[1] for x in dist)
        best_strict = min(x[1] for x in strict)
        print(f"\npaper scenario, {args.stop_time:g} s simulated, {steps} steps, 3 vehicles, {os.cpu_count()} cores")
        print(f"  in-process (1 process)                  {best_local:7.2f} s  {best_local / steps * 1e6:7.0f} us/step")
        print(f"  distributed (master+emulator, 3 nodes)  {best_dist:7.2f} s  {best_dist / steps * 1e6:7.0f} us/step")
        print(f"  per-step overhead of distributed stepping {(best_dist - best_local) / steps * 1e6:7.0f} us/step")
        ratio = best_dist / best_local
        print(f"  ratio distributed / in-process          {ratio:7.2f}   target < 3: {'PASS' if ratio < 3 else 'FAIL'}")
        print(f"  same, --window 1 (wait for every step)  {best_strict:7.2f} s  ratio {best_strict / best_local:.2f}")
        print("  (wall times are the runs' own, from FMU set-up to the last step; node start-up included)")
        if args.long_stop_time > args.stop_time:
            per_step(args, tmp, best_local, best_dist, steps)
        if args.fleet:
            fleet(args, tmp)


def per_step(args, tmp: Path, short_local: float, short_dist: float, short_steps: int) -> None:
    """What a step costs once running: (long run - short run) / (steps between), each kind's best."""
    local, dist = [], []
    for i in range(args.repeat):
        w, s_local = run(args.build_dir, tmp / f"long-local{i}", args.long_stop_time)
        local.append(s_local["wall_time"])
        w, s_dist = run(args.build_dir, tmp / f"long-dist{i}", args.long_stop_time, "--distributed", "--spawn-local",
                        "3", "--window", str(args.window))
        dist.append(s_dist["wall_time"])
    steps = s_local["steps"] - short_steps
    step_local = (min(local) - short_local) / steps
    step_dist = (min(dist) - short_dist) / steps
    print(f"\nper step once running ({args.long_stop_time:g} s run minus the {args.stop_time:g} s one, best of "
          f"{args.repeat} each: start-up and the end left out)")
    print(f"  in-process                               {step_local * 1e6:7.0f} us/step")
    print(f"  distributed (3 nodes)                    {step_dist * 1e6:7.0f} us/step")
    print(f"  ratio distributed / in-process          {step_dist / step_local:7.2f}   target <= 1.25: "
          f"{'PASS' if step_dist / step_local <= 1.25 else 'FAIL'}")
    print(f"  start-up and end: in-process {short_local - step_local * short_steps:.2f} s, distributed "
          f"{short_dist - step_dist * short_steps:.2f} s (3 node processes start, load and set up their FMUs)")


def fleet(args, tmp: Path) -> None:
    """More cores for a large fleet: the ring of benchmarks/fleet.py in one process and on 2 nodes."""
    sys.path.insert(0, str(ROOT / "benchmarks"))
    from fleet import fleet_toml
    scenario = tmp / f"fleet-{args.fleet}.toml"
    scenario.write_text(fleet_toml(args.fleet, args.fleet_stop_time, empty=False))
    kw = {"scenario": str(scenario)}
    run(args.build_dir, tmp / "fleet-warm", 1.0, **kw)
    local, dist = [], []
    for i in range(args.repeat):
        local.append(run(args.build_dir, tmp / f"fl{i}", args.fleet_stop_time, **kw)[1]["wall_time"])
        dist.append(run(args.build_dir, tmp / f"fd{i}", args.fleet_stop_time, "--distributed", "--spawn-local",
                        str(args.fleet_nodes), **kw)[1]["wall_time"])
        same = (tmp / f"fl{i}" / "results.csv").read_bytes() == (tmp / f"fd{i}" / "results.csv").read_bytes()
        print(f"fleet repeat {i + 1}: in-process {local[-1]:.2f} s, {args.fleet_nodes} nodes {dist[-1]:.2f} s; "
              f"results identical: {same}")
    print(f"\n{args.fleet}-vehicle ring, {args.fleet_stop_time:g} s simulated, {os.cpu_count()} cores")
    print(f"  in-process (1 process)                  {min(local):7.2f} s")
    print(f"  distributed over {args.fleet_nodes} nodes                {min(dist):7.2f} s   "
          f"speed-up {min(local) / min(dist):.2f}x")


if __name__ == "__main__":
    main()
