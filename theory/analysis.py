"""analyze(): everything the paper's analysis says about a network plan and a law, typed.

Ghabcheloo, Aguiar, Pascoal, Silvestre, Kaminer, Hespanha (2009), "Coordinated path-following
in the presence of communication losses and time delays", SIAM J. Control Optim. 48(1).
Equation, lemma and theorem numbers are the paper's; docs/theory.md explains every formula.
"""
from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from fmus.laws import LAWS, delayed_speed
from network.schedule import NetworkPlan

from .channel import ChannelAnalysis, channel_notes, implied_plan
from .connectivity import brief_connectivity_losses, dwell_time, switch_steps, uniformly_connected_in_mean
from .constants import PFConstants
from .graphs import EDGE_RULE_REASON, EdgeRule, GraphSequence, graph_sequence
from .results import (ComparableRate, Coordination, DwellTime, Gains, GraphSummary, GuaranteedRate, Horizon,
                      PFInfo, TheoremResult, TheoryResult, fmt)
from .spectra import GraphSpectrum, gain_vector, graph_spectra, spectral_constants
from .theorems import Dwell, TheoryContext, applies_section_5, lemma_6_1, lemma_6_2, theorem_5_2, theorem_5_3

MAX_LISTED_GRAPHS = 16  # analyze() lists the most frequent graphs only (random losses make thousands)


def _pf_types(seq: GraphSequence, pf_types: Mapping[str, int] | Sequence[int]) -> dict[str, int]:
    if isinstance(pf_types, Mapping):
        missing = [v for v in seq.nodes if v not in pf_types]
        if missing:
            raise ValueError(f"pf_types has no entry for {missing}")
        types = {v: int(pf_types[v]) for v in seq.nodes}
    else:
        if len(pf_types) != seq.n:
            raise ValueError(f"pf_types: expected {seq.n} entries, got {len(pf_types)}")
        types = dict(zip(seq.nodes, (int(t) for t in pf_types)))
    if any(t not in (1, 2) for t in types.values()):
        raise ValueError(f"pf types must be 1 or 2, got {types}")
    return types


def _dwell(seq: GraphSequence) -> Dwell:
    """tau_D, and the value Theorem 5.2 uses when p switches at most once."""
    tau_D, switches = dwell_time(seq), switch_steps(seq)
    if tau_D is not None:
        return Dwell(tau_D, tau_D, f"tau_D = {fmt(tau_D)} s", int(switches.size))
    if switches.size == 0:
        return Dwell(None, None, "p never switches: constant graph, no brief instabilities", 0)
    used = min(s[1] for s in seq.segments()) * seq.step
    return Dwell(None, used, f"p switches once: tau_D taken as the shorter run, {fmt(used)} s", int(switches.size))


def build_context(plan: NetworkPlan, seq: GraphSequence, spectra: Sequence[GraphSpectrum], *, k: float,
                  v_L: float, tau: float, law: str, pf_types: Mapping[str, int] | Sequence[int], K: Any,
                  pf: PFConstants | None, lipschitz: float, v_max: float | None,
                  delays: tuple[float, ...] | None = None) -> TheoryContext:
    """The :class:`TheoryContext` of a graph sequence and a law (inputs checked here)."""
    types = _pf_types(seq, pf_types)
    l = float(lipschitz)
    if l < 0:
        raise ValueError(f"lipschitz must be >= 0, got {lipschitz!r}")
    K_diag = gain_vector(K, seq.n, k)
    node_set = set(seq.nodes)
    if delays is None:
        delays = tuple(lk.delay_steps * seq.step for key, lk in plan.links.items() if set(key) <= node_set)
    return TheoryContext(
        seq=seq, bcl=brief_connectivity_losses(~seq.connected, seq.step), ucm=uniformly_connected_in_mean(seq),
        spec=spectral_constants(seq, K_diag, spectra), dwell=_dwell(seq), K_diag=tuple(K_diag.tolist()),
        law=law, k=k, v_L=v_L, tau=tau, lipschitz=l, v_max=abs(v_L) if v_max is None else float(v_max),
        pf=pf or PFConstants(), pf_assumed=pf is None, types=types, delays=delays)


