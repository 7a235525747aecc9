"""Link state over simulation steps: always up, periodic outage, down intervals, graph switching.

A link is up at a step iff every part of its schedule says up (:func:`all_up`).
"""

from __future__ import annotations

import bisect
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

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


def edge(a: str, b: str) -> tuple[str, str]:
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
        graphs = tuple(frozenset(edge(a, b) for a, b in g) for g in self.graphs)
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
        e = edge(self.a, self.b)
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
