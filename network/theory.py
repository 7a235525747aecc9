"""What the paper's analysis says about a network plan (pure; numpy only).

Ghabcheloo, Aguiar, Pascoal, Silvestre, Kaminer, Hespanha (2009), "Coordinated path-following
in the presence of communication losses and time delays", SIAM J. Control Optim. 48(1).
Equation, lemma and theorem numbers below are the paper's; docs/theory.md explains every
formula, the choices made here and the places where the paper's printed numbers disagree
with its own formulas (this module follows the formulas, as derived in the paper's proofs).

Time is the plan's integer step counter k, t = k*h.  The switching signal p(t) is piecewise
constant on the step intervals [k h, (k+1) h), so every quantity below is computed exactly at
step resolution over the horizon [0, n_steps h):

- the graph sequence G_p(k) and whether each G_p(k) is connected,
- brief connectivity losses (Definition 3.1): loss rate alpha and the smallest bound T0,
- the dwell time tau_D, uniform connectivity in mean (Definition 3.3) and its smallest T,
- lambda_2,m, lambda_m and lambda_bar_m (Lemma 3.2, property 8),
- the conditions and guaranteed rates of Theorems 5.2 and 5.3 and Lemmas 6.1 and 6.2.

Rates.  Lemma 4.1 bounds a Lyapunov function V ~ |gamma_tilde|^2:
V(t) <= c V(t0) exp(-lambda (t - t0)), so |gamma_tilde| decays at least at lambda / 2.  Every
rate is reported twice, as ``rate_V`` (for V) and ``rate_norm`` (for |gamma_tilde|, or for
the coordination errors gamma_i - gamma_j, which a run records).  Theorem 5.3's rates are
V rates; Theorem 5.2's lambda_alpha (5.9)-(5.14) is a norm rate (its V rate is 2 lambda_alpha).

Only the public surface of :mod:`network.schedule` is used: ``plan.links`` (mapping
``(src, dst) -> Link`` with ``.schedule.is_up(k)`` and ``.delay_steps``), ``plan.nodes`` and
``plan.gate``, so new schedule kinds work here unchanged.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import asdict, dataclass
from typing import Any, Literal

import numpy as np

from network.schedule import NetworkPlan

EdgeRule = Literal["both", "either"]
EDGE_RULES: tuple[str, ...] = ("both", "either")
LAWS: tuple[str, ...] = ("5.1", "6.1", "6.9")

_EIG_TOL = 1e-9  # eigenvalues below this (relative to n) count as zero
MAX_LISTED_GRAPHS = 16  # analyze() lists the most frequent graphs only (random losses make thousands)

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


# ---------------------------------------------------------------------------
# Graphs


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


def algebraic_connectivity(L: np.ndarray) -> float:
    """lambda_2: the second smallest eigenvalue of a Laplacian (> 0 iff connected)."""
    if L.shape[0] < 2:
        raise ValueError("lambda_2 needs at least two nodes")
    return float(np.linalg.eigvalsh(L)[1])


def smallest_nonzero_eigenvalue(L: np.ndarray) -> float | None:
    """Smallest nonzero eigenvalue of a Laplacian (None for the graph without edges).

    This is what Lemma 3.2's lambda_bar_m means: read literally, the infimum of
    v^T L v / v^T v over {v : L v != 0} is 0 (add a small component outside ker L to a
    kernel vector); the proof uses it as the smallest nonzero eigenvalue.
    """
    ev = np.linalg.eigvalsh(L)
    nonzero = ev[ev > _EIG_TOL * max(1, L.shape[0])]
    return float(nonzero[0]) if nonzero.size else None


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


def graph_sequence(
    plan: NetworkPlan,
    n_steps: int,
    step: float,
    *,
    nodes: Sequence[str] | None = None,
    rule: EdgeRule = "both",
) -> GraphSequence:
    """The undirected graph sequence G_p(k), k = 0..n_steps-1, of a network plan.

    A directed link is up at step k iff ``plan.links[(src, dst)].schedule.is_up(k)``.
    ``rule="both"`` (default; the paper's setting): edge {i, j} is present iff both
    directions are up -- see ``EDGE_RULE_REASON``.  ``rule="either"``: iff one is.
    The link state is read at step k whatever the delay: with ``plan.gate == "receive"``
    that is exactly the neighbour set N_i(t) of (3.7)/(6.2) (gamma_j(t - tau) used at t iff
    the link is up at t).  With ``gate == "send"`` the receiver sees the state of step
    k - delay; for a homogeneous delay that is a pure time shift, which leaves alpha, T0,
    tau_D and the UCM T unchanged up to the edges of the horizon.
    """
    if rule not in EDGE_RULES:
        raise ValueError(f"rule must be one of {EDGE_RULES}, got {rule!r}")
    if isinstance(n_steps, bool) or not isinstance(n_steps, (int, np.integer)) or n_steps < 1:
        raise ValueError(f"n_steps must be an integer >= 1, got {n_steps!r}")
    if not step > 0 or not math.isfinite(step):
        raise ValueError(f"step must be a finite number > 0, got {step!r}")
    names = tuple(nodes) if nodes else tuple(plan.nodes)
    if len(set(names)) != len(names):
        raise ValueError(f"duplicate node names in {names!r}")
    index = {name: i for i, name in enumerate(names)}
    for src, dst in plan.links:
        if src not in index or dst not in index:
            raise ValueError(f"link {src!r} -> {dst!r} uses a node not in {names!r}")

    pairs = sorted({(min(index[s], index[d]), max(index[s], index[d])) for s, d in plan.links})
    states: list[np.ndarray] = []
    edges: list[tuple[int, int]] = []
    cache: dict[tuple[str, str], np.ndarray] = {}

    def up(src: str, dst: str) -> np.ndarray | None:
        link = plan.links.get((src, dst))
        if link is None:
            return None
        if (src, dst) not in cache:
            is_up = link.schedule.is_up
            cache[(src, dst)] = np.fromiter((bool(is_up(k)) for k in range(n_steps)), bool, n_steps)
        return cache[(src, dst)]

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
    packed = np.packbits(matrix, axis=1)
    ids: dict[bytes, int] = {}
    graph_of_step = np.empty(n_steps, dtype=np.int64)
    first_rows: list[int] = []
    for k in range(n_steps):
        key = packed[k].tobytes()
        g = ids.get(key)
        if g is None:
            g = ids[key] = len(first_rows)
            first_rows.append(k)
        graph_of_step[k] = g
    graphs = tuple(frozenset(int(e) for e in np.flatnonzero(matrix[k])) for k in first_rows)
    connected = tuple(is_connected(len(names), [edges[e] for e in g]) for g in graphs)
    return GraphSequence(names, tuple(edges), graphs, graph_of_step, connected, float(step), rule)


# ---------------------------------------------------------------------------
# Definition 3.1: brief connectivity losses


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


# ---------------------------------------------------------------------------
# Dwell time and Definition 3.3: uniformly connected in mean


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
    edge_lists = [np.array(sorted(g), dtype=np.int64) for g in seq.graphs]
    counts = np.zeros(len(seq.edges), dtype=np.int64)
    present: set[int] = set()
    verdicts: dict[frozenset[int], bool] = {}
    connected_runs = 0  # runs of a connected graph inside the window: then the union is connected

    def union_connected() -> bool:
        if connected_runs:
            return True
        key = frozenset(present)
        if key not in verdicts:
            verdicts[key] = is_connected(seq.n, [seq.edges[e] for e in key])
        return verdicts[key]

    def add(g: int, sign: int) -> None:
        nonlocal connected_runs
        connected_runs += sign * seq.graph_connected[g]
        idx = edge_lists[g]
        if sign > 0:
            fresh = idx[counts[idx] == 0]
            present.update(fresh.tolist())
            counts[idx] += 1
        else:
            counts[idx] -= 1
            present.difference_update(idx[counts[idx] == 0].tolist())

    worst, worst_start, j = 0, None, 0
    for i, (start, _, g) in enumerate(segs):
        if j <= i:  # empty window: start afresh at run i
            present.clear()
            counts[:] = 0
            connected_runs = 0
            j = i
        while not union_connected() and j < len(segs):
            add(segs[j][2], +1)
            j += 1
        need = segs[j - 1][0] + 1 - start if union_connected() else N - start + 1
        if need > worst:
            worst, worst_start = need, start
        add(g, -1)
    if worst > N:
        return UCM(False, None, None, 0.0, seq.horizon)
    return UCM(True, worst * seq.step, worst, (worst_start or 0) * seq.step, seq.horizon)


# ---------------------------------------------------------------------------
# Lemma 3.2, property 8


def gain_vector(K: Any, n: int, k: float) -> np.ndarray:
    """Diagonal of K > 0: None -> k I; a number -> that times I; a vector; a diagonal matrix."""
    if K is None:
        K = k
    arr = np.asarray(K, dtype=float)
    if arr.ndim == 0:
        arr = np.full(n, float(arr))
    elif arr.ndim == 2:
        if arr.shape != (n, n) or np.any(arr - np.diag(np.diag(arr))):
            raise ValueError(f"K must be a diagonal {n}x{n} matrix")
        arr = np.diag(arr).copy()
    if arr.shape != (n,) or not np.all(arr > 0) or not np.all(np.isfinite(arr)):
        raise ValueError(f"K must have {n} positive finite diagonal entries, got {arr!r}")
    return arr


def lambda_m_factor(K_diag: Sequence[float] | np.ndarray) -> float:
    """(beta^T 1)^2 / (n beta^T beta), beta = K^-1 1: lambda_m = factor * lambda_2,m.

    Equals 1 for K = k I and is < 1 otherwise (Cauchy-Schwarz).
    """
    beta = 1.0 / np.asarray(K_diag, dtype=float)
    return float(beta.sum() ** 2 / (beta.size * beta @ beta))


def lambda_m_exact(L: np.ndarray, K_diag: Sequence[float] | np.ndarray) -> float:
    """min v^T L v / v^T v over v != 0 with beta^T v = 0 (the value property 8 bounds below)."""
    beta = 1.0 / np.asarray(K_diag, dtype=float)
    n = beta.size
    # Orthonormal basis of beta-perp: the last n-1 columns of a QR of [beta, I].
    q, _ = np.linalg.qr(np.column_stack([beta, np.eye(n)]))
    B = q[:, 1:n]
    return float(np.linalg.eigvalsh(B.T @ L @ B)[0])


@dataclass(frozen=True)
class Spectral:
    """lambda_2,m: min lambda_2 over the connected graphs that occur (None if none does);
    lambda_m = lambda_m_factor * lambda_2,m (property 8, for the given K); lambda_bar_m:
    smallest nonzero Laplacian eigenvalue over every graph that occurs (None: no edges ever).
    """

    lambda_2m: float | None
    lambda_m: float | None
    lambda_m_factor: float
    lambda_bar_m: float | None


def graph_spectra(seq: GraphSequence) -> list[tuple[float | None, float | None]]:
    """Per distinct graph: (lambda_2, smallest nonzero eigenvalue), one eigvalsh each."""
    if seq.n < 2:
        return [(None, None)] * len(seq.graphs)
    # One dense eigvalsh per distinct graph: O(n^3) each.  (Measured here: a batched call
    # on a stack of Laplacians was no faster single-threaded and several times slower with
    # a multi-threaded BLAS on a loaded machine.)
    out: list[tuple[float | None, float | None]] = []
    tol = _EIG_TOL * seq.n
    for g in range(len(seq.graphs)):
        ev = np.linalg.eigvalsh(seq.laplacian(g))
        nonzero = ev[ev > tol]
        out.append((float(ev[1]), float(nonzero[0]) if nonzero.size else None))
    return out


def spectral_constants(seq: GraphSequence, K_diag: Sequence[float] | np.ndarray,
                       spectra: Sequence[tuple[float | None, float | None]] | None = None) -> Spectral:
    """Lemma 3.2 property 8 over the graphs of ``seq`` (``spectra``: from :func:`graph_spectra`)."""
    factor = lambda_m_factor(K_diag)
    if seq.n < 2:
        return Spectral(None, None, factor, None)
    spectra = graph_spectra(seq) if spectra is None else spectra
    l2 = [sp[0] for sp, c in zip(spectra, seq.graph_connected) if c]
    nz = [sp[1] for sp in spectra if sp[1] is not None]
    l2m = min(l2) if l2 else None
    return Spectral(l2m, None if l2m is None else factor * l2m, factor, min(nz) if nz else None)


def delayed_speed(v_L: float, k: float, tau: float) -> float:
    """v_L* = v_L / (1 + k tau): the consensus speed of laws (6.1)/(6.9) under delay tau."""
    return v_L / (1.0 + k * tau)


# ---------------------------------------------------------------------------
# PF constants (Assumption 2.2)


@dataclass(frozen=True)
class PFConstants:
    """Constants of Assumption 2.2 for every PF closed loop:
    alpha_1 ||zeta||^2 <= W <= alpha_1_upper ||zeta||^2, W' <= -lambda_1 W + rho_1 |v_r~|^2 + ...

    The defaults are the section-5 numerical example's (lambda_1 = alpha_1 = sqrt 6,
    rho_1 = 1/24; it gives no upper alpha_1, taken = alpha_1).  For the AUV of section 7 the
    constants are not known analytically: conditions that need them (Type I: (5.16), the
    small-gain part of Theorem 5.3 (a)) are then evaluated with these assumed values and
    flagged so.  Type II coordination results (Theorem 5.2 Type II, Theorem 5.3 (b),
    Lemmas 6.1/6.2) do not depend on them and hold for any values.
    """

    lambda_1: float = math.sqrt(6.0)
    alpha_1: float = math.sqrt(6.0)
    alpha_1_upper: float = math.sqrt(6.0)
    rho_1: float = 1.0 / 24.0

    def __post_init__(self) -> None:
        for name in ("lambda_1", "alpha_1", "alpha_1_upper", "rho_1"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"PF constant {name} must be a finite number > 0, got {value!r}")
        if self.alpha_1_upper < self.alpha_1:
            raise ValueError("alpha_1_upper must be >= alpha_1")


# ---------------------------------------------------------------------------
# Lemma 4.1 and Theorem 5.3 (BCL)


def lemma_4_1_lambda_0(lambda_1: float, lambda_2: float, rho_1: float, rho_2: float,
                       alpha_1: float, alpha_2: float) -> float | None:
    """(4.4): the common rate of V = V1 + a V2 (None unless the small gain (4.5) holds)."""
    if not (lambda_1 > 0 and lambda_2 > 0 and rho_1 * rho_2 < alpha_1 * alpha_2 * lambda_1 * lambda_2):
        return None
    s = 0.5 * (lambda_1 + lambda_2)
    return s - math.sqrt(s * s - lambda_1 * lambda_2 + rho_1 * rho_2 / (alpha_1 * alpha_2))


@dataclass(frozen=True)
class BCLConstants:
    """Every number of Theorem 5.3 that does not depend on alpha.

    lambda_2: the theorem's k_m lambda_m - k_M l sqrt(2n) / k_m.  In the proof
      (5.18) lambda_2 = 2 lambda_m k_m - lambda2~; for Type I, with the optimal
      theta_1 = lambda_2 / 2, that is the same number; for Type II (theta_1 = 0) it is
      lambda_2_II = 2 lambda_m k_m - 2 k_M l sqrt(2n) / k_m = 2 lambda_2, the one
      condition (b) and the Type II rate need.
    lambda_3 = lambda_2 + lambda2~ = 2 k_m lambda_m for both types.
    k_g: k_m lambda_2^2 / (n^2 k_M^3), the maximum over theta_1 in the proof (reproduces the
      printed 4/36 and 1/36); k_g_printed: the theorem's k_m lambda_m^2 / (n^2 k_M^3).
    lambda_0: the theorem's formula with k_g (None if the small gain fails or lambda_2 <= 0).
    alpha_max_I = lambda_0 / lambda_3, alpha_max_II = lambda_2_II / lambda_3.
    """

    n: int
    k_m: float
    k_M: float
    lambda_m: float
    lipschitz: float
    lhs_5_17: float
    rhs_5_17: float
    lambda_2: float
    lambda_2_II: float
    lambda_2_tilde_I: float
    lambda_2_tilde_II: float
    lambda_3: float
    theta_1: float
    k_g: float
    k_g_printed: float
    small_gain_lhs: float
    rho_1_limit: float
    lambda_0_tilde: float
    lambda_0: float | None
    alpha_max_I: float | None
    alpha_max_II: float


def bcl_constants(*, n: int, k_m: float, k_M: float, lambda_m: float, lipschitz: float,
                  pf: PFConstants) -> BCLConstants:
    """Theorem 5.3's constants (see :class:`BCLConstants`)."""
    l, r2n = lipschitz, math.sqrt(2 * n)
    lam2 = k_m * lambda_m - k_M * l * r2n / k_m
    lam2_II = 2 * lambda_m * k_m - 2 * k_M * l * r2n / k_m
    theta = 0.5 * lam2
    lam3 = 2 * k_m * lambda_m
    k_g = k_m * lam2 ** 2 / (n ** 2 * k_M ** 3) if lam2 > 0 else 0.0
    sg = pf.rho_1 / (pf.alpha_1 * pf.lambda_1)
    lam0_t = 0.5 * (pf.lambda_1 + lam2)
    lam0 = None
    if lam2 > 0 and sg < k_g:
        lam0 = lam0_t - math.sqrt(lam0_t ** 2 - pf.lambda_1 * lam2 * (1 - pf.rho_1 / (k_g * pf.alpha_1 * pf.lambda_1)))
    return BCLConstants(
        n=n, k_m=k_m, k_M=k_M, lambda_m=lambda_m, lipschitz=l,
        lhs_5_17=k_m ** 2 / k_M, rhs_5_17=l * r2n / lambda_m,
        lambda_2=lam2, lambda_2_II=lam2_II,
        lambda_2_tilde_I=2 * k_M * l * r2n / k_m + 2 * theta, lambda_2_tilde_II=2 * k_M * l * r2n / k_m,
        lambda_3=lam3, theta_1=theta,
        k_g=k_g, k_g_printed=k_m * lambda_m ** 2 / (n ** 2 * k_M ** 3),
        small_gain_lhs=sg, rho_1_limit=k_g * pf.alpha_1 * pf.lambda_1,
        lambda_0_tilde=lam0_t, lambda_0=lam0,
        alpha_max_I=None if lam0 is None else lam0 / lam3,
        alpha_max_II=lam2_II / lam3,
    )


