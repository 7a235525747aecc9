"""Connectivity over time: brief connectivity losses (Definition 3.1), the dwell time tau_D and
uniform connectivity in mean (Definition 3.3), exactly at step resolution."""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from .graphs import GraphSequence, is_connected


def _max_rise(increments: np.ndarray) -> float:
    """max over a <= b of sum(increments[a:b]) (0 for the empty window)."""
    prefix = np.concatenate(([0], np.cumsum(increments)))
    return float(np.max(prefix - np.minimum.accumulate(prefix)))


def _longest_run(flags: np.ndarray) -> int:
    best = run = 0
    for f in flags:
        run = run + 1 if f else 0
        best = max(best, run)
    return best


def loss_bound(disconnected: Sequence[bool] | np.ndarray, step: float, alpha: float) -> float | None:
    """Smallest T0 with T_p(t, tau) <= alpha (t - tau) + (1 - alpha) T0 for every window.

    T_p(t, tau) - alpha (t - tau) is piecewise linear in t and tau with kinks on step
    boundaries, so its maximum over all real windows inside the horizon is attained on step
    boundaries: T0 = max_window (T_p - alpha (t - tau)) / (1 - alpha), a maximum-rise scan
    of the prefix sums of (chi_k - alpha) h.  Returns 0.0 when no window loses connectivity
    faster than alpha (then any T0 > 0 works) and None for alpha >= 1 (every T0 works).
    """
    if not 0.0 <= alpha <= 1.0:
        raise ValueError(f"alpha must be in [0, 1], got {alpha!r}")
    if alpha >= 1.0:
        return None
    chi = np.asarray(disconnected, dtype=float)
    return _max_rise((chi - alpha) * step) / (1.0 - alpha)


@dataclass(frozen=True)
class BCL:
    """Brief connectivity losses over a horizon (Definition 3.1).

    alpha: disconnected fraction of the horizon (the long-run rate for a periodic schedule
    observed over whole periods); T0: the smallest bound for that alpha (None when
    alpha = 1: never connected, (3.3) then says nothing); longest_outage: longest run of
    consecutive disconnected steps (T0 >= longest_outage always: a window inside an outage
    needs t - tau <= T0).
    """

    alpha: float
    T0: float | None
    loss_time: float
    longest_outage: float
    horizon: float


def brief_connectivity_losses(disconnected: Sequence[bool] | np.ndarray, step: float) -> BCL:
    """alpha and the smallest T0 of Definition 3.1, exactly (integer arithmetic).

    With N steps of which D are disconnected, alpha = D / N and the scan runs on the
    integers N chi_k - D, so T0 = h * max_rise / (N - D) carries no rounding error.
    """
    chi = np.asarray(disconnected, dtype=bool)
    N, D = int(chi.size), int(chi.sum())
    if N == 0:
        raise ValueError("empty horizon")
    alpha = D / N
    T0 = None if D == N else step * _max_rise(N * chi.astype(np.int64) - D) / (N - D)
    return BCL(alpha, T0, D * step, _longest_run(chi) * step, N * step)


def switch_steps(seq: GraphSequence) -> np.ndarray:
    """Steps k >= 1 at which p switches (G_p(k) differs from G_p(k-1))."""
    return np.flatnonzero(np.diff(seq.graph_of_step)) + 1


def dwell_time(seq: GraphSequence) -> float | None:
    """tau_D: shortest interval between consecutive switches of p(t) in the horizon.

    None when p switches fewer than twice (no two consecutive switches to measure).
    The horizon's first and last runs are not intervals between switches and do not count.
    """
    s = switch_steps(seq)
    return float(np.diff(s).min() * seq.step) if s.size >= 2 else None


@dataclass(frozen=True)
class UCM:
    """Definition 3.3 at step resolution.

    holds: every window of T_steps consecutive steps inside the horizon has a connected
    union graph, for some T_steps <= n_steps; T = T_steps h is the smallest such multiple
    of h.  Windows are half-open [t, t + T) as in the proof of Theorem 5.2 (the graphs at t
    and at the switching times s_i < t + T); any real T > (T_steps - 1) h works as well.
    worst_start: start of a window of T_steps - 1 steps whose union is disconnected.
    """

    holds: bool
    T: float | None
    T_steps: int | None
    worst_start: float | None
    horizon: float


class _WindowUnion:
    """The union graph of a sliding window of runs: edge multiplicities and a verdict cache."""

    def __init__(self, seq: GraphSequence) -> None:
        self.seq = seq
        self.edge_lists = [np.array(sorted(g), dtype=np.int64) for g in seq.graphs]
        self.counts = np.zeros(len(seq.edges), dtype=np.int64)
        self.present: set[int] = set()
        self.verdicts: dict[frozenset[int], bool] = {}
        self.connected_runs = 0  # runs of a connected graph inside: then the union is connected

    def clear(self) -> None:
        self.present.clear()
        self.counts[:] = 0
        self.connected_runs = 0

    def connected(self) -> bool:
        if self.connected_runs:
            return True
        key = frozenset(self.present)
        if key not in self.verdicts:
            self.verdicts[key] = is_connected(self.seq.n, [self.seq.edges[e] for e in key])
        return self.verdicts[key]

    def add(self, g: int) -> None:
        self.connected_runs += self.seq.graph_connected[g]
        idx = self.edge_lists[g]
        self.present.update(idx[self.counts[idx] == 0].tolist())
        self.counts[idx] += 1

    def remove(self, g: int) -> None:
        self.connected_runs -= self.seq.graph_connected[g]
        idx = self.edge_lists[g]
        self.counts[idx] -= 1
        self.present.difference_update(idx[self.counts[idx] == 0].tolist())


def uniformly_connected_in_mean(seq: GraphSequence) -> UCM:
    """Smallest window length (in steps) whose union graph is connected everywhere.

    Two pointers over the runs of equal graphs: the worst window starts at the first step
    of a run (starting later inside a run only adds steps to the union) and the shortest
    connected window from run i ends no earlier than the one from run i - 1.
    """
    N = seq.n_steps
    if seq.n < 2:
        return UCM(True, seq.step, 1, None, seq.horizon)
    segs = seq.segments()
    window = _WindowUnion(seq)
    worst, worst_start, j = 0, None, 0
    for i, (start, _, g) in enumerate(segs):
        if j <= i:  # empty window: start afresh at run i
            window.clear()
            j = i
        while not window.connected() and j < len(segs):
            window.add(segs[j][2])
            j += 1
        need = segs[j - 1][0] + 1 - start if window.connected() else N - start + 1
        if need > worst:
            worst, worst_start = need, start
        window.remove(g)
    if worst > N:
        return UCM(False, None, None, 0.0, seq.horizon)
    return UCM(True, worst * seq.step, worst, (worst_start or 0) * seq.step, seq.horizon)
