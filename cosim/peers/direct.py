"""A scenario's FMUs with the network replaced by direct connections, for other masters.

Each message slot of a coordination FMU (nbr<j>_gamma, nbr<j>_valid) becomes a connection
from the neighbour's gamma output, with the valid flag held true (links always up) and the
message's age, where the law reads one, held at 0.  The FMUs, their start values and the
other connections are the scenario's as `cpf run` builds them (cosim.scenario.build_system).

Equivalence (docs/other-masters.md): libcosim's and Ecos's fixed-step masters are Jacobi
masters: at every step they read every output, then set every input, then step every FMU.
Our coordination FMU's v_r passes its inputs through, so a Jacobi master hands each vehicle
v_r computed from the gammas of the step before: a direct connection there acts as a delay
of one step h on every gamma the law reads, the vehicle's own included.  `cpf run` gives the
same numbers with `equivalent_overrides`: links always up with no delay, and the master in
Jacobi order (run.coupling = "jacobi"); step 0 is the same in all three (each master
propagates the initial values through the feed-through outputs before the first step).
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

from ..engine.system import Connection, InstanceSpec, System

FMI_TYPES = ("Real", "Integer", "Boolean", "String")


@dataclass(frozen=True)
class DirectInstance:
    name: str
    fmu: Path
    start: Mapping[str, tuple[str, Any]] = field(default_factory=dict)   # variable -> (FMI type, value)
    feedthrough: bool = False   # outputs answer inputs at once (our master's order needs it)


@dataclass(frozen=True)
class DirectSystem:
    """FMU instances and connections only: what SSP and the other masters can express."""
    name: str
    step: float        # s, the communication step
    stop_time: float   # s
    instances: tuple[DirectInstance, ...]
    connections: tuple[Connection, ...]
    record: tuple[tuple[str, str], ...] = ()   # (instance, variable) worth recording


def equivalent_overrides(raw: Mapping[str, Any]) -> tuple[str, ...]:
    """`--set` overrides that make `cpf run` of a scenario (its raw TOML table) the run of its
    direct system in a Jacobi master: the network reduced to its topology with no delay and
    no outage, loss or channel (links always up), and the master in Jacobi order."""
    topology = raw.get("network", {}).get("topology", [])
    return (f"network={{topology={json.dumps(topology)}, delay=0.0}}", 'run.coupling="jacobi"')


def direct_system(name: str, step: float, stop_time: float, system: System) -> DirectSystem:
    """The System of a scenario (build_system) with its publications and subscriptions made
    direct connections; start values typed from each FMU's model description."""
    for spec in system.instances:
        if any(c.scale != 1.0 or c.offset != 0.0 for c in system.connections if c.dst == spec.name):
            raise ValueError(f"instance {spec.name}: a connection with scale or offset has no direct form here")
    source_of = {p.node: (p.instance, p.variable) for p in system.publications}
    start = {spec.name: dict(spec.start) for spec in system.instances}
    connections = list(system.connections)
    for sub in system.subscriptions:
        for slot in sub.slots:
            src_instance, src_var = source_of[slot[0]]
            connections.append(Connection(src_instance, src_var, sub.instance, slot[1]))
            start[sub.instance][slot[2]] = True          # valid: the link is always up
            if len(slot) == 4 and slot[3] is not None:
                start[sub.instance][slot[3]] = 0.0       # age: a direct connection is never late
    instances = tuple(DirectInstance(spec.name, Path(spec.fmu), _typed(Path(spec.fmu), start[spec.name]),
                                     spec.feedthrough) for spec in system.instances)
    return DirectSystem(name, step, stop_time, instances, tuple(connections), tuple(system.record))


def as_system(direct: DirectSystem) -> System:
    """The direct system for our own master, with no network: with coupling = "jacobi" it
    flies as libcosim and Ecos fly it (benchmarks/peers.py times the three)."""
    instances = tuple(InstanceSpec(i.name, i.fmu, {n: v for n, (_, v) in i.start.items()}, feedthrough=i.feedthrough)
                      for i in direct.instances)
    return System(instances, direct.connections, record=direct.record)


def _typed(fmu: Path, values: Mapping[str, Any]) -> dict[str, tuple[str, Any]]:
    types = variable_types(fmu)
    typed = {}
    for variable, value in values.items():
        if variable not in types:
            raise ValueError(f"{fmu.name}: no variable named {variable!r}")
        kind = types[variable]
        typed[variable] = (kind, {"Real": float, "Integer": int, "Boolean": bool, "String": str}[kind](value))
    return typed


_VARIABLES: dict[Path, dict[str, tuple[str, str]]] = {}


def variables(fmu: Path) -> dict[str, tuple[str, str]]:
    """Variable name -> (FMI type name, causality) of an FMU, read once per file."""
    key = Path(fmu).resolve()
    if key not in _VARIABLES:
        from fmpy import read_model_description
        _VARIABLES[key] = {v.name: (v.type, v.causality) for v in read_model_description(str(key)).modelVariables
                           if v.type in FMI_TYPES}
    return _VARIABLES[key]


def variable_types(fmu: Path) -> dict[str, str]:
    """Variable name -> FMI type name (Real, Integer, Boolean, String) of an FMU."""
    return {name: kind for name, (kind, _) in variables(fmu).items()}


def scenario_direct_system(scenario: Path, build_dir: Path, overrides: tuple[str, ...] = ()):
    """(the direct system of a scenario file, the equivalent Scenario `cpf run` flies): the FMUs
    built if missing, the scenario read with `overrides`, then with `equivalent_overrides` too."""
    from ..run import load_run
    _, _, scn, _ = load_run(Path(scenario), build_dir, overrides)
    _, _, scn, system = load_run(Path(scenario), build_dir, (*overrides, *equivalent_overrides(scn.raw)))
    return direct_system(scn.name, scn.step, scn.stop_time, system), scn