# ---------------------------------------------------------------------------
# Theorem 5.2 (UCM)


@dataclass(frozen=True)
class UCMConstants:
    """Numbers of section 5.1 / Theorem 5.2.

    alpha_bar = 1 - tau_D / (T + 2 tau_D) and T0_bar = T + tau_D: the bounds on the brief
    instabilities of (5.7); lambda_alpha = (1 - alpha_bar) k_m lambda_bar_m (5.9) is the
    |gamma_tilde| rate of (5.10) (V rate 2 lambda_alpha); c = exp(2 lambda_alpha T0_bar),
    c1 = sqrt(c k_M / k_m); lambda_alpha_bar = lambda_alpha - c1 l sqrt(2n) (5.11).
    l_max_5_15 = 1 / ((T + tau_D) sqrt(2n) e) (for k_m = k_M; in general l sqrt(k_M/k_m)
    must be below it).  max_lambda_bar_0: the best lambda_alpha_bar any gain scaling gives
    (proof of (5.15)); None (unbounded) for l = 0.  rho_bar_1 = sqrt(rho_1 n^2 k_M^2 /
    (lambda_1 alpha_1)) is the gain of Lemma 5.1 in (5.16); lambda_bar_1 = alpha_1 lambda_1 /
    (2 alpha_1_upper) the PF rate of (5.6).  ispS_constant = 2 v_M c1 sqrt(n) / lambda_alpha.
    """

    T: float
    tau_D: float | None
    alpha_bar: float
    T0_bar: float
    lambda_alpha: float
    c: float
    c1: float
    lambda_alpha_bar: float
    l_max_5_15: float
    max_lambda_bar_0: float | None
    rho_bar_1: float
    lambda_bar_1: float
    ispS_constant: float


