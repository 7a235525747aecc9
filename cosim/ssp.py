"""SSP 1.0 export: a scenario's FMUs and connections as one .ssp package (docs/other-masters.md).

The package holds SystemStructure.ssd and the FMUs under resources/.  The network is replaced
by direct connections (cosim.peers.direct: links always up, no delay); the .ssd says so in
the system's description, and `cpf export-ssp` on stderr.  Start values go in an inline
parameter set per component (ssd:ParameterValues holding an ssv:ParameterSet); every
connected, valued or recorded variable (what `cpf run` records) has a connector of its FMU
causality and type.  The step size
is not part of SSP 1.0: the description names it, and a master is given it when it loads
the package (libcosim's from_ssp_file, Ecos's EcosSimulation both take one).
"""
from __future__ import annotations

import io
import xml.etree.ElementTree as ET
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Iterable, Mapping

from .peers.direct import DirectSystem

SSD = "http://ssp-standard.org/SSP1/SystemStructureDescription"
SSC = "http://ssp-standard.org/SSP1/SystemStructureCommon"
SSV = "http://ssp-standard.org/SSP1/SystemStructureParameterValues"
SSD_NAME = "SystemStructure.ssd"
FMU_MIME = "application/x-fmu-sharedlibrary"
KINDS = {"input": "input", "output": "output", "parameter": "parameter",
         "calculatedParameter": "calculatedParameter", "local": "output"}
PARAMETER_SET = "start"   # every component's set has this name: Ecos applies sets by name (init)
DIRECT_NOTE = ("network replaced by direct connections: every link always up, no delay; in a Jacobi master "
               "(libcosim, Ecos) this is cpf run with network.delay = 0, no outage and run.coupling = jacobi")

for prefix, uri in (("ssd", SSD), ("ssc", SSC), ("ssv", SSV)):
    ET.register_namespace(prefix, uri)


def _q(ns: str, tag: str) -> str:
    return f"{{{ns}}}{tag}"


def _text(kind: str, value: object) -> str:
    if kind == "Boolean":
        return "true" if value else "false"
    return repr(float(value)) if kind == "Real" else str(value)


def ssd_tree(system: DirectSystem, sources: dict[str, str]) -> ET.ElementTree:
    """The SystemStructureDescription of `system`; `sources`: instance -> its FMU's path in the package."""
    from .peers.direct import variables
    root = ET.Element(_q(SSD, "SystemStructureDescription"), {"version": "1.0", "name": system.name,
                                                              "generationTool": "cpf-cosim"})
    element = ET.SubElement(root, _q(SSD, "System"), {
        "name": system.name, "description": f"{DIRECT_NOTE}; communication step {system.step!r} s"})
    elements = ET.SubElement(element, _q(SSD, "Elements"))
    for inst in system.instances:
        described = variables(inst.fmu)
        comp = ET.SubElement(elements, _q(SSD, "Component"), {"name": inst.name, "source": sources[inst.name],
                                                              "type": FMU_MIME})
        used = [c.src_var for c in system.connections if c.src == inst.name]
        used += [c.dst_var for c in system.connections if c.dst == inst.name] + list(inst.start)
        used += [var for name, var in system.record if name == inst.name]   # what a host may want to record
        connectors = ET.SubElement(comp, _q(SSD, "Connectors"))
        for name in dict.fromkeys(used):
            kind, causality = described[name]
            conn = ET.SubElement(connectors, _q(SSD, "Connector"), {"name": name, "kind": KINDS[causality]})
            ET.SubElement(conn, _q(SSC, kind))
        if inst.start:
            bindings = ET.SubElement(comp, _q(SSD, "ParameterBindings"))
            values = ET.SubElement(ET.SubElement(bindings, _q(SSD, "ParameterBinding")), _q(SSD, "ParameterValues"))
            pset = ET.SubElement(values, _q(SSV, "ParameterSet"), {"version": "1.0", "name": PARAMETER_SET})
            params = ET.SubElement(pset, _q(SSV, "Parameters"))
            for name, (kind, value) in inst.start.items():
                ET.SubElement(ET.SubElement(params, _q(SSV, "Parameter"), {"name": name}), _q(SSV, kind),
                              {"value": _text(kind, value)})
    connections = ET.SubElement(element, _q(SSD, "Connections"))
    for c in system.connections:
        ET.SubElement(connections, _q(SSD, "Connection"), {"startElement": c.src, "startConnector": c.src_var,
                                                           "endElement": c.dst, "endConnector": c.dst_var})
    ET.SubElement(root, _q(SSD, "DefaultExperiment"), {"startTime": "0.0", "stopTime": repr(float(system.stop_time))})
    ET.indent(root)
    return ET.ElementTree(root)


