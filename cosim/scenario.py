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

from fmus.laws import LAWS
from network.schedule import NetworkConfigError, NetworkPlan, plan_from_config

from .fmi import ModelInfo
from .engine.system import Connection, InstanceSpec, Publication, Subscription, System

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
    vehicles: Mapping[str, Mapping[str, Any]]   # name -> AUV (or path follower) start values
    raw: Mapping[str, Any]
    split: Mapping[str, "SplitVehicle"] = None  # vehicles with their own dynamics FMU

    def __post_init__(self) -> None:
        if self.split is None:
            object.__setattr__(self, "split", {})


@dataclass(frozen=True)
class SplitVehicle:
    """A vehicle whose dynamics are a separate FMU, driven by the CpfPathFollower FMU."""
    fmu: Path                              # the vehicle FMU (ours: CpfVehicle, or a user's)
    parameters: Mapping[str, Any]          # its start values
    mapping: Mapping[str, Any]             # contract name -> cosim.mapping.Mapped


@dataclass(frozen=True)
class Catalog:
    """The FMUs a scenario may use: ours by name, users' by path."""
    auv: ModelInfo
    path_follower: ModelInfo | None = None
    vehicle: ModelInfo | None = None
    load: Any = None                       # Path -> ModelInfo, for a user's vehicle FMU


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


def load_scenario(path: Path, catalog: "Catalog | ModelInfo", overrides: Sequence[str] = ()) -> Scenario:
    if isinstance(catalog, ModelInfo):
        catalog = Catalog(auv=catalog)
    auv_model = catalog.auv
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
    delay = network.get("delay", 0.0)
    if isinstance(delay, list) and delay and isinstance(delay[0], list) and len(delay[0]) == 2:
        delay = delay[0][1]  # piecewise delay: the law assumes the first piece unless told
    tau = _number(source, coord, "tau", "coordination",
                  default=float(delay) if isinstance(delay, (int, float)) and not isinstance(delay, bool) else 0.0)

    defaults = raw.get("vehicle_defaults", {})
    if not isinstance(defaults, dict):
        raise _err(source, "vehicle_defaults", "expected a table of AUV FMU parameters")
    vehicles: dict[str, dict[str, Any]] = {}
    split: dict[str, SplitVehicle] = {}
    for n in names:
        table = vehicles_raw[n]
        if not isinstance(table, dict):
            raise _err(source, f"vehicles.{n}", "expected a table of AUV FMU parameters")
        if "vehicle" in table:
            model = catalog.path_follower
            if model is None:
                raise _err(source, f"vehicles.{n}.vehicle", "split vehicles need the CpfPathFollower FMU")
            own = {k: v for k, v in table.items() if k not in SPLIT_KEYS}
            split[n] = _split_vehicle(source, n, table, catalog, defaults)
            # Defaults that only the composite AUV knows (its initial attitude, ...) stay there.
            applicable = {k: v for k, v in defaults.items() if k in model.variables}
            _check_params(source, f"vehicles.{n}", own, model)
            init = {k: v for k, v in split[n].parameters.items() if k in ("init_x", "init_y", "init_z")}
            vehicles[n] = {"v_L": v_L, **applicable, **init, **own}
        else:
            _check_params(source, f"vehicles.{n}", table, auv_model)
            vehicles[n] = {"v_L": v_L, **defaults, **table}
    # Defaults reach every vehicle: each must be a parameter of an FMU the fleet uses.
    if split and len(split) == len(names):
        known = [m for m in (catalog.path_follower, catalog.vehicle) if m is not None]
    else:
        known = [auv_model]
    for key in defaults:
        if not any(key in m.variables and m.variables[key].causality == "parameter" for m in known):
            _check_params(source, "vehicle_defaults", {key: defaults[key]}, known[0])
    if len(split) < len(names):
        _check_params(source, "vehicle_defaults", defaults, auv_model)
    return Scenario(source, name, stop_time, step, transient, tuple(record), law, k, v_L, tau,
                    network, plan, vehicles, raw, split)


SPLIT_KEYS = ("vehicle", "vehicle_parameters", "mapping")


def _check_params(source: Path, where: str, table: Mapping, model: ModelInfo) -> None:
    params = {n: v for n, v in model.variables.items() if v.causality == "parameter"}
    for key, value in table.items():
        if key not in params:
            near = difflib.get_close_matches(key, params, n=3)
            raise _err(source, f"{where}.{key}", f"not a parameter of {model.path.name}"
                       + (f"; did you mean {', '.join(near)}?" if near else ""))
        expected = params[key].type
        ok = {"Real": isinstance(value, (int, float)) and not isinstance(value, bool),
              "Integer": isinstance(value, int) and not isinstance(value, bool),
              "Boolean": isinstance(value, bool)}.get(expected, True)
        if not ok:
            raise _err(source, f"{where}.{key}", f"expected {expected}, got {type(value).__name__} {value!r}")


