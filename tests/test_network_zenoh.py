"""The Zenoh network emulator on 127.0.0.1: deliveries, watermark, handshake, timeouts.

The wire is batched (network/wire.py): each station sends one tx batch per step and gets one
rx batch back per watermark; the emulator's roster says which station hosts which node."""

from __future__ import annotations

import json
import math
import os
import random
import re
import struct
import subprocess
import sys
import textwrap
import time
import uuid
from collections import Counter
from collections.abc import Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
import pytest
import zenoh

from network.auth import TAG_BYTES, RunKey
from network.emulator import Emulator
from network.inprocess import LOCAL_STATION, SESSION_LAYOUTS, InProcessNetwork
from network.station import Port, Station, connect_all
from network.wire import MessageRecord, NetworkProtocolError, NetworkTimeout, key_rx
from cosim.config import plan_from_config
from network.schedule import NetworkPlan
from network.zenoh_config import free_tcp_port, loopback_endpoint, peer_config

REPO = Path(__file__).resolve().parents[1]
NODES = ("auv1", "auv2", "auv3")
H = 0.1
STEPS = 300

Delivery = tuple[str, str, int, int]  # (src, dst, send_step, deliver_step)

# An rx batch as network/wire.py documents it, written out here: the watermark, then entries
# (dst, src: indices into the plan's nodes; send_step, deliver_step, value); the run's tag follows.
RX_HEAD, RX_ENTRY = struct.Struct("<q"), struct.Struct("<HHqqd")


def rx_batch(payload: bytes) -> tuple[int, list[tuple[int, int, int, int, float]]]:
    """(watermark, entries) of a tagged rx sample's payload."""
    body = payload[:-TAG_BYTES]
    assert len(body) >= RX_HEAD.size and (len(body) - RX_HEAD.size) % RX_ENTRY.size == 0, len(payload)
    return RX_HEAD.unpack_from(body)[0], list(RX_ENTRY.iter_unpack(body[RX_HEAD.size:]))


def hosted_by(sessions: str) -> dict[str, list[str]]:
    """The stations of an InProcessNetwork of NODES and the nodes each hosts."""
    return {LOCAL_STATION: list(NODES)} if sessions == "shared" else {n: [n] for n in NODES}


@dataclass
class Rig:
    """An emulator and stations all on one session (``session``): a put reaches every
    subscriber of its own session inside put, so a station's batch is in the emulator's channel
    when send returns, whatever number of stations (no timing in the tests that use it)."""

    session: zenoh.Session
    run_id: str
    emulator: Emulator
    stations: dict[str, Station]
    key: RunKey

    @property
    def ports(self) -> dict[str, Port]:
        return {n: p for st in self.stations.values() for n, p in st.ports.items()}


@contextmanager
def one_session(plan: NetworkPlan, hosted: Mapping[str, Sequence[str]],
                on_record=lambda r: None) -> Iterator[Rig]:
    rid, key = run_id(), RunKey.fresh()
    with zenoh.open(peer_config()) as session:
        emulator = Emulator(session, rid, plan, hosted, on_record, key=key)
        stations: dict[str, Station] = {}
        try:
            for name, nodes in hosted.items():
                ports = [Port(n, plan.in_sources(n), plan.send_schedule(n), freshness_steps=plan.freshness_steps)
                         for n in nodes]
                stations[name] = Station(session, rid, name, ports, plan.nodes, key=key,
                                         intrusions=emulator.intrusions)
            connect_all(emulator, stations.values(), timeout=5.0)
            yield Rig(session, rid, emulator, stations, key)
        finally:
            for st in stations.values():
                st.close()
            emulator.close()


def paper_plan(delay: float = 5.0, gate: str = "receive") -> NetworkPlan:
    cfg = {
        "topology": [["auv1", "auv2"], ["auv2", "auv3"]],
        "delay": delay,
        "gate": gate,
        "outage": {"period": 10.0, "fraction_down": 0.75, "phase": 0.0},
    }
    return plan_from_config(cfg, NODES, H)


def run_id() -> str:
    return f"test-{uuid.uuid4().hex[:8]}"


def random_values(seed: int, n: int) -> dict[str, list[float]]:
    """Arbitrary finite doubles (all bit patterns but NaN/inf): bit-exactness must hold for all."""
    rng = random.Random(seed)

    def one() -> float:
        while True:
            x = struct.unpack("<d", rng.getrandbits(64).to_bytes(8, "little"))[0]
            if math.isfinite(x):
                return x

    return {name: [one() for _ in range(n)] for name in NODES}


def predicted(plan: NetworkPlan, steps: int) -> set[Delivery]:
    out = set()
    for (src, dst) in plan.links:
        for s in plan.send_schedule(src).steps(0, steps):
            d = plan.decide(src, dst, s)
            if d is not None:
                out.add((src, dst, s, d))
    return out


def run_lockstep(
    net: InProcessNetwork, values: dict[str, list[float]], steps: int
) -> set[Delivery]:
    """Drive ``steps`` exchanges; return what the ports saw, checking values bit-exactly."""
    seen: set[Delivery] = set()
    for k in range(steps):
        out = net.exchange(k, {name: values[name][k] for name in NODES})
        for dst, got in out.items():
            for src, (value, send_step) in got.items():
                assert struct.pack("<d", value) == struct.pack("<d", values[src][send_step])
                seen.add((src, dst, send_step, k))
    return seen


