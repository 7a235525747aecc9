"""Coordination-only checks with Type II PF (gamma_dot = v_r exactly, so the vehicle model
does not matter): section 6's predictions, through the full co-simulation."""
from __future__ import annotations

import numpy as np
import pytest


@pytest.mark.parametrize("delay", [5.0, 2.0])
def test_lemma_6_1_speed_with_delay_and_no_losses(cpf, tmp_path, delay):
    """Law (6.1) with K = k D^-1, every link up, delay tau: gamma_dot -> v_L / (1 + k tau)."""
    run = cpf("run", "scenarios/paper-fig5.toml", "--no-plots", "--set", 'network.outage="none"',
              "--set", f"network.delay={delay}", "--set", 'coordination.law="6.1"',
              "--set", "run.stop_time=400", out=tmp_path)
    assert run.returncode == 0, run.stderr
    expected = 0.5 / (1 + 0.1 * delay)
    assert run.summary["v_L_star"] == pytest.approx(expected)
    for value in run.summary["final_gamma_dot"].values():
        assert value == pytest.approx(expected, rel=1e-6)
    assert run.summary["max_final_coordination_error"] < 1e-6
    assert run.summary["messages"]["dropped"] == 0


def _run_isolated(cpf, tmp_path, law):
    run = cpf("run", "scenarios/isolated-node.toml", "--no-plots", "--set", f'coordination.law="{law}"',
              "--set", "run.stop_time=600", out=tmp_path)
    assert run.returncode == 0, run.stderr
    return run, run.results()


def test_law_6_1_drifts_when_a_node_is_isolated(cpf, tmp_path):
    """(6.1): while auv3 has no neighbour it runs at v_L, not v_L*: gamma_13 never settles."""
    run, r = _run_isolated(cpf, tmp_path, "6.1")
    t, g13 = r["time"], r["auv1.gamma"] - r["auv3.gamma"]
    isolated = r["auv3_coord.v_r"][(t % 20.0 < 5.0) & (t > 100)]  # link 2-3 down (after delay)
    assert np.allclose(isolated, 0.5)                              # runs at v_L when alone
    assert np.abs(g13[t > 400]).max() > 0.3                       # persistent error


def test_law_6_9_converges_when_a_node_is_isolated(cpf, tmp_path):
    """(6.9): an isolated node runs at v_L* (Lemma 6.2), so agreement is reached."""
    run, r = _run_isolated(cpf, tmp_path, "6.9")
    t, g13 = r["time"], r["auv1.gamma"] - r["auv3.gamma"]
    isolated = r["auv3_coord.v_r"][(t % 20.0 < 5.0) & (t > 100)]
    assert np.allclose(isolated, 0.5 / 1.5)
    assert np.abs(g13[t > 400]).max() < 1e-3
    assert run.summary["final_gamma_dot"]["auv3"] == pytest.approx(1 / 3, rel=1e-6)
