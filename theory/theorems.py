"""Theorems 5.2 and 5.3 and Lemmas 6.1 and 6.2, each a function of one :class:`TheoryContext`.

Rates.  Lemma 4.1 bounds a Lyapunov function V ~ |gamma_tilde|^2:
V(t) <= c V(t0) exp(-lambda (t - t0)), so |gamma_tilde| decays at least at lambda / 2.  Every
rate is a :class:`~theory.results.Rate` with ``rate_V`` (for V) and ``rate_norm`` (for
|gamma_tilde|, or for the coordination errors gamma_i - gamma_j, which a run records).
Theorem 5.3's rates are V rates; Theorem 5.2's lambda_alpha (5.9)-(5.14) is a norm rate (its V
rate is 2 lambda_alpha).
"""
from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import asdict, dataclass

import numpy as np

from fmus.laws import delayed_speed

from .connectivity import BCL, UCM
from .constants import PFConstants, UCMConstants, bcl_constants, ucm_constants
from .graphs import GraphSequence
from .results import Condition, Rate, TheoremResult, condition, fmt
from .spectra import Spectral


@dataclass(frozen=True)
class Dwell:
    """tau_D as measured, and as Theorem 5.2 uses it (a single switch: the shorter run)."""

    tau_D: float | None
    used: float | None
    note: str
    switches: int


@dataclass(frozen=True, eq=False)
class TheoryContext:
    """Everything the theorems read: the graph sequence and its connectivity notions, the
    law and its gains, the PF loops and the link delays (seconds, one entry per link)."""

    seq: GraphSequence
    bcl: BCL
    ucm: UCM
    spec: Spectral
    dwell: Dwell
    K_diag: tuple[float, ...]
    law: str
    k: float
    v_L: float
    tau: float
    lipschitz: float
    v_max: float
    pf: PFConstants
    pf_assumed: bool
    types: Mapping[str, int]
    delays: tuple[float, ...]

    @property
    def n(self) -> int:
        return self.seq.n

    @property
    def k_m(self) -> float:
        return min(self.K_diag)

    @property
    def k_M(self) -> float:
        return max(self.K_diag)

    @property
    def all_type_II(self) -> bool:
        return all(t == 2 for t in self.types.values())

    @property
    def pf_type(self) -> int:
        """The PF type analysed: mixed fleets as Type I (its bounds cover Type II loops, eta_i = 0)."""
        return 2 if self.all_type_II else 1

    @property
    def max_delay(self) -> float:
        return max(self.delays, default=0.0)


def applies_section_5(ctx: TheoryContext) -> Condition:
    why = []
    if ctx.law != "5.1":
        why.append(f"law is {ctx.law}, the theorem is about law 5.1 (constant K)")
    if ctx.max_delay > 0:
        why.append(f"links have delay up to {fmt(ctx.max_delay)} s; section 5 assumes none")
    return condition(not why, "; ".join(why) if why else "law 5.1 without delay")


def applies_section_6(ctx: TheoryContext, law: str) -> Condition:
    ok = ctx.law == law
    return condition(ok, f"law {ctx.law}" if ok else f"law is {ctx.law}, the lemma is about law {law}")


def _ucm_condition(ucm: UCM, *, with_T: bool) -> Condition:
    if ucm.holds:
        return condition(True, f"UCM with T = {fmt(ucm.T)} s", **({"T": ucm.T} if with_T else {}))
    return condition(False, "the graph sequence is not UCM within the horizon")


# ---------------------------------------------------------------------------
# Theorem 5.2 (UCM)

_TITLE_5_2 = "Theorem 5.2 (CPF with a UCM network, no delay)"


def _theorem_5_2_conditions(ctx: TheoryContext, uc: UCMConstants) -> dict[str, Condition]:
    l, k_m, k_M = ctx.lipschitz, ctx.k_m, ctx.k_M
    iss_gain = uc.lambda_alpha_bar > 0
    lhs = uc.c1 * uc.rho_bar_1
    assumed = " (assumed PF constants)" if ctx.pf_assumed else ""
    return {
        "ucm": _ucm_condition(ctx.ucm, with_T=True),
        "dwell_time": condition(True, ctx.dwell.note, tau_D=ctx.dwell.used),
        "5.15": condition(
            l * math.sqrt(k_M / k_m) < uc.l_max_5_15,
            f"l sqrt(k_M/k_m) = {fmt(l * math.sqrt(k_M / k_m))} must be < 1/((T + tau_D) sqrt(2n) e) = "
            f"{fmt(uc.l_max_5_15)} (then gains with lambda_alpha_bar > 0 exist)",
            lhs=l * math.sqrt(k_M / k_m), rhs=uc.l_max_5_15),
        "lambda_alpha_bar_positive": condition(
            iss_gain, f"lambda_alpha_bar = lambda_alpha - c1 l sqrt(2n) = {fmt(uc.lambda_alpha_bar)} "
            f"with the given gains ({'ISS' if iss_gain else 'only ISpS'})", value=uc.lambda_alpha_bar),
        "type_I_5.16_ISpS": condition(
            lhs < uc.lambda_alpha, f"c1 rho_bar_1 = {fmt(lhs)} must be < lambda_alpha = "
            f"{fmt(uc.lambda_alpha)}{assumed}", lhs=lhs, rhs=uc.lambda_alpha),
        "type_I_5.16_ISS": condition(
            iss_gain and lhs < uc.lambda_alpha_bar, f"needs lambda_alpha_bar > 0 and c1 rho_bar_1 = "
            f"{fmt(lhs)} < lambda_alpha_bar = {fmt(uc.lambda_alpha_bar)}{assumed}",
            lhs=lhs, rhs=uc.lambda_alpha_bar),
        "type_II": condition(True, "Type II: ISpS always (5.16); ISS when lambda_alpha_bar > 0"),
    }


