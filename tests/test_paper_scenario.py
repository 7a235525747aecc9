"""The paper's section 7 scenario through the real CLI: FMUs, Zenoh network, master, files.

Numbers are checked against the analysis (Lemma 6.2 and the exact gamma_13 law of
docs/design.md), not against a stored run.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from network.schedule import PeriodicOutage

K, V_L, TAU, H = 0.1, 0.5, 5.0, 0.1
V_L_STAR = V_L / (1 + K * TAU)  # = 1/3


@pytest.fixture(scope="module")
def paper_run(cpf, tmp_path_factory):
    out = tmp_path_factory.mktemp("paper")
    run = cpf("run", "scenarios/paper-fig5.toml", out=out)
    assert run.returncode == 0, run.stderr
    return run


def test_speeds_converge_to_v_L_star(paper_run):
    gamma_dot = paper_run.summary["final_gamma_dot"]
    assert set(gamma_dot) == {"auv1", "auv2", "auv3"}
    for value in gamma_dot.values():
        assert abs(value - V_L_STAR) / V_L_STAR < 0.005
    assert paper_run.summary["v_L_star"] == pytest.approx(V_L_STAR)


def test_coordination_errors_vanish(paper_run):
    errors = paper_run.summary["final_coordination_errors"]
    assert set(errors) == {"auv1-auv2", "auv1-auv3", "auv2-auv3"}
    assert max(abs(e) for e in errors.values()) < 1e-3
    r = paper_run.results()
    assert abs(r["auv1.gamma"][0] - r["auv3.gamma"][0]) > 5.0  # it started far from coordinated


def test_gamma13_follows_the_exact_law(paper_run):
    """gamma_13' = -k gamma_13 while links are up, frozen while down (docs/design.md).  The law's
    input is held over each step, so the co-simulation obeys the discrete form exactly:
    gamma_13(t_k) = gamma_13(0) (1 - k h)^N_on(k); the continuous exp(-k T_on) differs by
    the sampling effect only."""
    r = paper_run.results()
    g13 = r["auv1.gamma"] - r["auv3.gamma"]
    outage = PeriodicOutage(period_steps=100, down_steps=75, phase_steps=0)
    up = np.array([outage.is_up(k) for k in range(len(g13))])
    n_on = np.concatenate([[0], np.cumsum(up[:-1])])
    discrete = g13[0] * (1 - K * H) ** n_on
    big = np.abs(discrete) > 1e-8
    # atol: rounding of gamma itself (|gamma| ~ 500, one ulp ~ 1e-13, summed over steps)
    assert np.allclose(g13[big], discrete[big], rtol=1e-7, atol=1e-10)
    t300 = int(300 / H)
    continuous = g13[0] * np.exp(-K * n_on[: t300 + 1] * H)
    assert np.allclose(g13[: t300 + 1], continuous, rtol=0.05)


def test_measured_decay_rate_matches_the_prediction(paper_run):
    decay = paper_run.summary["coordination_decay"]
    assert decay["predicted_mean_rate"] == pytest.approx(K * 0.25)
    # Sampled law: the rate per up-second is -ln(1 - k h)/h, 0.5% above k.
    expected = 0.25 * -math.log(1 - K * H) / H
    assert decay["measured_rate"]["auv1-auv3"] == pytest.approx(expected, rel=0.02)


def test_pf_errors_settle_in_a_small_ball(paper_run):
    r = paper_run.results()
    late = r["time"] >= 300.0
    for v in ("auv1", "auv2", "auv3"):
        e = r[f"{v}.e_norm"]
        assert e[0] > 1.5                        # starts off the path
        assert e[late].max() < 0.5               # then stays in a small ball
        assert e[late].max() - e[late].min() < 0.01  # and the ball is steady
        assert paper_run.summary["max_pf_error_after_transient"][v] == pytest.approx(e[late].max())


def test_results_files_and_columns(paper_run):
    out = paper_run.out
    header = (out / "results.csv").read_text().split("\n", 1)[0].split(",")
    assert header[0] == "time"
    for col in ("auv1.gamma", "auv2.gamma_dot", "auv3.e_norm", "auv1.u1", "auv2.u2_z", "auv1_coord.v_r"):
        assert col in header
    r = paper_run.results()
    assert len(r["time"]) == 12001 and r["time"][-1] == 1200.0
    for name in ("trajectories.png", "coordination.png"):
        assert (out / name).stat().st_size > 20_000
    assert paper_run.summary["steps"] == 12000 and paper_run.summary["status"] == "completed"


def test_network_log_matches_the_schedule(paper_run):
    """Every directed link's message of step s is delivered iff the link is up at s + 50."""
    lines = (paper_run.out / "network.csv").read_text().strip().split("\n")
    assert lines[0] == "send_time,src,dst,value,status,delivery_time"
    outage = PeriodicOutage(period_steps=100, down_steps=75, phase_steps=0)
    rows = [line.split(",") for line in lines[1:]]
    assert len(rows) == 4 * 12001
    for send, src, dst, value, status, when in rows[::97]:
        s = round(float(send) / H)
        assert status == ("delivered" if outage.is_up(s + 50) else "dropped")
        if status == "delivered":
            assert round(float(when) / H) == s + 50
    summary = paper_run.summary["messages"]
    assert summary["published"] == 3 * 12001 and summary["link_messages"] == len(rows)
    assert summary["delivered"] == sum(r[4] == "delivered" for r in rows)
    assert summary["dropped"] == sum(r[4] == "dropped" for r in rows)
    # Gate "receive", freshness one step: a neighbour is present exactly while its link is up
    # (from step 50 on; the first 50 steps are down anyway), so the graph the laws had is the
    # schedule's: connected 25% of the steps.
    assert paper_run.summary["delivered_connected_fraction"] == paper_run.summary["graph_connected_fraction"] == 0.25


def test_cosim_equals_the_monolithic_run_of_the_same_physics(paper_run, fmu_paths, build_dir, tmp_path):
    """FMI and Zenoh change nothing: the monolithic reference (same physics functions, same
    step semantics, no FMUs, no network) writes a byte-identical results.csv."""
    from cosim.fmi import load_model
    from cosim.reference import run_reference
    from cosim.scenario import load_scenario
    from tests.conftest import ROOT
    scn = load_scenario(ROOT / "scenarios" / "paper-fig5.toml", load_model(fmu_paths["CpfAuv"], build_dir / "extracted"))
    run_reference(scn, tmp_path / "reference.csv")
    assert (tmp_path / "reference.csv").read_bytes() == (paper_run.out / "results.csv").read_bytes()


def test_cpf_plot_redraws_the_figures(paper_run, cpf):
    for name in ("trajectories.png", "coordination.png"):
        (paper_run.out / name).unlink()
    run = cpf("plot", str(paper_run.out))
    assert run.returncode == 0, run.stderr
    for name in ("trajectories.png", "coordination.png"):
        assert (paper_run.out / name).stat().st_size > 20_000
    missing = cpf("plot", str(paper_run.out / "nowhere"))
    assert missing.returncode == 2 and "no results to plot" in missing.stderr
