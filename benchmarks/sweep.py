"""Benchmark: sweep throughput on a 2-worker Dask LocalCluster against the same cases one after
another in one process, and the cost per vehicle and step of ring fleets with their peak memory.

Part 1 runs --cases cases of the paper scenario (--stop-time s each, a delay axis) three ways:
one after another in this process, on a warm 2-worker LocalCluster, and on 2 warm plain processes
without Dask, in --rounds interleaved rounds (each round also times the machine's own ceiling, a
CPU-bound loop in 2 processes against one), so a slow spell of this noisy machine hits the sides of
a round alike; the figure is the median over rounds of cluster / one process (target >= 1.8 on 2
cores). Then `cpf sweep` end to end once (cluster start-up included).
Part 2 runs ring fleets of --fleets vehicles (benchmarks/fleet.py, --fleet-time s) with `cpf run`,
each in its own process, and prints wall time per vehicle and step and the process's peak RSS
(--before REV: the same fleets with the code at REV too, from a temporary git worktree, each size
right after this code's run), then where a --profile N vehicle run's stepping loop spends its time
(cProfile: physics, FMU slaves, FMI calls, network, recording, master loop).

    .venv/bin/python benchmarks/sweep.py [--cases 8] [--stop-time 300] [--rounds 3] [--fleets 3,10,30,100]
        [--fleet-time 50] [--skip 1|2] [--before REV] [--profile 100]
"""
from __future__ import annotations

import argparse
import contextlib
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path[0] = str(ROOT)   # not benchmarks/: its distributed.py would shadow dask's `distributed`

from benchmarks.fleet import fleet_toml  # noqa: E402
from cosim.exit import hard_exit  # noqa: E402


def _sweep_file(folder: Path, cases: int, stop_time: float) -> Path:
    delays = ", ".join(repr(0.5 * i) for i in range(cases))
    path = folder / "bench-sweep.toml"
    path.write_text(f'[sweep]\nscenario = "{ROOT / "scenarios" / "paper-fig5.toml"}"\n'
                    f'set = {{ "run.stop_time" = {stop_time!r}, "run.transient" = 50.0 }}\n'
                    f'[grid]\n"network.delay" = [{delays}]\n[record]\nevery = 10\n')
    return path


def _cpf(build_dir: Path, *args: str) -> subprocess.CompletedProcess:
    cmd = [sys.executable, "-m", "cosim.cli", "--build-dir", str(build_dir), *args]
    proc = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True)
    if proc.returncode != 0:
        raise SystemExit(f"{' '.join(args[:2])} failed:\n{proc.stderr}")
    return proc


