"""The typed pieces of the theory package: conditions, rates, the context, the result and
its JSON boundary; and that importing the package costs no numba, fmpy or zenoh."""
from __future__ import annotations

import dataclasses
import json
import math
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

from fmus.laws import LAWS, delayed_speed
from cosim.config import plan_from_config
from network.schedule import AlwaysUp, Link, NetworkPlan, PeriodicOutage
from theory import Condition, Rate, TheoremResult, TheoryResult, analyze, format_report, graph_sequence
from theory.analysis import build_context
from theory.results import ComparableRate, GuaranteedRate, json_value
from theory.spectra import graph_spectra
from theory.theorems import lemma_6_1, lemma_6_2, theorem_5_2, theorem_5_3

ROOT = Path(__file__).resolve().parents[1]
H = 0.1


def _path_plan(down: int, delay: int = 0) -> NetworkPlan:
    """auv1 - auv2 - auv3, both links down `down` of every 100 steps (both directions)."""
    links = {}
    for a, b in (("auv1", "auv2"), ("auv2", "auv3")):
        sched = PeriodicOutage(100, down) if down else AlwaysUp()
        links[(a, b)] = Link(a, b, sched, delay)
        links[(b, a)] = Link(b, a, sched, delay)
    return NetworkPlan(links=links)


def test_importing_theory_imports_no_numba_fmpy_or_zenoh():
    code = ("import sys, theory, theory.report, theory.analysis, fmus.laws; "
            "print(sorted(m for m in ('numba', 'fmpy', 'zenoh', 'pythonfmu') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


def test_laws_and_delayed_speed_have_one_definition():
    """fmus.laws (host, no numba) and the physics the FMUs bundle share the one definition."""
    from fmus.physics import coordination
    assert LAWS == {"5.1": 51, "6.1": 61, "6.9": 69}
    assert coordination.LAWS == LAWS
    assert coordination.delayed_speed.__code__.co_filename == delayed_speed.__code__.co_filename
    assert delayed_speed(0.5, 0.1, 5.0) == pytest.approx(1 / 3)
    assert coordination.reference_speed(69, 0.0, [], [], 0.1, 0.5, 5.0) == pytest.approx(1 / 3)


def test_condition_and_rate_are_frozen_and_serialise_at_the_boundary():
    c = Condition(1, "why", {"lhs": math.inf, "rhs": 2})
    assert c.holds is True and c.values["rhs"] == 2
    assert c.to_json() == {"holds": True, "reason": "why", "lhs": None, "rhs": 2}
    with pytest.raises(dataclasses.FrozenInstanceError):
        c.holds = False  # type: ignore[misc]
    with pytest.raises(TypeError):
        c.values["lhs"] = 1.0  # type: ignore[index]
    r = Rate(0.3, "note")
    assert r.rate_norm == pytest.approx(0.15)
    assert Rate(None, "none").to_json() == {"rate_V": None, "rate_norm": None, "note": "none"}
    cr = ComparableRate("Theorem 5.3", 0.1, 0.2, "why", GuaranteedRate("Theorem 5.2", 0.05, 0.1, "ref"))
    assert list(cr.to_json()) == ["source", "rate_norm", "rate_V", "reason", "without_delay_counterpart"]
    assert cr.to_json()["without_delay_counterpart"]["source"] == "Theorem 5.2"


def test_typed_result_fields_and_json_agree():
    """Law 5.1, no delay, both links down 25 of 100 steps: alpha = 0.25, Theorem 5.3 Type II
    holds with norm rate k lambda_2(P_3) (1 - alpha) = 0.1 * 0.75."""
    res = analyze(_path_plan(25), None, 1000, H, k=0.1, v_L=0.5, tau=0.0, law="5.1", pf_types=[2, 2, 2])
    assert isinstance(res, TheoryResult)
    assert res.bcl.alpha == pytest.approx(0.25) and res.connected_fraction == pytest.approx(0.75)
    assert isinstance(res.theorem_5_3, TheoremResult) and res.theorem_5_3.holds
    assert res.theorem_5_3.rates["type_II_coordination"].rate_norm == pytest.approx(0.075)
    assert res.comparable_rate.source == "Theorem 5.3"
    assert res.comparable_rate.rate_norm == pytest.approx(0.075)
    assert res.comparable_rate.without_delay_counterpart is None
    assert list(res.theorems()) == ["theorem_5_2", "theorem_5_3", "lemma_6_1", "lemma_6_2"]
    js = res.to_json()
    assert json.loads(json.dumps(js, allow_nan=False)) == js
    assert js["bcl"]["alpha"] == res.bcl.alpha
    assert js["theorem_5_3"]["rates"]["type_II_coordination"]["rate_norm"] == pytest.approx(0.075)
    assert "conclusion" not in js["theorem_5_3"] and "conclusion" in js["theorem_5_2"]
    assert "rate_rigorous" in js["theorem_5_2"] and "rate_rigorous" not in js["lemma_6_1"]
    with pytest.raises(dataclasses.FrozenInstanceError):
        res.connected_fraction = 1.0  # type: ignore[misc]


def test_theorems_are_functions_of_one_context():
    """Each theorem reads a TheoryContext: delay 2 s, law 6.9 with tau = 2 s, every link up:
    Lemma 6.2 holds with v_L* = 0.5 / (1 + 0.1 * 2); section 5 does not apply (delay)."""
    plan = _path_plan(0, delay=20)
    seq = graph_sequence(plan, 500, H)
    ctx = build_context(plan, seq, graph_spectra(seq), k=0.1, v_L=0.5, tau=2.0, law="6.9",
                        pf_types=[2, 2, 2], K=None, pf=None, lipschitz=0.0, v_max=None)
    assert ctx.n == 3 and ctx.k_m == ctx.k_M == 0.1 and ctx.max_delay == pytest.approx(2.0)
    assert ctx.pf_type == 2 and ctx.pf_assumed and ctx.dwell.tau_D is None
    lem = lemma_6_2(ctx)
    assert lem.holds and lem.values["v_L_star"] == pytest.approx(0.5 / 1.2)
    assert lem.conclusion == f"agreement, gamma_dot -> v_L* = {0.5 / 1.2:.6g}"
    assert not lemma_6_1(ctx).applies.holds and lemma_6_1(ctx).conditions["no_isolated_node"].holds
    for thm in (theorem_5_2(ctx), theorem_5_3(ctx)):
        assert not thm.applies.holds and not thm.holds and "delay up to 2 s" in thm.applies.reason
    with pytest.raises(dataclasses.FrozenInstanceError):
        ctx.k = 1.0  # type: ignore[misc]


def test_report_reads_the_typed_result():
    """The report takes the typed result; its JSON is already JSON-safe (json_value idempotent)."""
    raw = tomllib.loads((ROOT / "scenarios/paper-fig5.toml").read_text())
    nodes = list(raw["vehicles"])
    plan = plan_from_config(raw["network"], nodes, raw["run"]["step"])
    res = analyze(plan, nodes, 12000, raw["run"]["step"], k=0.1, v_L=0.5, tau=5.0, law="6.9",
                  pf_types={v: 2 for v in nodes})
    assert json_value(res.to_json()) == res.to_json()
    report = format_report(res)
    assert "Lemma 6.2 (law 6.9, delay tau): HOLDS" in report
    assert "alpha = 0.75" in report and "T0 = 7.5 s" in report