def _split_vehicle(source: Path, name: str, table: Mapping, catalog: "Catalog", defaults: Mapping) -> "SplitVehicle":
    from .mapping import CONTRACT_INPUTS, MappingError, parse_mapping
    where = f"vehicles.{name}"
    fmu = table["vehicle"]
    if not isinstance(fmu, str):
        raise _err(source, f"{where}.vehicle", 'expected "CpfVehicle" or the path of a vehicle FMU')
    params = table.get("vehicle_parameters", {})
    if not isinstance(params, dict):
        raise _err(source, f"{where}.vehicle_parameters", "expected a table of the vehicle FMU's parameters")
    if fmu == "CpfVehicle":
        model = catalog.vehicle
        if "mapping" in table:
            raise _err(source, f"{where}.mapping", "CpfVehicle satisfies the contract as it is: no mapping")
        # Our own dynamics take the vehicle's composite-AUV parameters from the defaults too.
        params = {**{k: v for k, v in defaults.items() if k in model.variables
                     and model.variables[k].causality == "parameter"}, **params}
    else:
        path = Path(fmu) if Path(fmu).is_absolute() or fmu.startswith("example:") else source.parent / fmu
        try:
            model = catalog.load(path)
        except (OSError, ValueError) as exc:
            raise _err(source, f"{where}.vehicle", str(exc)) from None
    from .fmi import INTEGRATOR_KEYS
    integrator = {k for k in INTEGRATOR_KEYS if k in params and k not in model.variables}
    if integrator and model.kind != "me":
        raise _err(source, f"{where}.vehicle_parameters.{sorted(integrator)[0]}",
                   f"integrator settings apply to model-exchange FMUs; {model.path.name} is {model.kind}")
    _check_params(source, f"{where}.vehicle_parameters", {k: v for k, v in params.items() if k not in integrator},
                  model)
    try:
        mapping = parse_mapping(table.get("mapping", {}), f"{where}.mapping")
    except MappingError as exc:
        raise ScenarioError(f"{source}: {exc}") from None
    for contract, m in mapping.items():
        var = model.variables.get(m.variable)
        expected = "input" if contract in CONTRACT_INPUTS else "output"
        if var is None:
            near = difflib.get_close_matches(m.variable, model.variables, n=3)
            raise _err(source, f"{where}.mapping.{contract}", f"{m.variable!r} is not a variable of {model.path.name}"
                       + (f"; nearest: {', '.join(near)}" if near else ""))
        if var.causality != expected:
            raise _err(source, f"{where}.mapping.{contract}",
                       f"{m.variable!r} is an {var.causality} of {model.path.name}; the contract's {contract} "
                       f"needs an {expected}")
    return SplitVehicle(model.path, params, mapping)


def coordination_instance(vehicle: str) -> str:
    return f"{vehicle}_coord"


def instances_of_vehicles(scn: "Scenario") -> dict[str, list[str]]:
    """Each vehicle's FMU instances: AUV or path follower, coordination, vehicle dynamics."""
    return {v: [v, coordination_instance(v)] + ([vehicle_instance(v)] if v in scn.split else [])
            for v in scn.vehicles}


def build_system(scn: Scenario, auv_fmu: Path, coordination_fmu: Path,
                 path_follower_fmu: Path | None = None) -> System:
    """Each vehicle: an AUV FMU (with its PF controller) and a coordination FMU;
    gamma goes to the own law directly and to the neighbours over the network."""
    instances, connections, pubs, subs, record = [], [], [], [], []
    for name, start in scn.vehicles.items():
        coord = coordination_instance(name)
        if name in scn.split:
            if path_follower_fmu is None:
                raise ValueError(f"vehicle {name}: split vehicles need the CpfPathFollower FMU")
            _add_split(name, scn.split[name], start, scn, path_follower_fmu, instances, connections, record)
        else:
            instances.append(InstanceSpec(name, auv_fmu, {"v_r": scn.v_L, **start}))
            record += [(name, var) for var in scn.record]
        instances.append(InstanceSpec(coord, coordination_fmu,
                                      {"law": LAWS[scn.law], "k": scn.k, "v_L": scn.v_L, "tau": scn.tau},
                                      feedthrough=True))
        connections.append(Connection(name, "gamma", coord, "gamma"))
        connections.append(Connection(coord, "v_r", name, "v_r"))
        pubs.append(Publication(name, name, "gamma"))
        sources = scn.plan.in_sources(name)
        subs.append(Subscription(name, coord, tuple(
            (src, f"nbr{j + 1}_gamma", f"nbr{j + 1}_valid") for j, src in enumerate(sources))))
        record.append((coord, "v_r"))
    return System(tuple(instances), tuple(connections), tuple(pubs), tuple(subs), tuple(record))


SPLIT_RECORD = ("gamma", "gamma_dot", "eta", "x", "y", "z", "roll", "pitch", "yaw", "u", "v", "w", "p", "q", "r",
                "e_x", "e_y", "e_z", "e_norm", "force_x", "torque_x", "torque_y", "torque_z")


def vehicle_instance(vehicle: str) -> str:
    return f"{vehicle}_vehicle"


def _add_split(name: str, sv: SplitVehicle, start: Mapping, scn: Scenario, path_follower_fmu: Path,
               instances: list, connections: list, record: list) -> None:
    """Path follower `name` (records under the vehicle's name) + vehicle FMU `name_vehicle`:
    contract outputs -> follower inputs, follower forces -> vehicle inputs, through the mapping."""
    from .mapping import CONTRACT_INPUTS, CONTRACT_OUTPUTS
    dyn = vehicle_instance(name)
    instances.append(InstanceSpec(name, path_follower_fmu, {"v_r": scn.v_L, **start}, feedthrough=True,
                                  feedthrough_outputs=frozenset(CONTRACT_INPUTS)))
    instances.append(InstanceSpec(dyn, sv.fmu, dict(sv.parameters)))
    for contract in CONTRACT_OUTPUTS:
        m = sv.mapping[contract]
        connections.append(Connection(dyn, m.variable, name, contract, m.scale, m.offset))
    for contract in CONTRACT_INPUTS:
        m = sv.mapping[contract]
        scale, offset = m.inverse()
        connections.append(Connection(name, contract, dyn, m.variable, scale, offset))
    record += [(name, var) for var in SPLIT_RECORD]
