"""Send schedules, directed links with their delivery deciders, and the network plan of a run.

A message sent by ``src`` at step ``s`` on the link ``src -> dst`` is delivered at ``s + d(s)``
(delay by send time plus jitter, first-in-first-out unless the jitter reorders) iff the link is up
at the plan's gate step (delivery step for ``gate="receive"``, send step for ``gate="send"``)
and its loss draw passes.
"""

from __future__ import annotations

import bisect
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any, Literal

from .acoustic.channel import AcousticChannel
from .links import AlwaysUp, GraphSwitching, LinkSchedule
from .loss import Jitter, LossModel

Gate = Literal["receive", "send"]
GATES: tuple[str, ...] = ("receive", "send")

Decider = Callable[[int], "int | None"]


@dataclass(frozen=True)
class SendSchedule:
    """A node publishes at steps k >= 0 with ``(k - offset_steps) % period_steps == 0``."""

    period_steps: int = 1
    offset_steps: int = 0

    def __post_init__(self) -> None:
        if self.period_steps < 1:
            raise ValueError(f"period_steps must be >= 1, got {self.period_steps}")
        if not 0 <= self.offset_steps < self.period_steps:
            raise ValueError(
                f"offset_steps must be in [0, period_steps={self.period_steps}), got {self.offset_steps}"
            )

    @property
    def every_step(self) -> bool:
        return self.period_steps == 1

    def sends(self, step: int) -> bool:
        """True if the node publishes at ``step``."""
        return step >= 0 and (step - self.offset_steps) % self.period_steps == 0

    def next_send(self, step: int) -> int:
        """First step >= max(step, 0) at which the node publishes."""
        if step < 0:
            step = 0
        return step + (self.offset_steps - step) % self.period_steps

    def steps(self, start: int, stop: int) -> range:
        """The send steps in ``[start, stop)``."""
        return range(self.next_send(start), max(stop, 0), self.period_steps)


EVERY_STEP = SendSchedule()
_NEVER = -(1 << 62)  # "no earlier delivery" for the FIFO rule


@dataclass(frozen=True)
class Link:
    """A directed link ``src -> dst``: state schedule, delay in steps, optional loss and jitter.

    The delay of a message sent at step s is ``delay_at(s)``: ``delay_steps``, or
    after each ``(start_step, delay_steps)`` of ``delay_changes`` (increasing
    start steps > 0) that delay; plus ``jitter.at(s)`` if there is a jitter.
    """

    src: str
    dst: str
    schedule: LinkSchedule
    delay_steps: int = 0
    loss: LossModel | None = None
    jitter: Jitter | None = None
    delay_changes: tuple[tuple[int, int], ...] = ()
    _deciders: dict[Any, Decider] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if self.src == self.dst:
            raise ValueError(f"a link needs two distinct nodes, got {self.src!r} -> {self.dst!r}")
        if self.delay_steps < 0:
            raise ValueError(f"delay_steps must be >= 0, got {self.delay_steps}")
        changes = tuple((int(t), int(d)) for t, d in self.delay_changes)
        prev = 0
        for t, d in changes:
            if t <= prev:
                raise ValueError(f"delay_changes must have increasing start steps > 0, got {changes}")
            if d < 0:
                raise ValueError(f"delay_changes: delay_steps must be >= 0, got {d}")
            prev = t
        object.__setattr__(self, "delay_changes", changes)
        object.__setattr__(self, "_deciders", {})

    def delay_at(self, send_step: int) -> int:
        """Delay (without jitter) of a message sent at ``send_step``, in steps."""
        changes = self.delay_changes
        if not changes or send_step < changes[0][0]:
            return self.delay_steps
        i = bisect.bisect_right(changes, (send_step, math.inf)) - 1
        return changes[i][1]

    @property
    def min_delay_steps(self) -> int:
        """Smallest delay any message on this link can have."""
        return min([self.delay_steps, *(d for _, d in self.delay_changes)])

    @property
    def max_delay_steps(self) -> int:
        """Largest delay before the FIFO rule (base delay plus the largest jitter)."""
        jit = self.jitter.max_steps if self.jitter is not None else 0
        return max([self.delay_steps, *(d for _, d in self.delay_changes)]) + jit

    @property
    def fifo(self) -> bool:
        """True if the FIFO rule can change a delivery step on this link."""
        if self.jitter is None or self.jitter.reorder:
            return False
        if self.jitter.max_steps > 0:
            return True
        delays = [self.delay_steps, *(d for _, d in self.delay_changes)]
        return any(b < a for a, b in zip(delays, delays[1:]))

    def decider(self, gate: Gate, send: SendSchedule = EVERY_STEP) -> Decider:
        """``decide(send_step) -> deliver_step | None`` for this link, built once per (gate, send).

        ``send`` is the source's send schedule: under the FIFO rule the previous
        message is the previous *sent* one. Steps that are not send steps are
        decided as if a message were sent there (without changing later ones).
        """
        key = (gate, send)
        fn = self._deciders.get(key)
        if fn is None:
            if gate not in GATES:
                raise ValueError(f"gate must be one of {GATES}, got {gate!r}")
            fn = _make_decider(self, gate == "receive", send)
            self._deciders[key] = fn
        return fn


