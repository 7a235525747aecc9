"""From an FMU file to a loaded model: choose the kind, check the binary, extract it once.

Extraction goes into a folder keyed by the file's content hash, so numba's compiled cache
inside a pythonfmu FMU survives between runs and processes on one host share one copy.
"""
from __future__ import annotations

import hashlib
import shutil
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Mapping

import fmpy

from .description import KIND_NAMES, FmuDescription, Variable, kind_label, nearest_names, read_fmu

# (FMI major version, kind) pairs this layer can drive.
SUPPORTED = {(2, "cs"), (2, "me"), (3, "cs")}


@dataclass(frozen=True)
class ModelInfo:
    """A loaded model: what the FMU declares, where it was extracted and the kind it runs as."""
    description: FmuDescription
    unzip_dir: Path
    kind: str = "cs"                        # run as: "cs" | "me"

    @property
    def path(self) -> Path:
        return self.description.path

    @property
    def fmi_version(self) -> str:
        return self.description.fmi_version

    @property
    def fmi_major(self) -> int:
        return self.description.fmi_major

    @property
    def guid(self) -> str:
        return self.description.guid

    @property
    def variables(self) -> Mapping[str, Variable]:
        return self.description.variables

    @property
    def model_identifier(self) -> str:
        """Of the kind it is run as."""
        return self.description.identifiers[self.kind]

    @property
    def kinds(self) -> tuple[str, ...]:
        """Every kind the FMU provides."""
        return self.description.kinds

    @property
    def platforms(self) -> tuple[str, ...]:
        return self.description.platforms

    @property
    def states(self) -> tuple[str, ...]:
        """ME: the continuous states in state-vector order; none when run as co-simulation."""
        return self.description.states if self.kind == "me" else ()

    @property
    def n_event_indicators(self) -> int:
        return self.description.n_event_indicators if self.kind == "me" else 0

    @property
    def label(self) -> str:
        """e.g. 'FMI 2.0 model exchange'."""
        return f"FMI {self.fmi_version} {kind_label(self.kind)}"

    def names(self, causality: str) -> list[str]:
        return self.description.names(causality)

    def nearest(self, name: str, causality: str | None = None, n: int = 4) -> list[str]:
        return nearest_names(self, name, causality, n)


def choose_kind(desc: FmuDescription, kind: str | None = None) -> str:
    """The kind to run `desc` as: `kind` if given (it must exist), else co-simulation if the
    FMU has it, else model exchange.  ValueError naming the file for what cannot be run."""
    if kind is not None and kind not in KIND_NAMES:
        raise ValueError(f"kind must be 'cs' (co-simulation) or 'me' (model exchange), not {kind!r}")
    if not desc.kinds:
        raise ValueError(f"{desc.path}: FMI {desc.fmi_version} FMU with neither a co-simulation nor a "
                         "model-exchange interface")
    if kind is not None and kind not in desc.kinds:
        raise ValueError(f"{desc.path}: asked for {kind_label(kind)}, but this FMI {desc.fmi_version} FMU "
                         f"provides only {desc.kinds_label}")
    chosen = kind or ("cs" if "cs" in desc.kinds else "me")
    if (desc.fmi_major, chosen) not in SUPPORTED:
        raise ValueError(f"{desc.path}: FMI {desc.fmi_version} {kind_label(chosen)} is not supported "
                         "(supported: FMI 2.0 co-simulation and model exchange, FMI 3.0 co-simulation)")
    return chosen


def check_binary(desc: FmuDescription, kind: str) -> None:
    if desc.has_binary(kind):
        return
    has = ", ".join(desc.platforms) if desc.platforms else "none"
    src = "; it ships C sources (sources/), which cpf does not compile" if desc.has_sources else ""
    raise ValueError(f"{desc.path}: no binary for this platform ({desc.this_platform}: "
                     f"{desc.binary(kind)} is missing); binaries present for: {has}{src}")


def load_model(path: Path, extract_root: Path, kind: str | None = None) -> ModelInfo:
    """Read and check an FMU (kind: None = co-simulation when it has it, or "cs" / "me");
    extract it once, keyed by content hash.  ValueError naming the file for bad input."""
    desc = read_fmu(path)
    chosen = choose_kind(desc, kind)
    check_binary(desc, chosen)
    digest = hashlib.sha256(desc.path.read_bytes()).hexdigest()[:16]
    unzip_dir = Path(extract_root).resolve() / f"{desc.path.stem}-{digest}"   # fmpy needs an absolute URI
    if not (unzip_dir / "modelDescription.xml").exists():
        _extract(desc.path, unzip_dir)
    return ModelInfo(desc, unzip_dir, chosen)


def _extract(path: Path, unzip_dir: Path) -> None:
    unzip_dir.parent.mkdir(parents=True, exist_ok=True)
    # A folder of its own per process and thread: nodes on one host share the cache.
    tmp = Path(tempfile.mkdtemp(dir=unzip_dir.parent, prefix=unzip_dir.name + ".tmp"))
    try:
        fmpy.extract(str(path), unzipdir=str(tmp))
    except Exception as exc:  # a damaged member (CRC error, truncated data)
        shutil.rmtree(tmp, ignore_errors=True)
        raise ValueError(f"{path}: not a valid FMU (cannot be extracted: {exc})") from None
    try:
        tmp.rename(unzip_dir)
    except OSError:  # another process won the race: use its copy
        shutil.rmtree(tmp, ignore_errors=True)