def write_ssp(system: DirectSystem, path: Path) -> Path:
    """Write `system` as an SSP package at `path` (written whole, then moved into place)."""
    path = Path(path)
    fmus = {inst.name: Path(inst.fmu) for inst in system.instances}
    sources = {name: f"resources/{fmu.name}" for name, fmu in fmus.items()}
    _distinct(fmus.values())
    tmp = path.with_name(f".{path.name}.partial")
    with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as z:
        with z.open(SSD_NAME, "w") as f:
            ssd_tree(system, sources).write(f, encoding="UTF-8", xml_declaration=True)
        for fmu in dict.fromkeys(fmus.values()):
            z.write(fmu, f"resources/{fmu.name}")
    tmp.replace(path)
    return path


def _distinct(fmus: Iterable[Path]) -> None:
    """Two different FMU files of one name would land on one resources/ entry."""
    seen: dict[str, Path] = {}
    for fmu in fmus:
        other = seen.setdefault(fmu.name, fmu)
        if other.resolve() != fmu.resolve():
            raise ValueError(f"two FMUs named {fmu.name}: {other} and {fmu}; an SSP package keeps one per name")


# -- reading ----------------------------------------------------------------------------------

class SspError(ValueError):
    """An SSP package is malformed: names the file and the element."""

    def __init__(self, path: Path, element: str, what: str):
        self.path, self.element, self.what = Path(path), element, what
        super().__init__(f"{path}: {element}: {what}")


@dataclass(frozen=True)
class SspComponent:
    name: str
    source: str                           # its FMU's path in the package
    start: Mapping[str, tuple[str, str]]  # variable -> (SSV type, value text), inline parameter sets
    outputs: tuple[str, ...] = ()         # its connectors of kind output


@dataclass(frozen=True)
class SspSystem:
    """What an .ssp package says: components, connections (startElement None: a connector of the
    system itself), the system's own connectors (name -> kind) and the DefaultExperiment's stop time."""
    path: Path
    name: str
    components: tuple[SspComponent, ...]
    connections: tuple[tuple[str | None, str, str | None, str], ...]
    connectors: Mapping[str, str]
    stop_time: float | None


