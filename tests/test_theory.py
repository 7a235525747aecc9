"""The theory package: the paper's connectivity notions, constants and theorem conditions.

Every expected value here is computed by hand (explained in the docstrings) or by an
independent brute force, never by calling the function under test twice.  Results are read
through their JSON form (``TheoryResult.to_json()``, what theory.json holds), so these tests
also pin its keys; tests/test_theory_typed.py reads the typed fields.
"""
from __future__ import annotations

import itertools
import json
import math
import tomllib
from dataclasses import dataclass
from fractions import Fraction
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from cosim.config import plan_from_config
from network.schedule import AlwaysUp, Link, NetworkPlan, PeriodicOutage
from theory import (
    PFConstants,
    algebraic_connectivity,
    analyze,
    brief_connectivity_losses,
    dwell_time,
    format_report,
    graph_sequence,
    is_connected,
    lambda_m_exact,
    lambda_m_factor,
    laplacian,
    lemma_4_1_lambda_0,
    loss_bound,
    section5_example,
    smallest_nonzero_eigenvalue,
    spectral_constants,
    uniformly_connected_in_mean,
)

ROOT = Path(__file__).resolve().parents[1]
H = 0.1
S6 = math.sqrt(6.0)
NODES3 = ("auv1", "auv2", "auv3")


# ---------------------------------------------------------------------------
# helpers: plans built directly from NetworkPlan objects


@dataclass(frozen=True)
class Pattern:
    """A test schedule: up at step k iff pattern[k % len(pattern)] (a LinkSchedule)."""

    pattern: tuple[bool, ...]

    def is_up(self, step: int) -> bool:
        return self.pattern[step % len(self.pattern)]


def undirected_plan(edges: dict[tuple[str, str], object], nodes=None, delay: int = 0,
                    gate: str = "receive") -> NetworkPlan:
    links = {}
    for (a, b), sched in edges.items():
        links[(a, b)] = Link(a, b, sched, delay)
        links[(b, a)] = Link(b, a, sched, delay)
    return NetworkPlan(links=links, gate=gate, nodes=tuple(nodes) if nodes else ())


def names(n: int) -> list[str]:
    return [f"v{i}" for i in range(n)]


def paper_plan(step: float = H) -> NetworkPlan:
    raw = tomllib.loads((ROOT / "scenarios/paper-fig5.toml").read_text())
    return plan_from_config(raw["network"], list(raw["vehicles"]), step)


def analyze_json(*args, **kw) -> dict:
    """analyze()'s result in its JSON form (theory.json)."""
    return analyze(*args, **kw).to_json()


def analyze_simple(plan, n_steps, *, law="5.1", k=1.0, tau=0.0, types=2, **kw):
    nodes = plan.nodes
    return analyze_json(plan, nodes, n_steps, H, k=k, v_L=0.5, tau=tau, law=law,
                   pf_types={v: types for v in nodes}, **kw)


# ---------------------------------------------------------------------------
# Definition 3.1 (BCL), dwell time, Definition 3.3 (UCM) on hand-checked schedules


def test_paper_schedule_alpha_T0_dwell_ucm():
    """Paper section 7: both links down for the first 7.5 s of every 10 s (h = 0.1 s).

    alpha = 7.5 / 10 = 0.75 exactly (1200 s = 120 whole periods).
    T0: the tightest window is one outage, [10 m, 10 m + 7.5): T_p = 7.5 and (3.3) reads
    7.5 <= 0.75 * 7.5 + 0.25 * T0, i.e. T0 >= 7.5.  Longer windows are no worse: m outages
    and the m - 1 up-times between them give T_p - alpha (t - tau) = 7.5 m - 0.75 (10 m - 2.5)
    = 1.875 for every m, the same excess.  So T0 = 1.875 / (1 - 0.75) = 7.5 s -- the longest
    outage, as the paper's reading of T0 as "connectivity loss upper bound" says (not
    7.5 / (1 - 0.75) = 30 s).
    tau_D: switches every 7.5 s and 2.5 s alternately: tau_D = 2.5 s.
    UCM: a window must contain one connected step; the longest run of disconnected steps is
    75, so T = 76 steps = 7.6 s (any real T > 7.5 s works).
    """
    seq = graph_sequence(paper_plan(), 12000, H)
    bcl = brief_connectivity_losses(~seq.connected, H)
    assert bcl.alpha == 0.75
    assert bcl.T0 == pytest.approx(7.5, abs=1e-12)
    assert bcl.longest_outage == pytest.approx(7.5)
    assert dwell_time(seq) == pytest.approx(2.5)
    u = uniformly_connected_in_mean(seq)
    assert u.holds and u.T_steps == 76 and u.T == pytest.approx(7.6)
    spec = spectral_constants(seq, [0.1, 0.1, 0.1])
    assert spec.lambda_2m == pytest.approx(1.0)     # the path 1-2-3
    assert spec.lambda_bar_m == pytest.approx(1.0)  # path: eigenvalues 0, 1, 3; empty graph: none
    assert spec.lambda_m == pytest.approx(1.0)


