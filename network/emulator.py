"""The network emulator: a Zenoh relay that delivers messages in simulation time.

The emulator knows messages, links and schedules, never FMUs or vehicles. Every
participant (a :class:`Port`) publishes one message at each step of its send
schedule (every step unless the plan says otherwise); the :class:`Emulator`
decides each directed link with the :class:`NetworkPlan` and republishes the
delivered messages to their receivers, stamped with the step they are due at.
Nothing here reads the wall clock to decide anything: wall time only bounds how
long we wait for a message before calling it lost.

Key space of one run (``<run_id>``, ``<src>``, ``<dst>``, ``<name>`` are single
key chunks); payloads are little-endian ``struct`` formats:

========================================  =======  ==============================================
key                                       payload  meaning
========================================  =======  ==============================================
``cpf/<run_id>/net/tx/<src>``             ``<qd``  (send_step, value): src's message of send_step
``cpf/<run_id>/net/rx/<dst>/<src>``       ``<qqd`` (send_step, deliver_step, value): delivered
``cpf/<run_id>/net/clock``                ``<q``   watermark W: every delivery with
                                                   deliver_step <= W has been published
``cpf/<run_id>/net/hello/<name>``         empty    handshake: port <name> asks to join
``cpf/<run_id>/net/ack/<name>``           empty    handshake: the emulator answers <name>
========================================  =======  ==============================================

Ordering: one Zenoh session sends everything over one reliable link with one
priority, so a receiver sees samples in publication order, across keys too
(and a subscriber on the publisher's own session gets each sample inside put).
Hence a port that has seen clock W also has every rx sample due by W in its
channel, and the handshake can rely on declaration order:

- a port declares rx and clock subscribers *before* its ack subscriber, so an
  ack arriving proves the emulator already routes rx/clock to it;
- the emulator declares its tx subscriber *before* its hello subscriber, and a
  port only says hello once its tx publisher has a match, so a hello arriving
  proves the port's tx reaches the emulator.

Watermark: a sender sends each step of its send schedule, in order, from its
first send step >= 0. Once the emulator has processed sender s's message of
step ``L_s``, s's messages of every step up to ``C_s = next_send_s(L_s + 1) - 1``
are complete (``C_s = next_send_s(0) - 1`` before its first message), and no
future delivery can be due before ``min_s C_s + 1 + min_delay``:
``W = min_s C_s + min_delay``. With a delay of at least one step W runs ahead
of the receivers and nobody waits; with zero delay every step costs one
loopback round trip.

Records: ``on_record`` gets one :class:`MessageRecord` per message and link in a
canonical order, by (send step, sender in plan order, receiver), whatever order
the senders' samples arrived in, so a run's log does not depend on timing.
Records of steps not yet complete for every sender are held back; ``close()``
hands over any still held.
"""

from __future__ import annotations

import bisect
import heapq
import operator
import struct
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from contextlib import ExitStack
from dataclasses import dataclass
from types import TracebackType
from typing import Any

import zenoh

from network.schedule import NetworkPlan, SendSchedule
from network.zenoh_config import free_tcp_port, loopback_endpoint, peer_config

TX = struct.Struct("<qd")
RX = struct.Struct("<qqd")
CLOCK = struct.Struct("<q")

# Big enough that a receiver never fills a channel between two polls: a full
# FIFO channel blocks the Zenoh thread feeding it, and with BLOCK congestion
# control that would stall the publisher too (with the ports on the emulator's
# session, the publisher is the polling thread itself).  Every channel is
# drained each step and holds at most one step's samples.
CHANNEL_CAPACITY = 1 << 16
HELLO_PERIOD_S = 0.005
_SPIN_POLLS = 200  # polls with sleep(0) before falling back to 50 us sleeps
_FORBIDDEN_IN_CHUNK = set("/*$?#")


class NetworkTimeout(TimeoutError):
    """A message or handshake did not arrive in time; the message says who and which step."""


class NetworkProtocolError(RuntimeError):
    """A participant broke the protocol (unknown sender, a step skipped or repeated)."""


