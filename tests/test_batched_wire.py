"""The batched wire itself (network/wire.py): one tx sample per station and step, at most one rx
sample per station and watermark, whatever number of nodes a station hosts; what a batch holds
at a step only some of a station's nodes send; replays and batches of the wrong size."""
from __future__ import annotations

import re
import struct
import threading
import time
from collections import Counter

import pytest
import zenoh

from cosim.config import plan_from_config
from network.auth import TAG_BYTES
from network.inprocess import SESSION_LAYOUTS, InProcessNetwork
from network.wire import MessageRecord, NetworkProtocolError
from network.zenoh_config import peer_config
from tests.test_network_zenoh import NODES, H, hosted_by, one_session, predicted, run_id, rx_batch

N = 60


def tx_size(m: int) -> int:
    """Bytes of a tagged tx batch of m nodes without positions: step, m codes, m values, tag."""
    return 8 + m * (1 + 8) + TAG_BYTES


def drain(sub) -> list[tuple[str, bytes]]:
    out = []
    while (m := sub.try_recv()) is not None:
        out.append((str(m.key_expr), m.payload.to_bytes()))
    return out


@pytest.mark.parametrize("sessions", SESSION_LAYOUTS)
def test_one_tx_sample_per_station_and_step_and_one_rx_sample_per_watermark(sessions: str) -> None:
    """N steps of a 3-node run: N tx samples per station (shared: N in all, not 3N) and at most
    N+1 rx samples per station (shared: not 4N deliveries + N watermarks), nothing else on the
    network's keys (but for a hello of the handshake still on its way); each rx batch carries the
    watermark, and the deliveries are all in them."""
    plan = plan_from_config({"topology": [["auv1", "auv2"], ["auv2", "auv3"]], "delay": 0.5}, NODES, H)
    hosted = hosted_by(sessions)
    records: list[MessageRecord] = []
    rid = run_id()
    base = f"cpf/{rid}/net"
    with InProcessNetwork(rid, plan, records.append, timeout=5.0, sessions=sessions) as net:
        # On the emulator's session: every station's tx arrives there, its rx leave from there.
        local = net.session.declare_subscriber(f"{base}/**", zenoh.handlers.FifoChannel(1 << 16))
        # And from another session over loopback, as any watcher.
        with zenoh.open(peer_config(connect=[net.endpoint])) as watch:
            remote = watch.declare_subscriber(f"{base}/**", zenoh.handlers.FifoChannel(1 << 16))
            probe = watch.declare_subscriber(f"cpf/{rid}/watch/**", zenoh.handlers.FifoChannel(1024))
            try:
                deadline = time.monotonic() + 10.0
                while not any(k.endswith("/ping") for k, _ in drain(probe)):   # routed to the watcher now
                    assert time.monotonic() < deadline, "watcher never connected"
                    net.session.put(f"cpf/{rid}/watch/ping", b"")
                    time.sleep(0.005)
                for k in range(N):
                    net.exchange(k, {n: float(k) + 0.5 * i for i, n in enumerate(NODES)})
                net.drain(N - 1)
                got = drain(local)
                # Same session as the rx publishers: the marker arrives after them.
                net.session.put(f"cpf/{rid}/watch/stop", b"", congestion_control=zenoh.CongestionControl.BLOCK)
                seen: list[tuple[str, bytes]] = []
                stopped = False
                deadline = time.monotonic() + 10.0
                while not stopped:
                    assert time.monotonic() < deadline, "stop marker never arrived"
                    seen += drain(remote)
                    stopped = any(k.endswith("/stop") for k, _ in drain(probe))
                    time.sleep(0.001)
                seen += drain(remote)
            finally:
                probe.undeclare()
                remote.undeclare()
        local.undeclare()
        watermark = net.emulator.watermark
    assert {k.split("/")[3] for k, _ in got + seen} <= {"tx", "rx", "hello", "ack"}   # no clock, nothing else
    got = [x for x in got if x[0].split("/")[3] in ("tx", "rx")]
    seen = [x for x in seen if x[0].split("/")[3] in ("tx", "rx")]
    counts = Counter(k for k, _ in got)
    assert set(counts) == {f"{base}/{kind}/{s}" for s in hosted for kind in ("tx", "rx")}, counts
    for station, nodes in hosted.items():
        tx = [p for k, p in got if k == f"{base}/tx/{station}"]
        assert len(tx) == N                                         # one per step, whatever m
        assert [int.from_bytes(p[:8], "little") for p in tx] == list(range(N))
        assert {len(p) for p in tx} == {tx_size(len(nodes))}      # every hosted node's entry in it
        rx = [rx_batch(p) for k, p in got if k == f"{base}/rx/{station}"]
        assert 0 < len(rx) <= N + 1
        marks = [w for w, _ in rx]
        assert marks == sorted(set(marks)) and marks[-1] == watermark   # one batch per watermark
        delivered = [r for r in records if r.delivered and r.dst in nodes]
        entries = [(NODES[src], NODES[dst], s, d, v) for _, batch in rx for dst, src, s, d, v in batch]
        assert sorted(entries) == sorted((r.src, r.dst, r.send_step, r.deliver_step, r.value) for r in delivered)
    assert sum(counts[f"{base}/tx/{s}"] for s in hosted) == N * len(hosted)
    if sessions == "shared":
        assert counts == {f"{base}/tx/local": N, f"{base}/rx/local": counts[f"{base}/rx/local"]}
        assert counts[f"{base}/rx/local"] <= N + 1 < 4 * N + N
        # Over loopback the same samples, in the same order.
        assert seen == got
    else:   # the stations' tx may not reach the watcher (peers need not route for each other)
        assert [x for x in seen if "/rx/" in x[0]] == [x for x in got if "/rx/" in x[0]]
    assert len(records) == 4 * N and all(r.delivered for r in records)


