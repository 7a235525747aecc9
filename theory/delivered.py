"""The graph the laws actually had: which neighbours were present, step by step, from the messages
a run delivered (network.csv's records), for any network model (schedules or an acoustic channel).

A receiver has sender j present at step k iff the newest message of j delivered by k (newest by
send step) was delivered less than `freshness_steps` steps before k: the rule of
network.station.Port.fresh, which sets the laws' valid flags.  Edges follow THE edge rule of
theory.graphs.  Records arrive as the emulator hands them over, in send-step order, so the
presence of every step before the newest send step is final and is counted then: memory stays
bounded by the records in flight, not the run's length.
"""
from __future__ import annotations

from collections.abc import Iterable, Sequence

import numpy as np

from theory.graphs import DEFAULT_EDGE_RULE, EdgeRule, connected_rows, edges_of_links


class _LinkPresence:
    """The steps at which one receiver has one sender present, as disjoint [start, end) intervals."""

    def __init__(self, fresh: int):
        self.fresh = fresh
        self.intervals: list[list[int]] = []
        self.last_send = -1

    def add(self, send: int, deliver: int) -> None:
        self.last_send = send
        iv = self.intervals
        # From `deliver` on this message is the newest delivered one: earlier messages count
        # only before it (one delivered later than it never becomes the newest).
        while iv and iv[-1][0] >= deliver:
            iv.pop()
        if iv and iv[-1][1] >= deliver:
            iv[-1][1] = deliver + self.fresh
        else:
            iv.append([deliver, deliver + self.fresh])

    def states(self, first: int, end: int) -> np.ndarray:
        """Presence at steps first..end-1; intervals wholly before `end` are dropped."""
        out = np.zeros(end - first, dtype=bool)
        for a, b in self.intervals:
            if a < end and b > first:
                out[max(a, first) - first: min(b, end) - first] = True
        self.intervals = [iv for iv in self.intervals if iv[1] > end]
        return out


class DeliveredConnectivity:
    """Whether the graph of present neighbours is connected, per step 0..n_steps-1, fed with a
    run's message records (network.wire.MessageRecord, in send-step order) block by block."""

    def __init__(self, nodes: Sequence[str], links: Iterable[tuple[str, str]], n_steps: int,
                 freshness_steps: int, rule: EdgeRule = DEFAULT_EDGE_RULE):
        self._names = tuple(nodes)
        self._links = {tuple(link): _LinkPresence(freshness_steps) for link in links}
        self._rule = rule
        self._connected = np.zeros(max(n_steps, 0), dtype=bool)
        self._done = 0      # steps [0, done) counted
        self._send = 0      # newest send step seen: steps before it are final

    def __call__(self, records: Sequence) -> None:
        for r in records:
            if r.send_step < self._send:
                raise ValueError(f"message records out of send order: step {r.send_step} after {self._send}")
            self._send = r.send_step
            presence = self._links.get((r.src, r.dst))
            if r.delivered and presence is not None:
                presence.add(r.send_step, r.deliver_step)
        self._count(self._send)

    def _count(self, end: int) -> None:
        end = min(end, len(self._connected))
        if end <= self._done:
            return
        first = self._done
        states = {link: p.states(first, end) for link, p in self._links.items()}
        edges, matrix = edges_of_links(self._names, self._links, lambda s, d: states.get((s, d)), end - first,
                                       self._rule)
        self._connected[first:end] = connected_rows(len(self._names), edges, matrix)
        self._done = end

    def fraction(self, n_steps: int) -> float | None:
        """Share of steps 0..n_steps-1 (a run's completed steps) with a connected graph."""
        n_steps = min(n_steps, len(self._connected))
        if n_steps < 1:
            return None
        self._count(n_steps)
        return float(self._connected[:n_steps].mean())