def _make_decider(link: Link, receive: bool, send: SendSchedule) -> Decider:
    lost = link.loss.lost if link.loss is not None else None
    if link.jitter is None and not link.delay_changes and lost is None:
        return _constant_decider(link, receive)
    is_up, d = link.schedule.is_up, link.delay_steps
    delay_at = link.delay_at if link.delay_changes else None
    jitter_at = link.jitter.at if link.jitter is not None and link.jitter.max_steps > 0 else None

    def raw(s: int) -> int:
        t = s + (d if delay_at is None else delay_at(s))
        return t if jitter_at is None else t + jitter_at(s)

    def passes(s: int, t: int) -> bool:
        return is_up(t if receive else s) and (lost is None or not lost(s))

    if not link.fifo:
        def decide_any(s: int) -> int | None:
            t = raw(s)
            return t if passes(s, t) else None
        return decide_any
    return _fifo_decider(raw, passes, send)


def _constant_decider(link: Link, receive: bool) -> Decider:
    """The paper's links: a constant delay and a state schedule."""
    is_up, d = link.schedule.is_up, link.delay_steps
    if isinstance(link.schedule, AlwaysUp):
        return lambda s: s + d
    if d == 0 or receive:
        def decide_const(s: int) -> int | None:
            t = s + d
            return t if is_up(t) else None
    else:
        def decide_const(s: int) -> int | None:
            return s + d if is_up(s) else None
    return decide_const


def _fifo_decider(raw: Callable[[int], int], passes: Callable[[int, int], bool], send: SendSchedule) -> Decider:
    """First in, first out: D(s_n) = max(raw(s_n), D of the latest delivered s_m, m < n),
    over the send steps s_0 < s_1 < ... >= 0, computed in order and memoized."""
    first, period = send.next_send(0), send.period_steps
    results: list[int | None] = []
    latest: list[int] = []  # latest delivery step after message n (_NEVER if none yet)

    def extend(n: int) -> None:
        prev = latest[-1] if latest else _NEVER
        for i in range(len(results), n + 1):
            s = first + i * period
            t = raw(s)
            if t < prev:
                t = prev
            if passes(s, t):
                results.append(t)
                latest.append(t)
                prev = t
            else:
                results.append(None)
                latest.append(prev)

    def decide_fifo(s: int) -> int | None:
        if s < first:
            prev = _NEVER
        else:
            n, r = divmod(s - first, period)
            if n >= len(results):
                extend(n)
            if r == 0:
                return results[n]
            prev = latest[n]
        t = raw(s)
        if t < prev:
            t = prev
        return t if passes(s, t) else None

    return decide_fifo


def decide_link(link: Link, gate: Gate, send_step: int, send: SendSchedule = EVERY_STEP) -> int | None:
    """Delivery step of a message sent at ``send_step`` on ``link``, or None if dropped."""
    return link.decider(gate, send)(send_step)


# ---------------------------------------------------------------------------
# The plan of a run.