def check_records(plan: NetworkPlan, records: list[MessageRecord], steps: int) -> set[Delivery]:
    """One record per link per send step, matching plan.decide, in the canonical order
    (send step, sender in plan order, receiver); return the delivered ones."""
    keys = [(r.src, r.dst, r.send_step) for r in records]
    assert len(keys) == len(set(keys)), "duplicate records"
    assert set(keys) == {(s, d, k) for (s, d) in plan.links for k in plan.send_schedule(s).steps(0, steps)}
    for r in records:
        assert r.deliver_step == plan.decide(r.src, r.dst, r.send_step)
        assert r.delivered == (r.deliver_step is not None)
    order = [(r.send_step, plan.nodes.index(r.src), r.dst) for r in records]
    assert order == sorted(order), "records not in canonical order"
    return {(r.src, r.dst, r.send_step, r.deliver_step) for r in records if r.delivered}  # type: ignore[misc]


@pytest.mark.parametrize("sessions", SESSION_LAYOUTS)
@pytest.mark.parametrize(("delay", "gate"), [(5.0, "receive"), (5.0, "send"), (0.0, "receive")])
def test_deliveries_through_zenoh_match_the_plan(delay: float, gate: str, sessions: str) -> None:
    plan = paper_plan(delay, gate)
    values = random_values(1, STEPS)
    records: list[MessageRecord] = []
    with InProcessNetwork(run_id(), plan, records.append, timeout=5.0, sessions=sessions) as net:
        seen = run_lockstep(net, values, STEPS)
        # Flush: every sent step processed, so the records are complete.
        net.emulator.pump(until_step=STEPS - 1 + plan.min_delay_steps, timeout=5.0)
    expected = {d for d in predicted(plan, STEPS) if d[3] < STEPS}
    assert len(expected) > 100  # the schedule really delivers and drops here
    assert seen == expected
    delivered = check_records(plan, records, STEPS)
    assert {d for d in delivered if d[3] < STEPS} == seen
    for r in records:
        assert struct.pack("<d", r.value) == struct.pack("<d", values[r.src][r.send_step])


def test_freshness_window_keeps_newest_message() -> None:
    plan = paper_plan(1.0)  # 10-step delay
    fresh = 7
    values = {name: [float(k) + 0.25 * i for k in range(STEPS)] for i, name in enumerate(NODES)}
    by_link: dict[tuple[str, str], dict[int, int]] = {}  # deliver_step -> send_step
    for src, dst, s, d in predicted(plan, STEPS):
        by_link.setdefault((src, dst), {})[d] = s
    with InProcessNetwork(run_id(), plan, lambda r: None, freshness_steps=fresh, timeout=5.0) as net:
        stale_seen = False
        for k in range(STEPS):
            out = net.exchange(k, {name: values[name][k] for name in NODES})
            for dst in NODES:
                expected = {}
                for src in plan.in_sources(dst):
                    due = [d for d in by_link[(src, dst)] if k - fresh < d <= k]
                    if due:
                        s = by_link[(src, dst)][max(due)]
                        expected[src] = (values[src][s], s)
                        stale_seen |= max(due) < k
                assert out[dst] == expected, (k, dst)
        assert stale_seen  # the window mattered, not only exact-step deliveries


WATCHER = textwrap.dedent(
    """
    import json, struct, sys, time
    import zenoh
    endpoint, run_id, limit = sys.argv[1], sys.argv[2], float(sys.argv[3])
    RX_HEAD, RX_ENTRY, TAG = struct.Struct("<q"), struct.Struct("<HHqqd"), 16   # network/wire.py
    cfg = zenoh.Config()
    for k, v in {"mode": "peer", "listen/endpoints": [], "connect/endpoints": [endpoint],
                 "scouting/multicast/enabled": False, "scouting/gossip/enabled": False}.items():
        cfg.insert_json5(k, json.dumps(v))
    got, batches, stopped, roster = [], [], False, None
    with zenoh.open(cfg) as s:
        rx = s.declare_subscriber(f"cpf/{run_id}/net/rx/**", zenoh.handlers.FifoChannel(1 << 16))
        stop = s.declare_subscriber(f"cpf/{run_id}/watch/stop", zenoh.handlers.FifoChannel(16))
        ready = s.declare_publisher(f"cpf/{run_id}/watch/ready")
        try:
            deadline = time.monotonic() + limit
            # The emulator's roster says how to read a batch's node indices.
            while roster is None and time.monotonic() < deadline:
                for reply in s.get(f"cpf/{run_id}/net/roster", timeout=1.0):
                    if reply.ok is not None:
                        roster = json.loads(reply.ok.payload.to_bytes())
                time.sleep(0.01)
            nodes = roster["nodes"]
            next_ready = 0.0
            while time.monotonic() < deadline and not stopped:
                stopped = stop.try_recv() is not None
                # Declared before 'ready' is sent: the first ready heard proves we are subscribed.
                if not batches and time.monotonic() >= next_ready:
                    ready.put(b"")
                    next_ready = time.monotonic() + 0.01
                while (m := rx.try_recv()) is not None:
                    station = str(m.key_expr).split("/")[-1]
                    body = m.payload.to_bytes()[:-TAG]   # the run tag follows
                    assert (len(body) - RX_HEAD.size) % RX_ENTRY.size == 0, len(body)
                    (w,) = RX_HEAD.unpack_from(body)
                    entries = list(RX_ENTRY.iter_unpack(body[RX_HEAD.size:]))
                    batches.append([station, w, len(entries)])
                    for dst, src, send, deliver, value in entries:
                        got.append([station, nodes[src], nodes[dst], send, deliver, struct.pack("<d", value).hex()])
                time.sleep(0.0005)
        finally:
            rx.undeclare(); stop.undeclare(); ready.undeclare()
    print(json.dumps({"stopped": stopped, "roster": roster, "batches": batches, "got": got}))
    """
)