def test_a_station_of_nodes_with_different_send_periods_batches_the_nodes_that_send() -> None:
    """A station hosting auv1 (steps 2, 7, 12, ...) and auv3 (0, 3, 6, ...) sends a batch at each
    step at which one of them sends, with an entry for each node that sends then (in plan order),
    none at the other steps; the deliveries are the plan's."""
    cfg = {"topology": [["auv1", "auv2"], ["auv2", "auv3"]], "delay": 0.3,
           "send": {"periods": {"auv1": 0.5, "auv3": 0.3}, "offsets": {"auv1": 0.2}}}
    plan = plan_from_config(cfg, NODES, H)
    steps = 40
    values = {n: [float(k) + 0.125 * i for k in range(steps)] for i, n in enumerate(NODES)}
    hosted = {"pair": ["auv1", "auv3"], "middle": ["auv2"]}
    records: list[MessageRecord] = []
    with one_session(plan, hosted, records.append) as rig:
        tx = rig.session.declare_subscriber(f"cpf/{rig.run_id}/net/tx/pair", zenoh.handlers.FifoChannel(1024))
        seen = set()
        for k in range(steps):
            for st in rig.stations.values():
                st.send(k, {n: values[n][k] for n in st.ports})
            rig.emulator.pump(until_step=k, timeout=5.0)
            for st in rig.stations.values():
                for dst, got in st.receive(k, timeout=5.0).items():
                    for src, (value, send_step) in got.items():
                        assert value == values[src][send_step]
                        seen.add((src, dst, send_step, k))
        rig.emulator.pump(until_step=steps - 1 + plan.min_delay_steps, timeout=5.0)
        batches = [m.payload.to_bytes() for m in iter(tx.try_recv, None)]
        tx.undeclare()
        published = {n: p.published for n, p in rig.ports.items()}
    sends = {n: set(plan.send_schedule(n).steps(0, steps)) for n in ("auv1", "auv3")}
    union = sorted(sends["auv1"] | sends["auv3"])
    assert sends["auv1"] & sends["auv3"]            # a step both send (12, 27): two entries
    assert len(union) < steps                       # steps neither sends: no batch
    assert [int.from_bytes(b[:8], "little") for b in batches] == union
    for step, batch in zip(union, batches):
        nodes = [n for n in ("auv1", "auv3") if step in sends[n]]
        m = len(nodes)
        assert len(batch) == tx_size(m), step
        fields = struct.unpack(f"<q{m}B{m}d", batch[:-TAG_BYTES])
        assert fields[1:1 + m] == (255,) * m          # nodes that send every opportunity
        assert list(fields[1 + m:]) == [values[n][step] for n in nodes]
    assert published == {"auv1": len(sends["auv1"]), "auv2": steps, "auv3": len(sends["auv3"])}
    assert seen == {d for d in predicted(plan, steps) if d[3] < steps}
    assert len(records) == sum(len(plan.out_links(n)) * len(list(plan.send_schedule(n).steps(0, steps)))
                               for n in NODES)