def ucm_constants(*, n: int, k_m: float, k_M: float, lambda_bar_m: float, T: float,
                  tau_D: float | None, lipschitz: float, pf: PFConstants, v_max: float) -> UCMConstants:
    """Section 5.1's constants.  tau_D = None means p never switches: then the graph is
    constant, (5.7) has no instabilities (alpha_bar = 0, T0_bar = 0, c = 1)."""
    l, r2n = lipschitz, math.sqrt(2 * n)
    if tau_D is None:
        alpha_bar, T0_bar = 0.0, 0.0
    else:
        alpha_bar, T0_bar = 1.0 - tau_D / (T + 2 * tau_D), T + tau_D
    lam_a = (1.0 - alpha_bar) * k_m * lambda_bar_m
    c = math.exp(2 * lam_a * T0_bar)
    c1 = math.sqrt(c * k_M / k_m)
    l_max = math.inf if T0_bar == 0 else 1.0 / (T0_bar * r2n * math.e)
    if l == 0:
        best = None
    elif T0_bar == 0:
        best = None  # c1 does not grow with the gains: lambda_alpha_bar is unbounded
    else:
        arg = math.sqrt(k_m / k_M) / (math.e * l * r2n * T0_bar)
        best = math.log(arg) / T0_bar
    return UCMConstants(
        T=T, tau_D=tau_D, alpha_bar=alpha_bar, T0_bar=T0_bar, lambda_alpha=lam_a, c=c, c1=c1,
        lambda_alpha_bar=lam_a - c1 * l * r2n, l_max_5_15=l_max, max_lambda_bar_0=best,
        rho_bar_1=math.sqrt(pf.rho_1 * n ** 2 * k_M ** 2 / (pf.lambda_1 * pf.alpha_1)),
        lambda_bar_1=pf.alpha_1 * pf.lambda_1 / (2 * pf.alpha_1_upper),
        ispS_constant=2 * v_max * c1 * math.sqrt(n) / lam_a if lam_a > 0 else math.inf,
    )


