"""What an FMU file declares, read without extracting or loading anything.

`read_fmu` gives one typed record of the model description and the archive listing
(`FmuDescription`); the variable look-ups the application's messages use (nearest names,
a missing variable, a causality check) work on that record, or on a loaded model, which
carries one.
"""
from __future__ import annotations

import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Collection, Mapping, Protocol

import fmpy
from fmpy import read_model_description

from ..suggest import nearest, nearest_note

KIND_NAMES = {"cs": "co-simulation", "me": "model exchange"}


def kind_label(kind: str) -> str:
    return KIND_NAMES.get(kind, kind)


@dataclass(frozen=True)
class Variable:
    name: str
    value_reference: int
    type: str           # FMI 2: Real | Integer | Boolean | String | Enumeration; FMI 3: Float64 ...
    causality: str
    variability: str
    start: object
    description: str


def platform_for(fmi_major: int) -> str:
    """The binaries/ folder name of this machine for an FMI version (linux64, x86_64-linux)."""
    return fmpy.platform_tuple if fmi_major >= 3 else fmpy.platform


@dataclass(frozen=True)
class FmuDescription:
    """What an FMU file declares, read without extracting or loading anything."""
    path: Path
    fmi_version: str
    model_name: str
    guid: str
    identifiers: Mapping[str, str]          # kind ("cs" | "me") -> model identifier
    variables: Mapping[str, Variable]
    platforms: tuple[str, ...]              # folders under binaries/ that hold files
    files: frozenset[str]
    has_sources: bool
    states: tuple[str, ...]                 # continuous states (ME), in state-vector order
    n_event_indicators: int
    generation_tool: str
    # output -> the inputs it depends on at the same instant, where ModelStructure declares it
    direct_inputs: Mapping[str, tuple[str, ...]] = field(default_factory=dict)

    @property
    def fmi_major(self) -> int:
        return int(self.fmi_version.split(".")[0])

    @property
    def kinds(self) -> tuple[str, ...]:
        return tuple(k for k in ("cs", "me") if k in self.identifiers)

    @property
    def kinds_label(self) -> str:
        return " and ".join(kind_label(k) for k in self.kinds) or "no co-simulation or model exchange interface"

    @property
    def this_platform(self) -> str:
        return platform_for(self.fmi_major)

    def binary(self, kind: str) -> str:
        """The path inside the archive of the library for `kind` on this machine."""
        return f"binaries/{self.this_platform}/{self.identifiers[kind]}{fmpy.sharedLibraryExtension}"

    def has_binary(self, kind: str) -> bool:
        return self.binary(kind) in self.files

    def names(self, causality: str) -> list[str]:
        return [v.name for v in self.variables.values() if v.causality == causality]

    def nearest(self, name: str, causality: str | None = None, n: int = 4) -> list[str]:
        return nearest_names(self, name, causality, n)


class HasVariables(Protocol):
    """A description or a loaded model: what the variable look-ups below need."""
    @property
    def path(self) -> Path: ...

    @property
    def variables(self) -> Mapping[str, Variable]: ...


def nearest_names(model: HasVariables, name: str, causality: str | None = None,
                  n: int = 4, cutoff: float = 0.6) -> list[str]:
    """The variable names closest to `name`, those of `causality` first."""
    pool = [v.name for v in model.variables.values() if causality is None or v.causality == causality]
    near = nearest(name, pool, n, cutoff)
    if len(near) < n and causality is not None:
        near += [m for m in nearest(name, model.variables, n, cutoff) if m not in near][:n - len(near)]
    return near


def missing_variable_message(model: HasVariables, name: str, causality: str | None = None) -> str:
    near = nearest_names(model, name, causality)
    return f"{model.path}: no variable '{name}'" + nearest_note(near)


def check_causality(model: HasVariables, name: str, expected: str | Collection[str]) -> Variable:
    """The variable `name`, if its causality is `expected` (one name or several); otherwise
    ValueError naming the file, e.g. for a contract input mapped onto an FMU output."""
    accepted = (expected,) if isinstance(expected, str) else tuple(expected)
    var = model.variables.get(name)
    if var is None:
        raise ValueError(missing_variable_message(model, name, accepted[0]))
    if var.causality not in accepted:
        want = " or ".join(accepted)
        raise ValueError(f"{model.path}: variable '{name}' is {_article(var.causality)} {var.causality}, "
                         f"expected {_article(want)} {want}")
    return var


def _article(word: str) -> str:
    return "an" if word[:1] in "aeiou" else "a"


def read_fmu(path: Path) -> FmuDescription:
    """Read an FMU's model description and archive listing; ValueError naming the file if it
    is not a valid FMU (not a zip, no or unreadable modelDescription.xml, no interface)."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such FMU file")
    try:
        with zipfile.ZipFile(path) as archive:
            files = frozenset(archive.namelist())
    except (zipfile.BadZipFile, OSError) as exc:
        raise ValueError(f"{path}: not a valid FMU (not a zip archive: {exc})") from None
    if "modelDescription.xml" not in files:
        raise ValueError(f"{path}: not a valid FMU (no modelDescription.xml in the archive)")
    try:
        md = read_model_description(str(path), validate=False)
    except Exception as exc:  # fmpy raises plain Exceptions, lxml errors, BadZipFile (CRC) ...
        raise ValueError(f"{path}: not a valid FMU (modelDescription.xml cannot be read: {exc})") from None
    identifiers = {}
    if md.coSimulation is not None:
        identifiers["cs"] = md.coSimulation.modelIdentifier
    if md.modelExchange is not None:
        identifiers["me"] = md.modelExchange.modelIdentifier
    platforms = sorted({n.split("/")[1] for n in files
                        if n.startswith("binaries/") and n.count("/") >= 2 and not n.endswith("/")})
    variables = {v.name: Variable(v.name, v.valueReference, v.type, v.causality, v.variability,
                                  v.start, v.description or "") for v in md.modelVariables}
    return FmuDescription(path=path, fmi_version=str(md.fmiVersion), model_name=md.modelName or "",
                          guid=md.guid or "", identifiers=identifiers, variables=variables,
                          platforms=tuple(platforms), files=files,
                          has_sources=any(n.startswith("sources/") and not n.endswith("/") for n in files),
                          states=_states(md), n_event_indicators=int(md.numberOfEventIndicators or 0),
                          generation_tool=md.generationTool or "", direct_inputs=_direct_inputs(md))


def _direct_inputs(md) -> dict[str, tuple[str, ...]]:
    """ModelStructure: output -> the inputs it depends on at the same instant (where declared)."""
    direct = {}
    for unknown in md.outputs:
        inputs = tuple(d.name for d in unknown.dependencies or () if d.causality == "input")
        if inputs:
            direct[unknown.variable.name] = inputs
    return direct


def _states(md) -> tuple[str, ...]:
    """The continuous states in state-vector order (the order of ModelStructure/Derivatives)."""
    states = []
    for i, unknown in enumerate(md.derivatives):
        state = getattr(unknown.variable, "derivative", None)
        states.append(state.name if state is not None else f"state{i}")
    return tuple(states)