def test_a_replayed_batch_is_dropped_and_counted_each_way(capsys) -> None:
    """A genuine tx batch and a genuine rx batch, put again from another session: the emulator
    drops the tx batch (its step again), the station the rx batch (its watermark again), each
    counted on its key; the run goes on as if nothing happened."""
    plan = plan_from_config({"topology": [["auv1", "auv2"], ["auv2", "auv3"]], "delay": 0.5}, NODES, H)
    records: list[MessageRecord] = []
    rid = run_id()
    base = f"cpf/{rid}/net"

    def values(k: int) -> dict[str, float]:
        return {n: k + 0.25 * i for i, n in enumerate(NODES)}

    def expected(k: int) -> dict[str, dict[str, tuple[float, int]]]:   # 5 steps late, every step
        return {dst: {src: (values(k - 5)[src], k - 5) for src in plan.in_sources(dst)} if k >= 5 else {}
                for dst in NODES}

    with InProcessNetwork(rid, plan, records.append, timeout=5.0) as net:
        wire = net.session.declare_subscriber(f"{base}/**", zenoh.handlers.FifoChannel(1024))
        for k in range(10):
            assert net.exchange(k, values(k)) == expected(k)
        genuine = drain(wire)
        wire.undeclare()
        tx2 = next(p for k, p in genuine if k == f"{base}/tx/local" and int.from_bytes(p[:8], "little") == 2)
        rx_first = next(p for k, p in genuine if k == f"{base}/rx/local")
        before = list(records)
        with zenoh.open(peer_config(connect=[net.endpoint])) as replayer:
            pubs = [(replayer.declare_publisher(f"{base}/tx/local"), tx2),
                    (replayer.declare_publisher(f"{base}/rx/local"), rx_first)]
            deadline = time.monotonic() + 10.0   # only guards a hang
            while not all(pub.matching_status.matching for pub, _ in pubs):   # the emulator, the station
                assert time.monotonic() < deadline, "the replayer never matched"
                time.sleep(0.005)
            for pub, payload in pubs:
                pub.put(payload)
            while set(net.intrusions.keys) != {f"{base}/tx/local", f"{base}/rx/local"}:
                assert time.monotonic() < deadline, net.intrusions.keys
                net.emulator.pump()
                net.stations["local"].receive(9)
                time.sleep(0.005)
            for pub, _ in pubs:
                pub.undeclare()
        assert net.intrusions.keys == {f"{base}/tx/local": 1, f"{base}/rx/local": 1}
        assert records == before
        for k in range(10, 20):
            assert net.exchange(k, values(k)) == expected(k)
        net.drain(19)
    err = capsys.readouterr().err
    assert f"dropped a sample on {base}/tx/local: step 2 again after step 9 (a replay)" in err
    w0 = rx_batch(rx_first)[0]
    assert f"dropped a sample on {base}/rx/local: watermark {w0} after " in err and "(a replay)" in err
    assert [(r.send_step, r.src, r.dst, r.delivered, r.deliver_step) for r in records] == [
        (k, src, dst, True, k + 5) for k in range(20) for src in NODES for dst in NODES if (src, dst) in plan.links]


@pytest.mark.parametrize(("station", "step", "nodes", "sent"), [
    ("pair", 0, ["auv3"], ["auv1", "auv3"]),   # auv1 first sends at 2
    ("pair", 2, ["auv1"], ["auv1", "auv3"]),   # auv3 does not send at 2
    ("middle", 0, ["auv2"], []),               # no entry at all
])
def test_a_batch_of_the_wrong_size_from_a_genuine_station_is_a_protocol_error(
        station: str, step: int, nodes: list[str], sent: list[str]) -> None:
    """Signed with the run's key (so from a station of the run), a batch whose entries are not
    those of the station's nodes that send at its step is a NetworkProtocolError naming the
    station, the step and the nodes expected; unsigned, the same bytes are only counted."""
    cfg = {"topology": [["auv1", "auv2"], ["auv2", "auv3"]],
           "send": {"periods": {"auv1": 0.5, "auv3": 0.3}, "offsets": {"auv1": 0.2}}}
    plan = plan_from_config(cfg, NODES, H)   # auv1 at 2, 7, ...; auv2 every step; auv3 at 0, 3, ...
    with one_session(plan, {"pair": ["auv1", "auv3"], "middle": ["auv2"]}) as rig:
        if step == 2:   # the steps before, as they should be
            rig.stations["pair"].send(0, {"auv1": 1.0, "auv3": 3.0})
            for k in range(2):
                rig.stations["middle"].send(k, {"auv2": 2.0})
            assert rig.emulator.pump(until_step=1, timeout=2.0) == 1
        m = len(sent)
        body = struct.pack(f"<q{m}B{m}d", step, *(255,) * m, *(1.0,) * m)
        key = f"cpf/{rig.run_id}/net/tx/{station}"
        rig.session.put(key, body)                              # no tag: a stranger's
        rig.session.put(key, body + bytes(TAG_BYTES))           # a wrong tag
        rig.emulator.pump()
        assert rig.emulator.intrusions.keys == {key: 2}
        rig.session.put(key, rig.key.sign(key, body))
        expected = 8 + len(nodes) * 9
        with pytest.raises(NetworkProtocolError, match=re.escape(
                f"station {station!r}'s batch of step {step} is {len(body)} bytes, expected {expected}: "
                f"an entry for each of {nodes}")):
            rig.emulator.pump(until_step=step, timeout=2.0)