def _theorem_5_2_conclusion(ctx: TheoryContext, conds: Mapping[str, Condition], iss_gain: bool) -> str | None:
    """ISS or ISpS for the scenario's PF type, None when (5.16) fails for Type I."""
    if ctx.pf_type == 2:
        return "ISS" if iss_gain else "ISpS"
    if conds["type_I_5.16_ISS"].holds:
        return "ISS"
    return "ISpS" if conds["type_I_5.16_ISpS"].holds else None


def _theorem_5_2_rigorous(ctx: TheoryContext) -> Condition:
    # (5.8) bounds -gamma~^T L_p gamma~ by -lambda_bar_m |gamma~|^2 whenever L_p gamma~ != 0.
    # That needs gamma~ orthogonal to ker L_p: true for a connected graph with K = k I
    # (lambda_bar_m <= lambda_m then), false for a disconnected graph with edges, where
    # gamma~ can lie almost in ker L_p (docs/theory.md gives a 3-node counterexample).
    seq, spec = ctx.seq, ctx.spec
    nonempty_connected = all(c or not g for g, c in zip(seq.graphs, seq.graph_connected))
    rigorous = nonempty_connected and spec.lambda_m is not None and spec.lambda_bar_m <= spec.lambda_m + 1e-12
    return condition(
        rigorous,
        "every graph with edges that occurs is connected and lambda_bar_m <= lambda_m: (5.8) holds"
        if rigorous else
        "a disconnected graph with edges occurs (or lambda_bar_m > lambda_m): the bound (5.8) "
        "behind lambda_alpha is not valid, the paper's rate may overestimate the true rate")


def theorem_5_2(ctx: TheoryContext) -> TheoremResult:
    """Theorem 5.2: CPF with a UCM network and a dwell time, law 5.1 without delay."""
    applies, spec, ucm = applies_section_5(ctx), ctx.spec, ctx.ucm
    if spec.lambda_bar_m is None or not ucm.holds:
        conds = {"ucm": _ucm_condition(ucm, with_T=True),
                 "lambda_bar_m": condition(spec.lambda_bar_m is not None,
                                           "no edge is ever up: lambda_bar_m undefined"
                                           if spec.lambda_bar_m is None else f"lambda_bar_m = {fmt(spec.lambda_bar_m)}")}
        none = {"coordination": Rate(None, "no guarantee"), "all_states": Rate(None, "no guarantee")}
        return TheoremResult(_TITLE_5_2, applies, conds, {}, False, none, conclusion=None)
    uc = ucm_constants(n=ctx.n, k_m=ctx.k_m, k_M=ctx.k_M, lambda_bar_m=spec.lambda_bar_m, T=ucm.T,
                       tau_D=ctx.dwell.used, lipschitz=ctx.lipschitz, pf=ctx.pf, v_max=ctx.v_max)
    iss_gain = uc.lambda_alpha_bar > 0
    conds = _theorem_5_2_conditions(ctx, uc)
    conclusion = _theorem_5_2_conclusion(ctx, conds, iss_gain)
    ok = conclusion is not None
    lam0 = uc.lambda_alpha_bar if conclusion == "ISS" else uc.lambda_alpha
    values = asdict(uc) | {"lambda_bar_m": spec.lambda_bar_m, "k_m": ctx.k_m, "k_M": ctx.k_M,
                           "lambda_bar_0": lam0 if ok else None}
    ball = "" if conclusion == "ISS" else " to a ball of radius ~ ispS_constant"
    rates = {
        "coordination": Rate(2 * lam0 if ok else None,
                             f"|gamma_tilde| <= c1 e^(-lambda_bar_0 t) |gamma_tilde(0)|{ball} "
                             "(5.10)/(5.14): a norm rate; V rate is twice it"),
        "all_states": Rate(2 * min(lam0, uc.lambda_bar_1) if ok else None,
                           "min(lambda_bar_0, lambda_bar_1): PF errors included (needs PF constants)"),
    }
    return TheoremResult(_TITLE_5_2, applies, conds, values, applies.holds and ok, rates,
                         conclusion=conclusion, rate_rigorous=_theorem_5_2_rigorous(ctx))