@dataclass(frozen=True, slots=True)
class MessageRecord:
    """Fate of one message on one directed link."""

    send_step: int
    src: str
    dst: str
    value: float
    delivered: bool
    deliver_step: int | None


def _chunk(name: str, what: str) -> str:
    if not name or _FORBIDDEN_IN_CHUNK & set(name):
        raise ValueError(f"{what} must be a non-empty key chunk without any of '/*$?#', got {name!r}")
    return name


def key_tx(run_id: str, src: str) -> str:
    return f"cpf/{run_id}/net/tx/{src}"


def key_rx(run_id: str, dst: str, src: str) -> str:
    return f"cpf/{run_id}/net/rx/{dst}/{src}"


def key_clock(run_id: str) -> str:
    return f"cpf/{run_id}/net/clock"


def key_hello(run_id: str, name: str) -> str:
    return f"cpf/{run_id}/net/hello/{name}"


def key_ack(run_id: str, name: str) -> str:
    return f"cpf/{run_id}/net/ack/{name}"


def _publisher(session: zenoh.Session, key: str) -> zenoh.Publisher:
    # BLOCK: DROP (the default) loses samples under load; a lost message would
    # silently change the experiment.
    return session.declare_publisher(
        key,
        congestion_control=zenoh.CongestionControl.BLOCK,
        reliability=zenoh.Reliability.RELIABLE,
    )


def _subscriber(session: zenoh.Session, key: str) -> zenoh.Subscriber:
    # A channel polled at step boundaries: no Python callbacks on Zenoh threads.
    return session.declare_subscriber(key, zenoh.handlers.FifoChannel(CHANNEL_CAPACITY))


def _pause(polls: int) -> None:
    # Yield first (a loopback hop is ~0.1 ms), then sleep briefly to not burn a core.
    time.sleep(0 if polls < _SPIN_POLLS else 50e-6)


class _Entities:
    """Declared publishers/subscribers, undeclared in reverse order exactly once."""

    def __init__(self) -> None:
        self._items: list[Any] = []

    def add(self, entity: Any) -> Any:
        self._items.append(entity)
        return entity

    def close(self) -> None:
        items, self._items = self._items, []
        for entity in reversed(items):
            entity.undeclare()