def _held_run(plan, hold_every: int | None, steps: int):
    """Records, deliveries and tx samples of `steps` steps of a 3-node one-station run on one
    session; with `hold_every` the station holds its batches and flushes every `hold_every` steps
    (as a `cpf node` does between replies). The emulator is pumped by a thread of its own, as by
    the master's loop elsewhere."""
    records: list[MessageRecord] = []
    with one_session(plan, {"local": list(NODES)}, records.append) as rig:
        sub = rig.session.declare_subscriber(f"cpf/{rig.run_id}/net/tx/**", zenoh.handlers.FifoChannel(1 << 16))
        station = rig.stations["local"]
        delivered = []
        stop = threading.Event()

        def pump() -> None:
            while not stop.is_set():
                rig.emulator.pump()
                time.sleep(0.0005)
        pumper = threading.Thread(target=pump, daemon=True)
        pumper.start()
        try:
            for k in range(steps):
                station.send(k, {n: float(k) + 0.25 * i for i, n in enumerate(NODES)}, hold=hold_every is not None)
                if hold_every is not None and (k + 1) % hold_every == 0:
                    station.flush()
                delivered.append(station.receive(k, timeout=5.0))   # flushes first when it must wait
            station.flush()
        finally:
            stop.set()
            pumper.join(timeout=10)
        rig.emulator.pump(until_step=steps - 1 + plan.min_delay_steps, timeout=5.0)
        tx = drain(sub)
        sub.undeclare()
        return records, delivered, tx


@pytest.mark.parametrize("delay", [0.0, 0.5, 2.0])
def test_held_batches_travel_in_one_sample_and_change_nothing(delay: float) -> None:
    """A station that holds its batches (a `cpf node` between two replies) puts several steps in
    one tx sample; the emulator reads them one after the other: the same records and deliveries as
    a batch a sample, every step once and in order. A receive that must wait for the watermark
    flushes what is held first (else the run would wait for itself): with zero delay every step
    waits, so every step's batch leaves alone; with a delay longer than what is held nobody waits
    and the samples are the flushes."""
    plan = plan_from_config({"topology": [["auv1", "auv2"], ["auv2", "auv3"]], "delay": delay}, NODES, H)
    steps, batch = 40, tx_size(3) - TAG_BYTES
    plain, held = _held_run(plan, None, steps), _held_run(plan, 8, steps)
    assert held[0] == plain[0] and held[1] == plain[1]
    assert [len(p) for _, p in plain[2]] == [tx_size(3)] * steps
    sizes = [(len(p) - TAG_BYTES) // batch for _, p in held[2]]
    assert all((len(p) - TAG_BYTES) % batch == 0 for _, p in held[2]) and sum(sizes) == steps
    steps_sent = [struct.unpack_from("<q", p, i * batch)[0] for _, p in held[2] for i in range((len(p) - TAG_BYTES) // batch)]
    assert steps_sent == list(range(steps))
    if delay == 0.0:
        assert sizes == [1] * steps
    elif delay * 10 > 8 + 1:   # h = 0.1 s: more steps of delay than are held
        assert len(sizes) < steps and max(sizes) <= 8


def test_a_replayed_sample_of_held_batches_is_dropped_and_counted() -> None:
    plan = plan_from_config({"topology": [["auv1", "auv2"], ["auv2", "auv3"]], "delay": 0.5}, NODES, H)
    records: list[MessageRecord] = []
    with one_session(plan, {"local": list(NODES)}, records.append) as rig:
        sub = rig.session.declare_subscriber(f"cpf/{rig.run_id}/net/tx/**", zenoh.handlers.FifoChannel(1024))
        station = rig.stations["local"]
        for k in range(6):
            station.send(k, {n: 1.0 for n in NODES}, hold=True)
        station.flush()
        rig.emulator.pump(until_step=5, timeout=5.0)
        (key, sample), = drain(sub)
        n_records = len(records)
        rig.session.put(key, sample)   # a copy of the genuine six-step sample
        station.send(6, {n: 2.0 for n in NODES})
        rig.emulator.pump(until_step=6, timeout=5.0)
        assert rig.emulator.intrusions.keys == {key: 1}
        assert [r.value for r in records[n_records:]] == [2.0] * 4   # step 6 only, once
        sub.undeclare()
