"""Link schedules and the network plan, in simulation steps (pure, no Zenoh).

Time is an integer step counter k (t = k*h). Every time value of a scenario is
compiled to whole steps once, in :func:`plan_from_config`, so deciding a message
never touches floats and a run's deliveries do not depend on rounding.

A message sent by ``src`` at step ``s`` on the directed link ``src -> dst`` is
delivered at step ``s + d(s)`` or dropped, where ``d(s)`` is the link's delay at
send time (constant, or piecewise constant over time, plus a seeded jitter in
whole steps). It is delivered iff

- the link *state* (:class:`LinkSchedule`: always up, periodic outage, explicit
  down intervals, a switching sequence of graphs, or all of them together) is up
  at the plan's *gate* step, and
- the per-message *loss* draw (:class:`LossModel`: Bernoulli or Gilbert-Elliott,
  seeded) passes.

The gate:

- ``gate="receive"`` (default; the paper's eqs (3.7)/(6.2)): gamma_j(t - tau) is
  used at t iff the link is up at t, so the link is evaluated at the delivery
  step.
- ``gate="send"``: the message must leave while the link is up, so the link is
  evaluated at the send step ``s``.

With zero delay both gates coincide.

Randomness is counter based: every draw is ``splitmix64`` of a per-link stream
key (from the plan's seed and a stable hash of the link's names, never Python's
``hash()``) and the step. A decision is therefore a pure function of (seed, src,
dst, send_step) and the scenario, whatever order steps are asked in, so the
emulator, the monolithic reference and processes elsewhere agree. The two
sequential pieces, the Gilbert-Elliott channel state and first-in-first-out
order under jitter, are computed step by step from step 0 and memoized.

Nodes need not send every step: a :class:`SendSchedule` (period, offset) says
at which steps a node publishes. ``freshness_steps`` says how long a delivered
message keeps its sender present at the receiver.

TOML reference of ``[network]`` (times in seconds, each a multiple of the step h)::

    [network]
    topology = [["a", "b"], ["b", "c"]]    # undirected edges; two directed links each
    seed = 0                                # integer; seeds every random draw
    gate = "receive"                        # or "send"
    freshness = 0.1                         # s a delivered message counts (default h)
    delay = 5.0                             # s; or [[0.0, 5.0], [300.0, 2.0]] by send time
    jitter = { max = 1.0, reorder = false } # + uniform whole steps in [0, max]; "none"
    outage = { period = 10.0, fraction_down = 0.75, phase = 0.0 }   # or "none"
    down = [[10.0, 20.0], [50.0, 55.0]]     # half-open [t0, t1), sorted, disjoint
    loss = { model = "bernoulli", p = 0.2 } # or "none", or
    # loss = { model = "gilbert-elliott", p_good_to_bad = 0.05, p_bad_to_good = 0.3,
    #          loss_good = 0.0, loss_bad = 1.0 }
    [network.switching]                     # graphs in turn (all links); optional
    graphs = [[["a", "b"]], [["b", "c"]]]   # each a list of topology edges
    durations = [10.0, 10.0]                # s each graph lasts
    repeat = true                           # false: the last graph holds
    [network.send]                          # send schedule; optional
    period = 1.0                            # s, every node (default h)
    periods = { a = 2.0 }                   # s, per node
    offset = 0.0                            # s, in [0, period); offsets = { a = 0.5 }
    [[network.links]]                       # per link: between = [a, b] or from/to
    between = ["a", "b"]                    # then any of delay, jitter, outage, down, loss

A link is up at a step iff its outage, its down intervals and the switching
graph all say up (each absent part says up). ``jitter.reorder = false`` keeps
first-in-first-out order on the link: a message is delivered no earlier than the
previous delivered one, ``deliver = max(s + d(s), previous deliver)``; without a
jitter table, a piecewise delay is applied exactly by send time.
"""

from __future__ import annotations

import bisect
import hashlib
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any, Literal, Protocol, runtime_checkable

Gate = Literal["receive", "send"]
GATES: tuple[str, ...] = ("receive", "send")

# Relative tolerance for "this time is a whole number of steps".
_MULTIPLE_RTOL = 1e-9

Decider = Callable[[int], "int | None"]


class NetworkConfigError(ValueError):
    """A network section of a scenario is invalid; the message names the key path."""


# ---------------------------------------------------------------------------
# Counter-based random numbers (splitmix64), identical on every platform.

_M64 = (1 << 64) - 1
_GOLDEN = 0x9E3779B97F4A7C15
_C1 = 0xBF58476D1CE4E5B9
_C2 = 0x94D049BB133111EB
_ONE53 = 1 << 53