class Emulator:
    """Relays ``tx`` messages to ``rx`` keys according to a :class:`NetworkPlan`."""

    def __init__(
        self,
        session: zenoh.Session,
        run_id: str,
        plan: NetworkPlan,
        senders: Sequence[str],
        on_record: Callable[[MessageRecord], None],
    ) -> None:
        self._run_id = _chunk(run_id, "run_id")
        self._session = session
        self._plan = plan
        self._senders = tuple(senders)
        if not self._senders:
            raise ValueError("the emulator needs at least one sender")
        if len(set(self._senders)) != len(self._senders):
            raise ValueError(f"duplicate sender names in {self._senders!r}")
        unknown = [s for s in self._senders if s not in plan.nodes]
        if unknown:
            raise ValueError(f"senders {unknown} are not nodes of the plan {plan.nodes}")
        self._on_record = on_record
        self._min_delay = plan.min_delay_steps
        self._send: dict[str, SendSchedule] = {s: plan.send_schedule(s) for s in self._senders}
        self._last = {s: -1 for s in self._senders}  # last step processed per sender
        # Every message of the sender up to this step has been processed.
        self._complete = {s: self._send[s].next_send(0) - 1 for s in self._senders}
        self._watermark = min(self._complete.values()) + self._min_delay
        self._held: list[tuple[int, int, MessageRecord]] = []  # (send_step, sender index, record)
        self._published: int | None = None
        self._hellos: set[str] = set()
        self._entities = _Entities()
        try:
            # tx key string -> (src, index, send schedule, ((dst, decide, rx publisher put), ...)):
            # no parsing and no lookups by name in the loop.
            self._routes: dict[str, tuple[str, int, SendSchedule, tuple[tuple[str, Callable[[int], int | None], Callable[..., None]], ...]]] = {}
            for index, src in enumerate(self._senders):
                _chunk(src, "sender name")
                outs = []
                for link in plan.out_links(src):
                    pub = self._entities.add(_publisher(session, key_rx(run_id, link.dst, src)))
                    outs.append((link.dst, plan.decider(src, link.dst), pub.put))
                self._routes[key_tx(run_id, src)] = (src, index, self._send[src], tuple(outs))
            self._clock = self._entities.add(_publisher(session, key_clock(run_id)))
            # Declared before the hello subscriber: see the module docstring.
            self._tx_sub = self._entities.add(_subscriber(session, key_tx(run_id, "*")))
            self._hello_sub = self._entities.add(_subscriber(session, key_hello(run_id, "*")))
        except BaseException:
            self._entities.close()
            raise

    @property
    def watermark(self) -> int:
        """Every delivery with deliver_step <= watermark has been published."""
        return self._watermark

    @property
    def hellos(self) -> frozenset[str]:
        """Names of the ports that said hello so far."""
        return frozenset(self._hellos)

    def serve_handshake(self) -> frozenset[str]:
        """Acknowledge every pending hello; return the names seen so far."""
        recv = self._hello_sub.try_recv
        while (sample := recv()) is not None:
            name = str(sample.key_expr).rsplit("/", 1)[-1]
            self._hellos.add(name)
            self._session.put(
                key_ack(self._run_id, name), b"", congestion_control=zenoh.CongestionControl.BLOCK
            )
        return frozenset(self._hellos)

    def await_ports(self, names: Iterable[str], timeout: float = 10.0) -> None:
        """Serve hellos until every named port said hello (for ports in other processes)."""
        wanted = set(names)
        deadline = time.monotonic() + timeout
        polls = 0
        while not wanted <= self.serve_handshake():
            if time.monotonic() > deadline:
                missing = ", ".join(sorted(wanted - self._hellos))
                raise NetworkTimeout(f"emulator: no hello from port(s) {missing} within {timeout} s")
            _pause(polls)
            polls += 1

    def _drain(self) -> None:
        recv = self._tx_sub.try_recv
        routes = self._routes
        last = self._last
        complete = self._complete
        held = self._held
        got = False
        while (sample := recv()) is not None:
            key = str(sample.key_expr)
            route = routes.get(key)
            if route is None:
                raise NetworkProtocolError(f"emulator: message on {key!r} is not from a sender of this run")
            src, index, send, outs = route
            send_step, value = TX.unpack(sample.payload.to_bytes())
            expected = complete[src] + 1 if send.period_steps == 1 else send.next_send(complete[src] + 1)
            if send_step != expected:
                raise NetworkProtocolError(
                    f"emulator: sender {src!r} sent step {send_step} after step {last[src]}, expected "
                    f"step {expected} (each step of its send schedule, period {send.period_steps}, "
                    f"offset {send.offset_steps} steps, once, in order)"
                )
            last[src] = send_step
            complete[src] = send_step if send.period_steps == 1 else send.next_send(send_step + 1) - 1
            for dst, decide, put in outs:
                deliver = decide(send_step)
                if deliver is None:
                    held.append((send_step, index, MessageRecord(send_step, src, dst, value, False, None)))
                else:
                    put(RX.pack(send_step, deliver, value))
                    held.append((send_step, index, MessageRecord(send_step, src, dst, value, True, deliver)))
            got = True
        if got:
            done = min(complete.values())
            self._watermark = done + self._min_delay
            self._release(done)
        if self._published is None or self._watermark > self._published:
            # Published after the rx samples it covers: same link, so it arrives after them.
            self._clock.put(CLOCK.pack(self._watermark))
            self._published = self._watermark

    def _release(self, done: int | None) -> None:
        """Hand the held records of send steps <= ``done`` (all if None) to on_record, in order."""
        held = self._held
        if not held:
            return
        held.sort(key=_record_order)  # stable: a message's links stay in receiver order
        if done is None or held[-1][0] <= done:
            ready, self._held = held, []
        else:
            cut = bisect.bisect_right(held, done, key=_send_step_of)
            ready, self._held = held[:cut], held[cut:]
        on_record = self._on_record
        for _, _, record in ready:
            on_record(record)

    def pump(self, until_step: int | None = None, timeout: float = 10.0) -> int:
        """Relay every available message; with ``until_step``, wait until the watermark reaches it.

        Returns the watermark. Raises :class:`NetworkTimeout` naming the senders
        whose messages are missing if ``until_step`` is not reached within ``timeout`` s.
        """
        self._drain()
        self.serve_handshake()  # a port elsewhere may still be waiting for its ack
        if until_step is None or self._watermark >= until_step:
            return self._watermark
        deadline = time.monotonic() + timeout
        polls = 0
        while True:
            _pause(polls)
            polls += 1
            self._drain()
            if self._watermark >= until_step:
                return self._watermark
            if time.monotonic() > deadline:
                self.serve_handshake()
                needed = until_step - self._min_delay
                missing = ", ".join(
                    f"{s} (last step {self._last[s]})" for s, c in self._complete.items() if c < needed
                )
                raise NetworkTimeout(
                    f"emulator: messages of step {needed} missing from sender(s) {missing} "
                    f"after {timeout} s (needed for watermark >= {until_step})"
                )

    def close(self) -> None:
        """Hand over held records, undeclare everything (idempotent; the session stays open)."""
        try:
            self._release(None)
        finally:
            self._entities.close()


