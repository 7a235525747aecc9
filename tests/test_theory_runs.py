"""`cpf theory` from a scenario alone, and runs against the theorems' guaranteed rates."""
from __future__ import annotations

import json

import pytest


def test_cpf_theory_on_the_paper_scenario(cpf, tmp_path):
    run = cpf("theory", "scenarios/paper-fig5.toml", "--json", str(tmp_path / "t.json"))
    assert run.returncode == 0, run.stderr
    assert "alpha = 0.75" in run.stdout and "T0 = 7.5 s" in run.stdout
    assert "UCM: yes" in run.stdout and "v_L* = v_L / (1 + k tau) = 0.333333" in run.stdout
    result = json.loads((tmp_path / "t.json").read_text())
    assert result["lemma_6_2"]["holds"] and not result["lemma_6_1"]["holds"]  # nodes get isolated
    assert result["bcl"]["alpha"] == pytest.approx(0.75) and result["dwell_time"]["tau_D"] == pytest.approx(2.5)


@pytest.mark.parametrize("fraction_down", [0.1, 0.75])
def test_measured_decay_is_never_slower_than_guaranteed(cpf, tmp_path, fraction_down):
    """Section 5's example (law 5.1, K = 2 sqrt(6) I, no delay): Theorem 5.3's hypotheses hold
    for Type II at both loss rates; the measured rate of |gamma_1 - gamma_j| is at least the
    guaranteed norm rate."""
    run = cpf("run", "scenarios/section5-example.toml", "--no-plots", "--set",
              f"network.outage.fraction_down={fraction_down}", out=tmp_path)
    assert run.returncode == 0, run.stderr
    decay = run.summary["coordination_decay"]
    guaranteed = decay["guaranteed"]
    assert guaranteed["source"] == "Theorem 5.3" and guaranteed["rate_norm"] > 0
    assert run.summary["theory"]["theorem_5_3"]["holds"]
    for pair, measured in decay["measured_rate"].items():
        assert measured >= guaranteed["rate_norm"], pair
    theory = json.loads((tmp_path / "theory.json").read_text())
    assert theory["bcl"]["alpha"] == pytest.approx(fraction_down)
