"""The graph sequence G_p(k) of a network plan, and THE edge rule.

Time is the plan's integer step counter k, t = k*h.  The switching signal p(t) is piecewise
constant on the step intervals [k h, (k+1) h), so everything here is exact at step resolution
over the horizon [0, n_steps h).

Only the public surface of :mod:`network.schedule` is used: ``plan.links`` (mapping
``(src, dst) -> Link`` with ``.schedule.is_up(k)`` and ``.delay_steps``), ``plan.nodes`` and
``plan.gate``, so new schedule kinds work here unchanged.  :func:`connected_fraction` is the
one place a run's summary and ``cpf theory`` get "the share of connected steps" from.
"""
from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np

from network.schedule import NetworkPlan

EdgeRule = Literal["both", "either"]
EDGE_RULES: tuple[str, ...] = ("both", "either")
DEFAULT_EDGE_RULE: EdgeRule = "both"

EDGE_RULE_REASON = {
    "both": (
        "an undirected edge {i, j} is present at step k iff both directed links i->j and "
        "j->i are up at k: the paper assumes bidirectional links (i in N_j <=> j in N_i, "
        "section 2) and a symmetric Laplacian L = D - A; a one-way link is treated as absent, "
        "so a graph is never called connected because of a link only one side can use"
    ),
    "either": (
        "an undirected edge {i, j} is present at step k iff at least one of i->j, j->i is up "
        "(optimistic: a one-way link counts as an edge, outside the paper's symmetric analysis)"
    ),
}


def laplacian(n: int, edges: Iterable[tuple[int, int]]) -> np.ndarray:
    """Laplacian L = D - A of the undirected graph on nodes 0..n-1 with the given edges."""
    e = np.asarray(list(edges), dtype=np.int64).reshape(-1, 2)
    if np.any(e[:, 0] == e[:, 1]):
        raise ValueError(f"self-loop in {e[e[:, 0] == e[:, 1]].tolist()}")
    L = np.zeros((n, n))
    np.add.at(L, (e[:, 0], e[:, 0]), 1.0)
    np.add.at(L, (e[:, 1], e[:, 1]), 1.0)
    np.add.at(L, (e[:, 0], e[:, 1]), -1.0)
    np.add.at(L, (e[:, 1], e[:, 0]), -1.0)
    return L


def is_connected(n: int, edges: Iterable[tuple[int, int]]) -> bool:
    """Whether the undirected graph on nodes 0..n-1 is connected (one node: yes)."""
    parent = list(range(n))

    def find(a: int) -> int:
        while parent[a] != a:
            parent[a] = parent[parent[a]]
            a = parent[a]
        return a

    components = n
    for i, j in edges:
        ri, rj = find(i), find(j)
        if ri != rj:
            parent[ri] = rj
            components -= 1
    return components <= 1


@dataclass(frozen=True, eq=False)
class GraphSequence:
    """G_p(k) for k = 0..n_steps-1: which distinct graph occurs at each step.

    ``edges`` are the candidate undirected edges (index pairs i < j into ``nodes``),
    ``graphs`` the distinct edge sets that occur (indices into ``edges``, in order of first
    occurrence) and ``graph_of_step[k]`` the index of the graph at step k.
    """

    nodes: tuple[str, ...]
    edges: tuple[tuple[int, int], ...]
    graphs: tuple[frozenset[int], ...]
    graph_of_step: np.ndarray
    graph_connected: tuple[bool, ...]
    step: float
    rule: EdgeRule

    @property
    def n(self) -> int:
        return len(self.nodes)

    @property
    def n_steps(self) -> int:
        return int(self.graph_of_step.size)

    @property
    def horizon(self) -> float:
        return self.n_steps * self.step

    @property
    def connected(self) -> np.ndarray:
        """Per step: is G_p(k) connected."""
        return np.asarray(self.graph_connected, dtype=bool)[self.graph_of_step]

    @property
    def connected_fraction(self) -> float:
        """Share of the horizon's steps at which G_p(k) is connected."""
        return float(self.connected.mean())

    def graph_edges(self, g: int) -> list[tuple[int, int]]:
        return [self.edges[e] for e in sorted(self.graphs[g])]

    def edge_names(self, g: int) -> list[tuple[str, str]]:
        return [(self.nodes[i], self.nodes[j]) for i, j in self.graph_edges(g)]

    def laplacian(self, g: int) -> np.ndarray:
        return laplacian(self.n, self.graph_edges(g))

    def segments(self) -> list[tuple[int, int, int]]:
        """Maximal runs of one graph: (first step, length in steps, graph index)."""
        ids = self.graph_of_step
        if ids.size == 0:
            return []
        starts = np.flatnonzero(np.diff(ids)) + 1
        bounds = np.concatenate(([0], starts, [ids.size]))
        return [(int(a), int(b - a), int(ids[a])) for a, b in zip(bounds[:-1], bounds[1:])]


def _check_inputs(plan: NetworkPlan, n_steps: int, step: float, nodes: Sequence[str] | None,
                  rule: str) -> tuple[str, ...]:
    if rule not in EDGE_RULES:
        raise ValueError(f"rule must be one of {EDGE_RULES}, got {rule!r}")
    if isinstance(n_steps, bool) or not isinstance(n_steps, (int, np.integer)) or n_steps < 1:
        raise ValueError(f"n_steps must be an integer >= 1, got {n_steps!r}")
    if not step > 0 or not math.isfinite(step):
        raise ValueError(f"step must be a finite number > 0, got {step!r}")
    names = tuple(nodes) if nodes else tuple(plan.nodes)
    if len(set(names)) != len(names):
        raise ValueError(f"duplicate node names in {names!r}")
    known = set(names)
    for src, dst in plan.links:
        if src not in known or dst not in known:
            raise ValueError(f"link {src!r} -> {dst!r} uses a node not in {names!r}")
    return names


