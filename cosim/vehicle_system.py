"""A vehicle made of several FMUs connected in an SSP system (`vehicle = "my_vehicle.ssp"`).

The system's own connectors are the vehicle's variables: the scenario's mapping maps the
contract onto them as it maps a vehicle FMU's variables (names, units, frames), inputs onto
input connectors, outputs onto output connectors.  The master flattens the system into its
graph: each component an instance `<vehicle>_vehicle_<component>`, each of the system's
connections a connection, a system input connector fanned out to every component input it
feeds and a system output connector read from the component output that feeds it.  Start
values: the package's parameter sets, then `vehicle_parameters` keyed `<component>.<name>`.
A component is ordered as feed-through (Gauss-Seidel) only where its ModelStructure says an
output depends on an input; otherwise its outputs are states, read at the start of a step.

The example: LaggedVehicle.ssp (`vehicle = "example:LaggedVehicle"`), our CpfVehicle behind a
CpfThrustLag on its surge force (a propeller's spin-up), written by `lagged_vehicle`.
"""
from __future__ import annotations

import hashlib
import xml.etree.ElementTree as ET
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

from .ssp import SSC, SSD, SSD_NAME, SSV, SspError, _q, _text, read_ssp

EXAMPLE = "example:LaggedVehicle"
CONTRACT_IN = ("force_x", "torque_x", "torque_y", "torque_z")
CONTRACT_OUT = ("x", "y", "z", "roll", "pitch", "yaw", "u", "v", "w", "p", "q", "r")


class SystemParameterError(ValueError):
    """A `vehicle_parameters` key that is not `<component>.<variable>` of the system."""

    def __init__(self, key: str, what: str):
        self.key, self.what = key, what
        super().__init__(f"vehicle_parameters.{key}: {what}")


@dataclass(frozen=True)
class VehiclePart:
    name: str                      # the component's name in the system
    fmu: Path                      # its FMU, unpacked from the package
    start: Mapping[str, Any]       # start values
    feedthrough_outputs: frozenset[str] = frozenset()   # outputs that depend on inputs (ModelStructure)


@dataclass(frozen=True)
class VehicleSystem:
    path: Path
    parts: tuple[VehiclePart, ...]
    internal: tuple[tuple[str, str, str, str], ...]           # component.var -> component.var
    inputs: Mapping[str, tuple[tuple[str, str], ...]] = field(default_factory=dict)   # connector -> fed inputs
    outputs: Mapping[str, tuple[str, str]] = field(default_factory=dict)             # connector -> its source

    def kind(self, connector: str) -> str | None:
        return "input" if connector in self.inputs else "output" if connector in self.outputs else None


def load_vehicle_system(path: Path, unpack_root: Path, overrides: Mapping[str, Any]) -> VehicleSystem:
    """Read `path` (read_ssp's checks), unpack its FMUs under `unpack_root` once per content,
    and resolve its connectors.  SspError names the file and the element; a `vehicle_parameters`
    key that is not `<component>.<variable>` of the system is a ValueError naming it."""
    ssp = read_ssp(path)
    digest = hashlib.sha256(Path(path).read_bytes()).hexdigest()[:16]
    folder = Path(unpack_root) / f"{Path(path).stem}-{digest}"
    if not folder.exists():
        tmp = folder.with_name(folder.name + ".partial")
        with zipfile.ZipFile(path) as z:
            for comp in ssp.components:
                target = tmp / comp.source
                target.parent.mkdir(parents=True, exist_ok=True)
                target.write_bytes(z.read(comp.source))
        tmp.rename(folder)
    names = {c.name for c in ssp.components}
    given: dict[str, dict[str, Any]] = {n: {} for n in names}
    for key, value in overrides.items():
        comp, _, var = key.partition(".")
        if comp not in names or not var:
            raise SystemParameterError(key, f"a vehicle made of an SSP system takes '<component>.<variable>' "
                                            f"(components: {', '.join(sorted(names))})")
        given[comp][var] = value
    parts = tuple(_part(folder, comp, given[comp.name]) for comp in ssp.components)
    internal, inputs, outputs = [], {}, {}
    for a, ac, b, bc in ssp.connections:
        if a is None and b is None:
            raise SspError(Path(path), f"ssd:Connection {ac} -> {bc}", "joins two connectors of the system")
        if a is None:
            inputs.setdefault(ac, []).append((b, bc))
        elif b is None:
            outputs[bc] = (a, ac)
        else:
            internal.append((a, ac, b, bc))
    for connector, kind in ssp.connectors.items():
        if kind == "input" and connector not in inputs or kind == "output" and connector not in outputs:
            raise SspError(Path(path), f"ssd:Connector {connector!r}", f"a system {kind} connected to nothing")
    return VehicleSystem(Path(path), parts, tuple(internal), {k: tuple(v) for k, v in inputs.items()}, outputs)


def _part(folder: Path, comp, given: Mapping[str, Any]) -> VehiclePart:
    from fmpy import read_model_description
    fmu = folder / comp.source
    md = read_model_description(str(fmu))
    conv = {"Real": float, "Integer": int, "Boolean": lambda v: str(v).lower() in ("true", "1"), "String": str}
    start = {name: conv.get(kind, str)(value) for name, (kind, value) in comp.start.items()}
    through = frozenset(u.variable.name for u in md.outputs
                        if any(d.causality == "input" for d in (u.dependencies or ())))
    return VehiclePart(comp.name, fmu, {**start, **given}, through)


