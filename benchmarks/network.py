"""Benchmark of the network emulator: its own cost, and its share of a 30-vehicle co-simulation.

Not a test: it prints figures (and writes them as JSON with --json PATH).

1. Emulator cost. --nodes (100) nodes on a seeded random connected graph (a ring plus random
   chords up to an average degree of --degree (4), at most --max-neighbours (16) per node),
   Bernoulli loss p = --loss (0.2), a constant delay of --delay (1 s), h = 0.1 s, every node
   sending every step. network.inprocess.InProcessNetwork (--sessions shared: one station on the
   emulator's session, the default of cpf run; per-port: a session each, all in this process)
   logs every message into a NetworkLog (network.csv in a temp dir). After --warmup-steps,
   --steps calls of exchange(step, values) are timed: us per step and per message (one message =
   one directed link decided for one send step), wall and CPU of all threads (Zenoh's I/O
   threads run beside the caller). Then, without Zenoh: the pure decision (plan.decide per
   message, and the decider closures the emulator calls), the NetworkLog write per record, and
   a second pass split into exchange's three phases (stations send / emulator pump / stations
   receive), so the Zenoh share is visible.

2. The network's share of a --vehicles (30) vehicle co-simulation: a scenario generated in a
   temp dir like scenarios/fleet-ring-8.toml (stacked helices 3 m apart, ring topology, law 6.9,
   k = 0.1, v_L = 0.5, delay 2 s, each link down half of every 20 s with staggered phases), run
   with cosim.run.run_scenario(progress=False, plots=False) for --stop-time (100 s) simulated.
   InProcessNetwork.exchange / drain / __init__ / close are wrapped with timers (a monkeypatch of
   the class in this process, for the benchmark only). Direct estimate: time inside
   exchange + drain over the whole run_scenario wall time (target < 20 %). Second estimate: the
   same scenario with an empty topology (no links: no link messages; law 6.9 then runs every
   vehicle isolated at v_L*), (with - without) / without. Note that "empty topology" still runs
   the exchange: the ports publish gamma, the emulator drains it, and with no link the minimum
   delay is 0 steps, so every step waits for a loopback round trip. A third run therefore stubs
   exchange out (returns no deliveries; drain does nothing): the co-simulation with no network
   work at all (the network's sessions are still opened and closed, timed separately): the
   baseline of the target, (with - stubbed) / stubbed < 20 %. A fourth run gives every port a
   Zenoh session of its own (cpf run --network-sessions per-port), against the same baseline.
   One warm-up run (1 s simulated) first, so FMU loading / numba cache loading is not timed;
   the four runs are interleaved --repeat (3) times and the best wall times compared.

3. The emulator with an acoustic channel (TDMA, ALOHA, the physical model) against the schedule
   models in the same run: benchmarks/channel_cost.py (--channel-nodes, --skip-channel).

Run:  .venv/bin/python benchmarks/network.py [--repeat 3] [--steps 1000] [--stop-time 100]
                                              [--build-dir DIR] [--json PATH]
"""
from __future__ import annotations

import argparse
import functools
import gc
import json
import math
import os
import random
import resource
import statistics
import sys
import tempfile
import time
from collections import deque
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from cosim.exit import before_loading_fmus, hard_exit  # noqa: E402

before_loading_fmus()   # the host imports numba before an FMU does (cosim/exit.py)

import zenoh  # noqa: E402

from cosim.grid import StepGrid  # noqa: E402
from cosim.engine.recorder import NetworkLog  # noqa: E402
from fleet import fleet_toml  # noqa: E402  (benchmarks/fleet.py)
from cosim.run import RunOptions, run_scenario  # noqa: E402
from network.inprocess import InProcessNetwork  # noqa: E402
from network.wire import MessageRecord  # noqa: E402
from cosim.config import plan_from_config  # noqa: E402

TARGET_SHARE = 0.20     # network time / whole co-simulation wall time
STEP = 0.1              # s, communication step of both parts


def log(msg: str = "") -> None:
    print(msg, flush=True)


def threads_now() -> int:
    try:
        return len(os.listdir("/proc/self/task"))
    except OSError:
        return -1


def rss_mb() -> float:
    try:
        with open("/proc/self/status", encoding="ascii") as f:
            for line in f:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def pct(values: list[float], q: float) -> float:
    s = sorted(values)
    return s[min(len(s) - 1, max(0, int(round(q * (len(s) - 1)))))]


