"""Build the project's FMUs with pythonfmu, skipping those that are up to date.

Each FMU bundles its slave script, cpf_fmu_support.py and the physics package (as
`cpf_physics`, a name unlikely to clash with the host's modules).  A sidecar
`<Name>.fmu.sha256` holds the hash of every source that went in; a build is stale when
that hash changes.

pythonfmu imports the slave script (and so `cpf_physics`, `cpf_fmu_support`) from its temporary
build folder to write the model description; `build_one` drops those modules again, or an
FMU instantiated later in the same process would run the build's copy instead of its own.
`precompile` compiles the physics kernels once for this machine and source version: the C
library (fmus/physics/cbuild.py) or numba's cache, each shared by the source tree and every
FMU's bundled copy (the bundle carries ckernels.c; an FMU compiles it on first use if the
cached library is missing).
"""
from __future__ import annotations

import hashlib
import importlib
import os
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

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
    for path in [source.script, SUPPORT, *sorted(PHYSICS.glob("*.py")), *sorted(PHYSICS.glob("*.c"))]:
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
    before = set(sys.modules)
    try:
        with tempfile.TemporaryDirectory(prefix="cpf_build_") as tmp:
            bundled = Path(tmp) / "cpf_physics"
            shutil.copytree(PHYSICS, bundled, ignore=shutil.ignore_patterns("__pycache__"))
            out = FmuBuilder.build_FMU(source.script, dest=fmu_path(build_dir, source.name),
                                       project_files=[bundled, SUPPORT])
    finally:  # the build's imports of the bundled modules must not outlive it (see above)
        for name in set(sys.modules) - before:
            if name.split(".")[0] in ("cpf_physics", "cpf_fmu_support", source.script.stem):
                del sys.modules[name]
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


def precompile(progress: Callable[[str], None] | None = None, backend: str | None = None) -> bool:
    """Compile the physics kernels of `backend` (default: the one the physics runs,
    jit_cache.kernels_backend) once for this machine and source version: the C library
    (cbuild.py), or every kernel signature the FMUs call into the shared numba cache, for the
    physics as the FMUs bundle it (`cpf_physics`, in a child process).

    Returns True when it compiled.  `progress` gets one line before compiling and one after;
    nothing is said when the cache is already warm or the kernels are the readable Python.
    When the C library cannot be built, it says so and compiles the numba kernels instead
    (what the physics then falls back to).
    """
    from fmus.physics import cbuild, jit_cache
    backend = backend or jit_cache.kernels_backend()
    if backend == "c":
        if cbuild.library_path().exists():
            return False
        if progress:
            progress(f"cpf: compiling the physics (C, once per machine and source version) into "
                     f"{cbuild.library_path().parent} ...")
        started = time.perf_counter()
        try:
            cbuild.build()
        except cbuild.CompileError as exc:
            if progress:
                progress(f"cpf: the C kernels are unavailable ({str(exc).splitlines()[0]}); using numba")
            return precompile(progress, "numba")
        if progress:
            progress(f"cpf: physics compiled in {time.perf_counter() - started:.1f} s")
        return True
    if backend != "numba" or not jit_cache.jit_enabled() or jit_cache.is_warm():
        return False
    if progress:
        progress(f"cpf: compiling the physics (numba, once per machine and source version) into "
                 f"{jit_cache.cache_dir()} ...")
    started = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="cpf_compile_") as tmp:
        shutil.copytree(PHYSICS, Path(tmp) / jit_cache.FMU_PACKAGE, ignore=shutil.ignore_patterns("__pycache__"))
        code = (f"import sys; sys.path.insert(0, {tmp!r}); import fmus.build as b; "
                f"b.call_every_kernel({jit_cache.FMU_PACKAGE!r})")
        env = {**os.environ, jit_cache.KERNELS_ENV: "numba"}
        subprocess.run([sys.executable, "-c", code], check=True, cwd=HERE.parent, env=env)
    if progress:
        progress(f"cpf: physics compiled in {time.perf_counter() - started:.1f} s")
    return True


def call_every_kernel(package: str) -> None:
    """One call of each kernel entry point of the physics imported as `package`, with the
    argument types the FMUs pass (so numba compiles, or loads, exactly those signatures)."""
    cl = importlib.import_module(f"{package}.closed_loop")
    split = importlib.import_module(f"{package}.split")
    setup = cl.auv_setup({"pf_type": cl.PF_TYPE_I})
    y, _ = cl.advance(setup.y0, 0.5, 0.1, setup)
    cl.outputs(y, 0.5, setup)
    x = y[0:split.N_STATE].copy()
    split.vehicle_advance(x, [0.0, 0.0, 0.0, 0.0], 0.1, 0.05, setup.vehicle)
    split.controller_forces(x, 0.0, setup.vehicle, setup.path, setup.control)
    split.target_advance(0.0, 0.0, x, 0.5, 0.1, 0.05, cl.PF_TYPE_I, setup.vehicle, setup.path, setup.control)
    split.true_errors(x, 0.0, setup.path)