def _section_5_rates(thm52: TheoremResult, thm53: TheoremResult, pf_type: int,
                     only_if_holds: bool) -> list[tuple[str, float, float]]:
    """(source, rate_norm, rate_V) of the section-5 results that give a coordination rate."""
    found = []
    for name, thm, key in (("Theorem 5.3", thm53, "type_II_coordination" if pf_type == 2 else "type_I"),
                           ("Theorem 5.2", thm52, "coordination")):
        if thm is thm52 and not (thm.rate_rigorous is not None and thm.rate_rigorous.holds):
            continue  # the paper's lambda_alpha is not a valid bound here (see theorems._theorem_5_2_rigorous)
        if thm.holds or not only_if_holds:
            r = thm.rates[key]
            if r.rate_norm is not None:
                found.append((name, r.rate_norm, r.rate_V))
    return found


def comparable_rate(ctx: TheoryContext, thm52: TheoremResult, thm53: TheoremResult,
                    lemmas: Sequence[TheoremResult]) -> ComparableRate:
    """The guaranteed rate a run's coordination error can be compared with."""
    counterpart = None
    if not applies_section_5(ctx).holds:
        alt = _section_5_rates(thm52, thm53, ctx.pf_type, only_if_holds=False)
        if alt:
            src, norm, rate_V = max(alt, key=lambda c: c[1])
            counterpart = GuaranteedRate(src, norm, rate_V,
                                         "what section 5 would guarantee on the same graph sequence for "
                                         "law 5.1 with this K and no delay (not a guarantee for this scenario)")
    candidates = _section_5_rates(thm52, thm53, ctx.pf_type, only_if_holds=True)
    if candidates:
        src, norm, rate_V = max(candidates, key=lambda c: c[1])
        return ComparableRate(src, norm, rate_V,
                              "largest guaranteed rate among the results that hold; compare with "
                              "the decay rate of |gamma_i - gamma_j| (rate_norm), not of its square",
                              counterpart)
    held = [x.title for x in lemmas if x.holds]
    return ComparableRate(None, None, None,
                          f"{held[0]} holds: agreement is uniformly exponential but the paper gives no rate"
                          if held else "no theorem with a rate holds for this scenario", counterpart)


def _notes(plan: NetworkPlan, ctx: TheoryContext) -> tuple[str, ...]:
    notes = []
    ucm, spec = ctx.ucm, ctx.spec
    if plan.gate == "send" and ctx.max_delay > 0:
        notes.append("gate = send: receivers see the link state of step k - delay; the graph "
                     "sequence here reads step k (a pure shift for a homogeneous delay)")
    if ucm.holds and ucm.T is not None and ucm.T > ctx.seq.horizon / 2:
        notes.append(f"UCM T = {fmt(ucm.T)} s is more than half the horizon: weak evidence")
    if ctx.pf_assumed:
        notes.append("PF constants not given: the section-5 example's values are assumed "
                     "(only Type I conditions and 'all states' rates use them)")
    if spec.lambda_2m is not None and spec.lambda_bar_m is not None and \
            not math.isclose(spec.lambda_2m, spec.lambda_bar_m, rel_tol=1e-9):
        notes.append(f"lambda_bar_m = {fmt(spec.lambda_bar_m)} != lambda_2,m = {fmt(spec.lambda_2m)} "
                     "(Lemma 3.2's 'lambda_2,m = lambda_bar_m' does not hold in general)")
    return tuple(notes)


def _graph_summaries(seq: GraphSequence, spectra: Sequence[GraphSpectrum]) -> tuple[GraphSummary, ...]:
    """The MAX_LISTED_GRAPHS most frequent graphs, by index."""
    counts = np.bincount(seq.graph_of_step, minlength=len(seq.graphs))
    listed = sorted(range(len(seq.graphs)), key=lambda g: (-counts[g], g))[:MAX_LISTED_GRAPHS]
    return tuple(GraphSummary(g, tuple(seq.edge_names(g)), seq.graph_connected[g], int(counts[g]),
                              float(counts[g] / seq.n_steps), spectra[g][0], spectra[g][1])
                 for g in sorted(listed))


