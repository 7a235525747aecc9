"""Generated fleets: a `[fleet]` section that makes n vehicles and their graph from a few numbers,
so fleet size is one scenario value (`cpf run --set fleet.n=30`, a sweep axis `fleet.n`).

```toml
[fleet]
n = 10                  # vehicles auv1..auv10
paths = "helices"       # the helices of section 7.1.2, one depth offset apart
first_depth = -12.0     # m, z0 of the first helix
depth_spacing = 3.0     # m between consecutive helices (the formation: a vertical line)
graph = "ring"          # line | ring | star | k-nearest | random
k = 2                   # k-nearest: each vehicle's k nearest helices (by offset; ties: the lower index)
p = 0.2                 # random: a seeded random spanning tree plus each other pair with probability p
seed = 1                # random graphs
```
The section expands into `[vehicles.<name>]` tables and `network.topology` before the scenario is
validated; a `[vehicles.<name>]` table the file also gives overrides that vehicle's parameters.
Link settings (delay, outages, loss) stay in `[network]`.
"""
from __future__ import annotations

import random
from typing import Literal

from pydantic import Field, ValidationError

from .errors import ConfigError, did_you_mean, from_validation
from .types import Finite, Integer, Table, Text

Graph = Literal["line", "ring", "star", "k-nearest", "random"]
# Initial offsets from the path, the paper's fleet of section 7 generalised: a pattern of 8 start
# points inside the helix (m), repeated; z starts 4 m below the helix's depth offset.
_START_X = tuple(5.0 + 0.5 * j for j in range(8))
_START_Y = tuple(-8.0 - 2.0 * j for j in range(8))
_START_DZ = 4.0


class FleetError(ConfigError):
    """A [fleet] section that cannot make a fleet (the message names the key)."""


class FleetSpec(Table):
    n: Integer = Field(ge=1, le=1000, description="vehicles auv1..auvN (graphs are built in O(n^2))")
    prefix: Text = Field(default="auv", pattern=r"^[A-Za-z][A-Za-z0-9_-]*$", description="of the vehicle names")
    paths: Literal["helices"] = "helices"
    first_depth: Finite = Field(-12.0, description="m, z0 of the first helix")
    depth_spacing: Finite = Field(3.0, description="m between consecutive helices")
    graph: Graph = "line"
    k: Integer = Field(default=2, ge=1, description="k-nearest: neighbours of each vehicle")
    p: Finite = Field(default=0.2, ge=0.0, le=1.0, description="random: probability of each further pair")
    seed: Integer = Field(0, description="random graphs")


def graph_edges(graph: str, n: int, *, k: int = 2, p: float = 0.2, seed: int = 0) -> list[tuple[int, int]]:
    """Undirected edges (i < j) over vehicles 0..n-1, ordered by their depth offsets."""
    if graph == "line":
        return [(i, i + 1) for i in range(n - 1)]
    if graph == "ring":
        return [(i, i + 1) for i in range(n - 1)] + ([(0, n - 1)] if n > 2 else [])
    if graph == "star":
        return [(0, i) for i in range(1, n)]
    if graph == "k-nearest":   # on a line of equally spaced helices: the k nearest by offset
        return sorted({(min(i, j), max(i, j)) for i in range(n)
                       for j in sorted(range(n), key=lambda j: (abs(j - i), j))[1:k + 1]})
    if graph == "random":
        rng = random.Random(seed)
        edges = {(rng.randrange(i), i) for i in range(1, n)}   # a random tree: connected
        edges |= {(i, j) for i in range(n) for j in range(i + 1, n) if rng.random() < p}
        return sorted(edges)
    raise FleetError("fleet.graph", f"unknown graph family {graph!r}")


def expand_fleet(raw: dict) -> dict:
    """A scenario's raw tables with its [fleet] section turned into vehicles and a topology."""
    if "fleet" not in raw:
        return raw
    for key in ("fleet", "network", "vehicles"):   # what the expansion reads must be tables
        if key in raw and not isinstance(raw[key], dict):
            raise FleetError(key, f"expected a table, got {raw[key]!r}")
    try:
        spec = FleetSpec.model_validate(raw["fleet"])
    except ValidationError as exc:
        err = exc.errors()[0]
        if err["type"] == "cpf_unknown":   # the key itself, as `fleet.grpah: unknown key`
            key = err["ctx"]["keys"][0]
            raise FleetError(f"fleet.{key}", f"unknown key{did_you_mean(key, err['ctx']['allowed'])}") from None
        raise from_validation(exc, "fleet", FleetError) from None
    names = [f"{spec.prefix}{i + 1}" for i in range(spec.n)]
    given = raw.get("vehicles", {})
    unknown = sorted(set(given) - set(names))
    if unknown:
        raise FleetError(f"vehicles.{unknown[0]}", f"not a vehicle of the generated fleet ({names[0]}..{names[-1]})")
    for name, table in given.items():
        if not isinstance(table, dict):
            raise FleetError(f"vehicles.{name}", f"expected a table of FMU parameters, got {table!r}")
    network = dict(raw.get("network", {}))
    if "topology" in network:
        raise FleetError("network.topology", "the [fleet] section makes the graph (fleet.graph); give one or the other")
    vehicles = {}
    for i, name in enumerate(names):
        z0 = float(spec.first_depth + spec.depth_spacing * i)
        j = i % len(_START_X)
        vehicles[name] = {"z0": z0, "init_x": _START_X[j], "init_y": _START_Y[j], "init_z": z0 + _START_DZ,
                          **given.get(name, {})}
    edges = graph_edges(spec.graph, spec.n, k=spec.k, p=float(spec.p), seed=spec.seed)
    network["topology"] = [[names[a], names[b]] for a, b in edges]
    out = {key: value for key, value in raw.items() if key != "fleet"}
    out.update(vehicles=vehicles, network=network)
    return out