def mix64(z: int) -> int:
    """The splitmix64 output function (a bijection of 64-bit integers)."""
    z &= _M64
    z = ((z ^ (z >> 30)) * _C1) & _M64
    z = ((z ^ (z >> 27)) * _C2) & _M64
    return z ^ (z >> 31)


def draw64(key: int, index: int) -> int:
    """The ``index``-th output of the splitmix64 stream ``key``: 64 uniform bits."""
    return mix64(key + (index + 1) * _GOLDEN)


def stable_hash(*parts: str) -> int:
    """64-bit hash of strings, the same in every process (unlike ``hash()``)."""
    data = "\x00".join(parts).encode("utf-8")
    return int.from_bytes(hashlib.blake2b(data, digest_size=8).digest(), "little")


def rng_key(seed: int, *names: str) -> int:
    """Key of the random stream ``names`` (e.g. src, dst, "loss") under ``seed``."""
    return mix64(mix64(seed) ^ stable_hash(*names))


def _threshold(p: float) -> int:
    """``(draw64 >> 11) < _threshold(p)`` has probability ``p`` (to 2**-53)."""
    return round(p * _ONE53)


# ---------------------------------------------------------------------------
# Link state.


@runtime_checkable
class LinkSchedule(Protocol):
    """State of one directed link over simulation steps (add new kinds by implementing this)."""

    def is_up(self, step: int) -> bool: ...


@dataclass(frozen=True)
class AlwaysUp:
    """A link that never fails."""

    def is_up(self, step: int) -> bool:
        return True


@dataclass(frozen=True)
class PeriodicOutage:
    """Down for ``down_steps`` steps from ``phase_steps + n*period_steps`` (any integer n), else up."""

    period_steps: int
    down_steps: int
    phase_steps: int = 0

    def __post_init__(self) -> None:
        if self.period_steps < 1:
            raise ValueError(f"period_steps must be >= 1, got {self.period_steps}")
        if not 0 <= self.down_steps <= self.period_steps:
            raise ValueError(
                f"down_steps must be in [0, period_steps={self.period_steps}], got {self.down_steps}"
            )

    def is_up(self, step: int) -> bool:
        # Python's % is non-negative for a positive divisor, so steps before phase work too.
        return (step - self.phase_steps) % self.period_steps >= self.down_steps


@dataclass(frozen=True)
class DownIntervals:
    """Down during each half-open step interval ``[start, end)``; sorted, disjoint, non-empty."""

    intervals: tuple[tuple[int, int], ...]
    _starts: tuple[int, ...] = field(init=False, repr=False, compare=False)
    _ends: tuple[int, ...] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        intervals = tuple((int(a), int(b)) for a, b in self.intervals)
        for i, (a, b) in enumerate(intervals):
            if not a < b:
                raise ValueError(f"interval {i} [{a}, {b}) is empty")
            if i and a < intervals[i - 1][1]:
                raise ValueError(
                    f"intervals {i - 1} {list(intervals[i - 1])} and {i} [{a}, {b}] overlap or are not sorted"
                )
        object.__setattr__(self, "intervals", intervals)
        object.__setattr__(self, "_starts", tuple(a for a, _ in intervals))
        object.__setattr__(self, "_ends", tuple(b for _, b in intervals))

    def is_up(self, step: int) -> bool:
        i = bisect.bisect_right(self._starts, step) - 1
        return i < 0 or step >= self._ends[i]


def _edge(a: str, b: str) -> tuple[str, str]:
    return (a, b) if a <= b else (b, a)


@dataclass(frozen=True)
class GraphSwitching:
    """A sequence of graphs, graph i for ``durations[i]`` steps, cyclic (or the last one holds).

    ``graphs[i]`` is a frozenset of undirected edges ``(a, b)`` with ``a < b``.
    Steps before 0 follow the cycle backwards (``repeat``) or take graph 0.
    """

    graphs: tuple[frozenset[tuple[str, str]], ...]
    durations: tuple[int, ...]
    repeat: bool = True
    _starts: tuple[int, ...] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        graphs = tuple(frozenset(_edge(a, b) for a, b in g) for g in self.graphs)
        durations = tuple(int(d) for d in self.durations)
        if not graphs:
            raise ValueError("a switching sequence needs at least one graph")
        if len(durations) != len(graphs):
            raise ValueError(f"{len(graphs)} graphs need {len(graphs)} durations, got {len(durations)}")
        if any(d < 1 for d in durations):
            raise ValueError(f"durations must be >= 1 step, got {durations}")
        starts, t = [], 0
        for d in durations:
            starts.append(t)
            t += d
        object.__setattr__(self, "graphs", graphs)
        object.__setattr__(self, "durations", durations)
        object.__setattr__(self, "_starts", tuple(starts))

    @property
    def cycle_steps(self) -> int:
        """Length of one pass through every graph."""
        return self._starts[-1] + self.durations[-1]

    def index(self, step: int) -> int:
        """Index of the graph in force at ``step``."""
        if self.repeat:
            step %= self.cycle_steps
        elif step < 0:
            return 0
        elif step >= self.cycle_steps:
            return len(self.graphs) - 1
        return bisect.bisect_right(self._starts, step) - 1

    def edges_at(self, step: int) -> frozenset[tuple[str, str]]:
        """Undirected edges ``(a, b)``, ``a < b``, of the graph in force at ``step``."""
        return self.graphs[self.index(step)]


