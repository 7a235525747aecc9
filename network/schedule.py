"""Link schedules and the network plan, in simulation steps (pure, no Zenoh).

Time is an integer step counter k (t = k*h). Every time value of a scenario is
compiled to whole steps once, in :func:`plan_from_config`, so deciding a message
never touches floats and a run's deliveries do not depend on rounding.

A message sent by ``src`` at step ``s`` on the directed link ``src -> dst`` with
constant delay ``d`` is delivered at step ``s + d`` or dropped. Which step the
link state is read at is the plan's *gate*:

- ``gate="receive"`` (default; the paper's eqs (3.7)/(6.2)): gamma_j(t - tau) is
  used at t iff the link is up at t, so the link is evaluated at the delivery
  step ``s + d``.
- ``gate="send"``: the message must leave while the link is up, so the link is
  evaluated at the send step ``s``.

With zero delay both gates coincide.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any, Literal, Protocol, runtime_checkable

Gate = Literal["receive", "send"]
GATES: tuple[str, ...] = ("receive", "send")

# Relative tolerance for "this time is a whole number of steps".
_MULTIPLE_RTOL = 1e-9


class NetworkConfigError(ValueError):
    """A network section of a scenario is invalid; the message names the key path."""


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
class Link:
    """A directed link ``src -> dst`` with a schedule and a constant delay in steps."""

    src: str
    dst: str
    schedule: LinkSchedule
    delay_steps: int = 0

    def __post_init__(self) -> None:
        if self.src == self.dst:
            raise ValueError(f"a link needs two distinct nodes, got {self.src!r} -> {self.dst!r}")
        if self.delay_steps < 0:
            raise ValueError(f"delay_steps must be >= 0, got {self.delay_steps}")


def decide_link(link: Link, gate: Gate, send_step: int) -> int | None:
    """Delivery step of a message sent at ``send_step`` on ``link``, or None if dropped."""
    deliver = send_step + link.delay_steps
    return deliver if link.schedule.is_up(deliver if gate == "receive" else send_step) else None


@dataclass(frozen=True)
class NetworkPlan:
    """Every directed link of a run, keyed by ``(src, dst)``, plus the gate and the node names."""

    links: Mapping[tuple[str, str], Link]
    gate: Gate = "receive"
    nodes: tuple[str, ...] = ()
    _out: Mapping[str, tuple[Link, ...]] = field(init=False, repr=False, compare=False)
    _in: Mapping[str, tuple[str, ...]] = field(init=False, repr=False, compare=False)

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
        # Frozen: freeze the mapping too and precompute the per-node indexes once.
        object.__setattr__(self, "links", MappingProxyType(dict(self.links)))
        object.__setattr__(self, "nodes", nodes)
        out = {
            n: tuple(sorted((l for l in self.links.values() if l.src == n), key=lambda l: l.dst))
            for n in nodes
        }
        inn = {n: tuple(sorted(l.src for l in self.links.values() if l.dst == n)) for n in nodes}
        object.__setattr__(self, "_out", MappingProxyType(out))
        object.__setattr__(self, "_in", MappingProxyType(inn))

    def out_links(self, src: str) -> tuple[Link, ...]:
        """Links leaving ``src``, sorted by destination."""
        return self._out.get(src, ())

    def in_sources(self, dst: str) -> tuple[str, ...]:
        """Sources of the links entering ``dst``, sorted."""
        return self._in.get(dst, ())

    @property
    def min_delay_steps(self) -> int:
        """Smallest delay over all links (0 without links): how far ahead deliveries are known."""
        return min((l.delay_steps for l in self.links.values()), default=0)

    def decide(self, src: str, dst: str, send_step: int) -> int | None:
        """Delivery step of a message ``src -> dst`` sent at ``send_step``, or None if dropped."""
        return decide_link(self.links[(src, dst)], self.gate, send_step)


# ---------------------------------------------------------------------------
# Parsing the [network] table of a scenario.

_TOP_KEYS = ("topology", "delay", "gate", "outage", "links")
_OUTAGE_KEYS = ("period", "fraction_down", "phase")
_LINK_KEYS = ("between", "from", "to", "delay", "outage")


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


def _number(value: Any, path: str) -> float:
    # bool is an int subclass; `delay = true` is a typo, not 1 s.
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise NetworkConfigError(f"{path}: expected a finite number, got {value!r}")
    return float(value)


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


def _delay(value: Any, step: float, path: str) -> int:
    seconds = _number(value, path)
    if seconds < 0:
        raise NetworkConfigError(f"{path}: expected a delay >= 0 s, got {value!r}")
    return _steps(seconds, step, path, "delay")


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
        fraction * period, step, f"{path}.fraction_down", f"down time fraction_down*period ="
    )
    phase_steps = _steps(phase, step, f"{path}.phase", "phase")
    if down_steps == 0:
        return AlwaysUp()
    return PeriodicOutage(period_steps, down_steps, phase_steps)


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
    entries override delay and/or outage of an edge (``between``) or of one
    direction (``from``/``to``).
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

    gate = cfg.get("gate", "receive")
    if gate not in GATES:
        raise NetworkConfigError(f"{path}.gate: expected one of {', '.join(GATES)}, got {gate!r}")
    delay = _delay(cfg.get("delay", 0.0), step, f"{path}.delay")
    schedule = _outage(cfg["outage"], step, f"{path}.outage") if "outage" in cfg else AlwaysUp()

    directed: dict[tuple[str, str], tuple[LinkSchedule, int]] = {}
    for a, b in edges:
        directed[(a, b)] = (schedule, delay)
        directed[(b, a)] = (schedule, delay)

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
        for key in keys:
            if key in overridden:
                raise NetworkConfigError(
                    f"{lpath}: link {key[0]!r} -> {key[1]!r} is listed twice "
                    f"(also in {overridden[key]})"
                )
            overridden[key] = lpath
            link_schedule, link_delay = directed[key]
            if "delay" in entry:
                link_delay = _delay(entry["delay"], step, f"{lpath}.delay")
            if "outage" in entry:
                link_schedule = _outage(entry["outage"], step, f"{lpath}.outage")
            directed[key] = (link_schedule, link_delay)

    links = {key: Link(key[0], key[1], s, d) for key, (s, d) in directed.items()}
    return NetworkPlan(links=links, gate=gate, nodes=nodes)