# ============================================================================ 1. emulator cost

def random_graph(n: int, degree: float, max_nbrs: int, seed: int) -> tuple[list[str], list[list[str]]]:
    """A ring over n nodes plus random chords until the average degree is `degree`."""
    names = [f"n{i:03d}" for i in range(n)]
    rng = random.Random(seed)
    edges = {frozenset((names[i], names[(i + 1) % n])) for i in range(n)}
    deg = {x: 2 for x in names}
    want = int(round(n * degree / 2))
    attempts = 0
    while len(edges) < want:
        attempts += 1
        if attempts > 100 * want:
            raise RuntimeError(f"cannot place {want} edges with at most {max_nbrs} neighbours per node")
        a, b = rng.sample(names, 2)
        e = frozenset((a, b))
        if e in edges or deg[a] >= max_nbrs or deg[b] >= max_nbrs:
            continue
        edges.add(e)
        deg[a] += 1
        deg[b] += 1
    topo = sorted(sorted(e) for e in edges)
    # connected by construction (the ring); checked anyway
    adj: dict[str, set[str]] = {x: set() for x in names}
    for a, b in topo:
        adj[a].add(b)
        adj[b].add(a)
    seen, todo = {names[0]}, deque([names[0]])
    while todo:
        for y in adj[todo.popleft()] - seen:
            seen.add(y)
            todo.append(y)
    if len(seen) != n:
        raise AssertionError("graph not connected")
    return names, topo