def read_ssp(path: Path) -> SspSystem:
    """Read and check an SSP 1.0 package: the .ssd parses, every component's FMU is in the package,
    every connection joins connectors that exist (on the system, or variables of the component's
    FMU).  SspError names the file and the element for anything else."""
    path = Path(path)
    try:
        with zipfile.ZipFile(path) as z:
            names = set(z.namelist())
            if SSD_NAME not in names:
                raise SspError(path, SSD_NAME, "missing: an SSP package holds SystemStructure.ssd at its root")
            text = z.read(SSD_NAME)
    except (zipfile.BadZipFile, OSError) as exc:
        raise SspError(path, "package", f"not a readable SSP package (a zip file): {exc}") from None
    try:
        root = ET.fromstring(text)
    except ET.ParseError as exc:
        raise SspError(path, SSD_NAME, f"not well-formed XML ({exc})") from None
    if root.tag != _q(SSD, "SystemStructureDescription"):
        raise SspError(path, root.tag, "the root element must be ssd:SystemStructureDescription (SSP 1.0)")
    system = root.find(_q(SSD, "System"))
    if system is None:
        raise SspError(path, "ssd:SystemStructureDescription", "has no ssd:System")
    components = [_component(path, c) for c in system.iter(_q(SSD, "Component"))]
    for comp in components:
        if comp.source not in names:
            raise SspError(path, f"ssd:Component {comp.name!r}", f"source {comp.source!r} is not in the package "
                           f"(it holds {', '.join(sorted(n for n in names if n.endswith('.fmu'))) or 'no FMU'})")
    connectors = {c.get("name"): c.get("kind") for c in system.findall(f"{_q(SSD, 'Connectors')}/{_q(SSD, 'Connector')}")}
    connections = []
    for conn in system.iter(_q(SSD, "Connection")):
        ends = (conn.get("startElement"), conn.get("startConnector"), conn.get("endElement"), conn.get("endConnector"))
        if ends[1] is None or ends[3] is None:
            raise SspError(path, "ssd:Connection", f"{_describe(ends)}: startConnector and endConnector are required")
        connections.append(ends)
    experiment = root.find(_q(SSD, "DefaultExperiment"))
    stop = experiment.get("stopTime") if experiment is not None else None
    out = SspSystem(path, system.get("name") or path.stem, tuple(components), tuple(connections), connectors,
                    float(stop) if stop is not None else None)
    _check_connections(out)
    return out


def _component(path: Path, comp: ET.Element) -> SspComponent:
    name, source = comp.get("name"), comp.get("source")
    if not name or not source:
        raise SspError(path, "ssd:Component", f"{name or '(no name)'}: needs a name and a source")
    start = {}
    for param in comp.iter(_q(SSV, "Parameter")):
        typed = [child for child in param if child.get("value") is not None]
        if not param.get("name") or not typed:
            raise SspError(path, f"ssd:Component {name!r} ssv:Parameter {param.get('name')!r}",
                           "needs a name and one typed value (ssv:Real, ssv:Integer, ssv:Boolean, ssv:String)")
        start[param.get("name")] = (typed[0].tag.split("}")[-1], typed[0].get("value"))
    outputs = tuple(c.get("name") for c in comp.findall(f"{_q(SSD, 'Connectors')}/{_q(SSD, 'Connector')}")
                    if c.get("kind") == "output")
    return SspComponent(name, source, start, outputs)


def _describe(ends: tuple) -> str:
    a, ac, b, bc = ends
    return f"{a + '.' if a else ''}{ac} -> {b + '.' if b else ''}{bc}"


def _check_connections(ssp: SspSystem) -> None:
    """Every connection end is a connector of the system or a variable of the component's FMU."""
    variables = {}
    with zipfile.ZipFile(ssp.path) as z:
        for comp in ssp.components:
            from fmpy import read_model_description
            try:
                md = read_model_description(io.BytesIO(z.read(comp.source)))
            except Exception as exc:
                raise SspError(ssp.path, f"ssd:Component {comp.name!r}",
                               f"{comp.source} is not a readable FMU ({exc})") from None
            variables[comp.name] = {v.name for v in md.modelVariables}
    for ends in ssp.connections:
        for element, connector in (ends[:2], ends[2:]):
            if element is None:
                if connector not in ssp.connectors:
                    raise SspError(ssp.path, f"ssd:Connection {_describe(ends)}",
                                   f"{connector!r} is not a connector of the system")
            elif element not in variables:
                raise SspError(ssp.path, f"ssd:Connection {_describe(ends)}", f"no element named {element!r}")
            elif connector not in variables[element]:
                raise SspError(ssp.path, f"ssd:Connection {_describe(ends)}",
                               f"{connector!r} is not a variable of {element!r}")
    for comp in ssp.components:
        for name in comp.start:
            if name not in variables[comp.name]:
                raise SspError(ssp.path, f"ssd:Component {comp.name!r} ssv:Parameter {name!r}",
                               f"not a variable of {comp.source}")