# ---------------------------------------------------------------------------
# Theorem 5.3 (brief connectivity losses)

_TITLE_5_3 = "Theorem 5.3 (CPF with brief connectivity losses, no delay)"


def theorem_5_3(ctx: TheoryContext) -> TheoremResult:
    """Theorem 5.3: CPF with brief connectivity losses, law 5.1 without delay."""
    applies, bcl, spec, a = applies_section_5(ctx), ctx.bcl, ctx.spec, ctx.bcl.alpha
    conds = {"bcl": condition(a < 1 and spec.lambda_m is not None,
                              f"alpha = {fmt(a)}, T0 = {fmt(bcl.T0)} s" if a < 1 else
                              "alpha = 1: the graph is never connected (Definition 3.1 gives nothing)",
                              alpha=a, T0=bcl.T0)}
    if spec.lambda_m is None:
        none = {name: Rate(None, "no connected graph")
                for name in ("type_I", "type_II_coordination", "type_II_all_states")}
        return TheoremResult(_TITLE_5_3, applies, conds, {}, False, none, states_conclusion=False)
    bc = bcl_constants(n=ctx.n, k_m=ctx.k_m, k_M=ctx.k_M, lambda_m=spec.lambda_m, lipschitz=ctx.lipschitz,
                       pf=ctx.pf)
    assumed = " (assumed PF constants)" if ctx.pf_assumed else ""
    conds["5.17"] = condition(bc.lhs_5_17 > bc.rhs_5_17,
                              f"k_m^2/k_M = {fmt(bc.lhs_5_17)} must be > l sqrt(2n)/lambda_m = {fmt(bc.rhs_5_17)}",
                              lhs=bc.lhs_5_17, rhs=bc.rhs_5_17)
    conds["type_I_small_gain"] = condition(bc.small_gain_lhs < bc.k_g,
                                           f"rho_1/(alpha_1 lambda_1) = {fmt(bc.small_gain_lhs)} must be < k_g = "
                                           f"{fmt(bc.k_g)}{assumed}", lhs=bc.small_gain_lhs, rhs=bc.k_g)
    conds["type_I_alpha"] = condition(bc.alpha_max_I is not None and a < bc.alpha_max_I,
                                      f"alpha = {fmt(a)} must be < lambda_0/(2 k_m lambda_m) = "
                                      f"{fmt(bc.alpha_max_I)}{assumed}", alpha=a, bound=bc.alpha_max_I)
    conds["type_II_alpha"] = condition(a < bc.alpha_max_II,
                                       f"alpha = {fmt(a)} must be < 1 - k_M l sqrt(2n)/(lambda_m k_m^2) = "
                                       f"{fmt(bc.alpha_max_II)} (condition (b))", alpha=a, bound=bc.alpha_max_II)
    base = conds["bcl"].holds and conds["5.17"].holds
    ok_I = base and conds["type_I_small_gain"].holds and conds["type_I_alpha"].holds
    ok_II = base and conds["type_II_alpha"].holds
    c = math.exp(bc.lambda_3 * (1 - a) * (bcl.T0 or 0.0))
    rate_I = bc.lambda_0 - a * bc.lambda_3 if ok_I else None
    rate_II = bc.lambda_2_II - a * bc.lambda_3 if ok_II else None
    rates = {
        "type_I": Rate(rate_I, "lambda_0 - 2 alpha k_m lambda_m: rate of V = V1 + a V2 (Lemma 4.1)"),
        "type_II_coordination": Rate(rate_II, "lambda_2_II - 2 alpha k_m lambda_m: rate of "
                                     "V2 = gamma_tilde^T K^-1 gamma_tilde / 2, with the proof's lambda_2"),
        "type_II_all_states": Rate(None if rate_II is None else min(ctx.pf.lambda_1, rate_II),
                                   "min(lambda_1, ...): PF errors included"),
    }
    holds = applies.holds and (ok_II if ctx.pf_type == 2 else ok_I)
    return TheoremResult(_TITLE_5_3, applies, conds, asdict(bc) | {"alpha": a, "T0": bcl.T0, "c": c},
                         holds, rates, states_conclusion=False)


# ---------------------------------------------------------------------------
# Section 6: Lemmas 6.1 and 6.2 (delays)