def instance_name(vehicle_instance: str, part: str) -> str:
    return f"{vehicle_instance}_{part}"


def lagged_vehicle(out_dir: Path, hull_fmu: Path, lag_fmu: Path, tau: float = 0.5) -> Path:
    """Write the example LaggedVehicle.ssp: CpfVehicle ("hull") with CpfThrustLag ("thrust") on its
    surge force; the system's connectors are the vehicle contract's names.  Rewritten when its
    FMUs change (the package is named after them)."""
    digest = hashlib.sha256(Path(hull_fmu).read_bytes() + Path(lag_fmu).read_bytes()).hexdigest()[:12]
    path = Path(out_dir) / f"LaggedVehicle-{digest}.ssp"
    if path.exists():
        return path
    root = ET.Element(_q(SSD, "SystemStructureDescription"), {"version": "1.0", "name": "LaggedVehicle",
                                                              "generationTool": "cpf-cosim"})
    system = ET.SubElement(root, _q(SSD, "System"), {
        "name": "LaggedVehicle", "description": "CpfVehicle behind a first-order thrust lag on its surge force"})
    connectors = ET.SubElement(system, _q(SSD, "Connectors"))
    for name, kind in [*((n, "input") for n in CONTRACT_IN), *((n, "output") for n in CONTRACT_OUT)]:
        ET.SubElement(ET.SubElement(connectors, _q(SSD, "Connector"), {"name": name, "kind": kind}), _q(SSC, "Real"))
    elements = ET.SubElement(system, _q(SSD, "Elements"))
    for name, fmu, start in (("hull", hull_fmu, {}), ("thrust", lag_fmu, {"tau": tau})):
        comp = ET.SubElement(elements, _q(SSD, "Component"), {"name": name, "source": f"resources/{Path(fmu).name}"})
        if start:
            values = ET.SubElement(ET.SubElement(ET.SubElement(comp, _q(SSD, "ParameterBindings")),
                                                 _q(SSD, "ParameterBinding")), _q(SSD, "ParameterValues"))
            params = ET.SubElement(ET.SubElement(values, _q(SSV, "ParameterSet"), {"version": "1.0", "name": "start"}),
                                   _q(SSV, "Parameters"))
            for key, value in start.items():
                ET.SubElement(ET.SubElement(params, _q(SSV, "Parameter"), {"name": key}), _q(SSV, "Real"),
                              {"value": _text("Real", value)})
    connections = ET.SubElement(system, _q(SSD, "Connections"))
    links = [(None, "force_x", "thrust", "force_x_cmd"), ("thrust", "force_x", "hull", "force_x")]
    links += [(None, n, "hull", n) for n in CONTRACT_IN[1:]] + [("hull", n, None, n) for n in CONTRACT_OUT]
    for a, ac, b, bc in links:
        attrs = {"startConnector": ac, "endConnector": bc, **({"startElement": a} if a else {}),
                 **({"endElement": b} if b else {})}
        ET.SubElement(connections, _q(SSD, "Connection"), attrs)
    ET.indent(root)
    Path(out_dir).mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".partial")
    with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as z:
        with z.open(SSD_NAME, "w") as f:
            ET.ElementTree(root).write(f, encoding="UTF-8", xml_declaration=True)
        for fmu in (hull_fmu, lag_fmu):
            z.write(fmu, f"resources/{Path(fmu).name}")
    tmp.replace(path)
    return path


def check_system(path: Path, mapping: Mapping[str, str], extract_dir: Path,
                 start: Mapping[str, Any] | None = None) -> tuple[bool, str]:
    """`cpf check-fmu X.ssp`: (ok, report): the package read and checked, the contract mapped onto
    the system's connectors (contract name -> connector; identity by default), and every part
    loaded and stepped on its own (cosim.check.check_fmu, its outputs read)."""
    from .check import check_fmu, format_report
    system = load_vehicle_system(Path(path), Path(extract_dir) / "systems", dict(start or {}))
    lines, ok = [f"{Path(path).name}: an SSP vehicle system of {len(system.parts)} FMUs "
                 f"({', '.join(p.name for p in system.parts)})"], True
    for contract in (*CONTRACT_IN, *CONTRACT_OUT):
        connector = mapping.get(contract, contract)
        expected, kind = ("input" if contract in CONTRACT_IN else "output"), system.kind(connector)
        good = kind == expected
        ok &= good
        lines.append(f"  {contract:9s} -> connector {connector!r}: "
                     + ("ok" if good else f"{'not a connector' if kind is None else 'an ' + kind} (needs an {expected})"))
    for part in system.parts:
        report = check_fmu(part.fmu, role=None, start=part.start, extract_dir=Path(extract_dir))
        ok &= report.ok
        lines.append(f"part {part.name}:")
        lines += ["  " + line for line in format_report(report).splitlines()]
    return ok, "\n".join(lines)
