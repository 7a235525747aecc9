"""Generated fleets: graph families and the [fleet] section's expansion."""
from __future__ import annotations

import pytest

from cosim.config.fleet import FleetError, expand_fleet, graph_edges


def _connected(n: int, edges) -> bool:
    seen, todo = {0}, [0]
    while todo:
        a = todo.pop()
        for i, j in edges:
            for b in ((j,) if i == a else (i,) if j == a else ()):
                if b not in seen:
                    seen.add(b)
                    todo.append(b)
    return len(seen) == n


@pytest.mark.parametrize("graph, n, count", [("line", 5, 4), ("ring", 5, 5), ("ring", 2, 1), ("star", 6, 5),
                                             ("k-nearest", 6, 7)])
def test_graph_families_have_their_edge_counts_and_are_connected(graph, n, count):
    edges = graph_edges(graph, n, k=2)
    assert len(edges) == count and len(set(edges)) == count
    assert all(i < j for i, j in edges) and _connected(n, edges)


def test_k_nearest_links_each_vehicle_to_its_k_nearest_offsets():
    assert graph_edges("k-nearest", 5, k=1) == [(0, 1), (1, 2), (2, 3), (3, 4)]
    assert (0, 2) in graph_edges("k-nearest", 5, k=2) and (0, 3) not in graph_edges("k-nearest", 5, k=2)


def test_random_graphs_are_connected_seeded_and_differ_between_seeds():
    graphs = [graph_edges("random", 30, p=0.05, seed=s) for s in range(5)]
    assert all(_connected(30, g) for g in graphs)
    assert graph_edges("random", 30, p=0.05, seed=3) == graphs[3]
    assert len({tuple(g) for g in graphs}) == 5
    assert graph_edges("random", 8, p=1.0, seed=1) == [(i, j) for i in range(8) for j in range(i + 1, 8)]


def test_fleet_section_expands_into_vehicles_and_topology():
    raw = {"run": {"stop_time": 10.0}, "network": {"delay": 2.0},
           "fleet": {"n": 4, "graph": "ring", "first_depth": -10.0, "depth_spacing": 5.0},
           "vehicles": {"auv2": {"init_x": 1.0}}}
    out = expand_fleet(raw)
    assert "fleet" not in out and list(out["vehicles"]) == ["auv1", "auv2", "auv3", "auv4"]
    assert [v["z0"] for v in out["vehicles"].values()] == [-10.0, -5.0, 0.0, 5.0]
    assert out["vehicles"]["auv2"]["init_x"] == 1.0 and out["vehicles"]["auv1"]["init_z"] == -6.0
    assert out["network"] == {"delay": 2.0, "topology": [["auv1", "auv2"], ["auv2", "auv3"], ["auv3", "auv4"],
                                                        ["auv1", "auv4"]]}
    assert raw["network"] == {"delay": 2.0}   # the input is not changed


@pytest.mark.parametrize("raw, key", [
    ({"fleet": {"n": 0}}, "fleet.n"),
    ({"fleet": {"n": 3, "grpah": "ring"}}, "fleet.grpah: unknown key"),
    ({"fleet": {"n": 3, "graph": "mesh"}}, "fleet.graph"),
    ({"fleet": {"n": 3, "p": 1.5}}, "fleet.p"),
    ({"fleet": {"n": 3}, "vehicles": {"auv9": {}}}, "vehicles.auv9"),
    ({"fleet": {"n": 3}, "network": {"topology": []}}, "network.topology"),
    ({"fleet": {"n": True}}, "fleet.n"),
])
def test_bad_fleet_sections_name_the_key(raw, key):
    with pytest.raises(FleetError, match=key.replace(".", r"\.")):
        expand_fleet(raw)


FLEET_SCENARIO = """
[run]
stop_time = 20.0
step = 0.1
[coordination]
k = 0.1
v_L = 0.5
[network]
delay = 2.0
[fleet]
n = 5
graph = "star"
"""


def test_a_scenario_with_a_fleet_section_loads_and_takes_fleet_overrides(tmp_path):
    from cosim.config.scenario import read_scenario
    path = tmp_path / "fleet.toml"
    path.write_text(FLEET_SCENARIO)
    spec, raw = read_scenario(path, ["fleet.n=7"])
    assert list(raw["vehicles"]) == [f"auv{i}" for i in range(1, 8)]
    assert raw["network"]["topology"] == [["auv1", f"auv{i}"] for i in range(2, 8)]


def test_a_bad_fleet_section_names_the_file_and_key(tmp_path):
    from cosim.config.errors import ScenarioError
    from cosim.config.scenario import read_scenario
    path = tmp_path / "fleet.toml"
    path.write_text(FLEET_SCENARIO)
    with pytest.raises(ScenarioError, match=r"fleet\.toml: fleet\.graph"):
        read_scenario(path, ['fleet.graph="mesh"'])
