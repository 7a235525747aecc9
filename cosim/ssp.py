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

import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path
from typing import Iterable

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
    from .peers.direct import variable_types
    root = ET.Element(_q(SSD, "SystemStructureDescription"), {"version": "1.0", "name": system.name,
                                                              "generationTool": "cpf-cosim"})
    element = ET.SubElement(root, _q(SSD, "System"), {
        "name": system.name, "description": f"{DIRECT_NOTE}; communication step {system.step!r} s"})
    elements = ET.SubElement(element, _q(SSD, "Elements"))
    for inst in system.instances:
        types, causality = variable_types(inst.fmu), _causalities(inst.fmu)
        comp = ET.SubElement(elements, _q(SSD, "Component"), {"name": inst.name, "source": sources[inst.name],
                                                              "type": FMU_MIME})
        used = [c.src_var for c in system.connections if c.src == inst.name]
        used += [c.dst_var for c in system.connections if c.dst == inst.name] + list(inst.start)
        used += [var for name, var in system.record if name == inst.name]   # what a host may want to record
        connectors = ET.SubElement(comp, _q(SSD, "Connectors"))
        for name in dict.fromkeys(used):
            conn = ET.SubElement(connectors, _q(SSD, "Connector"), {"name": name, "kind": KINDS[causality[name]]})
            ET.SubElement(conn, _q(SSC, types[name]))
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


def _causalities(fmu: Path) -> dict[str, str]:
    from fmpy import read_model_description
    return {v.name: v.causality for v in read_model_description(str(fmu)).modelVariables}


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
