"""Scenario files (TOML): load, validate, and translate vehicles into a System.

Layout (see scenarios/paper-fig5.toml and docs/scenario.md):
  [run]              name, stop_time (s), step (s), transient (s), record
  [coordination]     law ("5.1" | "6.1" | "6.9"), k (1/s), v_L (1/s), tau (s, default network.delay)
  [network]          topology, delay, gate, outage, links (network/schedule.py)
  [vehicle_defaults] AUV FMU parameters shared by every vehicle
  [vehicles.<name>]  AUV FMU parameters of one vehicle (override the defaults)
Every unknown key, wrong type or bad value is an error naming the file and the key.
"""
from __future__ import annotations

import difflib
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping, Sequence

from fmus.physics.coordination import LAWS
from network.schedule import NetworkConfigError, NetworkPlan, plan_from_config

from .fmu import ModelInfo
from .system import Connection, InstanceSpec, Publication, Subscription, System

SECTIONS = ("run", "coordination", "network", "vehicle_defaults", "vehicles")
RUN_KEYS = ("name", "stop_time", "step", "transient", "record")
COORDINATION_KEYS = ("law", "k", "v_L", "tau")
DEFAULT_RECORD = ("gamma", "gamma_dot", "x", "y", "z", "roll", "pitch", "yaw", "u", "v", "w",
                  "p", "q", "r", "e_x", "e_y", "e_z", "e_norm", "u1", "u2_x", "u2_y", "u2_z")
MAX_NEIGHBOURS = 16  # slots of the coordination FMU


class ScenarioError(ValueError):
    pass


@dataclass(frozen=True)
class Scenario:
    source: Path
    name: str
    stop_time: float
    step: float
    transient: float
    record: tuple[str, ...]
    law: str
    k: float
    v_L: float
    tau: float
    network: Mapping[str, Any]
    plan: NetworkPlan
    vehicles: Mapping[str, Mapping[str, Any]]   # name -> AUV FMU start values (defaults merged)
    raw: Mapping[str, Any]


def _err(source: Path, key: str, what: str) -> ScenarioError:
    return ScenarioError(f"{source}: {key}: {what}")


def _check_keys(source: Path, table: Mapping, allowed: Sequence[str], where: str) -> None:
    for key in table:
        if key not in allowed:
            near = difflib.get_close_matches(key, allowed, n=3)
            hint = f"; did you mean {', '.join(near)}?" if near else ""
            raise _err(source, f"{where}.{key}" if where else key,
                       f"unknown key{hint} (allowed: {', '.join(allowed)})")


def _number(source: Path, table: Mapping, key: str, where: str, default: float | None = None,
            positive: bool = False) -> float:
    if key not in table:
        if default is None:
            raise _err(source, f"{where}.{key}", "missing (expected a number)")
        return default
    value = table[key]
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise _err(source, f"{where}.{key}", f"expected a number, got {type(value).__name__} {value!r}")
    if positive and not value > 0:
        raise _err(source, f"{where}.{key}", f"expected a positive number, got {value}")
    return float(value)


def apply_overrides(raw: dict, overrides: Sequence[str], source: Path) -> dict:
    """--set a.b.c=value: the value is read as TOML (3, 0.5, true, "text", [1, 2])."""
    for item in overrides:
        if "=" not in item:
            raise ScenarioError(f"--set {item!r}: expected key=value, e.g. network.delay=2.0")
        path, text = item.split("=", 1)
        try:
            value = tomllib.loads(f"v = {text}")["v"]
        except tomllib.TOMLDecodeError:
            value = text  # bare words are strings
        node = raw
        parts = path.strip().split(".")
        for part in parts[:-1]:
            node = node.setdefault(part, {})
            if not isinstance(node, dict):
                raise ScenarioError(f"--set {item!r}: {part} is not a table in {source}")
        node[parts[-1]] = value
    return raw