def edge_states(plan: NetworkPlan, names: Sequence[str], n_steps: int,
                rule: EdgeRule) -> tuple[list[tuple[int, int]], np.ndarray]:
    """THE edge rule: the candidate undirected edges and, per step, which of them are present.

    A directed link is up at step k iff ``plan.links[(src, dst)].schedule.is_up(k)``.
    ``rule="both"`` (the paper's setting): edge {i, j} is present iff both directions are
    up -- see ``EDGE_RULE_REASON``; a one-way link is never an edge.  ``rule="either"``: iff
    one is.  Returns (edges as index pairs i < j, bool matrix of shape (n_steps, edges)).
    """
    def up(src: str, dst: str) -> np.ndarray | None:
        link = plan.links.get((src, dst))
        if link is None:
            return None
        is_up = link.schedule.is_up
        return np.fromiter((bool(is_up(k)) for k in range(n_steps)), bool, n_steps)

    return edges_of_links(names, plan.links, up, n_steps, rule)


def edges_of_links(names: Sequence[str], links: Iterable[tuple[str, str]],
                   up: Callable[[str, str], np.ndarray | None], n_steps: int,
                   rule: EdgeRule) -> tuple[list[tuple[int, int]], np.ndarray]:
    """The edge rule over directed links whose per-step states `up(src, dst)` gives (None: no
    such link): (edges as index pairs i < j, bool matrix of shape (n_steps, edges))."""
    index = {name: i for i, name in enumerate(names)}
    pairs = sorted({(min(index[s], index[d]), max(index[s], index[d])) for s, d in links})
    edges: list[tuple[int, int]] = []
    states: list[np.ndarray] = []
    for i, j in pairs:
        a, b = up(names[i], names[j]), up(names[j], names[i])
        if rule == "both":
            if a is None or b is None:
                continue  # a one-way link is never an undirected edge
            state = a & b
        else:
            state = a if b is None else b if a is None else (a | b)
        edges.append((i, j))
        states.append(state)
    matrix = np.stack(states, axis=1) if states else np.zeros((n_steps, 0), dtype=bool)
    return edges, matrix


def connected_rows(n: int, edges: Sequence[tuple[int, int]], matrix: np.ndarray) -> np.ndarray:
    """Per row of an edge-state matrix: is the graph of its present edges connected."""
    of_row, first_rows = _distinct_rows(matrix)
    connected = np.array([is_connected(n, [edges[e] for e in np.flatnonzero(matrix[k])]) for k in first_rows],
                         dtype=bool)
    return connected[of_row] if len(first_rows) else np.zeros(0, dtype=bool)


def _distinct_rows(matrix: np.ndarray) -> tuple[np.ndarray, list[int]]:
    """Per row the index of its distinct value (in order of first occurrence), and those rows."""
    packed = np.packbits(matrix, axis=1)
    ids: dict[bytes, int] = {}
    of_row = np.empty(matrix.shape[0], dtype=np.int64)
    first_rows: list[int] = []
    for k in range(matrix.shape[0]):
        key = packed[k].tobytes()
        g = ids.get(key)
        if g is None:
            g = ids[key] = len(first_rows)
            first_rows.append(k)
        of_row[k] = g
    return of_row, first_rows


def graph_sequence(
    plan: NetworkPlan,
    n_steps: int,
    step: float,
    *,
    nodes: Sequence[str] | None = None,
    rule: EdgeRule = DEFAULT_EDGE_RULE,
) -> GraphSequence:
    """The undirected graph sequence G_p(k), k = 0..n_steps-1, of a network plan.

    Edges follow :func:`edge_states` (``rule``: "both" by default, the paper's setting).
    The link state is read at step k whatever the delay: with ``plan.gate == "receive"``
    that is exactly the neighbour set N_i(t) of (3.7)/(6.2) (gamma_j(t - tau) used at t iff
    the link is up at t).  With ``gate == "send"`` the receiver sees the state of step
    k - delay; for a homogeneous delay that is a pure time shift, which leaves alpha, T0,
    tau_D and the UCM T unchanged up to the edges of the horizon.
    """
    names = _check_inputs(plan, n_steps, step, nodes, rule)
    edges, matrix = edge_states(plan, names, n_steps, rule)
    graph_of_step, first_rows = _distinct_rows(matrix)
    graphs = tuple(frozenset(int(e) for e in np.flatnonzero(matrix[k])) for k in first_rows)
    connected = tuple(is_connected(len(names), [edges[e] for e in g]) for g in graphs)
    return GraphSequence(names, tuple(edges), graphs, graph_of_step, connected, float(step), rule)


def connected_fraction(plan: NetworkPlan, nodes: Sequence[str], n_steps: int, step: float, *,
                       rule: EdgeRule = DEFAULT_EDGE_RULE) -> float:
    """Share of the steps 0..n_steps-1 at which G_p(k) is connected (the edge rule above)."""
    return graph_sequence(plan, n_steps, step, nodes=nodes, rule=rule).connected_fraction