_record_order = operator.itemgetter(0, 1)  # (send step, sender index) of a held record
_send_step_of = operator.itemgetter(0)


class Port:
    """One network participant: sends on ``tx/<name>``, receives deliveries due at a step.

    ``send_schedule`` (default: every step) is when this participant publishes:
    :meth:`send` may be called every step and only sends at the schedule's steps,
    so callers need not know the schedule. ``freshness_steps`` is how long a
    delivered message keeps its source present (see :meth:`receive`).
    """

    def __init__(
        self,
        session: zenoh.Session,
        run_id: str,
        name: str,
        sources: Sequence[str],
        freshness_steps: int = 1,
        send_schedule: SendSchedule | None = None,
    ) -> None:
        _chunk(run_id, "run_id")
        self.name = _chunk(name, "port name")
        self.sources = tuple(sources)
        if isinstance(freshness_steps, bool) or freshness_steps < 1:
            raise ValueError(f"freshness_steps must be >= 1, got {freshness_steps}")
        self._fresh = freshness_steps
        self.send_schedule = send_schedule if send_schedule is not None else SendSchedule()
        self._sends = None if self.send_schedule.every_step else self.send_schedule.sends
        self.published = 0  # messages sent
        # rx key string -> src; other sources are not reported.
        self._src_of = {key_rx(run_id, name, s): s for s in self.sources}
        self._pending: list[tuple[int, int, str, float]] = []  # heap by deliver_step
        self._newest: dict[str, tuple[int, int, float]] = {}  # src -> (send, deliver, value)
        self._clock_w = -(2**63)
        self._ready = False
        self._next_hello = 0.0
        self._entities = _Entities()
        try:
            self._tx = self._entities.add(_publisher(session, key_tx(run_id, name)))
            self._tx_put = self._tx.put
            self._hello = self._entities.add(_publisher(session, key_hello(run_id, name)))
            self._rx_sub = self._entities.add(_subscriber(session, key_rx(run_id, name, "*")))
            self._clock_sub = self._entities.add(_subscriber(session, key_clock(run_id)))
            # Declared last: see the module docstring.
            self._ack_sub = self._entities.add(_subscriber(session, key_ack(run_id, name)))
        except BaseException:
            self._entities.close()
            raise

    @property
    def ready(self) -> bool:
        """True once the handshake with the emulator completed."""
        return self._ready

    def handshake_poll(self) -> bool:
        """One non-blocking round of the hello/ack exchange; True once acknowledged."""
        if self._ready:
            return True
        if self._ack_sub.try_recv() is not None:
            self._ready = True
            return True
        now = time.monotonic()
        if now >= self._next_hello and self._tx.matching_status:
            self._hello.put(b"")
            self._next_hello = now + HELLO_PERIOD_S
        return False

    def handshake(self, timeout: float = 10.0) -> None:
        """Say hello until the emulator acknowledges (for an emulator in another process)."""
        deadline = time.monotonic() + timeout
        polls = 0
        while not self.handshake_poll():
            if time.monotonic() > deadline:
                raise NetworkTimeout(f"port {self.name!r}: no ack from the emulator within {timeout} s")
            _pause(polls)
            polls += 1

    def send(self, step: int, value: float) -> bool:
        """Publish this port's value of ``step`` if ``step`` is in its send schedule.

        Call it for steps in increasing order (every step, or every scheduled
        step); returns True if a message was sent.
        """
        if self._sends is not None and not self._sends(step):
            return False
        self._tx_put(TX.pack(step, value))
        self.published += 1
        return True

    def _poll_clock(self) -> None:
        recv = self._clock_sub.try_recv
        while (sample := recv()) is not None:
            (w,) = CLOCK.unpack(sample.payload.to_bytes())
            if w > self._clock_w:
                self._clock_w = w

    def receive(self, step: int, timeout: float = 10.0) -> dict[str, tuple[float, int]]:
        """``{src: (value, send_step)}`` of the sources with a fresh delivery at ``step``.

        Waits until the emulator's watermark reaches ``step`` (raises
        :class:`NetworkTimeout` after ``timeout`` s). For each source the newest
        delivered message (by send_step) with deliver_step <= step is kept; it is
        reported while ``step - deliver_step < freshness_steps``.
        """
        self._poll_clock()  # always: an undrained channel would eventually stall the emulator
        if self._clock_w < step:
            deadline = time.monotonic() + timeout
            polls = 0
            while True:
                _pause(polls)
                polls += 1
                self._poll_clock()
                if self._clock_w >= step:
                    break
                if time.monotonic() > deadline:
                    raise NetworkTimeout(
                        f"port {self.name!r}: no clock >= step {step} from the emulator within "
                        f"{timeout} s (last watermark seen: {self._clock_w})"
                    )
        # Rx after clock: every delivery due by the watermark is already in the channel.
        pending = self._pending
        src_of = self._src_of
        recv = self._rx_sub.try_recv
        while (sample := recv()) is not None:
            src = src_of.get(str(sample.key_expr))
            if src is not None:
                send_step, deliver_step, value = RX.unpack(sample.payload.to_bytes())
                heapq.heappush(pending, (deliver_step, send_step, src, value))
        newest = self._newest
        while pending and pending[0][0] <= step:
            deliver_step, send_step, src, value = heapq.heappop(pending)
            cur = newest.get(src)
            if cur is None or send_step > cur[0]:
                newest[src] = (send_step, deliver_step, value)
        fresh = self._fresh
        return {
            src: (value, send_step)
            for src, (send_step, deliver_step, value) in newest.items()
            if 0 <= step - deliver_step < fresh
        }

    def close(self) -> None:
        """Undeclare every publisher and subscriber (idempotent; the session stays open)."""
        self._entities.close()


