"""Part 3 of benchmarks/network.py: the emulator's cost with an acoustic channel against the
schedule models, in the same run (same fleet, same steps, same layout).

A fleet of --channel-nodes (8) vehicles on straight lines, every directed link in the plan,
h = 0.1 s, InProcessNetwork (ports on the emulator's session), every node reporting every step.
Variants: "schedule" (today's models: delay 1 s, Bernoulli loss 0.2, no positions), "tdma"
(round-robin TDMA, WHOI Micro-Modem PSK 5400 bit/s, range model), "aloha" (period 2 s, backoff
1 s, 400 bit/s, range model, collisions), "physical" (the TDMA frame with the physical model).
Each variant: --warmup-steps, then --steps exchanges timed, the variants interleaved --repeat
times, best wall time kept. Figures: us per exchange step, us per node report (one node's value
of one step into the emulator: what every variant handles every step), us per record (a record
per directed link and decided packet: far fewer with a channel, which transmits when the MAC
says), and the ratio of each channel variant to "schedule" per step (target <= 2). Then the
decisions alone, without Zenoh (plan.decide per link and step; the channel engine fed every
report): us per step and per record.
"""
from __future__ import annotations

import gc
import tempfile
import time
from pathlib import Path

from cosim.engine.recorder import NetworkLog
from network.acoustic import MODEMS, AcousticChannel, Aloha, Modem, PhysicalSuccess, RangeSuccess, Tdma
from network.inprocess import InProcessNetwork
from network.schedule import AlwaysUp, BernoulliLoss, Link, NetworkPlan, rng_key

STEP = 0.1
TARGET = 2.0


def plans(n: int) -> dict[str, NetworkPlan]:
    nodes = tuple(f"v{i}" for i in range(n))
    pairs = [(s, d) for s in nodes for d in nodes if s != d]
    schedule = {k: Link(k[0], k[1], AlwaysUp(), delay_steps=10, loss=BernoulliLoss(0.2, rng_key(1, *k)))
                for k in pairs}
    up = {k: Link(k[0], k[1], AlwaysUp()) for k in pairs}
    psk, slow = MODEMS["micromodem-psk5400"], Modem("bench-400", 400.0, 160)
    tdma = Tdma.round_robin(nodes, psk, 3000.0, guard=0.05)
    rng = RangeSuccess(2500.0, 3000.0, 3500.0, 0.9)
    channels = {
        "tdma": AcousticChannel(psk, rng, tdma, seed=1),
        "aloha": AcousticChannel(slow, rng, Aloha(2.0, 1.0), seed=1),
        "physical": AcousticChannel(psk, PhysicalSuccess(wind=5.0), tdma, seed=1),
    }
    out = {"schedule": NetworkPlan(schedule, nodes=nodes)}
    out.update({k: NetworkPlan(up, nodes=nodes, channel=ch.at_step(STEP)) for k, ch in channels.items()})
    return out


def position(i: int, k: int) -> tuple[float, float, float]:
    t = k * STEP
    return (150.0 * i + 0.8 * t, 90.0 * (i % 3) - 0.3 * t, 10.0 + i)


def one_run(kind: str, plan: NetworkPlan, warmup: int, steps: int, tmp: Path) -> dict:
    netlog = NetworkLog(tmp / f"{kind}.csv", STEP, channel=plan.channel is not None)
    names = plan.nodes
    vals = [{x: k * 1e-3 + i for i, x in enumerate(names)} for k in range(warmup + steps)]
    pos = ([{x: position(i, k) for i, x in enumerate(names)} for k in range(warmup + steps)]
           if plan.channel is not None else None)
    net = InProcessNetwork(f"bench-ch-{kind}", plan, netlog)
    try:
        for k in range(warmup):
            net.exchange(k, vals[k], pos[k] if pos else None)
        before = netlog.sent
        gc.collect()
        gc.disable()
        w0 = time.perf_counter()
        for k in range(warmup, warmup + steps):
            if pos is None:
                net.exchange(k, vals[k])
            else:
                net.exchange(k, vals[k], pos[k])
        wall = time.perf_counter() - w0
        gc.enable()
        records = netlog.sent - before
        net.drain(warmup + steps - 1)
    finally:
        net.close()
        netlog.close()
    return {"wall_s": wall, "us_per_step": wall / steps * 1e6,
            "us_per_report": wall / (steps * len(names)) * 1e6,
            "records": records, "us_per_record": wall / max(1, records) * 1e6,
            "causes": dict(netlog.causes) if plan.channel is not None else
            {"": netlog.delivered, "dropped": netlog.dropped}}


def pure_cost(plan: NetworkPlan, steps: int) -> dict:
    """The decisions alone, no Zenoh: plan.decide per link and step (schedule), or the channel
    engine fed every node's report every step; us per step and per record."""
    from network.acoustic.engine import ChannelEngine
    names, records = plan.nodes, 0
    gc.collect()
    gc.disable()
    t0 = time.perf_counter()
    if plan.channel is None:
        deciders = [plan.decider(*k) for k in plan.links]
        for k in range(steps):
            for decide in deciders:
                decide(k)
        records = steps * len(deciders)
    else:
        engine = ChannelEngine(plan, names)
        for k in range(steps):
            for i, x in enumerate(names):
                engine.report(x, k, k * 1e-3 + i, position(i, k))
            records += len(engine.advance(k))
    wall = time.perf_counter() - t0
    gc.enable()
    return {"us_per_step": wall / steps * 1e6, "us_per_record": wall / max(1, records) * 1e6, "records": records}


def channel_cost(nodes: int, warmup: int, steps: int, repeat: int, log) -> dict:
    variants = plans(nodes)
    runs: dict[str, list[dict]] = {k: [] for k in variants}
    with tempfile.TemporaryDirectory(prefix="cpf-bench-ch-") as tmpdir:
        for r in range(repeat):
            for kind, plan in variants.items():
                res = one_run(kind, plan, warmup, steps, Path(tmpdir))
                runs[kind].append(res)
                log(f"  run {r + 1} {kind:9s} {res['us_per_step']:7.1f} us/step, {res['us_per_report']:6.2f} us/report, "
                    f"{res['records']} records ({res['us_per_record']:.1f} us/record)")
    best = {k: min(v, key=lambda x: x["wall_s"]) for k, v in runs.items()}
    for kind, plan in variants.items():
        best[kind]["pure"] = min((pure_cost(plan, steps) for _ in range(repeat)), key=lambda x: x["us_per_step"])
        p = best[kind]["pure"]
        log(f"  pure decisions {kind:9s} {p['us_per_step']:7.2f} us/step, {p['us_per_record']:6.2f} us/record")
    base = best["schedule"]["us_per_step"]
    ratios = {k: best[k]["us_per_step"] / base for k in best if k != "schedule"}
    return {"nodes": nodes, "directed_links": nodes * (nodes - 1), "steps": steps, "repeat": repeat,
            "best": best, "ratio_per_step_to_schedule": ratios, "target": TARGET,
            "target_met": all(x <= TARGET for x in ratios.values())}