@pytest.mark.parametrize("period,down,phase", [(100, 75, 0), (40, 10, 7), (30, 29, 3), (50, 1, 0)])
def test_periodic_outage_T0_is_the_outage_length(period, down, phase):
    """A single periodic outage (down D of every P steps): alpha = D/P and, by the
    computation in the previous test with 7.5 -> D h, T0 = D h for any phase."""
    plan = undirected_plan({("a", "b"): PeriodicOutage(period, down, phase)})
    seq = graph_sequence(plan, period * 20, H)
    bcl = brief_connectivity_losses(~seq.connected, H)
    assert bcl.alpha == pytest.approx(down / period)
    assert bcl.T0 == pytest.approx(down * H)
    assert uniformly_connected_in_mean(seq).T_steps == down + 1


def test_always_up():
    """No losses: alpha = 0, T0 = 0 (any T0 > 0 works), p never switches (tau_D None), UCM
    with one step, and Theorem 5.3's Type II rate is the no-loss rate: V rate 2 k lambda_2,m."""
    plan = undirected_plan({("auv1", "auv2"): AlwaysUp(), ("auv2", "auv3"): AlwaysUp()})
    seq = graph_sequence(plan, 500, H)
    bcl = brief_connectivity_losses(~seq.connected, H)
    assert (bcl.alpha, bcl.T0, bcl.longest_outage) == (0.0, 0.0, 0.0)
    assert dwell_time(seq) is None
    u = uniformly_connected_in_mean(seq)
    assert u.holds and u.T_steps == 1
    res = analyze_simple(plan, 500, k=0.5)
    assert res["theorem_5_3"]["holds"]
    r = res["theorem_5_3"]["rates"]["type_II_coordination"]
    assert r["rate_V"] == pytest.approx(2 * 0.5 * 1.0) and r["rate_norm"] == pytest.approx(0.5)


@pytest.mark.parametrize("a,b", [(1, 1), (30, 20), (5, 40)])
def test_two_graph_switching_ucm_without_connected_graph(a, b):
    """1-2 up for a steps, then 2-3 up for b steps, repeated: no single graph is connected,
    the union of both is.  alpha = 1 (never connected: T0 undefined, BCL gives nothing).

    UCM T: a window must contain a step of each graph.  Starting at the first step of a
    1-2 run it needs a + 1 steps, at the first step of a 2-3 run b + 1: T = (max(a, b) + 1) h.
    That equals the cycle length (a + b) h only for a = b = 1; the cycle length is always a
    valid T but not the smallest one.  tau_D = min(a, b) h (runs alternate a, b).
    """
    P = a + b
    plan = undirected_plan({("auv1", "auv2"): PeriodicOutage(P, b, a),   # up on [0, a) mod P
                            ("auv2", "auv3"): PeriodicOutage(P, a, 0)})  # up on [a, P) mod P
    seq = graph_sequence(plan, P * 12, H)
    assert len(seq.graphs) == 2 and not any(seq.graph_connected)
    bcl = brief_connectivity_losses(~seq.connected, H)
    assert bcl.alpha == 1.0 and bcl.T0 is None
    u = uniformly_connected_in_mean(seq)
    assert u.holds and u.T_steps == max(a, b) + 1
    if a == b == 1:
        assert u.T == pytest.approx(P * H)
    assert dwell_time(seq) == pytest.approx(min(a, b) * H)
    spec = spectral_constants(seq, [1.0] * 3)
    assert spec.lambda_2m is None and spec.lambda_m is None
    assert spec.lambda_bar_m == pytest.approx(2.0)  # one edge: eigenvalues 0, 0, 2
    res = analyze_simple(plan, P * 12)
    assert not res["theorem_5_3"]["holds"]
    assert not res["theorem_5_3"]["conditions"]["bcl"]["holds"]
    assert res["ucm"]["holds"] and res["theorem_5_2"]["conditions"]["ucm"]["holds"]


def test_not_ucm_when_a_link_dies():
    """Link 2-3 goes down for good after step 100: the union over [100, N) misses node 3."""
    plan = undirected_plan({("auv1", "auv2"): AlwaysUp(),
                            ("auv2", "auv3"): Pattern(tuple([True] * 100 + [False] * 10_000))})
    seq = graph_sequence(plan, 1000, H)
    u = uniformly_connected_in_mean(seq)
    # 900 disconnected steps at the end: every window of <= 900 steps inside [100, 1000) is
    # disconnected, a window of 901 steps must start before 100 -> T = 901 steps.
    assert u.holds and u.T_steps == 901
    seq2 = graph_sequence(undirected_plan({("auv1", "auv2"): AlwaysUp()}, nodes=NODES3), 100, H)
    u2 = uniformly_connected_in_mean(seq2)
    assert not u2.holds and u2.T is None
    res = analyze_simple(undirected_plan({("auv1", "auv2"): AlwaysUp()}, nodes=NODES3), 100, law="6.9")
    assert not res["lemma_6_2"]["holds"] and not res["lemma_6_2"]["conditions"]["ucm"]["holds"]


def test_edge_needs_both_directions_by_default():
    """'both': 1->2 up but 2->1 down is no edge (the paper's links are bidirectional);
    'either' counts it."""
    links = {("a", "b"): Link("a", "b", AlwaysUp()),
             ("b", "a"): Link("b", "a", PeriodicOutage(10, 5))}
    plan = NetworkPlan(links=links)
    both = graph_sequence(plan, 20, H)
    either = graph_sequence(plan, 20, H, rule="either")
    assert both.connected.tolist() == [False] * 5 + [True] * 5 + [False] * 5 + [True] * 5
    assert either.connected.all()
    one_way = NetworkPlan(links={("a", "b"): Link("a", "b", AlwaysUp())})
    assert not graph_sequence(one_way, 5, H).connected.any()
    assert graph_sequence(one_way, 5, H, rule="either").connected.all()