# ---------------------------------------------------------------------------
# The section-5 numerical example


def section5_example(lipschitz: float) -> dict[str, Any]:
    """Every number of the example closing section 5, from the formulas.

    n = 3, K = 2 sqrt(6) I, lambda_m = 1 (the path 1-2-3), lambda_1 = alpha_1 = sqrt 6,
    rho_1 = 1/24; l = 0 (constant v_L) or l = 1 (v_L = 2 + sin gamma).  Values in units of
    sqrt 6 carry the suffix ``_over_sqrt6``.  ``printed`` holds what the paper prints.
    """
    s6 = math.sqrt(6.0)
    pf = PFConstants(lambda_1=s6, alpha_1=s6, alpha_1_upper=s6, rho_1=1.0 / 24.0)
    bc = bcl_constants(n=3, k_m=2 * s6, k_M=2 * s6, lambda_m=1.0, lipschitz=lipschitz, pf=pf)
    printed = {
        0.0: {"lambda_2_over_sqrt6": 2.0, "k_g": 4 / 36, "lambda_0_tilde_over_sqrt6": 1.5,
              "rho_1_limit": 4 / 6, "lambda_0_over_sqrt6": 0.54, "alpha_max_I": 0.135,
              "alpha_max_II": 1.0},
        1.0: {"lambda_2_over_sqrt6": 1.0, "k_g": 1 / 36, "lambda_0_tilde_over_sqrt6": 1.0,
              "rho_1_limit": 1 / 6, "lambda_0_over_sqrt6": 0.5, "alpha_max_I": 0.125,
              "alpha_max_II": 0.5},
    }.get(float(lipschitz))
    return {
        "lipschitz": lipschitz,
        "condition_5_17": bc.lhs_5_17 > bc.rhs_5_17,
        "lambda_2_over_sqrt6": bc.lambda_2 / s6,
        "lambda_2_II_over_sqrt6": bc.lambda_2_II / s6,
        "k_g": bc.k_g,
        "k_g_printed_formula": bc.k_g_printed,
        "lambda_0_tilde_over_sqrt6": bc.lambda_0_tilde / s6,
        "rho_1_limit": bc.rho_1_limit,
        "lambda_0_over_sqrt6": None if bc.lambda_0 is None else bc.lambda_0 / s6,
        "alpha_max_I": bc.alpha_max_I,
        "alpha_max_II": bc.alpha_max_II,
        "constants": asdict(bc),
        "printed": printed,
    }


# ---------------------------------------------------------------------------
# Results


def _num(x: Any) -> Any:
    """JSON-safe number: Python float/int, None for inf/nan/None."""
    if x is None:
        return None
    if isinstance(x, (bool, np.bool_)):
        return bool(x)
    if isinstance(x, (int, np.integer)):
        return int(x)
    x = float(x)
    return x if math.isfinite(x) else None


