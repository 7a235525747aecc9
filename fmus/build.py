"""Build the project's FMUs with pythonfmu, skipping those that are up to date.

Each FMU bundles its slave script, cpf_fmu_support.py and the physics package (as
`cpf_physics`, a name unlikely to clash with the host's modules).  A sidecar
`<Name>.fmu.sha256` holds the hash of every source that went in; a build is stale when
that hash changes.
"""
from __future__ import annotations

import hashlib
import shutil
import tempfile
from dataclasses import dataclass
from pathlib import Path

import pythonfmu
from pythonfmu import FmuBuilder

HERE = Path(__file__).resolve().parent
PHYSICS = HERE / "physics"
SUPPORT = HERE / "cpf_fmu_support.py"


@dataclass(frozen=True)
class FmuSource:
    name: str        # model identifier = class name = FMU file stem
    script: Path


FMU_SOURCES: tuple[FmuSource, ...] = (
    FmuSource("CpfAuv", HERE / "cpf_auv.py"),
    FmuSource("CpfCoordination", HERE / "cpf_coordination.py"),
    FmuSource("CpfVehicle", HERE / "cpf_vehicle.py"),              # dynamics only (vehicle contract)
    FmuSource("CpfPathFollower", HERE / "cpf_path_follower.py"),   # PF controller for a contract vehicle
)


def source_hash(source: FmuSource) -> str:
    digest = hashlib.sha256(f"pythonfmu {pythonfmu.__version__}\n".encode())
    for path in [source.script, SUPPORT, *sorted(PHYSICS.glob("*.py"))]:
        digest.update(path.name.encode())
        digest.update(path.read_bytes())
    return digest.hexdigest()


def fmu_path(build_dir: Path, name: str) -> Path:
    return Path(build_dir) / f"{name}.fmu"


def is_current(source: FmuSource, build_dir: Path) -> bool:
    fmu, stamp = fmu_path(build_dir, source.name), fmu_path(build_dir, source.name + ".fmu").with_suffix(".sha256")
    return fmu.exists() and stamp.exists() and stamp.read_text().strip() == source_hash(source)


def build_one(source: FmuSource, build_dir: Path) -> Path:
    build_dir = Path(build_dir)
    build_dir.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="cpf_build_") as tmp:
        bundled = Path(tmp) / "cpf_physics"
        shutil.copytree(PHYSICS, bundled, ignore=shutil.ignore_patterns("__pycache__"))
        out = FmuBuilder.build_FMU(source.script, dest=fmu_path(build_dir, source.name),
                                   project_files=[bundled, SUPPORT])
    fmu_path(build_dir, source.name + ".fmu").with_suffix(".sha256").write_text(source_hash(source) + "\n")
    return Path(out)


def build_all(build_dir: Path, force: bool = False) -> dict[str, Path]:
    """Build every FMU that is missing or stale; returns name -> FMU path."""
    paths = {}
    for source in FMU_SOURCES:
        if force or not is_current(source, build_dir):
            build_one(source, build_dir)
        paths[source.name] = fmu_path(build_dir, source.name)
    return paths