# ---------------------------------------------------------------------------
# The exact scans against brute force


def _brute_T0(chi: list[bool], alpha: Fraction) -> Fraction:
    """Smallest T0 (in steps) with T_p <= alpha (t - tau) + (1 - alpha) T0 on every step window."""
    best = Fraction(0)
    for a in range(len(chi) + 1):
        for b in range(a, len(chi) + 1):
            best = max(best, sum(chi[a:b]) - alpha * (b - a))
    return best / (1 - alpha)


@settings(max_examples=150, deadline=None)
@given(st.lists(st.booleans(), min_size=1, max_size=40))
def test_T0_matches_brute_force(chi):
    D, N = sum(chi), len(chi)
    bcl = brief_connectivity_losses(chi, 1.0)
    assert bcl.alpha == D / N
    if D == N:
        assert bcl.T0 is None
        return
    assert bcl.T0 == pytest.approx(float(_brute_T0(chi, Fraction(D, N))), abs=1e-9)
    # Continuous windows: T_p - alpha (t - tau) is linear between step boundaries, so checking
    # midpoints too must not find a larger excess.
    fine = [c for c in chi for _ in (0, 1)]
    assert brief_connectivity_losses(fine, 0.5).T0 == pytest.approx(bcl.T0, abs=1e-9)
    for alpha in (Fraction(1, 3), Fraction(9, 10)):
        assert loss_bound(chi, 1.0, float(alpha)) == pytest.approx(float(_brute_T0(chi, alpha)), abs=1e-9)


def _brute_ucm(graphs: list[frozenset], n: int) -> int | None:
    N = len(graphs)
    for m in range(1, N + 1):
        if all(is_connected(n, list(frozenset().union(*graphs[k:k + m]))) for k in range(N - m + 1)):
            return m
    return None


EDGES4 = [(0, 1), (1, 2), (2, 3), (0, 3), (0, 2)]


@settings(max_examples=150, deadline=None)
@given(st.lists(st.sets(st.sampled_from(range(len(EDGES4)))), min_size=1, max_size=30))
def test_ucm_and_dwell_match_brute_force(steps):
    """Random sequences of edge sets on 4 nodes, as a schedule per edge."""
    nodes = names(4)
    edges = {}
    for e, (i, j) in enumerate(EDGES4):
        edges[(nodes[i], nodes[j])] = Pattern(tuple(e in s for s in steps))
    seq = graph_sequence(undirected_plan(edges, nodes=nodes), len(steps), 1.0)
    graphs = [frozenset(EDGES4[e] for e in s) for s in steps]
    m = _brute_ucm(graphs, 4)
    u = uniformly_connected_in_mean(seq)
    assert u.holds == (m is not None) and u.T_steps == m
    switches = [k for k in range(1, len(steps)) if graphs[k] != graphs[k - 1]]
    gaps = [b - a for a, b in zip(switches, switches[1:])]
    assert dwell_time(seq) == (float(min(gaps)) if gaps else None)


# ---------------------------------------------------------------------------
# Lemma 3.2, property 8


@pytest.mark.parametrize("n", range(3, 9))
def test_lambda_2_closed_forms(n):
    """Path P_n: 2 - 2 cos(pi/n); ring C_n: 2 - 2 cos(2 pi/n); complete K_n: n."""
    path = [(i, i + 1) for i in range(n - 1)]
    ring = path + [(n - 1, 0)]
    complete = list(itertools.combinations(range(n), 2))
    for edges, expected in ((path, 2 - 2 * math.cos(math.pi / n)),
                            (ring, 2 - 2 * math.cos(2 * math.pi / n)), (complete, float(n))):
        assert algebraic_connectivity(laplacian(n, edges)) == pytest.approx(expected, abs=1e-12)
        nodes = names(n)
        plan = undirected_plan({(nodes[i], nodes[j]): AlwaysUp() for i, j in edges}, nodes=nodes)
        spec = spectral_constants(graph_sequence(plan, 3, H), [1.0] * n)
        assert spec.lambda_2m == pytest.approx(expected, abs=1e-12)


def test_lambda_2m_is_the_minimum_over_connected_graphs():
    """Ring C_6 with one edge periodically down: the graphs are C_6 and P_6 (both connected);
    lambda_2,m = lambda_2(P_6) = 2 - 2 cos(pi/6) < lambda_2(C_6) = 1."""
    nodes = names(6)
    edges = {(nodes[i], nodes[(i + 1) % 6]): AlwaysUp() for i in range(6)}
    edges[(nodes[5], nodes[0])] = PeriodicOutage(10, 3)
    seq = graph_sequence(undirected_plan(edges, nodes=nodes), 100, H)
    assert seq.connected.all()
    spec = spectral_constants(seq, [2.0] * 6)
    assert spec.lambda_2m == pytest.approx(2 - 2 * math.cos(math.pi / 6))
    assert spec.lambda_bar_m == pytest.approx(spec.lambda_2m)


