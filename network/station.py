"""A process's side of the emulated network: the ports of the plan nodes it hosts, one sample
each way per step (the batches of network/wire.py).

A :class:`Station` sends, at each step, one signed batch with the value (and the reason code, and
with an acoustic channel the position) of every hosted node that reports at that step, and reads
one signed batch back per watermark: the deliveries due to its nodes and the watermark that says
the step is complete.  What a node then sees of a delivery (the newest per source, kept while
fresh) is the node's own :class:`Port`: no Zenoh in it.  The emulator's batches arrive in order
(network/emulator.py), so one whose watermark does not grow is a replay and dropped.
"""

from __future__ import annotations

import heapq
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass

import zenoh

from network.auth import Intrusions, RunKey
from network.plan import EVERY_STEP, SendSchedule
from network.trigger import REASONS, REQUEST, SendGate
from network.wire import (
    HELLO_PERIOD_S,
    RX_ENTRY,
    RX_HEAD,
    UNGATED,
    Entities,
    NetworkTimeout,
    chunk,
    key_ack,
    key_hello,
    key_rx,
    key_tx,
    pause,
    poll_until,
    publisher,
    subscriber,
    tx_batch,
)


@dataclass(eq=False)
class Port:
    """One hosted plan node: what it listens to, when it sends, what it has received.

    ``send_schedule``: when it publishes (a gate's opportunities without an acoustic channel);
    ``gate`` (network/trigger.py): its law says when to send. ``freshness_steps``: how long a
    delivery keeps its source present (see :meth:`fresh`)."""

    name: str
    sources: tuple[str, ...]
    send_schedule: SendSchedule = EVERY_STEP
    gate: SendGate | None = None
    freshness_steps: int = 1
    published: int = 0     # messages sent

    def __post_init__(self) -> None:
        chunk(self.name, "port name")
        self.sources = tuple(self.sources)
        if isinstance(self.freshness_steps, bool) or self.freshness_steps < 1:
            raise ValueError(f"freshness_steps must be >= 1, got {self.freshness_steps}")
        self._pending: list[tuple[int, int, str, float]] = []   # heap by deliver_step
        self._newest: dict[str, tuple[int, int, float]] = {}    # src -> (send, deliver, value)
        self._listens = frozenset(self.sources)

    def deliver(self, src: str, send_step: int, deliver_step: int, value: float) -> None:
        if src in self._listens:   # a source this port does not report is dropped here
            heapq.heappush(self._pending, (deliver_step, send_step, src, value))

    def fresh(self, step: int) -> dict[str, tuple[float, int]]:
        """``{src: (value, send_step)}``: for each source the newest delivered message (by send
        step) with deliver_step <= step, while ``step - deliver_step < freshness_steps``."""
        pending, newest = self._pending, self._newest
        while pending and pending[0][0] <= step:
            deliver_step, send_step, src, value = heapq.heappop(pending)
            cur = newest.get(src)
            if cur is None or send_step > cur[0]:
                newest[src] = (send_step, deliver_step, value)
        fresh = self.freshness_steps
        return {src: (value, send_step) for src, (send_step, deliver_step, value) in newest.items()
                if 0 <= step - deliver_step < fresh}


def _code(code: int) -> int:
    """A triggered node's reason on the wire: a code we do not know is a plain request."""
    return code if not code or code in REASONS else REQUEST


