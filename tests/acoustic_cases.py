"""Shared cases of the acoustic channel tests: plans, vehicle motions, and runs of the channel
pure (ChannelEngine) or through Zenoh (InProcessNetwork); also run as a script (the stations in
another process): python -m tests.acoustic_cases ENDPOINT RUN_ID SECRET_HEX CASE STEPS LAYOUT."""
from __future__ import annotations

import json
import math
import sys

from network.acoustic import AcousticChannel, Aloha, Modem, RangeSuccess, Tdma, MODEMS
from network.acoustic.engine import ChannelEngine
from network.schedule import AlwaysUp, Link, NetworkPlan

H = 0.1
NODES = ("a", "b", "c", "d")
FAST = Modem("test-400", bit_rate=400.0, header_bits=160, processing=0.2)   # 0.64 s airtime


def full_links(nodes=NODES) -> dict:
    return {(s, d): Link(s, d, AlwaysUp()) for s in nodes for d in nodes if s != d}


def circling(node: str, t: float) -> tuple[float, float, float]:
    """Each vehicle on a circle of its own (1.5 m/s), around centres 300 m apart: not straight."""
    i = NODES.index(node)
    w = 1.5 / 100.0
    return (300.0 * i + 100.0 * math.cos(w * t + i), 200.0 * (i % 2) + 100.0 * math.sin(w * t + i), 5.0 + i)


def straight(node: str, t: float) -> tuple[float, float, float]:
    """Constant velocities, different for each vehicle (up to 2 m/s)."""
    i = NODES.index(node)
    return (400.0 * i + (1.0 - 0.5 * i) * t, 250.0 * (i % 3) + 0.7 * i * t, 10.0 + 0.05 * i * t)


def diverging(node: str, t: float) -> tuple[float, float, float]:
    """Drifting apart at 1 m/s each, from 20 m apart."""
    i = NODES.index(node)
    return (20.0 * i + (i - 1.5) * t, 0.0, 10.0)


MOTIONS = {"circling": circling, "straight": straight, "diverging": diverging}


def aloha_plan(seed: int = 7, capture_db: float | None = None) -> NetworkPlan:
    ch = AcousticChannel(FAST, RangeSuccess(2000.0, 2500.0, 3000.0, 1.0), Aloha(3.0, 2.5),
                         capture_db=capture_db, seed=seed).at_step(H)
    return NetworkPlan(full_links(), nodes=NODES, channel=ch)


def tdma_plan(modem: Modem = MODEMS["micromodem-psk5400"], max_range: float = 1500.0) -> NetworkPlan:
    mac = Tdma.round_robin(NODES, modem, max_range, guard=0.05)
    ch = AcousticChannel(modem, RangeSuccess(2000.0, 2500.0, 3000.0, 1.0), mac).at_step(H)
    return NetworkPlan(full_links(), nodes=NODES, channel=ch)


CASES = {"aloha": lambda: aloha_plan(), "aloha-capture": lambda: aloha_plan(capture_db=3.0), "tdma": tdma_plan}


def values(node: str, k: int) -> float:
    return 0.25 * k + NODES.index(node)


def run_engine(plan: NetworkPlan, steps: int, motion) -> list:
    """The channel alone, as the emulator drives it (every step reported, then advanced)."""
    engine = ChannelEngine(plan, plan.nodes)
    out = []
    for k in range(steps):
        for n in plan.nodes:
            engine.report(n, k, values(n, k), motion(n, k * H))
        out += engine.advance(k)
    out += engine.flush()
    out.sort(key=lambda d: d[0])
    return [record for _, record in out]


def run_zenoh(net, plan: NetworkPlan, steps: int, motion) -> dict:
    """Lockstep exchanges; returns {dst: [(step, src, value, send_step), ...]} as the ports saw them."""
    seen: dict[str, list] = {n: [] for n in plan.nodes}
    for k in range(steps):
        got = net.exchange(k, {n: values(n, k) for n in plan.nodes}, {n: motion(n, k * H) for n in plan.nodes})
        for dst, msgs in got.items():
            seen[dst] += [(k, src, v, s) for src, (v, s) in sorted(msgs.items())]
    net.drain(steps - 1)
    return seen


def stations_of(plan: NetworkPlan, layout: str) -> dict[str, list[str]]:
    """Station name -> hosted nodes: "shared" one station (``elsewhere``) hosting every node,
    "per-port" one station per node, named like it."""
    if layout == "shared":
        return {"elsewhere": list(plan.nodes)}
    if layout == "per-port":
        return {n: [n] for n in plan.nodes}
    raise ValueError(f"layout must be 'shared' or 'per-port', got {layout!r}")


def _stations_elsewhere(endpoint: str, run_id: str, secret: str, case: str, steps: int, layout: str) -> None:
    """Every node of the case's plan in this process: in one station on one session ("shared"),
    or a station per node, each on a session of its own ("per-port")."""
    import zenoh
    from network.auth import RunKey
    from network.station import Port, Station
    from network.zenoh_config import peer_config
    plan, key = CASES[case](), RunKey(bytes.fromhex(secret))
    hosted = stations_of(plan, layout)
    sessions = [zenoh.open(peer_config(connect=[endpoint])) for _ in hosted]
    stations = [Station(s, run_id, name, [Port(n, plan.in_sources(n), freshness_steps=plan.freshness_steps)
                                          for n in nodes], plan.nodes, key=key)
                for s, (name, nodes) in zip(sessions, hosted.items())]
    for st in stations:
        st.handshake(timeout=20.0)
    seen: dict[str, list] = {n: [] for n in plan.nodes}
    for k in range(steps):
        for st in stations:
            st.send(k, {n: values(n, k) for n in st.ports}, {n: MOTIONS["circling"](n, k * H) for n in st.ports})
        for st in stations:
            for n, got in st.receive(k, 20.0).items():
                seen[n] += [[k, src, v, s] for src, (v, s) in sorted(got.items())]
    print(json.dumps(seen), flush=True)
    for st in stations:
        st.close()
    for s in sessions:
        s.close()


if __name__ == "__main__":
    _stations_elsewhere(sys.argv[1], sys.argv[2], sys.argv[3], sys.argv[4], int(sys.argv[5]), sys.argv[6])