def test_lambda_bar_m_differs_from_lambda_2m():
    """Lemma 3.2's proof ends "simple numerical computations show that lambda_2,m =
    lambda_bar_m".  Not in general: K_3 always-connected plus, half the time, only edge 1-2:
    lambda_2,m = lambda_2(K_3) = 3, lambda_bar_m = 2 (single edge: eigenvalues 0, 0, 2)."""
    plan = undirected_plan({("auv1", "auv2"): AlwaysUp(), ("auv2", "auv3"): PeriodicOutage(10, 5),
                            ("auv1", "auv3"): PeriodicOutage(10, 5)})
    spec = spectral_constants(graph_sequence(plan, 100, H), [1.0] * 3)
    assert spec.lambda_2m == pytest.approx(3.0)
    assert spec.lambda_bar_m == pytest.approx(2.0)
    assert smallest_nonzero_eigenvalue(laplacian(3, [])) is None


def test_lambda_m_factor_is_a_valid_lower_bound():
    """lambda_m = (beta^T 1)^2 / (n beta^T beta) lambda_2,m (property 8): 1 for K = k I, and a
    lower bound of the exact min of v^T L v / v^T v over beta^T v = 0 for any K."""
    assert lambda_m_factor([0.3] * 5) == pytest.approx(1.0)
    K = [1.0, 2.0]
    assert lambda_m_factor(K) == pytest.approx((1.5 ** 2) / (2 * 1.25))  # beta = (1, 1/2)
    rng = np.random.default_rng(1)
    for n in (3, 4, 6):
        for _ in range(20):
            K = rng.uniform(0.1, 5.0, n)
            edges = [(i, i + 1) for i in range(n - 1)] + [
                e for e in itertools.combinations(range(n), 2) if rng.random() < 0.3]
            L = laplacian(n, set(edges))
            bound = lambda_m_factor(K) * algebraic_connectivity(L)
            assert bound <= lambda_m_exact(L, K) + 1e-9
        L = laplacian(n, [(i, i + 1) for i in range(n - 1)])
        assert lambda_m_exact(L, [2.0] * n) == pytest.approx(algebraic_connectivity(L))


# ---------------------------------------------------------------------------
# The section-5 numerical example


@pytest.mark.parametrize("l", [0.0, 1.0])
def test_section5_example_formulas(l):
    """n = 3, K = 2 sqrt6 I, lambda_m = 1, lambda_1 = alpha_1 = sqrt6, rho_1 = 1/24.

    Hand computation (k = 2 sqrt6, sqrt(2n) = sqrt6, k_M l sqrt(2n) / k_m = sqrt6 l):
      lambda_2 = k lambda_m - sqrt6 l               = 2 sqrt6 (l = 0), sqrt6 (l = 1)
      lambda_2_II = 2 k lambda_m - 2 sqrt6 l        = 4 sqrt6, 2 sqrt6
      k_g = k lambda_2^2 / (9 k^3) = lambda_2^2 / 216 = 24/216 = 4/36, 6/216 = 1/36
      rho_1 limit = k_g alpha_1 lambda_1 = 6 k_g    = 4/6, 1/6
      lambda_0~ = (lambda_1 + lambda_2) / 2         = 1.5 sqrt6, sqrt6
      x = rho_1 / (k_g alpha_1 lambda_1)            = 1/16, 1/4
      lambda_0 = sqrt6 (lambda_0~/sqrt6 - sqrt((lambda_0~/sqrt6)^2 - (lambda_2/sqrt6)(1 - x)))
               = sqrt6 (1.5 - sqrt(2.25 - 2 * 15/16)) = (1.5 - sqrt(0.375)) sqrt6, for l = 0
               = sqrt6 (1 - sqrt(1 - 3/4)) = 0.5 sqrt6,                              for l = 1
      alpha_max_I = lambda_0 / (2 k lambda_m) = lambda_0/sqrt6 / 4
      alpha_max_II = 1 - sqrt6 l / k^2 * k = 1 - l/2  = 100%, 50%
    """
    ex = section5_example(l)
    lam2 = 2.0 if l == 0 else 1.0
    assert ex["condition_5_17"]
    assert ex["lambda_2_over_sqrt6"] == pytest.approx(lam2)
    assert ex["lambda_2_II_over_sqrt6"] == pytest.approx(2 * lam2)
    assert ex["k_g"] == pytest.approx(lam2 ** 2 * 6 / 216)
    assert ex["k_g"] == pytest.approx({0.0: 4 / 36, 1.0: 1 / 36}[l])
    assert ex["rho_1_limit"] == pytest.approx({0.0: 4 / 6, 1.0: 1 / 6}[l])
    assert ex["lambda_0_tilde_over_sqrt6"] == pytest.approx((1 + lam2) / 2)
    lam0 = {0.0: 1.5 - math.sqrt(0.375), 1.0: 0.5}[l]
    assert ex["lambda_0_over_sqrt6"] == pytest.approx(lam0)
    assert ex["alpha_max_I"] == pytest.approx(lam0 / 4)
    assert ex["alpha_max_II"] == pytest.approx(1 - l / 2)


def test_section5_example_agrees_with_the_paper_where_the_paper_is_consistent():
    """The printed numbers that follow from the formulas: lambda_2, k_g = 4/36 and 1/36 (via
    the derived k_g, see the next test), the rho_1 limits 4/6 and 1/6, lambda_0~ (printed
    as "lambda_0 = 3/2 sqrt6" for l = 0), lambda_0 = 0.5 sqrt6 and alpha < 12.5% for l = 1,
    alpha < 100% and 50% for Type II."""
    for l in (0.0, 1.0):
        ex, pr = section5_example(l), section5_example(l)["printed"]
        for key in ("lambda_2_over_sqrt6", "k_g", "lambda_0_tilde_over_sqrt6", "rho_1_limit", "alpha_max_II"):
            assert ex[key] == pytest.approx(pr[key]), key
    ex1 = section5_example(1.0)
    assert ex1["lambda_0_over_sqrt6"] == pytest.approx(0.5)
    assert ex1["alpha_max_I"] == pytest.approx(0.125)


