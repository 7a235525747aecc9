"""Ecos (ecospy) as a host of our FMUs.

ecospy 0.7.2's library links libtbb.so.12 and finds it only on the loader's path; the `tbb`
wheel puts it in the environment's lib/ folder, which is not on that path.  Loading it by
its full path first (RTLD_GLOBAL) lets ecospy's own load resolve against it.
"""
from __future__ import annotations

import ctypes
import sys
import time
from pathlib import Path
from types import ModuleType

TBB = "libtbb.so.12"
PARAMETER_SET = "start"   # the start values' set, by name (cosim.ssp.PARAMETER_SET too)


def import_ecospy() -> ModuleType:
    """ecospy, with libtbb.so.12 loaded from this environment's lib/ (the `tbb` wheel) if there."""
    for prefix in dict.fromkeys((sys.prefix, sys.base_prefix)):
        candidate = Path(prefix) / "lib" / TBB
        if candidate.exists():
            ctypes.CDLL(str(candidate), mode=ctypes.RTLD_GLOBAL)
            break
    try:
        import ecospy
    except OSError as exc:
        raise ImportError(f"ecospy cannot load its library ({exc}); Ecos needs {TBB}: "
                          f"pip install tbb (into {sys.prefix})") from None
    return ecospy


def run(source: "DirectSystem | Path", record: list[tuple[str, str]], step: float, n_steps: int,
        timing: dict | None = None) -> dict:
    """Run a direct system (or an .ssp package) in Ecos for `n_steps` of `step`; returns
    "instance.variable" -> the n_steps + 1 values of a recorded Real (row 0 after init).
    `timing` gets "steps_s": the seconds of steps 2..n_steps, each with its reads of `record`
    (ecospy's get_real, one ctypes call a value)."""
    from .direct import DirectSystem
    ecospy = import_ecospy()
    ecospy.EcosLib.set_log_level("warn")
    structure = None
    if isinstance(source, DirectSystem):
        structure = _structure(ecospy, source)
        sim = ecospy.EcosSimulation(structure=structure, step_size=step)
    else:
        sim = ecospy.EcosSimulation(ssp_path=str(Path(source).resolve()), step_size=step)
    ok = sim.init(parameter_set=PARAMETER_SET)
    if not ok:
        raise RuntimeError(f"Ecos cannot initialise {source}: {ecospy.EcosLib.get_last_error()}")
    names = [f"{inst}::{var}" for inst, var in record]
    rows = [[sim.get_real(n) for n in names]]
    started = None
    for k in range(n_steps):
        sim.step(1)
        rows.append([sim.get_real(n) for n in names])
        if k == 0:
            started = time.perf_counter()
    if timing is not None and started is not None:
        timing["steps_s"] = time.perf_counter() - started
    sim.terminate()
    sim.free()
    if structure is not None:
        structure.free()
    return {f"{inst}.{var}": [row[j] for row in rows] for j, (inst, var) in enumerate(record)}


def _structure(ecospy: ModuleType, system):
    from .direct import variable_types
    structure = ecospy.EcosSimulationStructure()
    for inst in system.instances:
        structure.add_model(inst.name, str(Path(inst.fmu).resolve()))
    connect = {"Real": structure.make_real_connection, "Integer": structure.make_int_connection,
               "Boolean": structure.make_bool_connection, "String": structure.make_string_connection}
    fmu_of = {inst.name: inst.fmu for inst in system.instances}
    for c in system.connections:
        connect[variable_types(fmu_of[c.src])[c.src_var]](f"{c.src}::{c.src_var}", f"{c.dst}::{c.dst_var}")
    structure.add_parameter_set(PARAMETER_SET, {f"{inst.name}::{name}": value for inst in system.instances
                                          for name, (_, value) in inst.start.items()})
    return structure