@pytest.mark.parametrize("sessions", SESSION_LAYOUTS)
def test_watcher_in_another_process_sees_every_delivery(sessions: str) -> None:
    """Also with the stations on the emulator's session: the samples leave the process. The
    watcher reads the node names from the emulator's roster; each rx batch goes to the station
    hosting its receivers and carries a growing watermark that covers every delivery due by it."""
    plan = paper_plan(5.0)
    values = random_values(2, STEPS)
    records: list[MessageRecord] = []
    rid = run_id()
    with InProcessNetwork(rid, plan, records.append, timeout=5.0, sessions=sessions) as net:
        proc = subprocess.Popen(
            [sys.executable, "-c", WATCHER, net.endpoint, rid, "20"],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        try:
            ready = net.session.declare_subscriber(f"cpf/{rid}/watch/ready", zenoh.handlers.FifoChannel(1024))
            try:
                deadline = time.monotonic() + 10.0
                while ready.try_recv() is None:
                    assert proc.poll() is None, f"watcher exited early: {proc.communicate()}"
                    assert time.monotonic() < deadline, "watcher never said ready within 10 s"
                    time.sleep(0.002)
            finally:
                ready.undeclare()
            run_lockstep(net, values, STEPS)
            net.emulator.pump(until_step=STEPS - 1 + plan.min_delay_steps, timeout=5.0)
            final_watermark = net.emulator.watermark
            # Same session as the rx publishers: the stop marker arrives after all of them.
            net.session.put(f"cpf/{rid}/watch/stop", b"", congestion_control=zenoh.CongestionControl.BLOCK)
            out, err = proc.communicate(timeout=20.0)
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.communicate()
    assert proc.returncode == 0, err
    result = json.loads(out)
    assert result["stopped"], "watcher timed out before the stop marker"
    hosted = hosted_by(sessions)
    assert result["roster"] == {"nodes": list(NODES), "stations": hosted}
    watched = [tuple(x[1:]) for x in result["got"]]
    assert len(watched) == len(set(watched))
    delivered = check_records(plan, records, STEPS)
    expected = {
        (r.src, r.dst, r.send_step, r.deliver_step, struct.pack("<d", r.value).hex())
        for r in records
        if r.delivered
    }
    assert len(delivered) > 100
    assert set(watched) == expected
    # Each delivery in the batch of the station hosting its receiver.
    assert all(dst in hosted[station] for station, _, dst, *_ in result["got"])
    # Per station: the watermark grows from batch to batch, and every delivery due at a step
    # <= W is in the batch carrying W or an earlier one.
    for station, nodes in hosted.items():
        marks = [(w, n) for st, w, n in result["batches"] if st == station]
        assert [w for w, _ in marks] == sorted({w for w, _ in marks}), station
        assert marks[-1][0] == final_watermark
        due = sorted(r.deliver_step for r in records if r.delivered and r.dst in nodes)
        seen = 0
        for w, n in marks:
            seen += n
            assert seen >= sum(d <= w for d in due), (station, w)
        assert seen == len(due)


def test_pump_times_out_naming_the_missing_station() -> None:
    """Two stations on one session: the one that sent is relayed, the error names only the other
    (its nodes and its last step); its batch arriving late completes the step."""
    plan = paper_plan(0.0)
    records: list[MessageRecord] = []
    with one_session(plan, {"pair": ["auv1", "auv3"], "middle": ["auv2"]}, records.append) as rig:
        rig.stations["pair"].send(0, {"auv1": 1.0, "auv3": 3.0})
        with pytest.raises(NetworkTimeout, match=r"the batch of step 0 missing from station\(s\) middle \(nodes auv2; "
                                                 r"last step -1\) after 0.3 s \(needed for watermark >= 0\)") as info:
            rig.emulator.pump(until_step=0, timeout=0.3)
        assert "pair" not in str(info.value) and "auv1" not in str(info.value) and "auv3" not in str(info.value)
        assert records == []   # held until step 0 is complete for every station
        rig.stations["middle"].send(0, {"auv2": 2.0})
        assert rig.emulator.pump(until_step=0, timeout=2.0) >= 0
        assert len(records) == 4


def test_pump_times_out_naming_the_missing_station_across_sessions() -> None:
    """A station per node, each on a session of its own: auv2's batch is missing."""
    plan = paper_plan(0.0)
    with InProcessNetwork(run_id(), plan, lambda r: None, timeout=5.0, sessions="per-port") as net:
        net.stations["auv1"].send(0, {"auv1": 1.0})
        net.stations["auv3"].send(0, {"auv3": 3.0})
        # auv1's and auv3's batches cross loopback: until both are in, they are named too (the
        # deadline only guards a hang).
        deadline = time.monotonic() + 10.0
        while True:
            with pytest.raises(NetworkTimeout, match=r"the batch of step 0 missing from station\(s\) ") as info:
                net.emulator.pump(until_step=0, timeout=0.3)
            if "auv1" not in str(info.value) and "auv3" not in str(info.value):
                break
            assert time.monotonic() < deadline, str(info.value)
        assert re.search(r"missing from station\(s\) auv2 \(nodes auv2; last step -1\) after 0.3 s "
                         r"\(needed for watermark >= 0\)", str(info.value)), str(info.value)
        net.stations["auv2"].send(0, {"auv2": 2.0})
        assert net.emulator.pump(until_step=0, timeout=5.0) >= 0


@pytest.mark.parametrize("sessions", SESSION_LAYOUTS)
def test_station_receive_times_out_naming_the_station(sessions: str) -> None:
    with InProcessNetwork(run_id(), paper_plan(0.0), lambda r: None, timeout=5.0, sessions=sessions) as net:
        name, ports = ("local", "auv1, auv2, auv3") if sessions == "shared" else ("auv2", "auv2")
        with pytest.raises(NetworkTimeout, match=rf"station '{name}' \(ports {ports}\): no watermark >= step 3 from "
                                                 r"the emulator within 0.2 s \(last watermark seen: -?\d+\)"):
            net.stations[name].receive(3, timeout=0.2)


@pytest.mark.parametrize("sessions", SESSION_LAYOUTS)
def test_skipped_step_is_a_protocol_error(sessions: str) -> None:
    with InProcessNetwork(run_id(), paper_plan(5.0), lambda r: None, timeout=5.0, sessions=sessions) as net:
        name = "local" if sessions == "shared" else "auv1"
        net.stations[name].send(1, {n: 1.0 for n in net.stations[name].ports})
        with pytest.raises(NetworkProtocolError, match=rf"station '{name}' sent step 1 after step -1, expected step 0"):
            net.emulator.pump(until_step=60, timeout=5.0)


def test_handshake_times_out_naming_the_station() -> None:
    """A station of another run is never acknowledged (no emulator of its run); one of this run
    that the emulator does not know says hello, is refused and counted."""
    plan = paper_plan(0.0)
    endpoint = loopback_endpoint(free_tcp_port())
    with zenoh.open(peer_config(listen=[endpoint])) as em_session, zenoh.open(
        peer_config(connect=[endpoint])
    ) as port_session:
        key = RunKey.fresh()
        emulator = Emulator(em_session, "run-a", plan, {"middle": ["auv2"], "pair": ["auv1", "auv3"]},
                            lambda r: None, key=key)
        lost = Station(port_session, "run-b", "middle", [Port("auv2", ("auv1", "auv3"))], NODES, key=key)
        stray = Station(port_session, "run-a", "stray", [Port("auv2", ("auv1", "auv3"))], NODES, key=key)
        try:
            with pytest.raises(NetworkTimeout, match=r"station\(s\) middle, stray not acknowledged within 0.3 s"):
                connect_all(emulator, [lost, stray], timeout=0.3)
            assert not lost.ready and not stray.ready
            deadline = time.monotonic() + 10.0   # only guards a hang
            while "cpf/run-a/net/hello/stray" not in emulator.intrusions.keys:
                assert time.monotonic() < deadline, "the stray station's hello never arrived"
                stray.handshake_poll()
                emulator.serve_handshake()
                time.sleep(0.005)
            assert emulator.hellos == frozenset() and not stray.ready
            assert set(emulator.intrusions.keys) == {"cpf/run-a/net/hello/stray"}
        finally:
            stray.close()
            lost.close()
            emulator.close()


def test_exchange_rejects_missing_values_before_sending() -> None:
    records: list[MessageRecord] = []
    with InProcessNetwork(run_id(), paper_plan(0.0), records.append, timeout=5.0) as net:
        with pytest.raises(ValueError, match=r"missing values for \['auv3'\]"):
            net.exchange(0, {"auv1": 1.0, "auv2": 2.0})
        out = net.exchange(0, {"auv1": 1.0, "auv2": 2.0, "auv3": 3.0})  # nothing half-sent
    assert out == {"auv1": {}, "auv2": {}, "auv3": {}}  # step 0 is in the 75-step outage
    assert len(records) == 4


def test_process_exits_by_itself_after_a_run() -> None:
    """No Zenoh thread or declared subscriber keeps the interpreter alive (the timeout only
    guards against a hang)."""
    script = textwrap.dedent(
        """
        from network.inprocess import InProcessNetwork
        from cosim.config import plan_from_config
        plan = plan_from_config({"topology": [["a", "b"]], "delay": 0.2}, ["a", "b"], 0.1)
        with InProcessNetwork("exit", plan, lambda r: None, timeout=5.0) as net:
            for k in range(50):
                net.exchange(k, {"a": 1.0, "b": 2.0})
        print("ok")
        """
    )
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")])}
    done = subprocess.run([sys.executable, "-c", script], env=env, capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "ok"


@pytest.mark.parametrize("layout", ["one station", "a station per node"])
def test_receivers_only_report_their_listed_sources(layout: str) -> None:
    # auv2's port lists only auv1 although the plan also links auv3 -> auv2: the deliveries from
    # auv3 reach auv2's station (in its batch) and are dropped by the port.
    plan = paper_plan(0.0, "receive")
    endpoint = loopback_endpoint(free_tcp_port())
    hosted = {"trio": list(NODES)} if layout == "one station" else {n: [n] for n in NODES}
    listens = {"auv1": ("auv2",), "auv2": ("auv1",), "auv3": ("auv2",)}
    sessions = [zenoh.open(peer_config(listen=[endpoint]))]
    try:
        sessions += [zenoh.open(peer_config(connect=[endpoint])) for _ in hosted]
        key = RunKey.fresh()
        emulator = Emulator(sessions[0], "only", plan, hosted, lambda r: None, key=key)
        stations = [Station(session, "only", name, [Port(n, listens[n]) for n in nodes], NODES, key=key)
                    for session, (name, nodes) in zip(sessions[1:], hosted.items())]
        try:
            connect_all(emulator, stations, timeout=5.0)
            for k in range(80):  # 75..79 are up
                for st in stations:
                    st.send(k, {n: float(NODES.index(n)) for n in st.ports})
                emulator.pump(until_step=k, timeout=5.0)
                got = {n: fresh for st in stations for n, fresh in st.receive(k, timeout=5.0).items()}
            assert got["auv2"] == {"auv1": (0.0, 79)}
            assert got["auv1"] == {"auv2": (1.0, 79)}
            assert got["auv3"] == {"auv2": (1.0, 79)}
        finally:
            for st in stations:
                st.close()
            emulator.close()
    finally:
        for s in sessions:
            s.close()
    assert key_rx("only", "trio") == "cpf/only/net/rx/trio"


# --- random loss, jitter, send periods, freshness through Zenoh --------------------------

RICH_CFG = {
    "topology": [["auv1", "auv2"], ["auv2", "auv3"], ["auv1", "auv3"]],
    "seed": 42,
    "delay": 0.5,
    "freshness": 0.4,
    "jitter": {"max": 1.5, "reorder": False},
    "loss": {"model": "bernoulli", "p": 0.25},
    "outage": {"period": 6.0, "fraction_down": 0.2},
    "send": {"period": 0.2, "periods": {"auv3": 0.3}, "offsets": {"auv2": 0.1}},
    "links": [{"between": ["auv1", "auv3"], "jitter": {"max": 2.0, "reorder": True},
               "loss": {"model": "gilbert-elliott", "p_good_to_bad": 0.1, "p_bad_to_good": 0.3}}],
}


def expected_presence(plan: NetworkPlan, steps: int, fresh: int) -> dict[int, dict[str, dict[str, tuple[int, int]]]]:
    """From plan.decide alone: at step k, receiver dst has source src present iff the newest
    (by send step) message delivered by k was delivered less than ``fresh`` steps ago.
    Returns {k: {dst: {src: (send_step, deliver_step)}}}."""
    out: dict[int, dict[str, dict[str, tuple[int, int]]]] = {k: {n: {} for n in plan.nodes} for k in range(steps)}
    for (src, dst) in plan.links:
        msgs = [(s, plan.decide(src, dst, s)) for s in plan.send_schedule(src).steps(0, steps)]
        for k in range(steps):
            due = [(s, d) for s, d in msgs if d is not None and d <= k]
            if due:
                s, d = max(due)
                if k - d < fresh:
                    out[k][dst][src] = (s, d)
    return out


def test_loss_jitter_send_period_and_freshness_through_zenoh() -> None:
    plan = plan_from_config(RICH_CFG, NODES, H)
    assert plan.freshness_steps == 4
    values = random_values(3, STEPS)
    records: list[MessageRecord] = []
    rid = run_id()
    with InProcessNetwork(rid, plan, records.append, timeout=5.0) as net:  # freshness from the plan
        # An independent subscriber on the run's rx keys (own session, like any watcher).
        with zenoh.open(peer_config(connect=[net.endpoint])) as watch:
            rx = watch.declare_subscriber(f"cpf/{rid}/net/rx/**", zenoh.handlers.FifoChannel(1 << 16))
            probe = watch.declare_subscriber(f"cpf/{rid}/watch/**", zenoh.handlers.FifoChannel(1024))
            try:
                deadline = time.monotonic() + 10.0
                while probe.try_recv() is None:  # routed to the watcher from here on
                    assert time.monotonic() < deadline, "watcher never connected"
                    net.session.put(f"cpf/{rid}/watch/ping", b"")
                    time.sleep(0.005)
                presence = expected_presence(plan, STEPS, plan.freshness_steps)
                stale = 0
                for k in range(STEPS):
                    out = net.exchange(k, {name: values[name][k] for name in NODES})
                    for dst in NODES:
                        want = {src: (values[src][s], s) for src, (s, d) in presence[k][dst].items()}
                        assert out[dst] == want, (k, dst)
                        stale += sum(d < k for s, d in presence[k][dst].values())
                assert stale > 50  # the freshness window kept messages present
                net.drain(STEPS - 1)
                net.session.put(f"cpf/{rid}/watch/stop", b"", congestion_control=zenoh.CongestionControl.BLOCK)
                watched, stopped, last_w, batches = set(), False, -(2**63), 0
                deadline = time.monotonic() + 10.0
                while not stopped:
                    assert time.monotonic() < deadline, "stop marker never arrived"
                    while (m := rx.try_recv()) is not None:
                        assert str(m.key_expr) == f"cpf/{rid}/net/rx/{LOCAL_STATION}"   # the one station
                        w, entries = rx_batch(m.payload.to_bytes())
                        assert w > last_w   # one batch per watermark, growing
                        last_w = w
                        batches += 1
                        for dst_i, src_i, send, deliver, value in entries:
                            src, dst = NODES[src_i], NODES[dst_i]
                            assert struct.pack("<d", value) == struct.pack("<d", values[src][send])
                            assert (src, dst, send, deliver) not in watched
                            watched.add((src, dst, send, deliver))
                    while (m := probe.try_recv()) is not None:
                        stopped |= str(m.key_expr).endswith("/stop")
                    time.sleep(0.001)
                while (m := rx.try_recv()) is not None:  # published before the marker: already in
                    raise AssertionError(f"sample after the stop marker: {m.key_expr}")
            finally:
                rx.undeclare()
                probe.undeclare()
        sent = {n: list(plan.send_schedule(n).steps(0, STEPS)) for n in NODES}
        assert net.published == sum(len(v) for v in sent.values())
        assert net.ports["auv3"].published == len(sent["auv3"]) == 100
        assert last_w == net.emulator.watermark and 0 < batches <= STEPS + 1
    delivered = check_records(plan, records, STEPS)
    assert watched == delivered == predicted(plan, STEPS)
    assert len(records) == 2 * sum(len(v) for v in sent.values())
    dropped = [r for r in records if not r.delivered]
    assert 0.2 * len(records) < len(dropped) < 0.6 * len(records)
    # FIFO on the jittered links, overtaking allowed on auv1-auv3 (and it happens there).
    for (src, dst) in plan.links:
        got = [r.deliver_step for r in records if (r.src, r.dst) == (src, dst) and r.delivered]
        if {src, dst} == {"auv1", "auv3"}:
            assert got != sorted(got)
        else:
            assert got == sorted(got)


def test_watermark_and_protocol_with_send_periods() -> None:
    """A station per node (all on one session): a station sends a batch only at its node's send
    steps, the watermark follows the slowest, and a skipped send step breaks the protocol."""
    cfg = {"topology": [["auv1", "auv2"], ["auv2", "auv3"]],
           "send": {"periods": {"auv1": 0.5, "auv3": 0.3}, "offsets": {"auv1": 0.2}}}
    plan = plan_from_config(cfg, NODES, H)  # auv1 at 2, 7, 12...; auv2 every step; auv3 at 0, 3, 6...
    with one_session(plan, {n: [n] for n in NODES}) as rig:
        em, st = rig.emulator, rig.stations
        tx = rig.session.declare_subscriber(f"cpf/{rig.run_id}/net/tx/**", zenoh.handlers.FifoChannel(1024))

        def batches() -> list[tuple[str, int]]:
            """(station, step) of the tx batches sent since the last call."""
            out = []
            while (m := tx.try_recv()) is not None:
                out.append((str(m.key_expr).split("/")[-1], int.from_bytes(m.payload.to_bytes()[:8], "little")))
            return out

        assert em.watermark == -1  # auv2 and auv3 have sent nothing; auv1 is complete up to 1
        st["auv1"].send(0, {"auv1": 1.0})
        st["auv1"].send(1, {"auv1": 1.0})
        assert batches() == [] and rig.ports["auv1"].published == 0   # not its send steps: no batch
        st["auv2"].send(0, {"auv2": 2.0})
        st["auv3"].send(0, {"auv3": 3.0})
        assert batches() == [("auv2", 0), ("auv3", 0)]
        assert em.pump(until_step=0, timeout=2.0) == 0
        st["auv2"].send(1, {"auv2": 2.0})
        assert em.pump(until_step=1, timeout=2.0) == 1  # auv3 is complete up to 2, auv1 up to 1
        st["auv2"].send(2, {"auv2": 2.0})
        with pytest.raises(NetworkTimeout, match=r"the batch of step 2 missing from station\(s\) auv1 \(nodes auv1; "
                                                 r"last step -1\) after"):
            em.pump(until_step=2, timeout=0.3)
        st["auv3"].send(2, {"auv3": 3.0})   # not a send step of auv3: nothing happens
        assert batches() == [("auv2", 1), ("auv2", 2)]
        st["auv1"].send(2, {"auv1": 1.0})
        assert em.pump(until_step=2, timeout=2.0) == 2  # now auv2 (2) is the slowest
        for k in range(3, 7):
            st["auv2"].send(k, {"auv2": 2.0})
        st["auv3"].send(3, {"auv3": 3.0})
        assert em.pump(until_step=5, timeout=2.0) == 5  # auv3 complete up to 5, auv1 up to 6
        assert Counter(name for name, _ in batches()) == {"auv1": 1, "auv2": 4, "auv3": 1}
        assert [rig.ports[n].published for n in NODES] == [1, 7, 2]
        # A station skipping one of its send steps breaks the protocol.
        st["auv3"].send(9, {"auv3": 3.0})  # signed, but 6 is due first
        with pytest.raises(NetworkProtocolError, match=r"station 'auv3' sent step 9 after step 3, expected step 6"):
            em.pump(until_step=6, timeout=2.0)
        tx.undeclare()


def test_records_are_in_canonical_order_whatever_the_arrival_order() -> None:
    plan = paper_plan(0.5)
    records: list[MessageRecord] = []
    with InProcessNetwork(run_id(), plan, records.append, timeout=5.0, sessions="per-port") as net:
        last = {name: st for name, st in net.emulator._stations.items()}   # the emulator's view of each station
        for name in ("auv3", "auv2"):  # auv1 comes last
            for k in range(3):
                net.stations[name].send(k, {name: 0.0})
        deadline = time.monotonic() + 5.0
        while time.monotonic() < deadline and min(last[n].last for n in ("auv2", "auv3")) < 2:
            net.emulator.pump()
            time.sleep(0.001)
        assert min(last[n].last for n in ("auv2", "auv3")) == 2
        assert records == []  # held: step 0 is not complete for every station yet
        for k in range(3):
            net.stations["auv1"].send(k, {"auv1": 0.0})
        net.emulator.pump(until_step=2 + plan.min_delay_steps, timeout=2.0)
        assert [(r.send_step, r.src, r.dst) for r in records] == [
            (k, src, dst) for k in range(3) for src, dst in
            [("auv1", "auv2"), ("auv2", "auv1"), ("auv2", "auv3"), ("auv3", "auv2")]
        ]
        net.stations["auv3"].send(3, {"auv3": 0.0})
        deadline = time.monotonic() + 5.0
        while time.monotonic() < deadline and last["auv3"].last < 3:
            net.emulator.pump()
            time.sleep(0.001)
        assert last["auv3"].last == 3
        assert len(records) == 12  # step 3 is held: auv1 and auv2 have not sent it
    # Closing hands over what is still held.
    assert [(r.send_step, r.src) for r in records[12:]] == [(3, "auv3")]


def test_cosim_equals_the_reference_with_loss_jitter_periods_and_freshness(cpf, fmu_paths, build_dir, tmp_path):
    """The whole co-simulation (FMUs, master, Zenoh emulator, ports) and the monolithic
    reference agree byte for byte on results.csv under the new message semantics, and
    network.csv holds exactly plan.decide's decisions."""
    from cosim.fmi import load_model
    from cosim.reference import run_reference
    from cosim.scenario import load_scenario

    sets = ["run.stop_time=60", "network.seed=7", 'network.loss={model="bernoulli", p=0.3}',
            "network.jitter={max=1.0, reorder=false}", "network.outage={period=10.0, fraction_down=0.25}",
            "network.send={period=0.3, periods={auv2=0.5}}", "network.freshness=1.5"]
    args = [a for s in sets for a in ("--set", s)]
    run = cpf("run", "scenarios/paper-fig5.toml", *args, "--no-plots", out=tmp_path / "cosim")
    assert run.returncode == 0, run.stderr
    model = load_model(fmu_paths["CpfAuv"], build_dir / "extracted")
    scn = load_scenario(REPO / "scenarios/paper-fig5.toml", model, sets)
    assert scn.plan.freshness_steps == 15
    run_reference(scn, tmp_path / "reference.csv")
    assert (tmp_path / "cosim" / "results.csv").read_bytes() == (tmp_path / "reference.csv").read_bytes()
    # The semantics matter here: without the freshness window the reference differs.
    stale = load_scenario(REPO / "scenarios/paper-fig5.toml", model, sets[:-1])
    run_reference(stale, tmp_path / "reference-fresh1.csv")
    assert (tmp_path / "reference-fresh1.csv").read_bytes() != (tmp_path / "reference.csv").read_bytes()
    rows = [line.split(",") for line in (run.out / "network.csv").read_text().strip().split("\n")[1:]]
    expect = []
    for k in range(601):
        for src in scn.plan.nodes:
            if scn.plan.sends(src, k):
                for link in scn.plan.out_links(src):
                    d = scn.plan.decide(src, link.dst, k)
                    expect.append((k, src, link.dst, "dropped" if d is None else "delivered", d))
    got = [(round(float(t) / H), src, dst, status, round(float(w) / H) if w else None)
           for t, src, dst, _, status, w in rows]
    assert got == expect
    assert {"dropped", "delivered"} <= {e[3] for e in expect}


# --- strangers on the endpoint -----------------------------------------------------------

@pytest.mark.parametrize("sessions", SESSION_LAYOUTS)
def test_a_stranger_forging_and_replaying_changes_nothing_and_is_counted(sessions: str) -> None:
    """A foreign session on the emulator's endpoint forges gamma (tx batches as the run's station,
    as stations not of the run and as a station of no name, rx batches), a watermark far ahead and
    handshakes every step, and replays every genuine sample it sees: the deliveries and records
    are those of the undisturbed run, and every forged or replayed batch is counted."""
    from tests.stranger import STATIONS, Stranger, forged_samples

    plan = paper_plan(0.5)
    values = random_values(5, STEPS)
    clean: list[MessageRecord] = []
    with InProcessNetwork(run_id(), plan, clean.append, timeout=5.0, sessions=sessions) as net:
        seen_clean = run_lockstep(net, values, STEPS)
        net.drain(STEPS - 1)
    records: list[MessageRecord] = []
    rid = run_id()
    base = f"cpf/{rid}/net"
    with InProcessNetwork(rid, plan, records.append, timeout=5.0, sessions=sessions) as net:
        stranger = Stranger(net.endpoint, rid)
        try:
            seen: set[Delivery] = set()
            for k in range(STEPS):
                for item in forged_samples(rid, k):
                    stranger.put(*item)
                seen |= run_lockstep_step(net, values, k)
                stranger.replay_seen()
            net.drain(STEPS - 1)
            # What the stranger sent (forged and replayed; distinct payloads) on each key that a
            # subscriber of the run reads and counts every sample of: every tx key at the emulator,
            # in "shared" the station's rx key (the station is on the session the stranger reached).
            sent = Counter(key for key, _ in stranger._seen)
            counted = {key: n for key, n in sent.items()
                       if key.startswith(f"{base}/tx/") or (sessions == "shared" and key == f"{base}/rx/local")}
            hellos = {f"{base}/hello/{s}": STEPS for s in STATIONS}   # the same payload each round
            # It all reaches the emulator's session in the order sent; wait until counted (the
            # deadline only guards a hang).
            deadline = time.monotonic() + 10.0
            while any(net.intrusions.keys.get(k, 0) < n for k, n in {**counted, **hellos}.items()):
                assert time.monotonic() < deadline, "the stranger's samples were not all counted"
                net.emulator.pump()
                for station in net.stations.values():
                    station.receive(STEPS - 1)
                time.sleep(0.01)
        finally:
            stranger.stop()
    assert seen == seen_clean and records == clean
    keys = net.intrusions.keys
    # Exactly what was sent: a forged batch toward the emulator, a replayed one, a forged one to
    # the station, a hello from a stranger, each counted once.
    assert {k: keys[k] for k in counted} == counted
    assert {k: keys[k] for k in hellos} == hellos
    assert keys[f"{base}/tx/intruder"] == STEPS
    for station in STATIONS:   # tagless and tagged with a random tag, at every round
        assert keys[f"{base}/tx/{station}"] >= 2 * STEPS
    assert stranger.replayed > 0
    if sessions == "shared":   # the station is on the session the stranger reached: it saw the batches
        replayed_tx = sent[f"{base}/tx/local"] - 2 * STEPS
        replayed_rx = sent[f"{base}/rx/local"] - STEPS
        assert replayed_tx > STEPS // 2 and replayed_rx > STEPS // 2   # genuine batches, replayed and counted
        assert stranger.replayed > STEPS
    assert not any("/ack/" in k for k in keys)   # nobody listens for acks after the handshake
    genuine = set(net.stations)
    assert net.intrusions.dropped == sum(keys.values()) and set(keys) <= (
        {f"{base}/tx/intruder"} | {f"{base}/{kind}/{s}" for s in STATIONS for kind in ("tx", "hello")}
        | {f"{base}/{kind}/{s}" for s in genuine for kind in ("tx", "rx")})


def run_lockstep_step(net: InProcessNetwork, values: dict[str, list[float]], k: int) -> set[Delivery]:
    """One exchange of run_lockstep."""
    seen: set[Delivery] = set()
    out = net.exchange(k, {name: values[name][k] for name in NODES})
    for dst, got in out.items():
        for src, (value, send_step) in got.items():
            assert struct.pack("<d", value) == struct.pack("<d", values[src][send_step])
            seen.add((src, dst, send_step, k))
    return seen


def test_run_keys_tag_and_seal() -> None:
    from network.auth import JoinSecret, RunKey, seal

    key = RunKey.fresh()
    signed = key.sign("cpf/r/net/tx/a", b"payload")
    assert len(signed) == 7 + 16 and key.open("cpf/r/net/tx/a", signed) == b"payload"
    assert key.open("cpf/r/net/tx/b", signed) is None                     # another key expression
    assert key.open("cpf/r/net/tx/a", b"payloaD" + signed[7:]) is None    # another payload
    assert key.open("cpf/r/net/tx/a", b"payload") is None and key.open("cpf/r/net/tx/a", b"") is None
    assert RunKey.fresh().open("cpf/r/net/tx/a", signed) is None          # another run
    node = JoinSecret()
    sealed = seal(key, node.public)
    assert node.open(sealed).secret == key.secret
    assert JoinSecret().open(sealed).secret != key.secret   # only the node it was sealed for
    assert key.secret.hex() not in json.dumps(sealed) + repr(key)
    with pytest.raises(ValueError):
        seal(key, (1).to_bytes(256, "big"))   # a degenerate public value