def test_paper_inconsistency_k_g():
    """Theorem 5.3 prints k_g := k_m lambda_m^2 / (n^2 k_M^3).  For the example that is
    2 sqrt6 / (9 (2 sqrt6)^3) = 1/216 for both l = 0 and l = 1, but the paper prints
    k_g = 4/36 (l = 0) and 1/36 (l = 1), and its rho_1 limits 4/6 and 1/6 = 6 k_g use those.
    The proof maximises (4 k_m / (n^2 k_M^3)) theta_1 (lambda_m k_m - l sqrt(2n) k_M / k_m
    - theta_1) over theta_1; the maximum, at theta_1 = lambda_2 / 2, is
    k_m lambda_2^2 / (n^2 k_M^3) (lambda_2 the theorem's), which gives 4/36 and 1/36.
    We follow the derivation: the printed formula has lambda_m where lambda_2 belongs.
    It also makes the theorem's lambda_0 equal to Lemma 4.1's (4.4) with the proof's
    rho_1 n^2 k_M^2, rho_2 = 1/(4 k_m theta_1), alpha_2 = 1/(2 k_M) (checked here)."""
    for l in (0.0, 1.0):
        c = section5_example(l)["constants"]
        assert c["k_g_printed"] == pytest.approx(1 / 216)
        assert c["k_g"] != pytest.approx(c["k_g_printed"])
        k, n, lam_m = 2 * S6, 3, 1.0
        thetas = np.linspace(1e-6, c["lambda_2"], 200001)
        rhs = 4 * k / (n ** 2 * k ** 3) * thetas * (lam_m * k - l * math.sqrt(2 * n) - thetas)
        assert rhs.max() == pytest.approx(c["k_g"], rel=1e-9)
        assert thetas[rhs.argmax()] == pytest.approx(c["theta_1"], rel=1e-4)
        pf = PFConstants(S6, S6, S6, 1 / 24)
        lam0_lemma = lemma_4_1_lambda_0(pf.lambda_1, c["lambda_2"], pf.rho_1 * n ** 2 * k ** 2,
                                        1 / (4 * k * c["theta_1"]), pf.alpha_1, 1 / (2 * k))
        assert lam0_lemma == pytest.approx(c["lambda_0"], rel=1e-12)


def test_paper_inconsistency_lambda_2_type_II():
    """Theorem 5.3 defines lambda_2 := k_m lambda_m - k_M l sqrt(2n) / k_m; the proof (5.18)
    has lambda_2 = 2 lambda_m k_m - lambda2~.  Type I: lambda2~ = 2 k_M l sqrt(2n)/k_m +
    2 theta_1 and the optimal theta_1 = lambda_2/2 make the two equal (checked).  Type II:
    theta_1 = 0, so the proof's lambda_2_II = 2 lambda_m k_m - 2 k_M l sqrt(2n)/k_m, twice
    the theorem's.  Condition (b), alpha < 1 - k_M l sqrt(2n)/(lambda_m k_m^2) = lambda_2_II /
    lambda_3 with lambda_3 = 2 k_m lambda_m, and the printed 100% / 50% follow from
    lambda_2_II; with the theorem's lambda_2 the Type II rate lambda_2 - 2 alpha k_m lambda_m
    would be <= 0 already for alpha >= half of bound (b) (e.g. l = 1, alpha = 0.3 < 50%: rate
    -0.2 sqrt6).  We follow the proof: Type II uses lambda_2_II."""
    for l in (0.0, 1.0):
        c = section5_example(l)["constants"]
        assert 2 * c["lambda_m"] * c["k_m"] - c["lambda_2_tilde_I"] == pytest.approx(c["lambda_2"])
        assert c["lambda_2_II"] == pytest.approx(2 * c["lambda_2"])
        assert c["lambda_2_II"] + c["lambda_2_tilde_II"] == pytest.approx(c["lambda_3"])
        assert c["alpha_max_II"] == pytest.approx(c["lambda_2_II"] / c["lambda_3"])
    c = section5_example(1.0)["constants"]
    assert c["lambda_2"] - 2 * 0.3 * c["k_m"] * c["lambda_m"] == pytest.approx(-0.2 * S6)
    assert c["lambda_2_II"] - 2 * 0.3 * c["k_m"] * c["lambda_m"] > 0


def test_paper_inconsistency_lambda_0_for_l_0():
    """For l = 0 the paper prints lambda_0 = 0.54 sqrt6 and hence alpha < 13.5% (= 0.54/4).
    Its own formula with its own k_g = 4/36 and rho_1 = 1/24 gives
    lambda_0 = (1.5 - sqrt(2.25 - 2 (1 - 1/16))) sqrt6 = 0.8876 sqrt6 and alpha < 22.19%.
    0.54 sqrt6 is what the formula gives for 1 - rho_1/(k_g alpha_1 lambda_1) = 2/3 (i.e.
    rho_1/(alpha_1 lambda_1 k_g) = 1/3 instead of 1/16), which none of the stated values
    produce.  (l = 1 is consistent: 0.5 sqrt6, 12.5%.)  We report the formula's values."""
    ex = section5_example(0.0)
    assert ex["lambda_0_over_sqrt6"] == pytest.approx(0.8876, abs=1e-4)
    assert ex["alpha_max_I"] == pytest.approx(0.2219, abs=1e-4)
    assert ex["printed"]["lambda_0_over_sqrt6"] == 0.54
    assert ex["lambda_0_over_sqrt6"] != pytest.approx(0.54, abs=0.01)
    assert 1.5 - math.sqrt(2.25 - 2 * (2 / 3)) == pytest.approx(0.54, abs=0.005)
    assert ex["printed"]["alpha_max_I"] == pytest.approx(0.54 / 4, abs=0.001)