def _result(plan: NetworkPlan, ctx: TheoryContext, spectra: Sequence[GraphSpectrum],
            channel: ChannelAnalysis | None = None) -> TheoryResult:
    seq = ctx.seq
    thm52, thm53, lem61, lem62 = theorem_5_2(ctx), theorem_5_3(ctx), lemma_6_1(ctx), lemma_6_2(ctx)
    graphs = _graph_summaries(seq, spectra)
    return TheoryResult(
        horizon=Horizon(seq.n_steps, seq.step, seq.horizon), nodes=seq.nodes,
        edge_rule=seq.rule, edge_rule_reason=EDGE_RULE_REASON[seq.rule], gate=plan.gate,
        candidate_edges=tuple((seq.nodes[i], seq.nodes[j]) for i, j in seq.edges),
        distinct_graphs=len(seq.graphs), graphs=graphs,
        graphs_listed=f"the {len(graphs)} most frequent of {len(seq.graphs)}" if len(graphs) < len(seq.graphs)
        else "all",
        connected_fraction=seq.connected_fraction, switches=ctx.dwell.switches, bcl=ctx.bcl,
        dwell_time=DwellTime(ctx.dwell.tau_D, ctx.dwell.switches), ucm=ctx.ucm, spectral=ctx.spec,
        gains=Gains(ctx.K_diag, ctx.k_m, ctx.k_M),
        coordination=Coordination(ctx.law, ctx.k, ctx.v_L, ctx.tau, delayed_speed(ctx.v_L, ctx.k, ctx.tau),
                                  tuple(sorted(set(ctx.delays))), ctx.lipschitz, ctx.v_max),
        pf=PFInfo(ctx.types, ctx.pf_type, ctx.pf_assumed, ctx.pf),
        theorem_5_2=thm52, theorem_5_3=thm53, lemma_6_1=lem61, lemma_6_2=lem62,
        comparable_rate=comparable_rate(ctx, thm52, thm53, (lem61, lem62)),
        notes=_notes(plan, ctx) + channel_notes(channel), channel=channel)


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
    channel_ranges: Mapping[tuple[str, str], tuple[float, float]] | None = None,
) -> TheoryResult:
    """Everything the paper's analysis says about a scenario (``.to_json()`` for theory.json).

    plan, nodes (None: ``plan.nodes``), n_steps, step: the network over [0, n_steps h).
    k, v_L, tau, law ("5.1" | "6.1" | "6.9"): the coordination law (tau: the delay the law
    assumes, used by 6.9's v_L*).  pf_types: per vehicle 1 or 2 (a mapping name -> type, or a
    sequence in node order).  K: gains of law 5.1 for Theorems 5.2/5.3 (None: k I; a number,
    a diagonal, or a diagonal matrix).  pf: Assumption 2.2 constants (None: the section-5
    example's, flagged as assumed).  lipschitz: l of v_L (0 for constant v_L).  v_max:
    bound v_M on |v_L| (None: |v_L|).  rule: how directed links make undirected edges.
    channel_ranges: with an acoustic channel (``plan.channel``), the range interval (m) of each
    vehicle pair (names sorted), from the geometry; the theorems then read the link process the
    channel implies (theory/channel.py), its delays the ages of the values when used.
    """
    if law not in LAWS:
        raise ValueError(f"law must be one of {tuple(LAWS)}, got {law!r}")
    chan, delays, links_plan = None, None, plan
    if getattr(plan, "channel", None) is not None:
        chan, links_plan, delays = implied_plan(plan, nodes or plan.nodes, n_steps, step, channel_ranges)
    seq = graph_sequence(links_plan, n_steps, step, nodes=nodes, rule=rule)
    spectra = graph_spectra(seq)
    ctx = build_context(links_plan, seq, spectra, k=k, v_L=v_L, tau=tau, law=law, pf_types=pf_types, K=K, pf=pf,
                        lipschitz=lipschitz, v_max=v_max, delays=delays)
    return _result(plan, ctx, spectra, chan)
