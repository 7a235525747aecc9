"""What travels on the wire of a run: key expressions, payload codecs, Zenoh entities.

The participants of a run are *stations*: the emulator's peers, one per process (a `cpf node`, or
the ports of an in-process run), each hosting the ports of one or more plan nodes.  A station
sends one sample per step toward the emulator, whatever number of nodes it hosts, and the
emulator sends each station one sample back each time the watermark grows: the step's
deliveries to its nodes and the watermark, together.  ``<run_id>`` and ``<station>`` are single
key chunks; payloads are little-endian ``struct`` formats, each followed by the 16-byte tag of
network/auth.py (a stranger's samples fail it):

=====================================  ==================================================================
key                                    payload
=====================================  ==================================================================
``cpf/<run_id>/net/tx/<station>``      one or more successive batches (a station elsewhere
                                       may gather a few), each: ``<q`` k, then for the m nodes of the
                                       station that report at k (in the station's order; both ends
                                       know them from the send schedules: every node every step with
                                       an acoustic channel) ``m x B`` codes, ``m x d`` values and,
                                       with an acoustic channel, ``3m x d`` positions (x, y, z NED m,
                                       node by node). A code is 255 for a node that sends every
                                       opportunity, else a triggered node's reason (network/trigger.py;
                                       0: this opportunity silent, no message)
``cpf/<run_id>/net/rx/<station>``      ``<q`` watermark W (every delivery due at a step <= W is in
                                       this sample or an earlier one), then entries ``<HHqqd``
                                       (dst, src: indices into the plan's nodes; send_step,
                                       deliver_step, value). W grows from sample to sample.
``cpf/<run_id>/net/hello/<station>``   empty: handshake, the station asks to join
``cpf/<run_id>/net/ack/<station>``     empty: handshake, the emulator answers it
``cpf/<run_id>/net/roster``            a queryable of the emulator (no tag): JSON ``{"nodes":
                                       [...], "stations": {station: [nodes]}}``, how to read the
                                       indices (``cpf monitor`` asks it)
=====================================  ==================================================================

A replayed batch repeats a step (tx) or a watermark (rx) already seen, and is dropped; a forged
one fails its tag.  Both are counted (network/auth.py, ``Intrusions``).
"""

from __future__ import annotations

import struct
import time
from typing import Any, Callable, NamedTuple

import zenoh

UNGATED = 255                       # a batch entry's code: a node that sends every opportunity
RX_HEAD = struct.Struct("<q")       # the watermark
RX_ENTRY = struct.Struct("<HHqqd")  # dst, src (plan node indices), send_step, deliver_step, value
_TX_BATCH: dict[tuple[int, bool], struct.Struct] = {}


def tx_batch(m: int, positions: bool) -> struct.Struct:
    """The layout of a tx batch with ``m`` entries (with positions: an acoustic channel's)."""
    layout = _TX_BATCH.get((m, positions))
    if layout is None:
        layout = _TX_BATCH[(m, positions)] = struct.Struct("<q" + "B" * m + "d" * (4 * m if positions else m))
    return layout


def rx_entries(payload: bytes) -> tuple[int, list[tuple[int, int, int, int, float]]]:
    """(watermark, entries) of an rx batch's payload (without its tag); ValueError if malformed."""
    if len(payload) < RX_HEAD.size or (len(payload) - RX_HEAD.size) % RX_ENTRY.size:
        raise ValueError(f"an rx batch is {RX_HEAD.size} + n x {RX_ENTRY.size} bytes, got {len(payload)}")
    return RX_HEAD.unpack_from(payload)[0], list(RX_ENTRY.iter_unpack(payload[RX_HEAD.size:]))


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
    """A participant of the run broke the protocol (a step skipped or repeated)."""


NAN = float("nan")


class MessageRecord(NamedTuple):
    """Fate of one message on one directed link.

    With an acoustic channel (network/acoustic/) also: ``cause`` ("" delivered, else "schedule",
    "loss", "out-of-range", "noise", "collision", "half-duplex"), ``tx_time`` (s, the packet's
    start at the transmitter), ``distance`` (m, transmitter at tx_time to receiver at the
    arrival), ``delay`` (s, tx_time to the end of the arrival plus processing) and ``airtime``
    (s); nan (and cause "") for the schedule models. ``reason``: why a triggered sender sent
    ("trigger", "heartbeat", "request"; "" for a sender that sends every opportunity). A NamedTuple, not a frozen dataclass: as
    immutable, and made once per message and link (0.27 us against 0.74 us with six fields)."""

    send_step: int
    src: str
    dst: str
    value: float
    delivered: bool
    deliver_step: int | None
    cause: str = ""
    tx_time: float = NAN
    distance: float = NAN
    delay: float = NAN
    airtime: float = NAN
    reason: str = ""


def chunk(name: str, what: str) -> str:
    """``name`` if it is one key chunk, else ValueError naming ``what``."""
    if not name or _FORBIDDEN_IN_CHUNK & set(name):
        raise ValueError(f"{what} must be a non-empty key chunk without any of '/*$?#', got {name!r}")
    return name


def key_tx(run_id: str, station: str) -> str:
    return f"cpf/{run_id}/net/tx/{station}"


def key_rx(run_id: str, station: str) -> str:
    return f"cpf/{run_id}/net/rx/{station}"


def key_roster(run_id: str) -> str:
    return f"cpf/{run_id}/net/roster"


def key_hello(run_id: str, name: str) -> str:
    return f"cpf/{run_id}/net/hello/{name}"


def key_ack(run_id: str, name: str) -> str:
    return f"cpf/{run_id}/net/ack/{name}"


def publisher(session: zenoh.Session, key: str) -> zenoh.Publisher:
    # BLOCK: DROP (the default) loses samples under load; a lost message would
    # silently change the experiment.
    return session.declare_publisher(
        key,
        congestion_control=zenoh.CongestionControl.BLOCK,
        reliability=zenoh.Reliability.RELIABLE,
    )


def subscriber(session: zenoh.Session, key: str) -> zenoh.Subscriber:
    # A channel polled at step boundaries: no Python callbacks on Zenoh threads.
    return session.declare_subscriber(key, zenoh.handlers.FifoChannel(CHANNEL_CAPACITY))


def pause(polls: int) -> None:
    # Yield first (a loopback hop is ~0.1 ms), then sleep briefly to not burn a core.
    time.sleep(0 if polls < _SPIN_POLLS else 50e-6)


def poll_until(poll: Callable[[], object], ready: Callable[[], bool], timeout: float) -> bool:
    """Call `poll` (pausing between calls) until `ready()`; False after `timeout` s."""
    deadline = time.monotonic() + timeout
    polls = 0
    while True:
        pause(polls)
        polls += 1
        poll()
        if ready():
            return True
        if time.monotonic() > deadline:
            return False


class Entities:
    """Declared publishers/subscribers, undeclared in reverse order exactly once."""

    def __init__(self) -> None:
        self._items: list[Any] = []

    def add(self, entity: Any) -> Any:
        self._items.append(entity)
        return entity

    def drop(self, entity: Any) -> None:
        """Undeclare one entity now (it is not undeclared again by close)."""
        self._items.remove(entity)
        entity.undeclare()

    def close(self) -> None:
        items, self._items = self._items, []
        for entity in reversed(items):
            entity.undeclare()