def test_section5_example_through_analyze():
    """The example's K and PF constants through analyze, on the path 1-2-3 with both links
    down 2 or 6 of every 10 steps (alpha = 0.2 or 0.6).  Bounds (formulas): Type I 22.19%
    (l = 0) and 12.5% (l = 1); Type II 100% (l = 0) and 50% (l = 1).  So alpha = 0.2 passes
    everything but Type I with l = 1; alpha = 0.6 passes only Type II with l = 0."""
    pf = PFConstants(S6, S6, S6, 1 / 24)
    for down, l, type_I, type_II in [(2, 0.0, True, True), (6, 0.0, False, True),
                                     (2, 1.0, False, True), (6, 1.0, False, False)]:
        plan = undirected_plan({("auv1", "auv2"): PeriodicOutage(10, down),
                                ("auv2", "auv3"): PeriodicOutage(10, down)})
        for types, expect in ((1, type_I), (2, type_II)):
            res = analyze_simple(plan, 1000, k=2 * S6, types=types, pf=pf, lipschitz=l)
            t = res["theorem_5_3"]
            assert res["bcl"]["alpha"] == pytest.approx(down / 10)
            assert t["values"]["k_g"] == pytest.approx({0.0: 4 / 36, 1.0: 1 / 36}[l])
            assert t["holds"] is expect, (down, l, types)
            key = "type_I" if types == 1 else "type_II_coordination"
            r = t["rates"][key]
            if expect:
                assert r["rate_norm"] == pytest.approx(r["rate_V"] / 2)
                lam = (t["values"]["lambda_0"] if types == 1 else t["values"]["lambda_2_II"]) \
                    - 2 * (down / 10) * 2 * S6
                assert r["rate_V"] == pytest.approx(lam)
            else:
                assert r["rate_V"] is None


# ---------------------------------------------------------------------------
# Guaranteed rates against the exact decay of the switched linear system (law 5.1, l = 0)


def _exact_rate(plan: NetworkPlan, period: int, k: float) -> float:
    """Asymptotic decay rate of |gamma_tilde| for gamma' = -k L_p gamma over one period."""
    seq = graph_sequence(plan, period, H)
    n = seq.n
    phi = np.eye(n)
    for start, length, g in seq.segments():
        w, U = np.linalg.eigh(seq.laplacian(g))
        phi = U @ np.diag(np.exp(-k * w * length * H)) @ U.T @ phi
    B = np.linalg.qr(np.column_stack([np.ones(n), np.eye(n)]))[0][:, 1:]
    rho = max(abs(np.linalg.eigvals(B.T @ phi @ B)))
    return -math.log(rho) / (period * H)


@pytest.mark.parametrize("down", [75, 50, 10])
def test_guaranteed_norm_rate_never_exceeds_the_exact_rate(down):
    """Law 5.1 without delay on the paper's graph with both links down `down` of 100 steps:
    gamma_13' = -k gamma_13 while up, frozen while down, so |gamma_tilde| decays at exactly
    k lambda_2 (1 - alpha) (the slow mode; lambda_2(P_3) = 1).  Theorem 5.3 Type II
    guarantees V rate 2 k lambda_m (1 - alpha), i.e. norm rate k (1 - alpha): tight here.
    The V rate is twice the achievable norm rate: comparing a run's |error| with rate_V
    would be wrong by a factor 2."""
    k = 0.1
    plan = undirected_plan({("auv1", "auv2"): PeriodicOutage(100, down),
                            ("auv2", "auv3"): PeriodicOutage(100, down)})
    exact = _exact_rate(plan, 100, k)
    assert exact == pytest.approx(k * (1 - down / 100), rel=1e-9)
    res = analyze_simple(plan, 1000, k=k)
    cr = res["comparable_rate"]
    assert cr["source"] == "Theorem 5.3"
    assert cr["rate_norm"] == pytest.approx(exact, rel=1e-9)
    assert cr["rate_V"] > 1.5 * exact
    t52 = res["theorem_5_2"]
    assert t52["holds"] and t52["rate_rigorous"]["holds"]
    assert t52["rates"]["coordination"]["rate_norm"] <= exact + 1e-12