@dataclass(frozen=True)
class SwitchedEdge:
    """State of a link between ``a`` and ``b`` (either direction) under a :class:`GraphSwitching`."""

    switching: GraphSwitching
    a: str
    b: str
    _up: tuple[bool, ...] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        e = _edge(self.a, self.b)
        object.__setattr__(self, "_up", tuple(e in g for g in self.switching.graphs))

    def is_up(self, step: int) -> bool:
        return self._up[self.switching.index(step)]


@dataclass(frozen=True)
class AllUp:
    """Up iff every part is up (e.g. a periodic outage, down intervals and a switching graph)."""

    parts: tuple[LinkSchedule, ...]

    def is_up(self, step: int) -> bool:
        for part in self.parts:
            if not part.is_up(step):
                return False
        return True


def all_up(parts: Sequence[LinkSchedule]) -> LinkSchedule:
    """The simplest schedule that is up iff every part is: AlwaysUp, the only part, or AllUp."""
    parts = tuple(p for p in parts if not isinstance(p, AlwaysUp))
    if not parts:
        return AlwaysUp()
    return parts[0] if len(parts) == 1 else AllUp(parts)


# ---------------------------------------------------------------------------
# Per-message loss.


@runtime_checkable
class LossModel(Protocol):
    """Random loss of the message sent at a step on one link (add new kinds by implementing this)."""

    def lost(self, step: int) -> bool: ...


def _probability_ok(name: str, p: float) -> None:
    if not 0.0 <= p <= 1.0:
        raise ValueError(f"{name} must be in [0, 1], got {p!r}")


@dataclass(frozen=True)
class BernoulliLoss:
    """Each message is lost with probability ``p``, independently (stream ``key``)."""

    p: float
    key: int = 0
    _t: int = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        _probability_ok("p", self.p)
        object.__setattr__(self, "_t", _threshold(self.p))

    def lost(self, step: int) -> bool:
        # draw64 inlined: this is the per-message hot path.
        z = (self.key + (step + 1) * _GOLDEN) & _M64
        z = ((z ^ (z >> 30)) * _C1) & _M64
        z = ((z ^ (z >> 27)) * _C2) & _M64
        return ((z ^ (z >> 31)) >> 11) < self._t


@dataclass(frozen=True)
class GilbertElliottLoss:
    """Two-state Markov channel, one transition per step; loss probability by state.

    The state at step 0 is drawn from the stationary distribution, then for
    k >= 1: good -> bad with ``p_good_to_bad``, bad -> good with ``p_bad_to_good``.
    The message sent at step k is lost with ``loss_bad`` or ``loss_good``. The
    chain is generated sequentially from step 0 and memoized, so any order of
    queries gives the same answers. Defined for steps >= 0.
    """

    p_good_to_bad: float
    p_bad_to_good: float
    loss_good: float = 0.0
    loss_bad: float = 1.0
    key: int = 0
    _states: bytearray = field(init=False, repr=False, compare=False)
    _k: tuple[int, int, int, int, int, int, int] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        for name in ("p_good_to_bad", "p_bad_to_good", "loss_good", "loss_bad"):
            _probability_ok(name, getattr(self, name))
        object.__setattr__(self, "_states", bytearray())
        object.__setattr__(self, "_k", (
            mix64(self.key ^ 0x5354415445),  # "STATE"
            mix64(self.key ^ 0x4C4F5353),    # "LOSS"
            _threshold(self.p_good_to_bad),
            _threshold(self.p_bad_to_good),
            _threshold(self.stationary_bad),
            _threshold(self.loss_good),
            _threshold(self.loss_bad),
        ))

    @property
    def stationary_bad(self) -> float:
        """Long-run share of steps in the bad state (0 if the chain never leaves good)."""
        total = self.p_good_to_bad + self.p_bad_to_good
        return self.p_good_to_bad / total if total > 0 else 0.0

    @property
    def stationary_loss(self) -> float:
        """Long-run loss rate: pi_bad * loss_bad + pi_good * loss_good."""
        pb = self.stationary_bad
        return pb * self.loss_bad + (1.0 - pb) * self.loss_good

    @property
    def mean_burst_steps(self) -> float:
        """Mean stay in the bad state, 1 / p_bad_to_good steps."""
        return math.inf if self.p_bad_to_good == 0 else 1.0 / self.p_bad_to_good

    def _extend(self, step: int) -> None:
        states = self._states
        k_state, _, t_gb, t_bg, t_init, _, _ = self._k
        n = len(states)
        if n == 0:
            states.append((draw64(k_state, 0) >> 11) < t_init)
            n = 1
        bad = states[-1]
        append = states.append
        for i in range(n, step + 1):
            u = draw64(k_state, i) >> 11
            bad = (u >= t_bg) if bad else (u < t_gb)
            append(bad)

    def bad(self, step: int) -> bool:
        """True if the channel is in the bad state at ``step``."""
        if step < 0:
            raise ValueError(f"the Gilbert-Elliott chain starts at step 0, asked for step {step}")
        if step >= len(self._states):
            self._extend(step)
        return self._states[step] == 1

    def lost(self, step: int) -> bool:
        k = self._k
        return (draw64(k[1], step) >> 11) < (k[6] if self.bad(step) else k[5])