def emulator_cost(args, tmp: Path) -> dict:
    names, topo = random_graph(args.nodes, args.degree, args.max_neighbours, args.seed)
    cfg = {"topology": topo, "delay": args.delay, "loss": {"model": "bernoulli", "p": args.loss},
           "seed": args.seed}
    plan = plan_from_config(cfg, names, STEP)
    links = list(plan.links)
    n_links = len(links)
    degs = [len(plan.in_sources(x)) for x in names]
    fig: dict = {"nodes": len(names), "undirected_edges": len(topo), "directed_links": n_links,
                 "degree": {"min": min(degs), "mean": statistics.mean(degs), "max": max(degs)},
                 "loss_p": args.loss, "delay_s": args.delay, "delay_steps": plan.min_delay_steps,
                 "step_s": STEP, "seed": args.seed, "warmup_steps": args.warmup_steps, "steps": args.steps}
    log(f"graph: {len(names)} nodes, {len(topo)} edges (ring + {len(topo) - len(names)} chords), "
        f"{n_links} directed links, degree min/mean/max {min(degs)}/{statistics.mean(degs):.1f}/{max(degs)}; "
        f"Bernoulli p = {args.loss}, delay {args.delay} s = {plan.min_delay_steps} steps, h = {STEP} s")

    netlog = NetworkLog(tmp / "network.csv", STEP)
    threads0, rss0 = threads_now(), rss_mb()
    layout = args.sessions
    t0 = time.perf_counter()
    net = InProcessNetwork("bench-net", plan, netlog, sessions=layout)
    setup = time.perf_counter() - t0
    sessions = len(names) + 1 if layout == "per-port" else 1
    fig["layout"] = {"kind": layout, "sessions": sessions, "setup_s": setup,
                     "threads_before": threads0, "threads_after": threads_now(),
                     "rss_mb_before": rss0, "rss_mb_after": rss_mb()}
    log(f"layout: InProcessNetwork(sessions={layout!r}), "
        f"{sessions} Zenoh sessions in this process; setup + handshake {setup:.2f} s, "
        f"OS threads {threads0} -> {fig['layout']['threads_after']}, RSS {rss0:.0f} -> "
        f"{fig['layout']['rss_mb_after']:.0f} MB")

    def values_at(k: int) -> dict[str, float]:
        return {x: k * 1e-3 + i for i, x in enumerate(names)}

    vals = [values_at(k) for k in range(args.warmup_steps + 2 * args.steps)]
    k = 0
    try:
        for _ in range(args.warmup_steps):
            net.exchange(k, vals[k])
            k += 1
        # --- timed: exchange as the master calls it
        first = k
        per_step = []
        gc.collect()
        gc.disable()
        c0, w0 = time.process_time(), time.perf_counter()
        for _ in range(args.steps):
            s0 = time.perf_counter()
            net.exchange(k, vals[k])
            per_step.append(time.perf_counter() - s0)
            k += 1
        wall, cpu = time.perf_counter() - w0, time.process_time() - c0
        gc.enable()
        timed_steps = range(first, k)
        # --- breakdown pass: exchange's three phases, timed separately
        t_send = t_pump = t_recv = 0.0
        got = 0
        gc.collect()
        gc.disable()
        for _ in range(args.steps):
            v = vals[k]
            a = time.perf_counter()
            for station in net.stations.values():   # one batch per station (network/station.py)
                station.send(k, v)
            b = time.perf_counter()
            net.emulator.pump(until_step=k, timeout=net.timeout)
            c = time.perf_counter()
            out = {}
            for station in net.stations.values():
                out.update(station.receive(k, net.timeout))
            d = time.perf_counter()
            got += sum(len(x) for x in out.values())
            t_send += b - a
            t_pump += c - b
            t_recv += d - c
            k += 1
        gc.enable()
        net.drain(k - 1)
    finally:
        net.close()
        netlog.close()
    expected = k * n_links
    fig["log"] = {"records": netlog.sent, "expected": expected, "delivered": netlog.delivered,
                  "dropped": netlog.dropped, "delivered_fraction": netlog.delivered / max(1, netlog.sent),
                  "csv_bytes": (tmp / "network.csv").stat().st_size}
    if netlog.sent != expected:
        log(f"WARNING: network.csv has {netlog.sent} records, expected {expected}")

    us = 1e6
    fig["exchange"] = {
        "us_per_step": wall / args.steps * us,
        "us_per_step_median": statistics.median(per_step) * us,
        "us_per_step_p90": pct(per_step, 0.9) * us,
        "us_per_message": wall / args.steps / n_links * us,
        "cpu_us_per_step_all_threads": cpu / args.steps * us,
        "cpu_us_per_message_all_threads": cpu / args.steps / n_links * us,
        "messages_per_step": n_links,
    }
    n = args.steps
    fig["phases_us_per_step"] = {"ports_send": t_send / n * us, "emulator_pump": t_pump / n * us,
                                 "ports_receive": t_recv / n * us,
                                 "total": (t_send + t_pump + t_recv) / n * us,
                                 "deliveries_reported_per_step": got / n}

    # --- pure decision, no Zenoh: the same (link, step) pairs as the timed exchange
    def best_of(fn, r=3):
        ts = []
        for _ in range(r):
            gc.collect()
            gc.disable()
            t = time.perf_counter()
            fn()
            ts.append(time.perf_counter() - t)
            gc.enable()
        return min(ts)

    decide = plan.decide

    def run_decide():
        for s in timed_steps:
            for src, dst in links:
                decide(src, dst, s)

    deciders = [plan.decider(src, dst) for src, dst in links]

    def run_deciders():
        for s in timed_steps:
            for f in deciders:
                f(s)

    def run_empty():
        for s in timed_steps:
            for f in deciders:
                pass

    n_msg = len(timed_steps) * n_links
    t_decide = best_of(run_decide)
    t_deciders = best_of(run_deciders)
    t_empty = best_of(run_empty)
    # --- the NetworkLog write per record (a MessageRecord per message, as the emulator hands over)
    recs = []
    for s in list(timed_steps)[: max(1, min(len(timed_steps), 200_000 // n_links))]:
        for (src, dst), f in zip(links, deciders):
            t = f(s)
            recs.append(MessageRecord(s, src, dst, s * 1e-3, t is not None, t))
    log2 = NetworkLog(tmp / "network-logcost.csv", STEP)
    gc.collect()
    gc.disable()
    t = time.perf_counter()
    for r in recs:
        log2(r)
    t_log = time.perf_counter() - t
    gc.enable()
    log2.close()
    fig["pure"] = {
        "decide_us_per_message": t_decide / n_msg * us,            # plan.decide(src, dst, step)
        "decider_us_per_message": t_deciders / n_msg * us,        # the closure the emulator calls
        "loop_only_us_per_message": t_empty / n_msg * us,
        "networklog_us_per_record": t_log / len(recs) * us,
        "messages_decided": n_msg,
    }
    per_msg = fig["exchange"]["us_per_message"]
    rest = per_msg - fig["pure"]["decider_us_per_message"] - fig["pure"]["networklog_us_per_record"]
    fig["split_us_per_message"] = {"decision": fig["pure"]["decider_us_per_message"],
                                   "networklog": fig["pure"]["networklog_us_per_record"],
                                   "zenoh_and_rest": rest,
                                   "zenoh_and_rest_share": rest / per_msg}
    return fig


# ============================================================================ 2. co-simulation share

class NetTimer:
    """Wall time spent inside InProcessNetwork methods (class monkeypatch, this process only)."""

    METHODS = ("__init__", "exchange", "drain", "close")

    def __init__(self):
        self._orig = {m: InProcessNetwork.__dict__[m] for m in self.METHODS}
        self.stub = False
        self.reset()

    def reset(self):
        self.t = {m: 0.0 for m in self.METHODS}
        self.calls = {m: 0 for m in self.METHODS}

    def install(self):
        timer = self

        def stub_exchange(self, step, values):
            return {}

        def stub_drain(self, last_step, timeout=None):
            return None

        def wrap(name):
            orig = timer._orig[name]

            @functools.wraps(orig)
            def timed(*a, **kw):
                fn = orig
                if timer.stub and name == "exchange":
                    fn = stub_exchange
                elif timer.stub and name == "drain":
                    fn = stub_drain
                t0 = time.perf_counter()
                try:
                    return fn(*a, **kw)
                finally:
                    timer.t[name] += time.perf_counter() - t0
                    timer.calls[name] += 1
            return timed

        for m in self.METHODS:
            setattr(InProcessNetwork, m, wrap(m))

    def uninstall(self):
        for m, fn in self._orig.items():
            setattr(InProcessNetwork, m, fn)


def cosim_run(path: Path, out: Path, build_dir: Path, timer: NetTimer, stub: bool,
              overrides: tuple[str, ...] = (), sessions: str = "shared") -> dict:
    timer.reset()
    timer.stub = stub
    gc.collect()
    c0, t0 = time.process_time(), time.perf_counter()
    outcome = run_scenario(path, RunOptions(out_dir=out, build_dir=build_dir, overrides=overrides,
                                            progress=False, plots=False, network_sessions=sessions))
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    timer.stub = False
    if outcome.error is not None:
        raise RuntimeError(f"co-simulation {path.name} failed: {outcome.error}") from outcome.error
    s = outcome.summary
    net = timer.t["exchange"] + timer.t["drain"]
    setup = timer.t["__init__"] + timer.t["close"]
    msgs = s.get("messages", {})
    gd = s.get("final_gamma_dot") or {}
    pf = s.get("max_pf_error_after_transient") or {}
    return {"wall_s": wall, "cpu_s_all_threads": cpu, "loop_wall_s": s["wall_time"], "steps": s["steps"],
            "status": s["status"], "exchange_s": timer.t["exchange"], "exchange_calls": timer.calls["exchange"],
            "drain_s": timer.t["drain"], "network_setup_close_s": setup,
            "network_s": net, "share_of_wall": net / wall, "share_of_loop": net / s["wall_time"],
            "share_incl_setup_of_wall": (net + setup) / wall,
            "us_per_exchange": timer.t["exchange"] / max(1, timer.calls["exchange"]) * 1e6,
            "link_messages": msgs.get("link_messages"), "delivered": msgs.get("delivered"),
            "published": msgs.get("published"),
            "v_L_star": s.get("v_L_star"),
            "final_gamma_dot_min_max": [min(gd.values()), max(gd.values())] if gd else None,
            "max_final_coordination_error": s.get("max_final_coordination_error"),
            "max_pf_error_after_transient": max(pf.values()) if pf else None}


def cosim_share(args, tmp: Path) -> dict:
    build_dir = args.build_dir.resolve()
    with_net = tmp / f"fleet-ring-{args.vehicles}.toml"
    no_net = tmp / f"fleet-ring-{args.vehicles}-nonet.toml"
    with_net.write_text(fleet_toml(args.vehicles, args.stop_time, empty=False), encoding="utf-8")
    no_net.write_text(fleet_toml(args.vehicles, args.stop_time, empty=True), encoding="utf-8")
    steps = StepGrid.from_stop_time(args.stop_time, STEP).n_steps
    fig: dict = {"vehicles": args.vehicles, "fmus": 2 * args.vehicles, "stop_time_s": args.stop_time,
                 "steps": steps, "repeat": args.repeat, "build_dir": str(build_dir),
                 "scenario_with_network": with_net.read_text(encoding="utf-8")}
    log(f"scenario: {args.vehicles} AUVs (+ {args.vehicles} coordination FMUs), ring of {args.vehicles} links "
        f"({2 * args.vehicles} directed), delay 2 s, each link down 10 s of every 20 s (staggered), law 6.9, "
        f"{args.stop_time:g} s = {steps} steps; build dir {build_dir}")
    timer = NetTimer()
    timer.install()
    try:
        t0 = time.perf_counter()
        cosim_run(with_net, tmp / "warm", build_dir, timer, False, ("run.stop_time=1.0",))
        fig["warmup_s"] = time.perf_counter() - t0
        log(f"warm-up: 1 s simulated in {fig['warmup_s']:.1f} s (builds if stale, loads FMUs / numba cache; not timed)")
        runs: dict[str, list[dict]] = {"network": [], "empty_topology": [], "network_per_port": [],
                                       "no_exchange": []}
        kinds = [("network", with_net, False, "shared"), ("empty_topology", no_net, False, "shared"),
                 ("network_per_port", with_net, False, "per-port"), ("no_exchange", with_net, True, "shared")]
        if args.no_stub:
            kinds = kinds[:3]
        for r in range(args.repeat):
            for kind, path, stub, sessions in kinds:
                res = cosim_run(path, tmp / f"{kind}-{r}", build_dir, timer, stub, sessions=sessions)
                runs[kind].append(res)
                log(f"  run {r + 1} {kind:15s} wall {res['wall_s']:6.2f} s (loop {res['loop_wall_s']:6.2f} s), "
                    f"in network {res['network_s']:5.2f} s = {100 * res['share_of_wall']:4.1f} % "
                    f"({res['us_per_exchange']:.0f} us/exchange), setup+close {res['network_setup_close_s']:.2f} s, "
                    f"{res['link_messages']} link messages")
    finally:
        timer.uninstall()
    fig["runs"] = {k: v for k, v in runs.items() if v}

    def best(kind):
        return min(runs[kind], key=lambda x: x["wall_s"])

    b_net, b_empty = best("network"), best("empty_topology")
    shares = [x["share_of_wall"] for x in runs["network"]]
    est = {"direct_share_of_wall": b_net["share_of_wall"],
           "direct_share_of_wall_median": statistics.median(shares),
           "direct_share_of_wall_range": [min(shares), max(shares)],
           "direct_share_of_loop": b_net["share_of_loop"],
           "direct_share_incl_setup_of_wall": b_net["share_incl_setup_of_wall"],
           "with_minus_empty_over_empty": (b_net["wall_s"] - b_empty["wall_s"]) / b_empty["wall_s"],
           "empty_topology_network_share": b_empty["share_of_wall"]}
    if runs["no_exchange"]:
        b_stub = best("no_exchange")
        est["with_minus_noexchange_over_noexchange"] = (b_net["wall_s"] - b_stub["wall_s"]) / b_stub["wall_s"]
        b_pp = best("network_per_port")
        est["per_port_minus_noexchange_over_noexchange"] = (b_pp["wall_s"] - b_stub["wall_s"]) / b_stub["wall_s"]
        est["target_met_against_stub"] = est["with_minus_noexchange_over_noexchange"] < TARGET_SHARE
    est["target"] = TARGET_SHARE
    est["target_met_direct"] = b_net["share_of_wall"] < TARGET_SHARE
    fig["estimates"] = est
    fig["per_message_us_in_cosim"] = b_net["exchange_s"] / max(1, b_net["exchange_calls"]) / (2 * args.vehicles) * 1e6
    return fig


# ============================================================================ main

def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--nodes", type=int, default=100)
    ap.add_argument("--degree", type=float, default=4.0, help="average degree of the random graph")
    ap.add_argument("--max-neighbours", type=int, default=16)
    ap.add_argument("--loss", type=float, default=0.2, help="Bernoulli loss probability")
    ap.add_argument("--delay", type=float, default=1.0, help="s, constant delay of every link")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--warmup-steps", type=int, default=100)
    ap.add_argument("--steps", type=int, default=1000, help="timed exchange steps of part 1")
    ap.add_argument("--sessions", choices=("shared", "per-port"), default="shared",
                    help="part 1 layout: ports on the emulator's session (default) or one session each")
    ap.add_argument("--vehicles", type=int, default=30)
    ap.add_argument("--stop-time", type=float, default=100.0, help="s simulated in part 2")
    ap.add_argument("--repeat", type=int, default=3, help="interleaved repetitions of part 2's runs")
    ap.add_argument("--no-stub", action="store_true", help="skip part 2's stubbed-exchange run")
    ap.add_argument("--skip-emulator", action="store_true")
    ap.add_argument("--skip-cosim", action="store_true")
    ap.add_argument("--skip-channel", action="store_true")
    ap.add_argument("--channel-nodes", type=int, default=8, help="vehicles of part 3 (every directed link)")
    ap.add_argument("--build-dir", type=Path, default=Path(os.environ.get("CPF_BUILD_DIR", str(ROOT / "build"))))
    ap.add_argument("--json", type=Path, default=None, help="write the figures as JSON here")
    args = ap.parse_args()

    figures: dict = {"cpu_count": os.cpu_count(), "loadavg_start": os.getloadavg(),
                     "zenoh": getattr(zenoh, "__version__", None)}
    try:
        from fmus.physics._jit import BACKEND, JIT_ENABLED
        figures["jit"], figures["kernels"] = JIT_ENABLED, BACKEND
    except Exception:
        figures["jit"] = None
    started = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="cpf-bench-net-") as tmpdir:
        tmp = Path(tmpdir)
        if not args.skip_emulator:
            log("== 1. emulator cost")
            (tmp / "emu").mkdir()
            figures["emulator"] = emulator_cost(args, tmp / "emu")
        if not args.skip_channel:
            from channel_cost import channel_cost  # benchmarks/channel_cost.py
            log("== 3. emulator cost with an acoustic channel, against the schedule models")
            figures["channel"] = channel_cost(args.channel_nodes, args.warmup_steps, args.steps, args.repeat, log)
        if not args.skip_cosim:
            log("== 2. network share of a co-simulation")
            (tmp / "cosim").mkdir()
            figures["cosim"] = cosim_share(args, tmp / "cosim")
    figures["total_runtime_s"] = time.perf_counter() - started
    figures["loadavg_end"] = os.getloadavg()

    # --- table
    log("")
    log(f"== figures ({os.cpu_count()} cores, load average {figures['loadavg_start'][0]:.2f} at start, "
        f"{figures['loadavg_end'][0]:.2f} at end; total {figures['total_runtime_s']:.0f} s)")
    rows: list[tuple[str, str]] = []
    if "emulator" in figures:
        e = figures["emulator"]
        x, p, sp, ph = e["exchange"], e["pure"], e["split_us_per_message"], e["phases_us_per_step"]
        lay = e["layout"]
        rows += [
            (f"1. {e['nodes']} nodes, {e['directed_links']} directed links, p={e['loss_p']}, "
             f"delay {e['delay_s']:g} s, {lay['sessions']} Zenoh session{'s' if lay['sessions'] > 1 else ''} ({lay['kind']})", ""),
            ("   setup + handshake", f"{lay['setup_s']:.2f} s, {lay['threads_after']} OS threads, "
                                     f"RSS +{lay['rss_mb_after'] - lay['rss_mb_before']:.0f} MB"),
            ("   exchange per step (mean / median / p90)",
             f"{x['us_per_step']:.0f} / {x['us_per_step_median']:.0f} / {x['us_per_step_p90']:.0f} us"),
            ("   exchange per message", f"{x['us_per_message']:.2f} us wall, "
                                        f"{x['cpu_us_per_message_all_threads']:.2f} us CPU (all threads)"),
            ("   phases per step: send / pump / receive",
             f"{ph['ports_send']:.0f} / {ph['emulator_pump']:.0f} / {ph['ports_receive']:.0f} us"),
            ("   pure decision per message: plan.decide / decider",
             f"{p['decide_us_per_message']:.3f} / {p['decider_us_per_message']:.3f} us"),
            ("   NetworkLog write per record", f"{p['networklog_us_per_record']:.3f} us"),
            ("   per message: decision / log / Zenoh + rest",
             f"{sp['decision']:.2f} / {sp['networklog']:.2f} / {sp['zenoh_and_rest']:.2f} us "
             f"(Zenoh + rest {100 * sp['zenoh_and_rest_share']:.0f} %)"),
            ("   network.csv", f"{e['log']['records']} records (expected {e['log']['expected']}), "
                              f"{100 * e['log']['delivered_fraction']:.1f} % delivered"),
        ]
    if "cosim" in figures:
        c = figures["cosim"]
        est = c["estimates"]

        def best(kind):
            return min(c["runs"][kind], key=lambda x: x["wall_s"])
        rows += [(f"2. {c['vehicles']} vehicles ({c['fmus']} FMUs), {c['stop_time_s']:g} s = {c['steps']} steps, "
                  f"best of {c['repeat']}", "")]
        for kind, label in (("network", "with network"), ("empty_topology", "empty topology"),
                            ("network_per_port", "with network, a session per port"),
                            ("no_exchange", "exchange stubbed out")):
            if kind in c["runs"]:
                b = best(kind)
                rows.append((f"   {label}: wall (loop) / in network",
                             f"{b['wall_s']:.2f} s ({b['loop_wall_s']:.2f} s) / {b['network_s']:.2f} s "
                             f"({b['us_per_exchange']:.0f} us per exchange)"))
        rows += [
            ("   network time / whole run (direct, best-wall run)",
             f"{100 * est['direct_share_of_wall']:.1f} %  (target < {100 * TARGET_SHARE:.0f} %: "
             f"{'met' if est['target_met_direct'] else 'NOT met'}); of the loop "
             f"{100 * est['direct_share_of_loop']:.1f} %; with session setup {100 * est['direct_share_incl_setup_of_wall']:.1f} %"),
            ("   network time / whole run, every run (min / median / max)",
             f"{100 * est['direct_share_of_wall_range'][0]:.1f} / {100 * est['direct_share_of_wall_median']:.1f} / "
             f"{100 * est['direct_share_of_wall_range'][1]:.1f} %"),
            ("   per directed-link message in the co-sim", f"{c['per_message_us_in_cosim']:.1f} us"),
            ("   (with - empty topology) / empty topology", f"{100 * est['with_minus_empty_over_empty']:+.1f} %  "
             f"(its exchange still runs, with 0 min delay: {100 * est['empty_topology_network_share']:.1f} % of its wall)"),
        ]
        if "with_minus_noexchange_over_noexchange" in est:
            rows.append(("   (with - exchange stubbed) / exchange stubbed",
                         f"{100 * est['with_minus_noexchange_over_noexchange']:+.1f} %  (target < "
                         f"{100 * TARGET_SHARE:.0f} %: {'met' if est['target_met_against_stub'] else 'NOT met'})"))
            rows.append(("   same, a Zenoh session per port",
                         f"{100 * est['per_port_minus_noexchange_over_noexchange']:+.1f} %"))
    if "channel" in figures:
        ch = figures["channel"]
        rows.append((f"3. {ch['nodes']} vehicles, {ch['directed_links']} directed links, {ch['steps']} steps, "
                     f"best of {ch['repeat']}", ""))
        for kind, b in ch["best"].items():
            ratio = ch["ratio_per_step_to_schedule"].get(kind)
            rows.append((f"   {kind}: per step / per report / per record",
                         f"{b['us_per_step']:.1f} / {b['us_per_report']:.2f} / {b['us_per_record']:.2f} us"
                         + (f"  (x{ratio:.2f} of schedule per step)" if ratio else "")))
            rows.append((f"   {kind}: decisions alone, per step / per record",
                         f"{b['pure']['us_per_step']:.2f} / {b['pure']['us_per_record']:.3f} us"))
        rows.append(("   target: channel <= 2x schedule per step",
                     "met" if ch["target_met"] else "NOT met"))
    width = max(len(a) for a, b in rows if b)
    for a, b in rows:
        log(f"{a:<{width}}  {b}" if b else a)

    if args.json:
        def clean(o):
            if isinstance(o, dict):
                return {k: clean(v) for k, v in o.items()}
            if isinstance(o, (list, tuple)):
                return [clean(v) for v in o]
            if isinstance(o, float) and not math.isfinite(o):
                return None
            return o
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(clean(figures), indent=2) + "\n", encoding="utf-8")
        log(f"\nfigures written to {args.json}")


if __name__ == "__main__":
    code = 0
    try:
        main()
    except Exception:  # still end through hard_exit: FMUs ran here (cosim/exit.py)
        import traceback
        traceback.print_exc()
        code = 1
    hard_exit(code)