def test_paper_inconsistency_theorem_5_2_rate_can_exceed_the_true_rate():
    """(5.8) claims V' <= -2 k_m lambda_bar_m V on an interval where L_p gamma~ != 0.  That
    needs gamma~ orthogonal to ker L_p; with a disconnected graph that has edges it is not,
    and the resulting rate lambda_alpha of (5.9) is not a bound.  Counterexample: 3 nodes,
    edge 1-2 for one step, edge 2-3 for the next, h = 1 s, k = 1: UCM with T = 2 s, tau_D = 1 s,
    lambda_bar_m = 2, alpha_bar = 1 - 1/(2 + 2) = 3/4, lambda_alpha = 1/4 * 2 = 0.5 1/s, but
    the exact decay rate of |gamma~| is 0.4418 1/s.  analyze flags the rate as not rigorous
    and does not offer it for comparison."""
    plan = undirected_plan({("auv1", "auv2"): Pattern((True, False)),
                            ("auv2", "auv3"): Pattern((False, True))})
    seq = graph_sequence(plan, 2, 1.0)
    phi = np.eye(3)
    for _, length, g in seq.segments():
        ev, U = np.linalg.eigh(seq.laplacian(g))
        phi = U @ np.diag(np.exp(-ev * length)) @ U.T @ phi
    B = np.linalg.qr(np.column_stack([np.ones(3), np.eye(3)]))[0][:, 1:]
    exact = -math.log(max(abs(np.linalg.eigvals(B.T @ phi @ B)))) / 2.0
    assert exact == pytest.approx(0.4418, abs=1e-4)
    res = analyze_json(plan, NODES3, 100, 1.0, k=1.0, v_L=0.5, tau=0.0, law="5.1",
                  pf_types=[2, 2, 2])
    t52 = res["theorem_5_2"]
    assert t52["values"]["lambda_alpha"] == pytest.approx(0.5)
    assert t52["rates"]["coordination"]["rate_norm"] > exact      # the paper's rate is too fast
    assert not t52["rate_rigorous"]["holds"]
    assert res["comparable_rate"]["source"] is None


def test_theorem_5_2_constants_by_hand():
    """Paper schedule, law 5.1, no delay, k = 0.1, l = 0: T = 7.6, tau_D = 2.5,
    alpha_bar = 1 - 2.5/12.6, T0_bar = 10.1, lambda_alpha = (2.5/12.6) * 0.1 * 1,
    c1 = exp(lambda_alpha T0_bar); l = 0 so lambda_alpha_bar = lambda_alpha (ISS).
    With l = 0.01 < 1/(10.1 sqrt6 e) = 0.01487, (5.15) holds; with l = 0.02 it fails."""
    plan = paper_plan()
    plan0 = NetworkPlan({key: Link(l_.src, l_.dst, l_.schedule, 0) for key, l_ in plan.links.items()},
                        nodes=plan.nodes)
    res = analyze_json(plan0, None, 12000, H, k=0.1, v_L=0.5, tau=0.0, law="5.1", pf_types=[2, 2, 2])
    v = res["theorem_5_2"]["values"]
    lam_a = 2.5 / 12.6 * 0.1
    assert v["alpha_bar"] == pytest.approx(1 - 2.5 / 12.6)
    assert v["T0_bar"] == pytest.approx(10.1)
    assert v["lambda_alpha"] == pytest.approx(lam_a)
    assert v["c1"] == pytest.approx(math.exp(lam_a * 10.1))
    assert v["lambda_alpha_bar"] == pytest.approx(lam_a)
    assert v["l_max_5_15"] == pytest.approx(1 / (10.1 * math.sqrt(6) * math.e))
    assert res["theorem_5_2"]["holds"] and res["theorem_5_2"]["conclusion"] == "ISS"
    r = res["theorem_5_2"]["rates"]["coordination"]
    assert r["rate_norm"] == pytest.approx(lam_a) and r["rate_V"] == pytest.approx(2 * lam_a)
    ok = analyze_json(plan0, None, 12000, H, k=0.1, v_L=0.5, tau=0.0, law="5.1", pf_types=[2, 2, 2],
                 lipschitz=0.01)["theorem_5_2"]["conditions"]["5.15"]
    bad = analyze_json(plan0, None, 12000, H, k=0.1, v_L=0.5, tau=0.0, law="5.1", pf_types=[2, 2, 2],
                  lipschitz=0.02)["theorem_5_2"]["conditions"]["5.15"]
    assert ok["holds"] and not bad["holds"]


# ---------------------------------------------------------------------------
# Section 6


def _scenario(path: str, **over) -> dict:
    return _scenario_result(path, **over).to_json()


def _scenario_result(path: str, **over):
    raw = tomllib.loads((ROOT / path).read_text())
    nodes = list(raw["vehicles"])
    plan = plan_from_config(raw["network"], nodes, raw["run"]["step"])
    c = raw["coordination"] | over
    return analyze(plan, nodes, round(raw["run"]["stop_time"] / raw["run"]["step"]), raw["run"]["step"],
                   k=c["k"], v_L=c["v_L"], tau=c.get("tau", raw["network"]["delay"]), law=c["law"],
                   pf_types={v: raw["vehicle_defaults"]["pf_type"] for v in nodes})


def test_paper_scenario_lemma_6_2_holds():
    res = _scenario("scenarios/paper-fig5.toml")
    lem = res["lemma_6_2"]
    assert lem["applies"]["holds"] and lem["holds"]
    assert lem["values"]["v_L_star"] == pytest.approx(0.5 / 1.5)
    assert not res["theorem_5_2"]["applies"]["holds"] and not res["theorem_5_3"]["applies"]["holds"]
    assert res["comparable_rate"]["rate_norm"] is None
    # what section 5 would give without the delay: k (1 - alpha) = 0.025, the exact
    # decay of gamma_13 during outages (docs/theory.md)
    assert res["comparable_rate"]["without_delay_counterpart"]["rate_norm"] == pytest.approx(0.025)