def load_scenario(path: Path, auv_model: ModelInfo, overrides: Sequence[str] = ()) -> Scenario:
    source = Path(path)
    if not source.is_file():
        raise ScenarioError(f"{source}: no such scenario file")
    try:
        raw = tomllib.loads(source.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{source}: not valid TOML: {exc}") from None
    raw = apply_overrides(raw, overrides, source)
    _check_keys(source, raw, SECTIONS, "")
    for section in SECTIONS:
        if section in raw and not isinstance(raw[section], dict):
            raise _err(source, section, "expected a table")

    run = raw.get("run", {})
    _check_keys(source, run, RUN_KEYS, "run")
    step = _number(source, run, "step", "run", positive=True)
    stop_time = _number(source, run, "stop_time", "run", positive=True)
    if abs(round(stop_time / step) * step - stop_time) > 1e-9 * stop_time:
        raise _err(source, "run.stop_time", f"{stop_time} s is not a whole number of steps of {step} s")
    transient = _number(source, run, "transient", "run", default=0.0)
    name = run.get("name", source.stem)
    if not isinstance(name, str) or not name:
        raise _err(source, "run.name", f"expected a non-empty string, got {name!r}")
    record = run.get("record", list(DEFAULT_RECORD))
    outputs = auv_model.names("output")
    if not isinstance(record, list) or not all(isinstance(r, str) for r in record):
        raise _err(source, "run.record", "expected a list of AUV output names")
    for r in record:
        if r not in outputs:
            near = difflib.get_close_matches(r, outputs, n=3)
            raise _err(source, "run.record", f"{r!r} is not an output of {auv_model.path.name}"
                       + (f"; did you mean {', '.join(near)}?" if near else ""))

    coord = raw.get("coordination", {})
    _check_keys(source, coord, COORDINATION_KEYS, "coordination")
    law = coord.get("law", "6.9")
    if law not in LAWS:
        raise _err(source, "coordination.law", f"expected one of {', '.join(LAWS)}, got {law!r}")
    k = _number(source, coord, "k", "coordination", positive=True)
    v_L = _number(source, coord, "v_L", "coordination")

    vehicles_raw = raw.get("vehicles", {})
    if not vehicles_raw:
        raise _err(source, "vehicles", "missing: a scenario needs at least one [vehicles.<name>] table")
    names = list(vehicles_raw)
    for vname in names:
        if not vname.replace("_", "").replace("-", "").isalnum() or "." in vname:
            raise _err(source, f"vehicles.{vname}", "vehicle names may use letters, digits, _ and - only")

    network = raw.get("network", {"topology": []})
    try:
        plan = plan_from_config(network, names, step)
    except NetworkConfigError as exc:
        raise ScenarioError(f"{source}: {exc}") from None
    for vname in names:
        if len(plan.in_sources(vname)) > MAX_NEIGHBOURS:
            raise _err(source, "network.topology", f"{vname} has more than {MAX_NEIGHBOURS} neighbours")
    tau = _number(source, coord, "tau", "coordination",
                  default=float(network.get("delay", 0.0)) if isinstance(network.get("delay", 0.0), (int, float)) else 0.0)

    params = {n: v for n, v in auv_model.variables.items() if v.causality == "parameter"}
    defaults = raw.get("vehicle_defaults", {})
    vehicles: dict[str, dict[str, Any]] = {}
    for where, table in [("vehicle_defaults", defaults)] + [(f"vehicles.{n}", vehicles_raw[n]) for n in names]:
        if not isinstance(table, dict):
            raise _err(source, where, "expected a table of AUV FMU parameters")
        for key, value in table.items():
            if key not in params:
                near = difflib.get_close_matches(key, params, n=3)
                raise _err(source, f"{where}.{key}", f"not a parameter of {auv_model.path.name}"
                           + (f"; did you mean {', '.join(near)}?" if near else ""))
            expected = params[key].type
            ok = {"Real": isinstance(value, (int, float)) and not isinstance(value, bool),
                  "Integer": isinstance(value, int) and not isinstance(value, bool),
                  "Boolean": isinstance(value, bool)}.get(expected, True)
            if not ok:
                raise _err(source, f"{where}.{key}", f"expected {expected}, got {type(value).__name__} {value!r}")
    for n in names:
        merged = {"v_L": v_L, **defaults, **vehicles_raw[n]}
        vehicles[n] = merged
    return Scenario(source, name, stop_time, step, transient, tuple(record), law, k, v_L, tau,
                    network, plan, vehicles, raw)


def coordination_instance(vehicle: str) -> str:
    return f"{vehicle}_coord"


def build_system(scn: Scenario, auv_fmu: Path, coordination_fmu: Path) -> System:
    """Each vehicle: an AUV FMU (with its PF controller) and a coordination FMU;
    gamma goes to the own law directly and to the neighbours over the network."""
    instances, connections, pubs, subs, record = [], [], [], [], []
    for name, start in scn.vehicles.items():
        coord = coordination_instance(name)
        instances.append(InstanceSpec(name, auv_fmu, {"v_r": scn.v_L, **start}))
        instances.append(InstanceSpec(coord, coordination_fmu,
                                      {"law": LAWS[scn.law], "k": scn.k, "v_L": scn.v_L, "tau": scn.tau},
                                      feedthrough=True))
        connections.append(Connection(name, "gamma", coord, "gamma"))
        connections.append(Connection(coord, "v_r", name, "v_r"))
        pubs.append(Publication(name, name, "gamma"))
        sources = scn.plan.in_sources(name)
        subs.append(Subscription(name, coord, tuple(
            (src, f"nbr{j + 1}_gamma", f"nbr{j + 1}_valid") for j, src in enumerate(sources))))
        record += [(name, var) for var in scn.record] + [(coord, "v_r")]
    return System(tuple(instances), tuple(connections), tuple(pubs), tuple(subs), tuple(record))