def _clean(obj: Any) -> Any:
    if isinstance(obj, Mapping):
        return {str(k): _clean(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_clean(v) for v in obj]
    if isinstance(obj, str) or obj is None:
        return obj
    return _num(obj)


def _cond(holds: bool, reason: str, **values: Any) -> dict[str, Any]:
    return {"holds": bool(holds), "reason": reason, **values}


def _g(x: Any) -> str:
    if x is None:
        return "n/a"
    if isinstance(x, bool):
        return "yes" if x else "no"
    if isinstance(x, (int, np.integer)):
        return str(int(x))
    return f"{float(x):.6g}"


def _rate(rate_V: float | None, note: str) -> dict[str, Any]:
    return {"rate_V": rate_V, "rate_norm": None if rate_V is None else rate_V / 2, "note": note}


def _theorem_5_2(ucm: UCM, tau_D: float | None, tau_D_note: str, spec: Spectral,
                 n: int, k_m: float, k_M: float, l: float, pf: PFConstants, pf_assumed: bool,
                 v_max: float, applies: dict[str, Any], pf_type: int,
                 nonempty_connected: bool) -> dict[str, Any]:
    out: dict[str, Any] = {"title": "Theorem 5.2 (CPF with a UCM network, no delay)", "applies": applies}
    conds: dict[str, Any] = {}
    if not ucm.holds:
        conds["ucm"] = _cond(False, "the graph sequence is not UCM within the horizon")
    else:
        conds["ucm"] = _cond(True, f"UCM with T = {_g(ucm.T)} s", T=ucm.T)
    if spec.lambda_bar_m is None or not ucm.holds:
        conds["lambda_bar_m"] = _cond(spec.lambda_bar_m is not None,
                                      "no edge is ever up: lambda_bar_m undefined"
                                      if spec.lambda_bar_m is None else f"lambda_bar_m = {_g(spec.lambda_bar_m)}")
        out.update(conditions=conds, values={}, holds=False, conclusion=None,
                   rates={"coordination": _rate(None, "no guarantee"), "all_states": _rate(None, "no guarantee")})
        return out
    uc = ucm_constants(n=n, k_m=k_m, k_M=k_M, lambda_bar_m=spec.lambda_bar_m, T=ucm.T, tau_D=tau_D,
                       lipschitz=l, pf=pf, v_max=v_max)
    iss_gain = uc.lambda_alpha_bar > 0
    conds["dwell_time"] = _cond(True, tau_D_note, tau_D=tau_D)
    conds["5.15"] = _cond(
        l * math.sqrt(k_M / k_m) < uc.l_max_5_15,
        f"l sqrt(k_M/k_m) = {_g(l * math.sqrt(k_M / k_m))} must be < 1/((T + tau_D) sqrt(2n) e) = "
        f"{_g(uc.l_max_5_15)} (then gains with lambda_alpha_bar > 0 exist)",
        lhs=l * math.sqrt(k_M / k_m), rhs=uc.l_max_5_15)
    conds["lambda_alpha_bar_positive"] = _cond(
        iss_gain, f"lambda_alpha_bar = lambda_alpha - c1 l sqrt(2n) = {_g(uc.lambda_alpha_bar)} "
        f"with the given gains ({'ISS' if iss_gain else 'only ISpS'})", value=uc.lambda_alpha_bar)
    lam0_ispS, lam0_iss = uc.lambda_alpha, uc.lambda_alpha_bar
    lhs = uc.c1 * uc.rho_bar_1
    assumed = " (assumed PF constants)" if pf_assumed else ""
    conds["type_I_5.16_ISpS"] = _cond(lhs < lam0_ispS, f"c1 rho_bar_1 = {_g(lhs)} must be < lambda_alpha = "
                                      f"{_g(lam0_ispS)}{assumed}", lhs=lhs, rhs=lam0_ispS)
    conds["type_I_5.16_ISS"] = _cond(iss_gain and lhs < lam0_iss, f"needs lambda_alpha_bar > 0 and c1 rho_bar_1 = "
                                     f"{_g(lhs)} < lambda_alpha_bar = {_g(lam0_iss)}{assumed}",
                                     lhs=lhs, rhs=lam0_iss)
    conds["type_II"] = _cond(True, "Type II: ISpS always (5.16); ISS when lambda_alpha_bar > 0")
    if pf_type == 2:
        conclusion = "ISS" if iss_gain else "ISpS"
        ok = True
    else:
        ok = conds["type_I_5.16_ISpS"]["holds"] or conds["type_I_5.16_ISS"]["holds"]
        conclusion = ("ISS" if conds["type_I_5.16_ISS"]["holds"] else "ISpS") if ok else None
    lam0 = lam0_iss if conclusion == "ISS" else lam0_ispS
    out["conditions"] = conds
    out["values"] = asdict(uc) | {"lambda_bar_m": spec.lambda_bar_m, "k_m": k_m, "k_M": k_M,
                                  "lambda_bar_0": lam0 if ok else None}
    out["holds"] = bool(applies["holds"] and ok)
    out["conclusion"] = conclusion
    # (5.8) bounds -gamma~^T L_p gamma~ by -lambda_bar_m |gamma~|^2 whenever L_p gamma~ != 0.
    # That needs gamma~ orthogonal to ker L_p: true for a connected graph with K = k I
    # (lambda_bar_m <= lambda_m then), false for a disconnected graph with edges, where
    # gamma~ can lie almost in ker L_p (docs/theory.md gives a 3-node counterexample).
    rigorous = nonempty_connected and spec.lambda_m is not None and spec.lambda_bar_m <= spec.lambda_m + 1e-12
    out["rate_rigorous"] = _cond(
        rigorous,
        "every graph with edges that occurs is connected and lambda_bar_m <= lambda_m: (5.8) holds"
        if rigorous else
        "a disconnected graph with edges occurs (or lambda_bar_m > lambda_m): the bound (5.8) "
        "behind lambda_alpha is not valid, the paper's rate may overestimate the true rate")
    ball = "" if conclusion == "ISS" else " to a ball of radius ~ ispS_constant"
    out["rates"] = {
        "coordination": _rate(2 * lam0 if ok else None,
                              f"|gamma_tilde| <= c1 e^(-lambda_bar_0 t) |gamma_tilde(0)|{ball} "
                              "(5.10)/(5.14): a norm rate; V rate is twice it"),
        "all_states": _rate(2 * min(lam0, uc.lambda_bar_1) if ok else None,
                            "min(lambda_bar_0, lambda_bar_1): PF errors included (needs PF constants)"),
    }
    return out


def _theorem_5_3(bcl: BCL, spec: Spectral, n: int, k_m: float, k_M: float, l: float, pf: PFConstants,
                 pf_assumed: bool, applies: dict[str, Any], pf_type: int) -> dict[str, Any]:
    out: dict[str, Any] = {"title": "Theorem 5.3 (CPF with brief connectivity losses, no delay)",
                           "applies": applies}
    conds: dict[str, Any] = {}
    a = bcl.alpha
    conds["bcl"] = _cond(a < 1 and spec.lambda_m is not None,
                         f"alpha = {_g(a)}, T0 = {_g(bcl.T0)} s" if a < 1 else
                         "alpha = 1: the graph is never connected (Definition 3.1 gives nothing)",
                         alpha=a, T0=bcl.T0)
    if spec.lambda_m is None:
        out.update(conditions=conds, values={}, holds=False,
                   rates={"type_I": _rate(None, "no connected graph"),
                          "type_II_coordination": _rate(None, "no connected graph"),
                          "type_II_all_states": _rate(None, "no connected graph")})
        return out
    bc = bcl_constants(n=n, k_m=k_m, k_M=k_M, lambda_m=spec.lambda_m, lipschitz=l, pf=pf)
    assumed = " (assumed PF constants)" if pf_assumed else ""
    conds["5.17"] = _cond(bc.lhs_5_17 > bc.rhs_5_17,
                          f"k_m^2/k_M = {_g(bc.lhs_5_17)} must be > l sqrt(2n)/lambda_m = {_g(bc.rhs_5_17)}",
                          lhs=bc.lhs_5_17, rhs=bc.rhs_5_17)
    conds["type_I_small_gain"] = _cond(bc.small_gain_lhs < bc.k_g,
                                       f"rho_1/(alpha_1 lambda_1) = {_g(bc.small_gain_lhs)} must be < k_g = "
                                       f"{_g(bc.k_g)}{assumed}", lhs=bc.small_gain_lhs, rhs=bc.k_g)
    conds["type_I_alpha"] = _cond(bc.alpha_max_I is not None and a < bc.alpha_max_I,
                                  f"alpha = {_g(a)} must be < lambda_0/(2 k_m lambda_m) = {_g(bc.alpha_max_I)}"
                                  f"{assumed}", alpha=a, bound=bc.alpha_max_I)
    conds["type_II_alpha"] = _cond(a < bc.alpha_max_II,
                                   f"alpha = {_g(a)} must be < 1 - k_M l sqrt(2n)/(lambda_m k_m^2) = "
                                   f"{_g(bc.alpha_max_II)} (condition (b))", alpha=a, bound=bc.alpha_max_II)
    base = conds["bcl"]["holds"] and conds["5.17"]["holds"]
    ok_I = base and conds["type_I_small_gain"]["holds"] and conds["type_I_alpha"]["holds"]
    ok_II = base and conds["type_II_alpha"]["holds"]
    c = math.exp(bc.lambda_3 * (1 - a) * (bcl.T0 or 0.0))
    out["conditions"] = conds
    out["values"] = asdict(bc) | {"alpha": a, "T0": bcl.T0, "c": c}
    out["holds"] = bool(applies["holds"] and (ok_II if pf_type == 2 else ok_I))
    rate_I = bc.lambda_0 - a * bc.lambda_3 if ok_I else None
    rate_II = bc.lambda_2_II - a * bc.lambda_3 if ok_II else None
    out["rates"] = {
        "type_I": _rate(rate_I, "lambda_0 - 2 alpha k_m lambda_m: rate of V = V1 + a V2 (Lemma 4.1)"),
        "type_II_coordination": _rate(rate_II, "lambda_2_II - 2 alpha k_m lambda_m: rate of "
                                      "V2 = gamma_tilde^T K^-1 gamma_tilde / 2, with the proof's lambda_2"),
        "type_II_all_states": _rate(None if rate_II is None else min(pf.lambda_1, rate_II),
                                    "min(lambda_1, ...): PF errors included"),
    }
    return out


def _lemma_6(which: str, applies: dict[str, Any], seq: GraphSequence, ucm: UCM, pf_type_all_II: bool,
             types: Mapping[str, int], l: float, delays: Sequence[float], k: float, v_L: float,
             tau: float, step: float) -> dict[str, Any]:
    conds: dict[str, Any] = {}
    conds["ucm"] = _cond(ucm.holds, f"UCM with T = {_g(ucm.T)} s" if ucm.holds
                         else "the graph sequence is not UCM within the horizon")
    conds["type_II"] = _cond(pf_type_all_II, "every PF loop is Type II (section 6 assumes eta = 0)"
                             if pf_type_all_II else "Type I PF on: " +
                             ", ".join(v for v, t in types.items() if t != 2))
    conds["constant_v_L"] = _cond(l == 0, "v_L constant (Lipschitz l = 0)" if l == 0
                                  else f"l = {_g(l)}: section 6 assumes v_L constant")
    uniq = sorted(set(delays))
    homog = len(uniq) <= 1
    tau_net = uniq[0] if uniq else 0.0
    conds["homogeneous_delay"] = _cond(homog, f"every link has delay {_g(tau_net)} s" if homog
                                       else f"link delays differ: {', '.join(_g(d) for d in uniq)} s",
                                       delays=uniq)
    values: dict[str, Any] = {"tau_network": tau_net if homog else None}
    if which == "6.1":
        title = "Lemma 6.1 (law 6.1, K = k D_p^-1, delay tau)"
        member = np.zeros((len(seq.graphs), len(seq.edges)), dtype=np.int64)
        for g, edges_g in enumerate(seq.graphs):
            member[g, list(edges_g)] = 1
        incidence = np.zeros((len(seq.edges), seq.n), dtype=np.int64)
        for e, (i, j) in enumerate(seq.edges):
            incidence[e, i] = incidence[e, j] = 1
        degrees = member @ incidence
        lonely = (degrees == 0)[seq.graph_of_step]  # (steps, nodes)
        bad_steps = np.flatnonzero(lonely.any(axis=1))
        if bad_steps.size:
            k0 = int(bad_steps[0])
            who = [seq.nodes[i] for i in np.flatnonzero(lonely[k0])]
            conds["no_isolated_node"] = _cond(
                False, f"|N_i| = 0 for {', '.join(who)} at t = {_g(k0 * step)} s "
                f"({_g(100 * bad_steps.size / seq.n_steps)}% of steps have an isolated node); "
                "use law 6.9 (Lemma 6.2)", first_time=k0 * step, fraction=bad_steps.size / seq.n_steps)
        else:
            conds["no_isolated_node"] = _cond(True, "|N_i(t)| != 0 for every node and step")
        values["v_L_star"] = delayed_speed(v_L, k, tau_net) if homog else None
        values["v_L_star_note"] = "v_L/(1 + k tau) with tau the network delay"
    else:
        title = "Lemma 6.2 (law 6.9, delay tau)"
        match = homog and math.isclose(tau, tau_net, rel_tol=1e-9, abs_tol=1e-12)
        conds["tau_matches_network"] = _cond(
            match, f"the law's tau = {_g(tau)} s {'equals' if match else 'differs from'} the network "
            f"delay {_g(tau_net) if homog else 'n/a'} s (an isolated node runs at v_L/(1 + k tau))",
            tau=tau, tau_network=tau_net if homog else None)
        values["v_L_star"] = delayed_speed(v_L, k, tau)
        values["v_L_star_note"] = "v_L/(1 + k tau) with tau the law's delay"
    ok = all(c["holds"] for c in conds.values())
    return {"title": title, "applies": applies, "conditions": conds, "values": values,
            "holds": bool(applies["holds"] and ok),
            "conclusion": f"agreement, gamma_dot -> v_L* = {_g(values['v_L_star'])}" if ok else None,
            "rates": {"coordination": _rate(None, "uniform exponential agreement; the paper gives no rate")}}


def analyze(
    plan: NetworkPlan,
    nodes: Sequence[str] | None,
    n_steps: int,
    step: float,
    *,
    k: float,
    v_L: float,
    tau: float,
    law: str,
    pf_types: Mapping[str, int] | Sequence[int],
    K: Any = None,
    pf: PFConstants | None = None,
    lipschitz: float = 0.0,
    v_max: float | None = None,
    rule: EdgeRule = "both",
) -> dict[str, Any]:
    """Everything the paper's analysis says about a scenario, as a JSON-serialisable dict.

    plan, nodes (None: ``plan.nodes``), n_steps, step: the network over [0, n_steps h).
    k, v_L, tau, law ("5.1" | "6.1" | "6.9"): the coordination law (tau: the delay the law
    assumes, used by 6.9's v_L*).  pf_types: per vehicle 1 or 2 (a mapping name -> type, or a
    sequence in node order).  K: gains of law 5.1 for Theorems 5.2/5.3 (None: k I; a number,
    a diagonal, or a diagonal matrix).  pf: Assumption 2.2 constants (None: the section-5
    example's, flagged as assumed).  lipschitz: l of v_L (0 for constant v_L).  v_max:
    bound v_M on |v_L| (None: |v_L|).  rule: how directed links make undirected edges.

    Each condition is {"holds": bool, "reason": str, ...}; each result has "applies" (its
    law/delay hypotheses match the scenario), "conditions", "values", "holds" (applies and
    every condition for the scenario's PF type) and "rates" (``rate_V`` and ``rate_norm``).
    """
    if law not in LAWS:
        raise ValueError(f"law must be one of {LAWS}, got {law!r}")
    seq = graph_sequence(plan, n_steps, step, nodes=nodes, rule=rule)
    n = seq.n
    if isinstance(pf_types, Mapping):
        missing = [v for v in seq.nodes if v not in pf_types]
        if missing:
            raise ValueError(f"pf_types has no entry for {missing}")
        types = {v: int(pf_types[v]) for v in seq.nodes}
    else:
        if len(pf_types) != n:
            raise ValueError(f"pf_types: expected {n} entries, got {len(pf_types)}")
        types = dict(zip(seq.nodes, (int(t) for t in pf_types)))
    if any(t not in (1, 2) for t in types.values()):
        raise ValueError(f"pf types must be 1 or 2, got {types}")
    all_II = all(t == 2 for t in types.values())
    pf_type = 2 if all_II else 1  # mixed: Type I bounds cover Type II loops (eta_i = 0)
    pf_assumed = pf is None
    pf = pf or PFConstants()
    l = float(lipschitz)
    if l < 0:
        raise ValueError(f"lipschitz must be >= 0, got {lipschitz!r}")
    v_M = abs(v_L) if v_max is None else float(v_max)
    K_diag = gain_vector(K, n, k)
    k_m, k_M = float(K_diag.min()), float(K_diag.max())

    connected = seq.connected
    bcl = brief_connectivity_losses(~connected, step)
    tau_D = dwell_time(seq)
    switches = switch_steps(seq)
    ucm = uniformly_connected_in_mean(seq)
    spectra = graph_spectra(seq)
    spec = spectral_constants(seq, K_diag, spectra)

    node_set = set(seq.nodes)
    delays = [lk.delay_steps * step for key, lk in plan.links.items() if set(key) <= node_set]
    max_delay = max(delays, default=0.0)

    # Dwell time as used by Theorem 5.2.
    if tau_D is not None:
        tau_D_used, tau_D_note = tau_D, f"tau_D = {_g(tau_D)} s"
    elif switches.size == 0:
        tau_D_used, tau_D_note = None, "p never switches: constant graph, no brief instabilities"
    else:
        segs = seq.segments()
        tau_D_used = min(s[1] for s in segs) * step
        tau_D_note = (f"p switches once: tau_D taken as the shorter run, {_g(tau_D_used)} s")

    def applies_5() -> dict[str, Any]:
        why = []
        if law != "5.1":
            why.append(f"law is {law}, the theorem is about law 5.1 (constant K)")
        if max_delay > 0:
            why.append(f"links have delay up to {_g(max_delay)} s; section 5 assumes none")
        return _cond(not why, "; ".join(why) if why else "law 5.1 without delay")

    def applies_6(which: str) -> dict[str, Any]:
        ok = law == which
        return _cond(ok, f"law {law}" if ok else f"law is {law}, the lemma is about law {which}")

    nonempty_connected = all(c or not g for g, c in zip(seq.graphs, seq.graph_connected))
    thm52 = _theorem_5_2(ucm, tau_D_used, tau_D_note, spec, n, k_m, k_M, l, pf, pf_assumed, v_M,
                         applies_5(), pf_type, nonempty_connected)
    thm53 = _theorem_5_3(bcl, spec, n, k_m, k_M, l, pf, pf_assumed, applies_5(), pf_type)
    lem61 = _lemma_6("6.1", applies_6("6.1"), seq, ucm, all_II, types, l, delays, k, v_L, tau, step)
    lem62 = _lemma_6("6.9", applies_6("6.9"), seq, ucm, all_II, types, l, delays, k, v_L, tau, step)

    # The guaranteed rate a run's coordination error can be compared with.
    def section_5_rates(only_if_applies: bool) -> list[tuple[str, dict[str, Any]]]:
        found = []
        for name, thm, key in (("Theorem 5.3", thm53, "type_II_coordination" if pf_type == 2 else "type_I"),
                               ("Theorem 5.2", thm52, "coordination")):
            if thm is thm52 and not thm.get("rate_rigorous", {}).get("holds", False):
                continue  # the paper's lambda_alpha is not a valid bound here (see _theorem_5_2)
            if thm["holds"] or (not only_if_applies and "rates" in thm):
                r = thm["rates"][key]
                if r["rate_norm"] is not None:
                    found.append((name, r))
        return found

    candidates = section_5_rates(True)
    counterpart = None
    if not applies_5()["holds"]:
        alt = section_5_rates(False)
        if alt:
            src, r = max(alt, key=lambda c: c[1]["rate_norm"])
            counterpart = {"source": src, "rate_norm": r["rate_norm"], "rate_V": r["rate_V"],
                           "reason": "what section 5 would guarantee on the same graph sequence for "
                                     "law 5.1 with this K and no delay (not a guarantee for this scenario)"}
    if candidates:
        src, r = max(candidates, key=lambda c: c[1]["rate_norm"])
        comparable = {"source": src, "rate_norm": r["rate_norm"], "rate_V": r["rate_V"],
                      "reason": "largest guaranteed rate among the results that hold; compare with "
                                "the decay rate of |gamma_i - gamma_j| (rate_norm), not of its square"}
    else:
        held = [x["title"] for x in (lem61, lem62) if x["holds"]]
        comparable = {"source": None, "rate_norm": None, "rate_V": None,
                      "reason": (f"{held[0]} holds: agreement is uniformly exponential but the paper "
                                 "gives no rate" if held else
                                 "no theorem with a rate holds for this scenario")}
    comparable["without_delay_counterpart"] = counterpart

    notes = []
    if plan.gate == "send" and max_delay > 0:
        notes.append("gate = send: receivers see the link state of step k - delay; the graph "
                     "sequence here reads step k (a pure shift for a homogeneous delay)")
    if ucm.holds and ucm.T is not None and ucm.T > seq.horizon / 2:
        notes.append(f"UCM T = {_g(ucm.T)} s is more than half the horizon: weak evidence")
    if pf_assumed:
        notes.append("PF constants not given: the section-5 example's values are assumed "
                     "(only Type I conditions and 'all states' rates use them)")
    if spec.lambda_2m is not None and spec.lambda_bar_m is not None and \
            not math.isclose(spec.lambda_2m, spec.lambda_bar_m, rel_tol=1e-9):
        notes.append(f"lambda_bar_m = {_g(spec.lambda_bar_m)} != lambda_2,m = {_g(spec.lambda_2m)} "
                     "(Lemma 3.2's 'lambda_2,m = lambda_bar_m' does not hold in general)")

    graphs = []
    counts = np.bincount(seq.graph_of_step, minlength=len(seq.graphs))
    listed = sorted(range(len(seq.graphs)), key=lambda g: (-counts[g], g))[:MAX_LISTED_GRAPHS]
    for g in sorted(listed):
        graphs.append({
            "id": g, "edges": [list(e) for e in seq.edge_names(g)], "connected": seq.graph_connected[g],
            "steps": int(counts[g]), "fraction": counts[g] / seq.n_steps,
            "lambda_2": spectra[g][0], "smallest_nonzero_eigenvalue": spectra[g][1],
        })

    result = {
        "paper": "Ghabcheloo et al. 2009, SIAM J. Control Optim. 48(1)",
        "horizon": {"n_steps": seq.n_steps, "step": step, "duration": seq.horizon},
        "nodes": list(seq.nodes),
        "edge_rule": {"rule": rule, "reason": EDGE_RULE_REASON[rule]},
        "gate": plan.gate,
        "candidate_edges": [[seq.nodes[i], seq.nodes[j]] for i, j in seq.edges],
        "distinct_graphs": len(seq.graphs),
        "graphs": graphs,
        "graphs_listed": f"the {len(graphs)} most frequent of {len(seq.graphs)}" if len(graphs) < len(seq.graphs)
                         else "all",
        "connected_fraction": float(connected.mean()),
        "switches": int(switches.size),
        "bcl": asdict(bcl),
        "dwell_time": {"tau_D": tau_D, "switches": int(switches.size)},
        "ucm": asdict(ucm),
        "spectral": asdict(spec) | {"K_diag": K_diag.tolist(), "k_m": k_m, "k_M": k_M},
        "coordination": {"law": law, "k": k, "v_L": v_L, "tau": tau,
                         "v_L_star": delayed_speed(v_L, k, tau),
                         "link_delays": sorted(set(delays)), "lipschitz": l, "v_max": v_M},
        "pf": {"types": types, "effective_type": pf_type, "assumed": pf_assumed,
               "constants": asdict(pf)},
        "theorem_5_2": thm52,
        "theorem_5_3": thm53,
        "lemma_6_1": lem61,
        "lemma_6_2": lem62,
        "comparable_rate": comparable,
        "notes": notes,
    }
    return _clean(result)


# ---------------------------------------------------------------------------
# Report


def _cond_lines(conds: Mapping[str, Any], indent: str = "    ") -> list[str]:
    return [f"{indent}[{'holds' if c['holds'] else 'FAILS'}] {name}: {c['reason']}" for name, c in conds.items()]


def _rate_line(name: str, r: Mapping[str, Any]) -> str:
    if r["rate_V"] is None:
        return f"    {name}: none guaranteed ({r['note']})"
    return (f"    {name}: |error| rate {_g(r['rate_norm'])} 1/s, V rate {_g(r['rate_V'])} 1/s "
            f"-- {r['note']}")


def _values_line(values: Mapping[str, Any], keys: Sequence[str]) -> str:
    return "    " + ", ".join(f"{k} = {_g(values.get(k))}" for k in keys if k in values)


def format_report(result: Mapping[str, Any]) -> str:
    """A readable terminal report of :func:`analyze`'s result."""
    r = result
    h = r["horizon"]
    out = [f"Theory report ({r['paper']})",
           f"horizon {_g(h['duration'])} s = {h['n_steps']} steps of {_g(h['step'])} s; "
           f"nodes: {', '.join(r['nodes'])}; gate = {r['gate']}",
           "", "Graph sequence G_p(k)",
           f"  edge rule '{r['edge_rule']['rule']}': {r['edge_rule']['reason']}",
           "  candidate edges: " + (", ".join(f"{a}-{b}" for a, b in r["candidate_edges"][:40]) or "none")
           + (f" ... ({len(r['candidate_edges'])} in all)" if len(r["candidate_edges"]) > 40 else ""),
           f"  {r['distinct_graphs']} distinct graphs occur; listed: {r['graphs_listed']}"]
    for g in r["graphs"]:
        edges = ", ".join(f"{a}-{b}" for a, b in g["edges"][:12]) or "no edges"
        if len(g["edges"]) > 12:
            edges += f", ... ({len(g['edges'])} edges)"
        out.append(f"  G{g['id']}: {{{edges}}}  {'connected' if g['connected'] else 'disconnected'}, "
                   f"{_g(100 * g['fraction'])}% of steps, lambda_2 = {_g(g['lambda_2'])}, "
                   f"smallest nonzero eigenvalue = {_g(g['smallest_nonzero_eigenvalue'])}")
    out.append(f"  connected at {_g(100 * r['connected_fraction'])}% of steps; {r['switches']} switches; "
               f"dwell time tau_D = {_g(r['dwell_time']['tau_D'])} s")
    b = r["bcl"]
    out += ["", "Brief connectivity losses (Definition 3.1)",
            f"  alpha = {_g(b['alpha'])} (disconnected fraction), T0 = {_g(b['T0'])} s (smallest for "
            f"this alpha), loss time {_g(b['loss_time'])} s, longest outage {_g(b['longest_outage'])} s"]
    u = r["ucm"]
    out += ["", "Uniformly connected in mean (Definition 3.3)",
            f"  UCM: {'yes' if u['holds'] else 'no'}" + (
                f", T = {_g(u['T'])} s ({u['T_steps']} steps; any T > {_g((u['T_steps'] - 1) * h['step'])} s "
                f"works for windows [t, t+T))" if u["holds"] else " (some window's union graph is "
                "disconnected for every T within the horizon)")]
    s = r["spectral"]
    out += ["", "Connectivity constants (Lemma 3.2, property 8)",
            f"  K = diag({', '.join(_g(x) for x in s['K_diag'])}), k_m = {_g(s['k_m'])}, k_M = {_g(s['k_M'])}",
            f"  lambda_2,m = {_g(s['lambda_2m'])}, lambda_m = {_g(s['lambda_m_factor'])} * lambda_2,m = "
            f"{_g(s['lambda_m'])}, lambda_bar_m = {_g(s['lambda_bar_m'])}"]
    c = r["coordination"]
    out += ["", "Coordination",
            f"  law {c['law']}, k = {_g(c['k'])} 1/s, v_L = {_g(c['v_L'])}, tau = {_g(c['tau'])} s, "
            f"link delays {', '.join(_g(d) for d in c['link_delays']) or 'none'} s, l = {_g(c['lipschitz'])}",
            f"  v_L* = v_L / (1 + k tau) = {_g(c['v_L_star'])}"]
    p = r["pf"]
    pc = p["constants"]
    out += [f"  PF types: {', '.join(f'{v} {t}' for v, t in p['types'].items())} (analysed as Type "
            f"{'II' if p['effective_type'] == 2 else 'I'})",
            f"  PF constants{' (ASSUMED: section-5 example values; unknown for the AUV)' if p['assumed'] else ''}: "
            f"lambda_1 = {_g(pc['lambda_1'])}, alpha_1 = {_g(pc['alpha_1'])}, "
            f"alpha_1_upper = {_g(pc['alpha_1_upper'])}, rho_1 = {_g(pc['rho_1'])}"]
    keys = {
        "theorem_5_2": ["T", "tau_D", "alpha_bar", "T0_bar", "lambda_bar_m", "lambda_alpha", "c", "c1",
                        "lambda_alpha_bar", "l_max_5_15", "max_lambda_bar_0", "rho_bar_1",
                        "lambda_bar_1", "ispS_constant", "lambda_bar_0"],
        "theorem_5_3": ["alpha", "T0", "lambda_m", "lambda_2", "lambda_2_II", "lambda_3", "theta_1",
                        "k_g", "k_g_printed", "rho_1_limit", "lambda_0_tilde", "lambda_0",
                        "alpha_max_I", "alpha_max_II", "c"],
        "lemma_6_1": ["tau_network", "v_L_star"],
        "lemma_6_2": ["tau_network", "v_L_star"],
    }
    for name in ("theorem_5_2", "theorem_5_3", "lemma_6_1", "lemma_6_2"):
        t = r[name]
        a = t["applies"]
        verdict = "HOLDS" if t["holds"] else ("conditions fail" if a["holds"] else "does not apply")
        out += ["", f"{t['title']}: {verdict}",
                f"    [{'applies' if a['holds'] else 'does not apply'}] {a['reason']}"]
        out += _cond_lines(t["conditions"])
        if "rate_rigorous" in t:
            out += _cond_lines({"rate_rigorous": t["rate_rigorous"]})
        if t.get("values"):
            out.append(_values_line(t["values"], keys[name]))
        hypothetical = "" if a["holds"] else " (if it applied)"
        if t.get("conclusion"):
            out.append(f"    conclusion{hypothetical}: {t['conclusion']}")
        if hypothetical:
            out.append("    rates (if it applied):")
        for rname, rate in t["rates"].items():
            out.append(_rate_line(rname, rate))
    cr = r["comparable_rate"]
    out += ["", "Rate to compare a run's coordination error |gamma_i - gamma_j| with:",
            f"  {_g(cr['rate_norm'])} 1/s" + (f" from {cr['source']}" if cr["source"] else "") +
            f" -- {cr['reason']}"]
    alt = cr.get("without_delay_counterpart")
    if alt:
        out.append(f"  for reference: {_g(alt['rate_norm'])} 1/s from {alt['source']} -- {alt['reason']}")
    if r["notes"]:
        out += ["", "Notes"] + [f"  - {n}" for n in r["notes"]]
    return "\n".join(out) + "\n"