# ---------------------------------------------------------------------------
# Delay jitter, send schedules, links.


@dataclass(frozen=True)
class Jitter:
    """Extra delay, uniform in whole steps ``[0, max_steps]`` per message (stream ``key``).

    ``reorder=False``: a message never overtakes an earlier one on its link.
    """

    max_steps: int
    reorder: bool = False
    key: int = 0

    def __post_init__(self) -> None:
        if self.max_steps < 0:
            raise ValueError(f"max_steps must be >= 0, got {self.max_steps}")

    def at(self, step: int) -> int:
        """Jitter of the message sent at ``step``, in steps."""
        return ((draw64(self.key, step) >> 11) * (self.max_steps + 1)) >> 53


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
    is_up = link.schedule.is_up
    d = link.delay_steps
    lost = link.loss.lost if link.loss is not None else None
    if link.jitter is None and not link.delay_changes and lost is None:
        # The paper's links: a constant delay and a state schedule.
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

    # First in, first out: D(s_n) = max(raw(s_n), D of the latest delivered s_m, m < n),
    # over the send steps s_0 < s_1 < ... >= 0, computed in order and memoized.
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
    """

    links: Mapping[tuple[str, str], Link]
    gate: Gate = "receive"
    nodes: tuple[str, ...] = ()
    send: Mapping[str, SendSchedule] = field(default_factory=dict)
    freshness_steps: int = 1
    seed: int = 0
    switching: GraphSwitching | None = None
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
        """Smallest delay over all links (0 without links): how far ahead deliveries are known."""
        return min((l.min_delay_steps for l in self.links.values()), default=0)

    @property
    def max_delay_steps(self) -> int:
        """Largest base delay plus jitter over all links (0 without links)."""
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


# ---------------------------------------------------------------------------
# Parsing the [network] table of a scenario.

_TOP_KEYS = ("topology", "seed", "gate", "freshness", "delay", "jitter", "outage", "down", "loss",
             "switching", "send", "links")
_OUTAGE_KEYS = ("period", "fraction_down", "phase")
_LINK_KEYS = ("between", "from", "to", "delay", "jitter", "outage", "down", "loss")
_JITTER_KEYS = ("max", "reorder")
_SWITCHING_KEYS = ("graphs", "durations", "repeat")
_SEND_KEYS = ("period", "periods", "offset", "offsets")
_LOSS_KEYS = {
    "bernoulli": ("model", "p"),
    "gilbert-elliott": ("model", "p_good_to_bad", "p_bad_to_good", "loss_good", "loss_bad"),
}


def _check_keys(table: Mapping[str, Any], allowed: Sequence[str], path: str) -> None:
    unknown = [k for k in table if k not in allowed]
    if unknown:
        names = ", ".join(repr(k) for k in unknown)
        raise NetworkConfigError(
            f"{path}: unknown key(s) {names}; allowed: {', '.join(allowed)}"
        )


def _table(value: Any, path: str) -> Mapping[str, Any]:
    if not isinstance(value, Mapping):
        raise NetworkConfigError(f"{path}: expected a table, got {value!r}")
    return value


def _list(value: Any, path: str, what: str) -> Sequence[Any]:
    if isinstance(value, (str, bytes, Mapping)) or not isinstance(value, Sequence):
        raise NetworkConfigError(f"{path}: expected {what}, got {value!r}")
    return value


def _number(value: Any, path: str) -> float:
    # bool is an int subclass; `delay = true` is a typo, not 1 s.
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise NetworkConfigError(f"{path}: expected a finite number, got {value!r}")
    return float(value)


def _bool(value: Any, path: str) -> bool:
    if not isinstance(value, bool):
        raise NetworkConfigError(f"{path}: expected true or false, got {value!r}")
    return value


def _probability(table: Mapping[str, Any], key: str, path: str, default: float | None = None) -> float:
    if key not in table:
        if default is None:
            raise NetworkConfigError(f"{path}.{key}: required key is missing")
        return default
    p = _number(table[key], f"{path}.{key}")
    if not 0.0 <= p <= 1.0:
        raise NetworkConfigError(f"{path}.{key}: expected a probability in [0, 1], got {table[key]!r}")
    return p


def _steps(seconds: float, step: float, path: str, what: str = "") -> int:
    """``seconds`` as a whole number of steps of ``step`` s, or an error naming ``path``."""
    ratio = seconds / step
    n = round(ratio)
    if abs(ratio - n) > _MULTIPLE_RTOL * max(1.0, abs(ratio)):
        raise NetworkConfigError(
            f"{path}: {what or 'value'} {seconds!r} s must be a multiple of the "
            f"communication step h = {step!r} s"
        )
    return int(n)


def _time(value: Any, step: float, path: str, what: str, *, positive: bool = False) -> int:
    """A time >= 0 s (> 0 s if ``positive``) in whole steps."""
    seconds = _number(value, path)
    article = "an" if what[0] in "aeiou" else "a"
    if positive and not seconds > 0:
        raise NetworkConfigError(f"{path}: expected {article} {what} > 0 s, got {value!r}")
    if seconds < 0:
        raise NetworkConfigError(f"{path}: expected {article} {what} >= 0 s, got {value!r}")
    return _steps(seconds, step, path, what)


def _node(value: Any, nodes: Sequence[str], path: str) -> str:
    if not isinstance(value, str):
        raise NetworkConfigError(f"{path}: expected a node name (string), got {value!r}")
    if value not in nodes:
        raise NetworkConfigError(
            f"{path}: unknown node {value!r}; known nodes: {', '.join(nodes)}"
        )
    return value


def _pair(value: Any, nodes: Sequence[str], path: str) -> tuple[str, str]:
    if isinstance(value, (str, bytes)) or not isinstance(value, Sequence) or len(value) != 2:
        raise NetworkConfigError(f"{path}: expected a pair of node names, got {value!r}")
    a = _node(value[0], nodes, f"{path}[0]")
    b = _node(value[1], nodes, f"{path}[1]")
    if a == b:
        raise NetworkConfigError(f"{path}: a link needs two distinct nodes, got {a!r} twice")
    return a, b


def _delay(value: Any, step: float, path: str) -> tuple[int, tuple[tuple[int, int], ...]]:
    """A constant delay, or ``[[t0 = 0, d0], [t1, d1], ...]`` by send time: (d0, changes)."""
    if isinstance(value, (list, tuple)):
        if not value:
            raise NetworkConfigError(f"{path}: expected a delay or a non-empty list of [time, delay] pairs")
        pieces: list[tuple[int, int]] = []
        for i, item in enumerate(value):
            ipath = f"{path}[{i}]"
            if isinstance(item, (str, bytes)) or not isinstance(item, Sequence) or len(item) != 2:
                raise NetworkConfigError(f"{ipath}: expected a pair [time, delay] in s, got {item!r}")
            t = _time(item[0], step, f"{ipath}[0]", "time")
            d = _time(item[1], step, f"{ipath}[1]", "delay")
            if i == 0 and t != 0:
                raise NetworkConfigError(f"{ipath}[0]: the first delay must start at time 0.0, got {item[0]!r}")
            if i and t <= pieces[-1][0]:
                raise NetworkConfigError(
                    f"{ipath}[0]: times must increase, got {item[0]!r} after {value[i - 1][0]!r}"
                )
            pieces.append((t, d))
        return pieces[0][1], tuple(pieces[1:])
    return _time(value, step, path, "delay"), ()


def _outage(value: Any, step: float, path: str) -> LinkSchedule:
    if value == "none":
        return AlwaysUp()
    if isinstance(value, str):
        raise NetworkConfigError(f'{path}: expected a table or "none", got {value!r}')
    table = _table(value, path)
    _check_keys(table, _OUTAGE_KEYS, path)
    for key in ("period", "fraction_down"):
        if key not in table:
            raise NetworkConfigError(f"{path}.{key}: required key is missing")
    period = _number(table["period"], f"{path}.period")
    if period <= 0:
        raise NetworkConfigError(f"{path}.period: expected a number > 0 s, got {table['period']!r}")
    fraction = _number(table["fraction_down"], f"{path}.fraction_down")
    if not 0.0 <= fraction <= 1.0:
        raise NetworkConfigError(
            f"{path}.fraction_down: expected a number in [0, 1], got {table['fraction_down']!r}"
        )
    phase = _number(table.get("phase", 0.0), f"{path}.phase")
    period_steps = _steps(period, step, f"{path}.period", "period")
    down_steps = _steps(
        fraction * period, step, f"{path}.fraction_down", "down time fraction_down*period ="
    )
    phase_steps = _steps(phase, step, f"{path}.phase", "phase")
    if down_steps == 0:
        return AlwaysUp()
    return PeriodicOutage(period_steps, down_steps, phase_steps)


def _down(value: Any, step: float, path: str) -> LinkSchedule:
    items = _list(value, path, "a list of [start, end] intervals in s")
    intervals: list[tuple[int, int]] = []
    for i, item in enumerate(items):
        ipath = f"{path}[{i}]"
        if isinstance(item, (str, bytes)) or not isinstance(item, Sequence) or len(item) != 2:
            raise NetworkConfigError(f"{ipath}: expected an interval [start, end] in s, got {item!r}")
        a = _time(item[0], step, f"{ipath}[0]", "start time")
        b = _time(item[1], step, f"{ipath}[1]", "end time")
        if not a < b:
            raise NetworkConfigError(f"{ipath}: expected start < end, got {list(item)!r}")
        if intervals:
            pa, pb = intervals[-1]
            prev = list(items[i - 1])
            if a < pb:
                kind = "overlaps" if b > pa else "is not sorted after"
                raise NetworkConfigError(
                    f"{path}: interval {path}[{i}] = {list(item)!r} {kind} {path}[{i - 1}] = {prev!r} "
                    "(down intervals are half-open [start, end), sorted and non-overlapping)"
                )
        intervals.append((a, b))
    return DownIntervals(tuple(intervals)) if intervals else AlwaysUp()


LossFactory = Callable[[int], LossModel]


def _loss(value: Any, path: str) -> LossFactory | None:
    """Parsed loss settings; the model of one link is ``factory(rng key of the link)``."""
    if value == "none":
        return None
    if isinstance(value, str):
        raise NetworkConfigError(f'{path}: expected a table or "none", got {value!r}')
    table = _table(value, path)
    if "model" not in table:
        raise NetworkConfigError(f"{path}.model: required key is missing (one of {', '.join(_LOSS_KEYS)})")
    model = table["model"]
    if model not in _LOSS_KEYS:
        raise NetworkConfigError(f"{path}.model: expected one of {', '.join(_LOSS_KEYS)}, got {model!r}")
    _check_keys(table, _LOSS_KEYS[model], path)
    if model == "bernoulli":
        p = _probability(table, "p", path)
        return lambda key: BernoulliLoss(p, key)
    gb = _probability(table, "p_good_to_bad", path)
    bg = _probability(table, "p_bad_to_good", path)
    lg = _probability(table, "loss_good", path, 0.0)
    lb = _probability(table, "loss_bad", path, 1.0)
    return lambda key: GilbertElliottLoss(gb, bg, lg, lb, key)


def _jitter(value: Any, step: float, path: str) -> tuple[int, bool] | None:
    if value == "none":
        return None
    if isinstance(value, str):
        raise NetworkConfigError(f'{path}: expected a table or "none", got {value!r}')
    table = _table(value, path)
    _check_keys(table, _JITTER_KEYS, path)
    if "max" not in table:
        raise NetworkConfigError(f"{path}.max: required key is missing")
    max_steps = _time(table["max"], step, f"{path}.max", "jitter")
    reorder = _bool(table.get("reorder", False), f"{path}.reorder")
    return max_steps, reorder


def _switching(value: Any, nodes: Sequence[str], edges: set[frozenset[str]], step: float,
               path: str, topo_path: str) -> GraphSwitching:
    table = _table(value, path)
    _check_keys(table, _SWITCHING_KEYS, path)
    for key in ("graphs", "durations"):
        if key not in table:
            raise NetworkConfigError(f"{path}.{key}: required key is missing")
    graphs_raw = _list(table["graphs"], f"{path}.graphs", "a list of graphs (lists of node pairs)")
    if not graphs_raw:
        raise NetworkConfigError(f"{path}.graphs: expected at least one graph")
    graphs: list[frozenset[tuple[str, str]]] = []
    for g, graph in enumerate(graphs_raw):
        gpath = f"{path}.graphs[{g}]"
        items = _list(graph, gpath, "a list of node pairs")
        seen: set[tuple[str, str]] = set()
        for e, item in enumerate(items):
            epath = f"{gpath}[{e}]"
            a, b = _pair(item, nodes, epath)
            if frozenset((a, b)) not in edges:
                raise NetworkConfigError(f"{epath}: {a!r}-{b!r} is not an edge of {topo_path}")
            if _edge(a, b) in seen:
                raise NetworkConfigError(f"{epath}: edge {a!r}-{b!r} is listed twice in this graph")
            seen.add(_edge(a, b))
        graphs.append(frozenset(seen))
    durations_raw = _list(table["durations"], f"{path}.durations", "a list of durations in s")
    if len(durations_raw) != len(graphs):
        raise NetworkConfigError(
            f"{path}.durations: expected {len(graphs)} durations (one per graph), got {len(durations_raw)}"
        )
    durations = [
        _time(d, step, f"{path}.durations[{i}]", "duration", positive=True)
        for i, d in enumerate(durations_raw)
    ]
    repeat = _bool(table.get("repeat", True), f"{path}.repeat")
    return GraphSwitching(tuple(graphs), tuple(durations), repeat)


def _send(value: Any, nodes: Sequence[str], step: float, path: str) -> dict[str, SendSchedule]:
    table = _table(value, path)
    _check_keys(table, _SEND_KEYS, path)
    period_path = f"{path}.period"
    period = _time(table["period"], step, period_path, "period", positive=True) if "period" in table else 1
    offset_path = f"{path}.offset"
    offset = _time(table["offset"], step, offset_path, "offset") if "offset" in table else 0
    per_node: dict[str, dict[str, tuple[int, str]]] = {}
    for key, what in (("periods", "period"), ("offsets", "offset")):
        if key not in table:
            continue
        sub = _table(table[key], f"{path}.{key}")
        for name, v in sub.items():
            npath = f"{path}.{key}.{name}"
            _node(name, nodes, npath)
            steps = _time(v, step, npath, what, positive=(what == "period"))
            per_node.setdefault(name, {})[what] = (steps, npath)
    out: dict[str, SendSchedule] = {}
    for n in nodes:
        p, p_path = per_node.get(n, {}).get("period", (period, period_path))
        o, o_path = per_node.get(n, {}).get("offset", (offset, offset_path))
        if not o < p:
            raise NetworkConfigError(
                f"{o_path}: offset of {n!r} ({o} steps) must be smaller than its send period "
                f"({p} steps, {p_path})"
            )
        out[n] = SendSchedule(p, o)
    return out


@dataclass
class _LinkSpec:
    """Settings of one directed link while the config is read (seconds already in steps)."""

    outage: LinkSchedule
    down: LinkSchedule
    delay: tuple[int, tuple[tuple[int, int], ...]]
    jitter: tuple[int, bool] | None
    loss: LossFactory | None


def plan_from_config(
    cfg: Mapping[str, Any],
    nodes: Sequence[str],
    step: float,
    *,
    path: str = "network",
) -> NetworkPlan:
    """Compile the ``[network]`` table of a scenario (``cfg``) into a :class:`NetworkPlan`.

    ``nodes`` are the names the topology may use, ``step`` is the communication
    step h in seconds and ``path`` is the table's key path used in error messages.
    Every undirected topology edge gives two directed links; ``[[network.links]]``
    entries override delay, jitter, outage, down and/or loss of an edge
    (``between``) or of one direction (``from``/``to``). See the module
    docstring for the keys.
    """
    if isinstance(step, bool) or not isinstance(step, (int, float)) or not 0 < step < math.inf:
        raise ValueError(f"communication step h must be a finite number > 0, got {step!r}")
    nodes = tuple(nodes)
    cfg = _table(cfg, path)
    _check_keys(cfg, _TOP_KEYS, path)

    if "topology" not in cfg:
        raise NetworkConfigError(f"{path}.topology: required key is missing (use [] for no links)")
    topology = cfg["topology"]
    if isinstance(topology, (str, bytes)) or not isinstance(topology, Sequence):
        raise NetworkConfigError(f"{path}.topology: expected a list of node pairs, got {topology!r}")
    edges: list[tuple[str, str]] = []
    seen: set[frozenset[str]] = set()
    for i, item in enumerate(topology):
        a, b = _pair(item, nodes, f"{path}.topology[{i}]")
        if frozenset((a, b)) in seen:
            raise NetworkConfigError(f"{path}.topology[{i}]: edge {a!r}-{b!r} is listed twice")
        seen.add(frozenset((a, b)))
        edges.append((a, b))

    seed = cfg.get("seed", 0)
    if isinstance(seed, bool) or not isinstance(seed, int):
        raise NetworkConfigError(f"{path}.seed: expected an integer, got {seed!r}")
    gate = cfg.get("gate", "receive")
    if gate not in GATES:
        raise NetworkConfigError(f"{path}.gate: expected one of {', '.join(GATES)}, got {gate!r}")
    freshness = (
        _time(cfg["freshness"], step, f"{path}.freshness", "freshness window", positive=True)
        if "freshness" in cfg else 1
    )
    default = _LinkSpec(
        outage=_outage(cfg["outage"], step, f"{path}.outage") if "outage" in cfg else AlwaysUp(),
        down=_down(cfg["down"], step, f"{path}.down") if "down" in cfg else AlwaysUp(),
        delay=_delay(cfg.get("delay", 0.0), step, f"{path}.delay"),
        jitter=_jitter(cfg["jitter"], step, f"{path}.jitter") if "jitter" in cfg else None,
        loss=_loss(cfg["loss"], f"{path}.loss") if "loss" in cfg else None,
    )
    switching = (
        _switching(cfg["switching"], nodes, seen, step, f"{path}.switching", f"{path}.topology")
        if "switching" in cfg else None
    )
    send = _send(cfg["send"], nodes, step, f"{path}.send") if "send" in cfg else {}

    directed: dict[tuple[str, str], _LinkSpec] = {}
    for a, b in edges:
        directed[(a, b)] = _LinkSpec(**vars(default))
        directed[(b, a)] = _LinkSpec(**vars(default))

    overrides = cfg.get("links", ())
    if isinstance(overrides, (str, bytes)) or not isinstance(overrides, Sequence):
        raise NetworkConfigError(f"{path}.links: expected a list of tables, got {overrides!r}")
    overridden: dict[tuple[str, str], str] = {}
    for i, entry in enumerate(overrides):
        lpath = f"{path}.links[{i}]"
        entry = _table(entry, lpath)
        _check_keys(entry, _LINK_KEYS, lpath)
        has_between = "between" in entry
        has_dir = "from" in entry or "to" in entry
        if has_between == has_dir:
            raise NetworkConfigError(f"{lpath}: give either 'between' or both 'from' and 'to'")
        if has_between:
            a, b = _pair(entry["between"], nodes, f"{lpath}.between")
            keys = [(a, b), (b, a)]
        else:
            for key in ("from", "to"):
                if key not in entry:
                    raise NetworkConfigError(f"{lpath}.{key}: required with the other of 'from'/'to'")
            a = _node(entry["from"], nodes, f"{lpath}.from")
            b = _node(entry["to"], nodes, f"{lpath}.to")
            if a == b:
                raise NetworkConfigError(f"{lpath}: a link needs two distinct nodes, got {a!r} twice")
            keys = [(a, b)]
        if (a, b) not in directed:
            raise NetworkConfigError(f"{lpath}: {a!r}-{b!r} is not an edge of {path}.topology")
        # Parsed once per entry (errors name the entry), applied to each direction.
        parsed: dict[str, Any] = {}
        if "delay" in entry:
            parsed["delay"] = _delay(entry["delay"], step, f"{lpath}.delay")
        if "jitter" in entry:
            parsed["jitter"] = _jitter(entry["jitter"], step, f"{lpath}.jitter")
        if "outage" in entry:
            parsed["outage"] = _outage(entry["outage"], step, f"{lpath}.outage")
        if "down" in entry:
            parsed["down"] = _down(entry["down"], step, f"{lpath}.down")
        if "loss" in entry:
            parsed["loss"] = _loss(entry["loss"], f"{lpath}.loss")
        for key in keys:
            if key in overridden:
                raise NetworkConfigError(
                    f"{lpath}: link {key[0]!r} -> {key[1]!r} is listed twice "
                    f"(also in {overridden[key]})"
                )
            overridden[key] = lpath
            for name, value in parsed.items():
                setattr(directed[key], name, value)

    links: dict[tuple[str, str], Link] = {}
    for (a, b), spec in directed.items():
        parts = [spec.outage, spec.down]
        if switching is not None:
            parts.append(SwitchedEdge(switching, a, b))
        jitter = None
        if spec.jitter is not None:
            jitter = Jitter(spec.jitter[0], spec.jitter[1], rng_key(seed, a, b, "jitter"))
        loss = spec.loss(rng_key(seed, a, b, "loss")) if spec.loss is not None else None
        links[(a, b)] = Link(a, b, all_up(parts), spec.delay[0], loss, jitter, spec.delay[1])
    return NetworkPlan(links=links, gate=gate, nodes=nodes, send=send, freshness_steps=freshness,
                       seed=seed, switching=switching)