def part1(build_dir: Path, cases: int, stop_time: float, workers: int, rounds: int = 3) -> None:
    from cosim.sweep.cases import expand
    from cosim.sweep.runner import _payload
    from cosim.sweep.spec import load_sweep
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        spec = _sweep_file(folder, cases, stop_time)
        _cpf(build_dir, "run", str(ROOT / "scenarios" / "paper-fig5.toml"), "--set", "run.stop_time=1.0",
             "--no-plots", "--no-progress", "--out", str(folder / "warm"))   # compiled once, cached
        sweep = load_sweep(spec)
        payloads = [_payload(sweep, case, str(build_dir)) for case in expand(sweep)]
        # Rounds of (one process, cluster, plain processes, the CPU control), so a slow spell of
        # this machine hits the sides of a round alike; each ratio is within its round. "One
        # process" is a worker process of its own too: this one hosts a Dask client whose thread
        # would share the case's interpreter.
        table = []
        with _WarmPool(payloads[0], 1) as single, _WarmCluster(payloads[0], workers) as cluster, \
                _WarmPool(payloads[0], workers) as pool:
            for _ in range(rounds):
                table.append({"one": single.run(payloads), "cluster": cluster.run(payloads),
                              "plain": pool.run(payloads), "ceiling": _cpu_ceiling(workers)})
        started = time.perf_counter()
        _cpf(build_dir, "sweep", str(spec), "--out", str(folder / "out"), "--workers", str(workers), "--no-progress")
        end_to_end = time.perf_counter() - started
    print(f"part 1: {cases} cases of the paper scenario, {stop_time:g} s each, {rounds} rounds")
    print(f"  {'round':>5} {'one process':>12} {f'{workers}-worker cluster':>17} {f'{workers} plain processes':>19} "
          f"{'cluster / one':>14} {'plain / one':>12} {'CPU control':>12}")
    for i, r in enumerate(table, 1):
        print(f"  {i:5d} {r['one']:10.2f} s {r['cluster']:15.2f} s {r['plain']:17.2f} s "
              f"{r['one'] / r['cluster']:13.2f}x {r['one'] / r['plain']:11.2f}x {r['ceiling']:11.2f}x")
    ratios = sorted(r["one"] / r["cluster"] for r in table)
    plain = sorted(r["one"] / r["plain"] for r in table)
    ceilings = sorted(r["ceiling"] for r in table)
    median = ratios[len(ratios) // 2]
    one = min(r["one"] for r in table)
    print(f"  throughput ratio, warm cluster / one process: median {median:.2f}x, best {ratios[-1]:.2f}x "
          f"(target >= 1.8 on 2 cores; {60 * cases / one:.1f} cases/min in one process at best); "
          f"2 plain processes: median {plain[len(plain) // 2]:.2f}x")
    print(f"  the machine's own ceiling: a CPU-bound Python loop in {workers} processes runs median "
          f"{ceilings[len(ceilings) // 2]:.2f}x the work of one in the same time")
    print(f"  cpf sweep end to end: {end_to_end:.2f} s ({one / end_to_end:.2f}x the fastest one-process run: "
          "cluster start-up, worker imports and first FMU loads included)")


class _WarmCluster:
    """A LocalCluster whose workers already ran one case each; `run` times a batch of cases."""

    def __init__(self, warm_payload, workers: int):
        self._warm, self._workers = warm_payload, workers

    def __enter__(self):
        from dask.distributed import Client, LocalCluster
        from cosim.sweep.worker import run_case
        self._cluster = LocalCluster(n_workers=self._workers, threads_per_worker=1, processes=True,
                                     host="127.0.0.1", dashboard_address=None)
        self._client = Client(self._cluster)
        for address in list(self._client.scheduler_info()["workers"]):
            self._client.submit(run_case, self._warm, workers=[address], pure=False).result()
        return self

    def run(self, payloads) -> float:
        from dask.distributed import wait
        from cosim.sweep.worker import run_case
        started = time.perf_counter()
        futures = self._client.map(run_case, payloads, pure=False)
        wait(futures)
        elapsed = time.perf_counter() - started
        assert all(f.result().status == "completed" for f in futures)
        return elapsed

    def __exit__(self, *exc) -> None:
        self._client.close()
        self._cluster.close()


class _WarmPool:
    """`workers` plain processes (no Dask) that each ran one case first; `run` times a batch."""

    def __init__(self, warm_payload, workers: int):
        self._warm, self._workers = warm_payload, workers

    def __enter__(self):
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor
        self._pool = ProcessPoolExecutor(self._workers, mp_context=multiprocessing.get_context("spawn"),
                                         initializer=_warm_worker, initargs=(self._warm,))
        seen: set[int] = set()
        while len(seen) < self._workers:   # a task ran on every process: each has run its warm-up case
            seen.update(self._pool.map(_pid, [0.05] * (2 * self._workers)))
        return self

    def run(self, payloads) -> float:
        from cosim.sweep.worker import run_case
        started = time.perf_counter()
        results = list(self._pool.map(run_case, payloads))
        elapsed = time.perf_counter() - started
        assert all(r.status == "completed" for r in results)
        return elapsed

    def __exit__(self, *exc) -> None:
        self._pool.shutdown()


def _spin(n: int) -> int:
    """CPU-bound pure Python (no memory traffic to speak of): the control for the machine's ceiling."""
    total = 0
    for i in range(n):
        total += (i * i) % 7
    return total


def _cpu_ceiling(workers: int, n: int = 4_000_000) -> float:
    """How many times one process's work `workers` processes do in the same time (best of 3): what any
    scheme of `workers` worker processes can reach on this machine (2 vCPUs may share a core).
    Both sides run in the pool's processes (this one hosts the benchmark's Dask client)."""
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor
    with ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn")) as pool:
        list(pool.map(_spin, [1000] * workers))   # the processes are up
        one, parallel = [], []
        for _ in range(3):
            started = time.perf_counter()
            pool.submit(_spin, n).result()
            one.append(time.perf_counter() - started)
            started = time.perf_counter()
            list(pool.map(_spin, [n] * workers))
            parallel.append(time.perf_counter() - started)
    return workers * min(one) / min(parallel)


def _pid(wait: float) -> int:
    time.sleep(wait)
    return os.getpid()


def _warm_worker(payload) -> None:
    from cosim.sweep.worker import _guard_process_exit, run_case
    _guard_process_exit()   # pythonfmu 0.7.0's exit (cosim/exit.py)
    run_case(payload)


def _fleet_child(mode: str, tree: Path, build_dir: Path, scenario: Path, out: Path) -> tuple[dict, int]:
    """A fleet run in its own process (benchmarks/fleet.py, run_scenario as `cpf run` calls it,
    the code of `tree`): ({setup_s, loop_s, wall_s, ...}, the process's peak RSS in bytes)."""
    cmd = [sys.executable, str(ROOT / "benchmarks" / "fleet.py"), mode, str(tree), str(scenario), str(build_dir),
           str(out)]
    with tempfile.TemporaryFile() as err:
        proc = subprocess.Popen(cmd, cwd=tree, stdout=subprocess.PIPE, stderr=err)
        stdout = proc.stdout.read()
        _, status, usage = os.wait4(proc.pid, 0)
        proc.returncode = os.waitstatus_to_exitcode(status)
        if proc.returncode != 0 or not stdout.strip():
            err.seek(0)
            raise SystemExit(f"fleet run {scenario.name} failed:\n{err.read().decode()}")
    return json.loads(stdout.decode().strip().splitlines()[-1]), usage.ru_maxrss * 1024   # Linux: kB


def part2(build_dir: Path, fleets: list[int], stop_time: float, step: float = 0.1, before: str | None = None,
          repeat: int = 3) -> None:
    """Each fleet size with this code (and, with `before`, the code at that git revision right
    after it, from a temporary worktree with its own build folder): both timed in this run.
    The per vehicle and step figure is the stepping loop's (the run wall of summary.json also
    holds the set-up: the Zenoh session, instantiating and initialising every FMU); each run
    `repeat` times, interleaved, and the fastest loop kept (the machine is shared and noisy)."""
    print(f"part 2: ring fleets, {stop_time:g} s at h = {step:g} s, each in its own process, best of {repeat}")
    print("  vehicles   code         set-up [s]  loop [s]  run wall [s]   loop us per vehicle and step   peak RSS [MiB]")
    steps = round(stop_time / step)
    with tempfile.TemporaryDirectory() as tmp, _worktree(before, Path(tmp)) as old_tree:
        trees = [("this", ROOT, build_dir)] + ([(before[:10], old_tree, Path(tmp) / "build-before")] if before else [])
        base: dict[str, float] = {}
        for n in fleets:
            scenario = Path(tmp) / f"ring-{n}.toml"
            scenario.write_text(fleet_toml(n, stop_time, empty=False, step=step))
            if n == fleets[0]:   # builds (the old tree's FMUs) and warms, outside the timings
                for label, tree, build in trees:
                    _fleet_child("time", tree, build, scenario, Path(tmp) / f"warm-{label}")
            best: dict[str, dict] = {}
            peak: dict[str, int] = {}
            for _ in range(repeat):
                for label, tree, build in trees:
                    r, rss = _fleet_child("time", tree, build, scenario, Path(tmp) / f"out-{label}-{n}")
                    if label not in best or r["loop_s"] < best[label]["loop_s"]:
                        best[label] = r
                    peak[label] = max(rss, peak.get(label, 0))
            for label, _, _ in trees:
                r, rss = best[label], peak[label]
                per = 1e6 * r["loop_s"] / (n * steps)
                base.setdefault(label, per)
                print(f"  {n:8d}   {label:<10}   {r['setup_s']:9.2f}  {r['loop_s']:8.2f}  {r['wall_s']:12.2f}   "
                      f"{per:10.1f} ({per / base[label]:4.2f}x of {fleets[0]})          {rss / 2**20:10.0f}", flush=True)


@contextlib.contextmanager
def _worktree(rev: str | None, folder: Path):
    if rev is None:
        yield None
        return
    tree = folder / "before"
    subprocess.run(["git", "worktree", "add", "--detach", str(tree), rev], cwd=ROOT, check=True, capture_output=True)
    try:
        yield tree
    finally:
        subprocess.run(["git", "worktree", "remove", "--force", str(tree)], cwd=ROOT, check=True)


def profile(build_dir: Path, n: int, stop_time: float, step: float = 0.1) -> None:
    """Where an n-vehicle ring fleet's stepping loop spends its time (cProfile, own time per
    category; the profiler slows Python calls, so the shares, not the seconds, are the figure)."""
    with tempfile.TemporaryDirectory() as tmp:
        scenario = Path(tmp) / f"ring-{n}.toml"
        scenario.write_text(fleet_toml(n, stop_time, empty=False, step=step))
        result, _ = _fleet_child("profile", ROOT, build_dir, scenario, Path(tmp) / "out")
        shares = result["shares"]
    total = sum(shares.values())
    per = 1e6 * total / (n * round(stop_time / step))
    print(f"profile: ring fleet of {n}, {stop_time:g} s, cProfile own time in the stepping loop "
          f"({total:.2f} s, {per:.0f} us per vehicle and step under the profiler)")
    for name, seconds in sorted(shares.items(), key=lambda kv: -kv[1]):
        print(f"  {name:<34} {100 * seconds / total:5.1f}%")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--cases", type=int, default=8)
    ap.add_argument("--stop-time", type=float, default=300.0)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--rounds", type=int, default=3, help="part 1: interleaved rounds of the three ways")
    ap.add_argument("--fleets", default="3,10,30,100")
    ap.add_argument("--fleet-time", type=float, default=50.0)
    ap.add_argument("--build-dir", type=Path, default=ROOT / "build" / "bench")
    ap.add_argument("--skip", choices=["1", "2"], help="skip a part")
    ap.add_argument("--before", metavar="REV", help="part 2: also run the fleets with the code at this git revision")
    ap.add_argument("--repeat", type=int, default=3, help="part 2: runs of each fleet, the fastest kept")
    ap.add_argument("--profile", type=int, default=100, metavar="N",
                    help="part 2: profile a ring fleet of N vehicles (0: none)")
    args = ap.parse_args()
    if args.skip != "1":
        part1(args.build_dir, args.cases, args.stop_time, args.workers, args.rounds)
    if args.skip != "2":
        part2(args.build_dir, [int(n) for n in args.fleets.split(",")], args.fleet_time, before=args.before,
              repeat=args.repeat)
        if args.profile:
            profile(args.build_dir, args.profile, args.fleet_time)
    hard_exit(0)   # FMUs were loaded in this process (cosim/exit.py)


if __name__ == "__main__":
    main()
