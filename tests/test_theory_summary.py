"""summary.json and `cpf theory` agree: the connected fraction comes from one edge rule."""
from __future__ import annotations

import numpy as np
import pytest

from cosim.summary import summarize
from network.schedule import AlwaysUp, Link, NetworkPlan, PeriodicOutage
from theory import analyze, connected_fraction

H = 0.1


def _summary(plan: NetworkPlan, nodes: list[str], n_steps: int, k: float = 0.1) -> dict:
    """summarize() on a recorded run of n_steps steps (gamma all zero: only the network matters)."""
    t = np.arange(n_steps + 1) * H
    columns = ["time"] + [f"{v}.gamma" for v in nodes]
    rows = np.column_stack([t] + [np.zeros_like(t)] * len(nodes))
    return summarize(columns, rows, nodes, k=k, v_L=0.5, tau=0.0, law="5.1", transient=0.0, plan=plan,
                     step=H, messages={}, wall_time=0.0, steps=n_steps, status="completed")


def _one_way_outage_plan(down: int) -> NetworkPlan:
    """Path auv1 - auv2 - auv3; auv3 -> auv2 is down `down` of every 10 steps, the other
    three directed links are always up."""
    links = {("auv1", "auv2"): Link("auv1", "auv2", AlwaysUp()),
             ("auv2", "auv1"): Link("auv2", "auv1", AlwaysUp()),
             ("auv2", "auv3"): Link("auv2", "auv3", AlwaysUp()),
             ("auv3", "auv2"): Link("auv3", "auv2", PeriodicOutage(10, down))}
    return NetworkPlan(links=links, nodes=("auv1", "auv2", "auv3"))


@pytest.mark.parametrize("down", [3, 7])
def test_summary_connected_fraction_is_the_theorys_with_a_one_way_outage(down):
    """With auv3 -> auv2 down, edge 2-3 is absent under the paper's rule (both directions up):
    the path is connected exactly (10 - down) of every 10 steps.  The summary's connected
    fraction and its predicted mean rate k * fraction must be the theory's, not 1 and k
    (counting a link that only one side can use as an edge)."""
    plan, nodes, n_steps, k = _one_way_outage_plan(down), ["auv1", "auv2", "auv3"], 1000, 0.1
    expected = (10 - down) / 10
    summary = _summary(plan, nodes, n_steps, k)
    theory = analyze(plan, nodes, n_steps, H, k=k, v_L=0.5, tau=0.0, law="5.1", pf_types=[2, 2, 2])
    assert theory.connected_fraction == pytest.approx(expected)
    assert theory.to_json()["connected_fraction"] == pytest.approx(expected)
    assert summary["graph_connected_fraction"] == pytest.approx(theory.connected_fraction)
    assert summary["coordination_decay"]["predicted_mean_rate"] == pytest.approx(k * expected)


def test_summary_connected_fraction_without_outages_and_for_one_vehicle():
    plan = _one_way_outage_plan(0)
    assert _summary(plan, ["auv1", "auv2", "auv3"], 50)["graph_connected_fraction"] == 1.0
    alone = NetworkPlan(links={}, nodes=("auv1",))
    assert _summary(alone, ["auv1"], 50)["graph_connected_fraction"] == 1.0


def test_connected_fraction_follows_the_edge_rule():
    """'either' counts the one-way link 3 -> 2 as an edge: always connected."""
    plan = _one_way_outage_plan(4)
    nodes = ["auv1", "auv2", "auv3"]
    assert connected_fraction(plan, nodes, 100, H) == pytest.approx(0.6)
    assert connected_fraction(plan, nodes, 100, H, rule="either") == 1.0


def test_a_channel_runs_summary_gives_no_rate_from_the_links_schedules():
    """Under an acoustic channel every link's own schedule is always up, but the channel decides
    what is delivered: the summary must not claim a connected fraction of 1 and a predicted rate
    of k (the TDMA paper fleet decays at 0.0078 1/s, not 0.1)."""
    from tests.acoustic_cases import tdma_plan
    plan = tdma_plan()
    summary = _summary(plan, list(plan.nodes), 200)
    assert summary["graph_connected_fraction"] is None
    assert summary["coordination_decay"]["predicted_mean_rate"] is None
    assert _summary(_one_way_outage_plan(3), ["auv1", "auv2", "auv3"], 200)["graph_connected_fraction"] == 0.7