class Station:
    """The ports one process hosts, on one Zenoh session: one batch out per step, one back.

    ``nodes``: the plan's nodes in order (the rx batch's indices). ``key`` is the run's secret;
    refused samples go to ``intrusions`` (a fresh counter unless given). ``sent``: for each gated
    port, whether its message left at the last :meth:`send`.
    """

    def __init__(self, session: zenoh.Session, run_id: str, name: str, ports: Iterable[Port],
                 nodes: Sequence[str], *, key: RunKey, intrusions: Intrusions | None = None) -> None:
        chunk(run_id, "run_id")
        self.name = chunk(name, "station name")
        ports = list(ports)
        if not ports:
            raise ValueError(f"station {name!r} hosts no port")
        unknown = sorted(p.name for p in ports if p.name not in nodes)
        if unknown:
            raise ValueError(f"station {name!r}: ports {unknown} are not nodes of the plan {tuple(nodes)}")
        self.nodes = tuple(nodes)
        # In plan order, the order the emulator reads a batch in.
        self.ports: dict[str, Port] = {p.name: p for p in sorted(ports, key=lambda p: self.nodes.index(p.name))}
        self._key = key
        self.intrusions = Intrusions() if intrusions is None else intrusions
        self._order = tuple(self.ports.values())
        self._names = tuple(self.ports)
        self._gated = tuple((p.name, p.gate) for p in self._order if p.gate is not None)
        self.sent: dict[str, bool] = {name: False for name, _ in self._gated}
        self._every = all(p.send_schedule.every_step for p in self._order)
        # Without a gate the code of every entry is the same: packed from one tuple.
        self._ungated_codes = (UNGATED,) * len(self._order) if not self._gated else None
        self._port_at = {self.nodes.index(n): p for n, p in self.ports.items()}
        self._watermark = -(2**63)
        self._held: list[bytes] = []   # batches sent with hold=True, not yet put (see flush)
        # Called before receive waits for the watermark (after putting the held batches): what
        # the process holds for others goes out before it waits for them.
        self.before_wait: Callable[[], None] | None = None
        self._sign_tx = key.signer(key_tx(run_id, name))
        self._open_rx = key.opener(key_rx(run_id, name))
        self._rx_key = key_rx(run_id, name)
        self._ack_key = key_ack(run_id, name)
        self._hello_payload = key.sign(key_hello(run_id, name), b"")
        self._ready = False
        self._next_hello = 0.0
        self._entities = Entities()
        try:
            self._tx = self._entities.add(publisher(session, key_tx(run_id, name)))
            self._tx_put = self._tx.put
            self._hello = self._entities.add(publisher(session, key_hello(run_id, name)))
            self._rx_sub = self._entities.add(subscriber(session, key_rx(run_id, name)))
            # Declared last: see network/emulator.py.
            self._ack_sub = self._entities.add(subscriber(session, key_ack(run_id, name)))
        except BaseException:
            self._entities.close()
            raise

    @property
    def ready(self) -> bool:
        """True once the handshake with the emulator completed."""
        return self._ready

    @property
    def watermark(self) -> int:
        """The newest watermark received."""
        return self._watermark

    @property
    def published(self) -> int:
        """Messages the station's ports sent so far (one per node and send step, not per link)."""
        return sum(p.published for p in self._order)

    def handshake_poll(self) -> bool:
        """One non-blocking round of the hello/ack exchange; True once acknowledged."""
        if self._ready:
            return True
        while (ack := self._ack_sub.try_recv()) is not None:
            if self._key.open(self._ack_key, ack.payload.to_bytes()) is not None:
                self._ready = True
                # Nobody reads acks any more: a stranger's must not fill the channel.
                self._entities.drop(self._ack_sub)
                return True
            self.intrusions.drop(self._ack_key, "an ack that is not from the run's emulator")
        now = time.monotonic()
        if now >= self._next_hello and self._tx.matching_status.matching:
            self._hello.put(self._hello_payload)
            self._next_hello = now + HELLO_PERIOD_S
        return False

    def handshake(self, timeout: float = 10.0) -> None:
        """Say hello until the emulator acknowledges (for an emulator in another process)."""
        deadline = time.monotonic() + timeout
        polls = 0
        while not self.handshake_poll():
            if time.monotonic() > deadline:
                raise NetworkTimeout(f"station {self.name!r} (ports {', '.join(self._names)}): no ack from the "
                                     f"emulator within {timeout} s")
            pause(polls)
            polls += 1

    def reporting(self, step: int, positions: bool) -> tuple[Port, ...]:
        """The ports with an entry in the batch of ``step``: with positions (an acoustic channel)
        every port, else those whose send schedule has ``step``."""
        if positions or self._every:
            return self._order
        return tuple(p for p in self._order if p.send_schedule.sends(step))

    def send(self, step: int, values: Mapping[str, float],
             positions: Mapping[str, tuple[float, float, float]] | None = None,
             requests: Mapping[str, int] | None = None, *, hold: bool = False) -> None:
        """Publish the batch of ``step`` (call for every step, in order): every hosted port's value
        (and position, for an acoustic channel); ``requests``: every gated port's transmit code.
        ``hold``: keep it for one sample with the next ones (:meth:`flush`; :meth:`receive` flushes
        before it waits), for a process elsewhere that runs ahead of the emulator's needs."""
        codes = self._ungated_codes
        if codes is None:
            codes = self._offer(step, requests or {}, positions is not None)
        if self._every or positions is not None:
            ports = self._order
        else:
            ports = self.reporting(step, False)
            if not ports:
                return
            codes = tuple(codes[i] for i, p in enumerate(self._order) if p in ports)
        fields = [step, *codes]
        fields.extend(values[p.name] for p in ports)
        if positions is not None:
            for p in ports:
                fields.extend(positions[p.name])
        batch = tx_batch(len(ports), positions is not None).pack(*fields)
        if hold or self._held:
            self._held.append(batch)
            if not hold:
                self.flush()
        else:
            self._tx_put(self._sign_tx(batch))
        for p, code in zip(ports, codes):
            if code:
                p.published += 1

    def flush(self) -> None:
        """Put the held batches, in order, as one sample."""
        if self._held:
            self._tx_put(self._sign_tx(b"".join(self._held)))
            self._held = []

    def _offer(self, step: int, requests: Mapping[str, int], positions: bool) -> tuple[int, ...]:
        """Each port's code at ``step``: a gate is offered its law's request every step."""
        missing = sorted(name for name, _ in self._gated if name not in requests)
        if missing:
            raise ValueError(f"station {self.name!r} at step {step}: no transmit request from {missing}")
        sent = self.sent
        codes = []
        for p in self._order:
            if p.gate is None:
                codes.append(UNGATED)
                continue
            code = _code(p.gate.offer(step, requests[p.name]))
            # Without a channel only a schedule step is an opportunity (the gate's own test).
            sent[p.name] = bool(code)
            codes.append(code)
        return tuple(codes)

    def _poll_rx(self) -> None:
        recv, open_ = self._rx_sub.try_recv, self._open_rx
        nodes, port_at = self.nodes, self._port_at
        while (sample := recv()) is not None:
            payload = open_(sample.payload.to_bytes())
            if payload is None or len(payload) < RX_HEAD.size or (len(payload) - RX_HEAD.size) % RX_ENTRY.size:
                self.intrusions.drop(self._rx_key, "missing or wrong tag")
                continue
            (w,) = RX_HEAD.unpack_from(payload)
            if w <= self._watermark:   # the emulator's watermarks only grow
                self.intrusions.drop(self._rx_key, f"watermark {w} after {self._watermark} (a replay)")
                continue
            self._watermark = w
            for dst, src, send_step, deliver_step, value in RX_ENTRY.iter_unpack(payload[RX_HEAD.size:]):
                port_at[dst].deliver(nodes[src], send_step, deliver_step, value)

    def receive(self, step: int, timeout: float = 10.0) -> dict[str, dict[str, tuple[float, int]]]:
        """``{port: {src: (value, send_step)}}`` of the fresh deliveries at ``step`` (see
        :meth:`Port.fresh`), once the emulator's watermark reaches ``step``; raises
        :class:`NetworkTimeout` after ``timeout`` s."""
        self._poll_rx()   # always: an undrained channel would eventually stall the emulator
        if self._watermark < step:
            self.flush()   # the watermark may wait for a batch held here
            if self.before_wait is not None:
                self.before_wait()
        if self._watermark < step and not poll_until(self._poll_rx, lambda: self._watermark >= step, timeout):
            raise NetworkTimeout(
                f"station {self.name!r} (ports {', '.join(self._names)}): no watermark >= step {step} from the "
                f"emulator within {timeout} s (last watermark seen: {self._watermark})"
            )
        return {p.name: p.fresh(step) for p in self._order}

    def close(self) -> None:
        """Undeclare every publisher and subscriber (idempotent; the session stays open)."""
        self._entities.close()


def connect_all(emulator, stations: Iterable[Station], timeout: float = 10.0) -> None:
    """Handshake in one thread: afterwards every station's tx reaches the emulator and back."""
    pending = list(stations)
    deadline = time.monotonic() + timeout
    polls = 0
    while True:
        emulator.serve_handshake()
        pending = [s for s in pending if not s.handshake_poll()]
        if not pending:
            return
        if time.monotonic() > deadline:
            names = ", ".join(s.name for s in pending)
            raise NetworkTimeout(f"handshake: station(s) {names} not acknowledged within {timeout} s")
        pause(polls)
        polls += 1
