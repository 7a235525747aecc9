"""The network emulator: a Zenoh relay that delivers messages in simulation time.

The emulator knows messages, links and schedules, never FMUs or vehicles. Every plan node
publishes one message at each step of its send schedule (every step unless the plan says
otherwise), through the *station* of its process (network/station.py), which batches its
nodes' messages of a step into one sample; the :class:`Emulator` decides each directed link
with the :class:`NetworkPlan` and sends each station one sample back per watermark: the
deliveries due to its nodes, stamped with the step they are due at, and the watermark.
Nothing here reads the wall clock to decide anything: wall time only bounds how
long we wait for a message before calling it lost.  The key space and payloads are
in network/wire.py; every sample is tagged with the run's key (network/auth.py),
and a sample that fails its tag, or repeats a step already processed, is dropped
and counted in ``intrusions``.

Ordering: one Zenoh session sends everything over one reliable link with one
priority, so a receiver sees samples in publication order, across keys too
(and a subscriber on the publisher's own session gets each sample inside put).
The handshake relies on declaration order:

- a station declares its rx subscriber *before* its ack subscriber, so an
  ack arriving proves the emulator already routes rx to it;
- the emulator declares its tx subscriber *before* its hello subscriber, and a
  station only says hello once its tx publisher has a match, so a hello arriving
  proves the station's tx reaches the emulator.

Watermark: a station sends a batch at each step at which one of its nodes sends, in order;
the batch of step ``L`` holds every message of its nodes of that step. Once the emulator has
processed station s's batch of step ``L_s``, s's messages of every step up to ``C_s =
next_s(L_s + 1) - 1`` are complete (``next_s``: the first step at which one of its nodes sends;
``C_s = next_s(0) - 1`` before its first batch), and no future delivery can be due before
``min_s C_s + 1 + min_delay``: ``W = min_s C_s + min_delay``. A station gets its deliveries and
W in one sample, sent when W grows (with every delivery decided so far, also those due later): one
per step.
With a delay of at least one step W runs ahead of the receivers and nobody waits; with zero
delay every step costs one loopback round trip.

Acoustic channel (``plan.channel``, network/acoustic/): every node reports its value and position
every step; the MAC, not the ports, decides when a node transmits, and
network/acoustic/engine.py decides each packet once every node's reports up to the step before
its delivery are in. A delivery is at least one step after its send step, so the watermark is
``min_s L_s + 1`` and the argument above holds unchanged.

Event-triggered senders (network/trigger.py) report each opportunity with a reason code;
an opportunity reported silent (code 0) completes its step like a message
but is no message: no delivery and no record. Records of a triggered message carry its reason.

Records: ``on_record`` gets one :class:`MessageRecord` per message and link in a
canonical order, by (send step, sender in plan order, receiver), whatever order
the senders' samples arrived in, so a run's log does not depend on timing.
Records of steps not yet complete for every sender are held back; ``close()``
hands over any still held.
"""

from __future__ import annotations

import bisect
import json
import operator
import struct
import time
from collections.abc import Callable, Iterable, Mapping, Sequence

import zenoh

from network.acoustic.engine import ChannelEngine
from network.auth import Intrusions, RunKey
from network.schedule import NetworkPlan, SendSchedule
from network.trigger import reason_name
from network.wire import (
    RX_ENTRY,
    RX_HEAD,
    UNGATED,
    Entities,
    MessageRecord,
    NetworkProtocolError,
    NetworkTimeout,
    chunk,
    key_ack,
    key_hello,
    key_roster,
    key_rx,
    key_tx,
    pause,
    poll_until,
    publisher,
    subscriber,
    tx_batch,
)

_NAN = float("nan")


class _Node:
    """A sender as the emulator sees it: its place in the plan and its outgoing links, each
    (the receiving station's pending deliveries, the receiver's index, decide(send_step) ->
    deliver_step | None, receiver name)."""

    __slots__ = ("name", "index", "schedule", "outs")

    def __init__(self, name: str, index: int, schedule: SendSchedule) -> None:
        self.name, self.index, self.schedule = name, index, schedule
        self.outs: list[tuple[list[bytes], int, Callable[[int], int | None], str]] = []


class _Station:
    """One station of the run: its nodes (in plan order), where its batches stand, its rx key."""

    __slots__ = ("name", "nodes", "every", "open", "put", "sign", "pending", "last", "complete")

    def __init__(self, name: str, nodes: tuple[_Node, ...], every: bool) -> None:
        self.name, self.nodes, self.every = name, nodes, every
        self.pending: list[bytes] = []   # packed deliveries to its nodes, until the watermark grows
        self.last = -1                   # the step of its last batch processed

    def next_send(self, step: int) -> int:
        """The first step >= step at which one of its nodes sends."""
        return step if self.every else min(n.schedule.next_send(step) for n in self.nodes)

    def reporting(self, step: int) -> tuple[_Node, ...]:
        return self.nodes if self.every else tuple(n for n in self.nodes if n.schedule.sends(step))