@dataclass(frozen=True)
class NetworkPlan:
    """Every directed link of a run, keyed by ``(src, dst)``, plus gate, nodes and schedules.

    ``send`` maps node names to their :class:`SendSchedule` (missing: every step);
    ``freshness_steps`` is how many steps a delivered message keeps its sender
    present at the receiver (1: only at the delivery step); ``switching`` is the
    graph sequence the link states came from, if any (for analysis tools).
    ``channel``: an acoustic channel (network/acoustic/, docs/channel.md) or None (the schedule
    models). With a channel every node reports every step, the MAC decides when it transmits,
    the channel the delays and losses; the links' topology and state schedules still gate
    (cause "schedule"), their loss models still apply (cause "loss"); their delays and jitter
    are the channel's; deliveries are at least one step after the send step.
    """

    links: Mapping[tuple[str, str], Link]
    gate: Gate = "receive"
    nodes: tuple[str, ...] = ()
    send: Mapping[str, SendSchedule] = field(default_factory=dict)
    freshness_steps: int = 1
    seed: int = 0
    switching: GraphSwitching | None = None
    channel: AcousticChannel | None = None
    _out: Mapping[str, tuple[Link, ...]] = field(init=False, repr=False, compare=False)
    _in: Mapping[str, tuple[str, ...]] = field(init=False, repr=False, compare=False)
    _deciders: Mapping[tuple[str, str], Decider] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if self.gate not in GATES:
            raise ValueError(f"gate must be one of {GATES}, got {self.gate!r}")
        for key, link in self.links.items():
            if key != (link.src, link.dst):
                raise ValueError(f"link key {key!r} does not match link {link.src!r} -> {link.dst!r}")
        endpoints = {n for key in self.links for n in key}
        nodes = tuple(self.nodes) if self.nodes else tuple(sorted(endpoints))
        if len(set(nodes)) != len(nodes):
            raise ValueError(f"duplicate node names in {nodes!r}")
        missing = endpoints - set(nodes)
        if missing:
            raise ValueError(f"links refer to nodes not in nodes: {sorted(missing)}")
        unknown = set(self.send) - set(nodes)
        if unknown:
            raise ValueError(f"send schedules for nodes not in nodes: {sorted(unknown)}")
        if isinstance(self.freshness_steps, bool) or self.freshness_steps < 1:
            raise ValueError(f"freshness_steps must be >= 1, got {self.freshness_steps}")
        send = {n: self.send.get(n, EVERY_STEP) for n in nodes}
        if self.channel is not None:
            if any(not s.every_step for s in send.values()):
                raise ValueError("with an acoustic channel every node reports every step (the MAC decides "
                                 "when it transmits): no send schedules")
            self.channel.check_nodes(nodes)
        # Frozen: freeze the mappings too and precompute the per-node indexes once.
        object.__setattr__(self, "links", MappingProxyType(dict(self.links)))
        object.__setattr__(self, "nodes", nodes)
        object.__setattr__(self, "send", MappingProxyType(send))
        out = {
            n: tuple(sorted((l for l in self.links.values() if l.src == n), key=lambda l: l.dst))
            for n in nodes
        }
        inn = {n: tuple(sorted(l.src for l in self.links.values() if l.dst == n)) for n in nodes}
        object.__setattr__(self, "_out", MappingProxyType(out))
        object.__setattr__(self, "_in", MappingProxyType(inn))
        deciders = {k: l.decider(self.gate, send[l.src]) for k, l in self.links.items()}
        object.__setattr__(self, "_deciders", MappingProxyType(deciders))

    def out_links(self, src: str) -> tuple[Link, ...]:
        """Links leaving ``src``, sorted by destination."""
        return self._out.get(src, ())

    def in_sources(self, dst: str) -> tuple[str, ...]:
        """Sources of the links entering ``dst``, sorted."""
        return self._in.get(dst, ())

    @property
    def min_delay_steps(self) -> int:
        """Smallest delay over all links (0 without links): how far ahead deliveries are known.
        With a channel: 1 (a packet needs airtime; see network/acoustic/engine.py)."""
        if self.channel is not None:
            return 1
        return min((l.min_delay_steps for l in self.links.values()), default=0)

    @property
    def max_delay_steps(self) -> int:
        """Largest base delay plus jitter over all links (0 without links). With a channel these
        are the links' own figures, not the channel's (which depend on the geometry)."""
        return max((l.max_delay_steps for l in self.links.values()), default=0)

    def send_schedule(self, node: str) -> SendSchedule:
        """When ``node`` publishes (every step unless the scenario says otherwise)."""
        return self.send[node]

    def sends(self, node: str, step: int) -> bool:
        """True if ``node`` publishes at ``step``."""
        return self.send[node].sends(step)

    def decider(self, src: str, dst: str) -> Decider:
        """The decision function of link ``src -> dst`` (for hot loops)."""
        return self._deciders[(src, dst)]

    def decide(self, src: str, dst: str, send_step: int) -> int | None:
        """Delivery step of a message ``src -> dst`` sent at ``send_step``, or None if dropped."""
        return self._deciders[(src, dst)](send_step)

