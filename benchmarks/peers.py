"""Per-step cost of the paper fleet's direct-connection system in three masters, same run.

The same six FMUs (3 CpfAuv, 3 CpfCoordination), the same direct connections (links always
up, cosim.peers.direct) and the same Jacobi order in: our master (cosim.engine.master, no
network, rows kept in memory), libcosim (libcosimpy, its time-series observer recording) and
Ecos (ecospy, the recorded values read with get_real after every step).  Each master runs in a
process of its own, rounds interleaved; the figure is microseconds per step over steps
2..N (step 1 also initialises in libcosim), median of the rounds, and the ratio to ours
(machines of this kind differ several-fold between sessions: only the ratios travel).  The
three must end on the same gammas (checked, to 1e-9).

    .venv/bin/python benchmarks/peers.py [--stop-time 300] [--rounds 3] [--build-dir DIR]
"""
from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

SCENARIO = ROOT / "scenarios" / "paper-fig5.toml"
MASTERS = ("ours", "libcosim", "ecos")
RECORD = [(v, var) for v in ("auv1", "auv2", "auv3") for var in ("gamma", "gamma_dot", "e_norm")] + \
         [(f"{v}_coord", "v_r") for v in ("auv1", "auv2", "auv3")]


class _Rows:
    def __init__(self) -> None:
        self.rows: list = []

    def append(self, row) -> None:
        self.rows.append(row)


def _ours(direct, n_steps: int, build_dir: Path) -> tuple[float, dict]:
    from cosim.engine.master import Master, MasterOptions
    from cosim.peers.direct import as_system
    from dataclasses import replace
    system = replace(as_system(direct), record=tuple(RECORD))
    rows = _Rows()
    master = Master(system, MasterOptions(step=direct.step, stop_time=n_steps * direct.step,
                                          extract_dir=build_dir / "extracted", progress=False, coupling="jacobi"),
                    None, rows)
    master.setup()
    master.step_once(0)
    started = time.perf_counter()
    for k in range(1, n_steps + 1):
        master.step_once(k)
    elapsed = time.perf_counter() - started
    master.close()
    last = rows.rows[-1]
    return elapsed, {f"{i}.{v}": last[1 + j] for j, (i, v) in enumerate(RECORD)}


def worker(master: str, stop_time: float, build_dir: Path) -> None:
    from cosim.exit import before_loading_fmus, hard_exit
    before_loading_fmus()
    from cosim.peers.direct import scenario_direct_system
    direct, _ = scenario_direct_system(SCENARIO, build_dir, (f"run.stop_time={stop_time!r}",))
    n_steps = round(direct.stop_time / direct.step)
    if master == "ours":
        elapsed, final = _ours(direct, n_steps, build_dir)
    else:
        from cosim.peers import ecos, libcosim
        timing: dict = {}
        series = {"libcosim": libcosim.run, "ecos": ecos.run}[master](direct, RECORD, direct.step, n_steps, timing)
        elapsed, final = timing["steps_s"], {name: values[-1] for name, values in series.items()}
    print(json.dumps({"us_per_step": 1e6 * elapsed / (n_steps - 1), "final": final}), flush=True)
    hard_exit(0)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--stop-time", type=float, default=300.0)
    p.add_argument("--rounds", type=int, default=3)
    p.add_argument("--build-dir", type=Path, default=ROOT / "build" / "bench")
    p.add_argument("--worker", choices=MASTERS)
    args = p.parse_args()
    if args.worker:
        worker(args.worker, args.stop_time, args.build_dir)
    from fmus.build import build_all, precompile
    build_all(args.build_dir)
    precompile()
    figures: dict[str, list[float]] = {m: [] for m in MASTERS}
    finals = {}
    for r in range(args.rounds):
        for master in MASTERS:
            out = subprocess.run([sys.executable, __file__, "--worker", master, "--stop-time", str(args.stop_time),
                                  "--build-dir", str(args.build_dir)], capture_output=True, text=True, check=True)
            got = json.loads(out.stdout.strip().splitlines()[-1])
            figures[master].append(got["us_per_step"])
            finals[master] = got["final"]
    for master in MASTERS[1:]:
        for name, value in finals["ours"].items():
            if name.endswith(".gamma") and abs(finals[master][name] - value) > 1e-9:
                raise SystemExit(f"{master} ends on {name} = {finals[master][name]!r}, ours on {value!r}")
    ours = statistics.median(figures["ours"])
    print(f"paper fleet, direct connections, Jacobi order, {args.stop_time:g} s at h = 0.1 s, "
          f"{args.rounds} rounds (median; rounds: us per step)")
    for master in MASTERS:
        median = statistics.median(figures[master])
        rounds = ", ".join(f"{x:.1f}" for x in figures[master])
        print(f"  {master:9s} {median:8.1f} us/step  ({median / ours:.2f}x ours)   [{rounds}]")
    print("  final gammas equal to 1e-9 in all three")


if __name__ == "__main__":
    main()