def test_lemma_6_1_fails_when_a_node_can_be_isolated():
    """isolated-node.toml: link 2-3 down half of every 20 s, so |N_3| = 0 half the time."""
    res = _scenario("scenarios/isolated-node.toml", law="6.1")
    lem = res["lemma_6_1"]
    assert lem["applies"]["holds"] and not lem["holds"]
    assert not lem["conditions"]["no_isolated_node"]["holds"]
    assert "auv3" in lem["conditions"]["no_isolated_node"]["reason"]
    assert lem["conditions"]["no_isolated_node"]["fraction"] == pytest.approx(0.5)
    assert lem["conditions"]["ucm"]["holds"]
    res9 = _scenario("scenarios/isolated-node.toml", law="6.9")
    assert res9["lemma_6_2"]["holds"]


def test_lemma_6_1_holds_without_outages():
    plan = undirected_plan({("auv1", "auv2"): AlwaysUp(), ("auv2", "auv3"): AlwaysUp()}, delay=20)
    res = analyze_json(plan, None, 1000, H, k=0.1, v_L=0.5, tau=2.0, law="6.1", pf_types=[2, 2, 2])
    lem = res["lemma_6_1"]
    assert lem["holds"] and lem["values"]["v_L_star"] == pytest.approx(0.5 / 1.2)


def test_lemma_6_conditions_fail_on_wrong_tau_mixed_delays_and_type_I():
    sched = {("auv1", "auv2"): PeriodicOutage(100, 75), ("auv2", "auv3"): PeriodicOutage(100, 75)}
    plan = undirected_plan(sched, delay=50)
    base = dict(k=0.1, v_L=0.5, law="6.9")
    assert analyze_json(plan, None, 1000, H, tau=5.0, pf_types=[2, 2, 2], **base)["lemma_6_2"]["holds"]
    wrong = analyze_json(plan, None, 1000, H, tau=4.0, pf_types=[2, 2, 2], **base)["lemma_6_2"]
    assert not wrong["holds"] and not wrong["conditions"]["tau_matches_network"]["holds"]
    t1 = analyze_json(plan, None, 1000, H, tau=5.0, pf_types=[2, 1, 2], **base)["lemma_6_2"]
    assert not t1["holds"] and "auv2" in t1["conditions"]["type_II"]["reason"]
    links = dict(plan.links)
    links[("auv1", "auv2")] = Link("auv1", "auv2", sched[("auv1", "auv2")], 30)
    mixed = analyze_json(NetworkPlan(links), None, 1000, H, tau=5.0, pf_types=[2, 2, 2], **base)["lemma_6_2"]
    assert not mixed["holds"] and not mixed["conditions"]["homogeneous_delay"]["holds"]
    lip = analyze_json(plan, None, 1000, H, tau=5.0, pf_types=[2, 2, 2], lipschitz=1.0, **base)["lemma_6_2"]
    assert not lip["conditions"]["constant_v_L"]["holds"]


def test_section_5_results_apply_only_to_law_5_1_without_delay():
    sched = {("auv1", "auv2"): PeriodicOutage(100, 50), ("auv2", "auv3"): PeriodicOutage(100, 50)}
    res = analyze_simple(undirected_plan(sched), 1000, law="5.1")
    assert res["theorem_5_3"]["applies"]["holds"] and res["theorem_5_3"]["holds"]
    for law, delay in (("6.9", 0), ("5.1", 10)):
        r = analyze_simple(undirected_plan(sched, delay=delay), 1000, law=law, tau=delay * H)
        assert not r["theorem_5_3"]["applies"]["holds"] and not r["theorem_5_3"]["holds"]
        assert not r["theorem_5_2"]["holds"]


# ---------------------------------------------------------------------------
# The result and the report


def test_analyze_is_json_and_report_lists_everything():
    result = _scenario_result("scenarios/paper-fig5.toml")
    res = result.to_json()
    text = json.dumps(res, allow_nan=False)
    assert json.loads(text) == res
    rep = format_report(result)
    for needle in ("alpha = 0.75", "T0 = 7.5 s", "tau_D = 2.5 s", "T = 7.6 s", "lambda_2,m = 1",
                   "v_L* = v_L / (1 + k tau) = 0.333333", "Theorem 5.2", "Theorem 5.3",
                   "Lemma 6.1", "Lemma 6.2", "[FAILS] no_isolated_node", "law 6.9", "ASSUMED"):
        assert needle in rep, needle
    assert rep.count("[holds]") + rep.count("[FAILS]") >= 20


def test_bad_inputs_are_rejected():
    plan = undirected_plan({("auv1", "auv2"): AlwaysUp()})
    with pytest.raises(ValueError, match="law"):
        analyze(plan, None, 10, H, k=1, v_L=1, tau=0, law="7.1", pf_types=[2, 2])
    with pytest.raises(ValueError, match="pf types"):
        analyze(plan, None, 10, H, k=1, v_L=1, tau=0, law="5.1", pf_types=[2, 3])
    with pytest.raises(ValueError, match="not in"):
        graph_sequence(plan, 10, H, nodes=["auv1"])
    with pytest.raises(ValueError, match="n_steps"):
        graph_sequence(plan, 0, H)
    with pytest.raises(ValueError, match="K must"):
        analyze(plan, None, 10, H, k=1, v_L=1, tau=0, law="5.1", pf_types=[2, 2], K=[1.0, -1.0])