def _lemma_6_conditions(ctx: TheoryContext) -> tuple[dict[str, Condition], float | None]:
    """The hypotheses both lemmas share, and the network delay (None: links differ)."""
    l, types = ctx.lipschitz, ctx.types
    uniq = sorted(set(ctx.delays))
    homog = len(uniq) <= 1
    tau_net = uniq[0] if uniq else 0.0
    conds = {
        "ucm": _ucm_condition(ctx.ucm, with_T=False),
        "type_II": condition(ctx.all_type_II, "every PF loop is Type II (section 6 assumes eta = 0)"
                             if ctx.all_type_II else "Type I PF on: " +
                             ", ".join(v for v, t in types.items() if t != 2)),
        "constant_v_L": condition(l == 0, "v_L constant (Lipschitz l = 0)" if l == 0
                                  else f"l = {fmt(l)}: section 6 assumes v_L constant"),
        "homogeneous_delay": condition(homog, f"every link has delay {fmt(tau_net)} s" if homog
                                       else f"link delays differ: {', '.join(fmt(d) for d in uniq)} s",
                                       delays=uniq),
    }
    return conds, tau_net if homog else None


def _isolated_steps(seq: GraphSequence) -> np.ndarray:
    """(steps, nodes): True where a node has no neighbour in G_p(k)."""
    member = np.zeros((len(seq.graphs), len(seq.edges)), dtype=np.int64)
    for g, edges_g in enumerate(seq.graphs):
        member[g, list(edges_g)] = 1
    incidence = np.zeros((len(seq.edges), seq.n), dtype=np.int64)
    for e, (i, j) in enumerate(seq.edges):
        incidence[e, i] = incidence[e, j] = 1
    return ((member @ incidence) == 0)[seq.graph_of_step]


def _no_isolated_node(ctx: TheoryContext) -> Condition:
    seq = ctx.seq
    lonely = _isolated_steps(seq)
    bad_steps = np.flatnonzero(lonely.any(axis=1))
    if not bad_steps.size:
        return condition(True, "|N_i(t)| != 0 for every node and step")
    k0 = int(bad_steps[0])
    who = [seq.nodes[i] for i in np.flatnonzero(lonely[k0])]
    return condition(
        False, f"|N_i| = 0 for {', '.join(who)} at t = {fmt(k0 * seq.step)} s "
        f"({fmt(100 * bad_steps.size / seq.n_steps)}% of steps have an isolated node); "
        "use law 6.9 (Lemma 6.2)", first_time=k0 * seq.step, fraction=bad_steps.size / seq.n_steps)


def _lemma_6_result(ctx: TheoryContext, law: str, title: str, conds: dict[str, Condition],
                    values: dict[str, object]) -> TheoremResult:
    applies = applies_section_6(ctx, law)
    ok = all(c.holds for c in conds.values())
    return TheoremResult(title, applies, conds, values, applies.holds and ok,
                         {"coordination": Rate(None, "uniform exponential agreement; the paper gives no rate")},
                         conclusion=f"agreement, gamma_dot -> v_L* = {fmt(values['v_L_star'])}" if ok else None)


def lemma_6_1(ctx: TheoryContext) -> TheoremResult:
    """Lemma 6.1: law 6.1 (K = k D_p^-1) under a homogeneous delay; no node may be isolated."""
    conds, tau_net = _lemma_6_conditions(ctx)
    conds["no_isolated_node"] = _no_isolated_node(ctx)
    values = {"tau_network": tau_net,
              "v_L_star": None if tau_net is None else delayed_speed(ctx.v_L, ctx.k, tau_net),
              "v_L_star_note": "v_L/(1 + k tau) with tau the network delay"}
    return _lemma_6_result(ctx, "6.1", "Lemma 6.1 (law 6.1, K = k D_p^-1, delay tau)", conds, values)


def lemma_6_2(ctx: TheoryContext) -> TheoremResult:
    """Lemma 6.2: law 6.9 under a homogeneous delay that equals the law's tau."""
    conds, tau_net = _lemma_6_conditions(ctx)
    match = tau_net is not None and math.isclose(ctx.tau, tau_net, rel_tol=1e-9, abs_tol=1e-12)
    conds["tau_matches_network"] = condition(
        match, f"the law's tau = {fmt(ctx.tau)} s {'equals' if match else 'differs from'} the network "
        f"delay {fmt(tau_net) if tau_net is not None else 'n/a'} s (an isolated node runs at v_L/(1 + k tau))",
        tau=ctx.tau, tau_network=tau_net)
    values = {"tau_network": tau_net, "v_L_star": delayed_speed(ctx.v_L, ctx.k, ctx.tau),
              "v_L_star_note": "v_L/(1 + k tau) with tau the law's delay"}
    return _lemma_6_result(ctx, "6.9", "Lemma 6.2 (law 6.9, delay tau)", conds, values)