class Emulator:
    """Relays the stations' batches to their receivers according to a :class:`NetworkPlan`.

    ``stations``: station name -> the plan nodes it hosts (every node of the plan exactly once).
    ``on_record`` is called with each record; if it has an ``extend(records)`` method too
    (cosim.engine.recorder.NetworkLog), that gets each step's records at once instead. ``key`` is the run's secret: samples are signed and checked with it; those that fail go to
    ``intrusions`` (a fresh counter unless one is given)."""

    def __init__(
        self,
        session: zenoh.Session,
        run_id: str,
        plan: NetworkPlan,
        stations: Mapping[str, Sequence[str]],
        on_record: Callable[[MessageRecord], None],
        *,
        key: RunKey,
        intrusions: Intrusions | None = None,
    ) -> None:
        self._run_id = chunk(run_id, "run_id")
        self._session = session
        self._plan = plan
        self._key = key
        self.intrusions = Intrusions() if intrusions is None else intrusions
        self._hosted = _check_stations(plan, stations)
        self._on_record = on_record
        self._on_records = getattr(on_record, "extend", None)
        self._min_delay = plan.min_delay_steps
        self._channel = plan.channel is not None
        index = {n: i for i, n in enumerate(plan.nodes)}
        self._nodes = {n: _Node(n, index[n], plan.send_schedule(n)) for n in plan.nodes}
        self._stations: dict[str, _Station] = {}
        for name, hosted in self._hosted.items():
            nodes = tuple(self._nodes[n] for n in sorted(hosted, key=index.__getitem__))
            every = self._channel or all(n.schedule.every_step for n in nodes)
            self._stations[name] = _Station(name, nodes, every)
        self._station_of = {n: st for st in self._stations.values() for n in (x.name for x in st.nodes)}
        for st in self._stations.values():
            st.complete = st.next_send(0) - 1   # every message of the station up to this step is processed
        self._watermark = min(st.complete for st in self._stations.values()) + self._min_delay
        self._held: list[tuple[int, object, MessageRecord]] = []  # (send_step, order within it, record)
        self._engine = ChannelEngine(plan, plan.nodes) if self._channel else None
        # One station's batches come in step order, its nodes in plan order: its records are in
        # canonical order as made.  Several stations' batches of a step arrive in any order.
        self._sort = self._channel or len(self._stations) > 1
        self._published: int | None = None
        self._hellos: set[str] = set()
        self._entities = Entities()
        try:
            self._declare(session, run_id, plan)
        except BaseException:
            self._entities.close()
            raise

    def _declare(self, session: zenoh.Session, run_id: str, plan: NetworkPlan) -> None:
        key = self._key
        if not self._channel:   # the channel decides, no link decider
            for src, node in self._nodes.items():
                for link in plan.out_links(src):
                    dst = self._station_of[link.dst]
                    node.outs.append((dst.pending, self._nodes[link.dst].index, plan.decider(src, link.dst), link.dst))
        # tx key string -> station: no parsing and no lookups by name in the loop.
        self._routes: dict[str, _Station] = {}
        for name, st in self._stations.items():
            rx = key_rx(run_id, name)
            st.put = self._entities.add(publisher(session, rx)).put
            st.sign = key.signer(rx)
            st.open = key.opener(key_tx(run_id, name))
            self._routes[key_tx(run_id, name)] = st
        roster = json.dumps({"nodes": list(plan.nodes), "stations": self._hosted}).encode()
        self._entities.add(session.declare_queryable(key_roster(run_id),
                                                     lambda query: query.reply(key_roster(run_id), roster)))
        # Declared before the hello subscriber: see the module docstring.
        self._tx_sub = self._entities.add(subscriber(session, key_tx(run_id, "*")))
        self._hello_sub = self._entities.add(subscriber(session, key_hello(run_id, "*")))

    @property
    def watermark(self) -> int:
        """Every delivery with deliver_step <= watermark has been published."""
        return self._watermark

    @property
    def hellos(self) -> frozenset[str]:
        """Names of the stations that said hello so far."""
        return frozenset(self._hellos)

    def serve_handshake(self) -> frozenset[str]:
        """Acknowledge every pending hello of the run; return the names seen so far."""
        recv = self._hello_sub.try_recv
        while (sample := recv()) is not None:
            hello = str(sample.key_expr)
            name = hello.rsplit("/", 1)[-1]
            if name not in self._stations or self._key.open(hello, sample.payload.to_bytes()) is None:
                self.intrusions.drop(hello, "a hello that is not from a station of the run")
                continue
            self._hellos.add(name)
            ack = key_ack(self._run_id, name)
            self._session.put(ack, self._key.sign(ack, b""), congestion_control=zenoh.CongestionControl.BLOCK)
        return frozenset(self._hellos)

    def await_stations(self, names: Iterable[str], timeout: float = 10.0) -> None:
        """Serve hellos until every named station said hello (for stations in other processes)."""
        wanted = set(names)
        deadline = time.monotonic() + timeout
        polls = 0
        while not wanted <= self.serve_handshake():
            if time.monotonic() > deadline:
                missing = ", ".join(sorted(wanted - self._hellos))
                raise NetworkTimeout(f"emulator: no hello from station(s) {missing} within {timeout} s")
            pause(polls)
            polls += 1

    def _batches(self, sample) -> list[tuple[_Station, int, tuple[_Node, ...], tuple]]:
        """(station, step, its nodes in the batch, fields) of each batch of a tx sample of the run
        with a right tag, the next ones of its station; a forged or replayed sample is dropped and
        counted (no batch)."""
        key = str(sample.key_expr)
        st = self._routes.get(key)
        if st is None:
            self.intrusions.drop(key, "no station of the run publishes there")
            return []
        payload = st.open(sample.payload.to_bytes())
        if payload is None or len(payload) < 8:
            self.intrusions.drop(key, "missing or wrong tag")
            return []
        batches, at, previous = [], 0, None
        while at < len(payload):
            (step,) = _STEP.unpack_from(payload, at)
            if not at and step <= st.last:  # signed, so a copy of a sample already relayed
                self.intrusions.drop(key, f"step {step} again after step {st.last} (a replay)")
                return []
            expected = st.next_send(st.complete + 1)
            if step != expected:
                if previous is not None:   # what follows a batch is no batch: that batch's size is wrong
                    self._wrong_size(st, *previous, len(payload) - previous[2])
                raise NetworkProtocolError(
                    f"emulator: station {st.name!r} sent step {step} after step {st.last}, expected step {expected} "
                    f"(a batch at each step at which one of its nodes sends, once, in order)")
            nodes = st.reporting(step)
            layout = tx_batch(len(nodes), self._channel)
            if len(payload) - at < layout.size:
                self._wrong_size(st, step, nodes, at, len(payload) - at)
            batches.append((st, step, nodes, layout.unpack_from(payload, at)))
            previous = (step, nodes, at)
            at += layout.size
            st.last = step
            st.complete = step if st.every else st.next_send(step + 1) - 1
        return batches

    def _wrong_size(self, st: _Station, step: int, nodes: tuple[_Node, ...], at: int, size: int) -> None:
        raise NetworkProtocolError(
            f"emulator: station {st.name!r}'s batch of step {step} is {size} bytes, expected "
            f"{tx_batch(len(nodes), self._channel).size}: an entry for each of {[n.name for n in nodes]}"
            + (" with its position (an acoustic channel needs every node's position every step)"
               if self._channel else ""))

    def _drain(self) -> None:
        recv = self._tx_sub.try_recv
        got = False
        while (sample := recv()) is not None:
            for batch in self._batches(sample):
                got = True
                if self._engine is not None:
                    self._report(*batch)
                else:
                    self._relay(*batch)
        if got:
            done = min(st.complete for st in self._stations.values())
            if self._engine is not None:
                self._publish_decided(self._engine.advance(done))
                self._watermark = done + 1
                self._release(self._engine.settled)
            else:
                self._watermark = done + self._min_delay
                self._release(done)
        if self._published is None or self._watermark > self._published:
            # The deliveries due by the watermark and the watermark, one sample per station.
            head = RX_HEAD.pack(self._watermark)
            for st in self._stations.values():
                st.put(st.sign(head + b"".join(st.pending)))
                st.pending.clear()
            self._published = self._watermark

    def _relay(self, st: _Station, step: int, nodes: tuple[_Node, ...], fields: tuple) -> None:
        """A schedule plan's batch: each message decided on each of its sender's links."""
        held, pack, record = self._held, RX_ENTRY.pack, MessageRecord
        m = len(nodes)
        for j, node in enumerate(nodes):
            code, value, src, index = fields[1 + j], fields[1 + m + j], node.name, node.index
            if code == UNGATED:
                for pending, dst_i, decide, dst in node.outs:
                    deliver = decide(step)
                    if deliver is None:
                        held.append((step, index, record(step, src, dst, value, False, None)))
                    else:
                        pending.append(pack(dst_i, index, step, deliver, value))
                        held.append((step, index, record(step, src, dst, value, True, deliver)))
            elif code:   # a triggered message: its records carry the reason; 0 is a silent opportunity
                reason = reason_name(code)
                for pending, dst_i, decide, dst in node.outs:
                    deliver = decide(step)
                    if deliver is not None:
                        pending.append(pack(dst_i, index, step, deliver, value))
                    held.append((step, index, record(step, src, dst, value, deliver is not None, deliver,
                                                     "", _NAN, _NAN, _NAN, _NAN, reason)))

    def _report(self, st: _Station, step: int, nodes: tuple[_Node, ...], fields: tuple) -> None:
        """An acoustic channel's batch: every node's value and position to the channel engine."""
        m = len(nodes)
        report = self._engine.report
        for j, node in enumerate(nodes):
            code = fields[1 + j]
            at = 1 + 2 * m + 3 * j
            report(node.name, step, fields[1 + m + j], fields[at:at + 3], None if code == UNGATED else code)

    def _publish_decided(self, decided, publish: bool = True) -> None:
        held, pack, nodes, station_of = self._held, RX_ENTRY.pack, self._nodes, self._station_of
        for order, record in decided:
            if publish and record.delivered:
                station_of[record.dst].pending.append(
                    pack(nodes[record.dst].index, nodes[record.src].index, record.send_step, record.deliver_step,
                         record.value))
            held.append((order[0], order[1:], record))

    def _release(self, done: int | None) -> None:
        """Hand the held records of send steps <= ``done`` (all if None) to on_record, in order."""
        held = self._held
        if not held:
            return
        if self._sort:   # stable: a message's links stay in receiver order
            held.sort(key=_record_order)
        if done is None or held[-1][0] <= done:
            ready, self._held = held, []
        else:
            cut = bisect.bisect_right(held, done, key=_send_step_of)
            ready, self._held = held[:cut], held[cut:]
        if self._on_records is not None:
            self._on_records([record for _, _, record in ready])
            return
        on_record = self._on_record
        for _, _, record in ready:
            on_record(record)

    def pump(self, until_step: int | None = None, timeout: float = 10.0) -> int:
        """Relay every available batch; with ``until_step``, wait until the watermark reaches it.

        Returns the watermark. Raises :class:`NetworkTimeout` naming the stations whose
        batches are missing if ``until_step`` is not reached within ``timeout`` s.
        """
        self._drain()
        self.serve_handshake()  # a station elsewhere may still be waiting for its ack
        if until_step is None or self._watermark >= until_step:
            return self._watermark
        if not poll_until(self._drain, lambda: self._watermark >= until_step, timeout):
            self.serve_handshake()
            needed = until_step - (1 if self._channel else self._min_delay)
            missing = ", ".join(f"{st.name} (nodes {', '.join(n.name for n in st.nodes)}; last step {st.last})"
                                for st in self._stations.values() if st.complete < needed)
            raise NetworkTimeout(
                f"emulator: the batch of step {needed} missing from station(s) {missing} "
                f"after {timeout} s (needed for watermark >= {until_step})"
            )
        return self._watermark

    def close(self) -> None:
        """Hand over held records, undeclare everything (idempotent; the session stays open)."""
        try:
            if self._engine is not None:   # packets still in the water at the end
                self._publish_decided(self._engine.flush(), publish=False)   # due after the run
            self._release(None)
        finally:
            self._entities.close()


def _check_stations(plan: NetworkPlan, stations: Mapping[str, Sequence[str]]) -> dict[str, list[str]]:
    """``stations`` as plain lists, if they host every node of the plan exactly once."""
    if not stations:
        raise ValueError("the emulator needs at least one station")
    hosted: dict[str, list[str]] = {}
    where: dict[str, str] = {}
    for name, nodes in stations.items():
        chunk(name, "station name")
        hosted[name] = list(nodes)
        if not hosted[name]:
            raise ValueError(f"station {name!r} hosts no node")
        for node in hosted[name]:
            if node not in plan.nodes:
                raise ValueError(f"station {name!r} hosts {node!r}, not a node of the plan {plan.nodes}")
            if node in where:
                raise ValueError(f"node {node!r} is hosted by two stations, {where[node]!r} and {name!r}")
            where[node] = name
    missing = [n for n in plan.nodes if n not in where]
    if missing:
        raise ValueError(f"node(s) {missing} of the plan are hosted by no station")
    return hosted


_STEP = struct.Struct("<q")   # the step at the head of each tx batch
_record_order = operator.itemgetter(0, 1)  # (send step, sender index) of a held record
_send_step_of = operator.itemgetter(0)