def connect_all(emulator: Emulator, ports: Iterable[Port], timeout: float = 10.0) -> None:
    """Handshake in one thread: afterwards every port's tx reaches the emulator and back."""
    pending = list(ports)
    deadline = time.monotonic() + timeout
    polls = 0
    while True:
        emulator.serve_handshake()
        pending = [p for p in pending if not p.handshake_poll()]
        if not pending:
            return
        if time.monotonic() > deadline:
            names = ", ".join(p.name for p in pending)
            raise NetworkTimeout(f"handshake: port(s) {names} not acknowledged within {timeout} s")
        _pause(polls)
        polls += 1


SESSION_LAYOUTS = ("shared", "per-port")


class InProcessNetwork:
    """Emulator and one port per plan node in this process.

    The emulator's session listens on ``tcp/127.0.0.1:<free port>`` (attribute
    ``endpoint``), so any Zenoh peer (``cpf monitor``, a test in another process)
    can join the run's key space. ``sessions`` says where the ports are:

    - ``"shared"`` (default): on the emulator's session. Zenoh routes a put to the
      session's own subscribers synchronously, so a step costs no loopback round
      trip and no wake-up of Zenoh's I/O threads; remote subscribers still get
      every sample over TCP.
    - ``"per-port"``: each port on a session of its own that connects to the
      emulator's: every message crosses TCP loopback twice, as between hosts.

    Both give the same deliveries and the same records (nothing here depends on
    timing). Use as a context manager; everything is undeclared and closed on
    exit, also after errors.
    """

    def __init__(
        self,
        run_id: str,
        plan: NetworkPlan,
        on_record: Callable[[MessageRecord], None],
        freshness_steps: int | None = None,
        timeout: float = 10.0,
        sessions: str = "shared",
    ) -> None:
        if sessions not in SESSION_LAYOUTS:
            raise ValueError(f"sessions must be one of {SESSION_LAYOUTS}, got {sessions!r}")
        self.run_id = run_id
        self.sessions = sessions
        self.plan = plan
        self.timeout = timeout
        self.freshness_steps = plan.freshness_steps if freshness_steps is None else freshness_steps
        self.ports: dict[str, Port] = {}
        self._stack = ExitStack()
        try:
            self.session, self.endpoint = self._open_listener()
            self.emulator = Emulator(self.session, run_id, plan, plan.nodes, on_record)
            self._stack.callback(self.emulator.close)
            for name in plan.nodes:
                session = self.session
                if sessions == "per-port":
                    session = zenoh.open(peer_config(connect=[self.endpoint]))
                    self._stack.callback(session.close)
                port = Port(session, run_id, name, plan.in_sources(name), self.freshness_steps,
                            plan.send_schedule(name))
                self._stack.callback(port.close)
                self.ports[name] = port
            self._senders = [(n, p.send) for n, p in self.ports.items()]
            connect_all(self.emulator, self.ports.values(), timeout)
        except BaseException:
            self._stack.close()
            raise

    def _open_listener(self) -> tuple[zenoh.Session, str]:
        # free_tcp_port() can race with another process: retry on a fresh port.
        for attempt in range(3):
            endpoint = loopback_endpoint(free_tcp_port())
            try:
                session = zenoh.open(peer_config(listen=[endpoint]))
            except zenoh.ZError:
                if attempt == 2:
                    raise
                continue
            self._stack.callback(session.close)
            return session, endpoint
        raise AssertionError("unreachable")

    def exchange(self, step: int, values: Mapping[str, float]) -> dict[str, dict[str, tuple[float, int]]]:
        """Send the value of ``step`` of every port that sends at ``step``, relay, and return
        ``{dst: {src: (value, send_step)}}``.

        ``values`` holds every port's value at every step (the caller need not know
        send schedules); a port whose schedule skips ``step`` does not send it.
        """
        if len(values) != len(self.ports) or not all(name in values for name in self.ports):
            # Checked before sending: a partial step would desynchronise the senders.
            missing = sorted(set(self.ports) - set(values))
            extra = sorted(set(values) - set(self.ports))
            raise ValueError(f"exchange at step {step}: missing values for {missing}, unknown ports {extra}")
        for name, send in self._senders:
            send(step, values[name])  # only at the port's send steps
        self.emulator.pump(until_step=step, timeout=self.timeout)
        return {name: port.receive(step, self.timeout) for name, port in self.ports.items()}

    @property
    def published(self) -> int:
        """Messages the ports sent so far (one per node and send step, not per link)."""
        return sum(p.published for p in self.ports.values())

    def drain(self, last_step: int, timeout: float | None = None) -> None:
        """Process every message sent up to ``last_step``, so the log holds each of them
        (with a delay of d steps the receivers never needed the last d steps' messages)."""
        if last_step >= 0:
            self.emulator.pump(until_step=last_step + self.plan.min_delay_steps,
                               timeout=self.timeout if timeout is None else timeout)

    def close(self) -> None:
        """Undeclare everything and close every session (idempotent)."""
        self._stack.close()

    def __enter__(self) -> InProcessNetwork:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()
