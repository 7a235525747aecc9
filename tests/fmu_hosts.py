"""Run FMUs in other hosts, in a process of their own: FMPy's own FMI classes, libcosim, Ecos.

Not our master: this drives each FMU as a stranger's host would, so tests can check that
our FMUs behave the same whatever else the host process has loaded, at the same time or
before.  `python tests/fmu_hosts.py SPEC OUT` reads a JSON spec and writes an .npz:

    {"host": "fmpy" | "libcosim" | "ecos", "mode": "sequence" | "together", "step": 0.1, "n_steps": 20,
     "cases": [{"fmu": PATH, "start": {name: value}, "outputs": [names]}, ...]}

`sequence`: one FMU after another, each loaded, run, freed and (FMPy) its folder deleted
before the next is loaded; `together`: all loaded at once and stepped in turn.  Output
`case<i>`: (n_steps + 1, outputs) array, row 0 after initialisation.  Start values hold the
inputs too (nobody else sets them).  A failed instantiation exits 3 with the FMU's log on
stderr.  CPF_TEST_HIDE_MODULES=numpy,...: FMPy's instantiation sees those modules as
not installed (FMPy itself needs numpy, so it cannot run in a Python without it).
"""
from __future__ import annotations

import ctypes
import json
import os
import shutil
import sys
from pathlib import Path

NS_PER_S = 1_000_000_000


class _Fmpy:
    """One FMU in FMPy's FMU2Slave, the way fmpy.simulate_fmu drives it (extract, free, delete)."""

    def __init__(self, case: dict, step: float, stop: float, name: str):
        from fmpy import extract, read_model_description
        from fmpy.fmi2 import FMU2Slave
        self.md = read_model_description(case["fmu"])
        self.unzipdir = extract(case["fmu"])
        self.vars = {v.name: v for v in self.md.modelVariables}
        self.log: list[str] = []
        self.fmu = FMU2Slave(guid=self.md.guid, unzipDirectory=self.unzipdir,
                             modelIdentifier=self.md.coSimulation.modelIdentifier, instanceName=name)
        hidden = {name: sys.modules.get(name) for name in os.environ.get("CPF_TEST_HIDE_MODULES", "").split(",") if name}
        sys.modules.update(dict.fromkeys(hidden))   # None: "import numpy" fails as if it were not installed
        try:
            self.fmu.instantiate(loggingOn=True, callbacks=self._callbacks())
        except Exception as exc:
            raise RuntimeError(f"{case['fmu']}: {exc}\n" + "\n".join(self.log)) from None
        finally:
            sys.modules.update(hidden)
        self.fmu.setupExperiment(startTime=0.0, stopTime=stop)
        self.fmu.enterInitializationMode()
        self._set(case["start"])
        self.fmu.exitInitializationMode()
        self.outputs = [self.vars[n].valueReference for n in case["outputs"]]

    def _callbacks(self):
        from fmpy.fmi2 import fmi2CallbackFunctions, fmi2CallbackLoggerTYPE, fmi2CallbackAllocateMemoryTYPE, \
            fmi2CallbackFreeMemoryTYPE, calloc, free

        def logger(env, instance, status, category, message):
            self.log.append(f"[{status}] {message.decode(errors='replace')}")
        callbacks = fmi2CallbackFunctions()
        callbacks.logger = fmi2CallbackLoggerTYPE(logger)
        callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        self._keep = callbacks
        return callbacks

    def _set(self, values: dict) -> None:
        for name, value in values.items():
            v = self.vars[name]
            {"Real": self.fmu.setReal, "Integer": self.fmu.setInteger, "Boolean": self.fmu.setBoolean,
             "String": self.fmu.setString}[v.type]([v.valueReference], [value])

    def read(self) -> list[float]:
        return self.fmu.getReal(self.outputs)

    def step(self, t: float, h: float) -> None:
        self.fmu.doStep(currentCommunicationPoint=t, communicationStepSize=h)

    def close(self) -> None:
        self.fmu.terminate()
        self.fmu.freeInstance()
        shutil.rmtree(self.unzipdir, ignore_errors=True)   # as simulate_fmu does


def _runs(spec: dict, series) -> list:
    """`series(cases, step, n_steps)` per case one after another ("sequence"), or once for all."""
    step, n, cases = spec["step"], spec["n_steps"], spec["cases"]
    if spec["mode"] == "sequence":
        return [series([case], step, n)[0] for case in cases]
    return series(cases, step, n)


def _fmpy_cases(cases: list[dict], step: float, n: int) -> list:
    return _fmpy_series([_Fmpy(case, step, n * step, f"m{i}") for i, case in enumerate(cases)], step, n)


def _fmpy_series(fmus: list[_Fmpy], step: float, n: int) -> list:
    import numpy as np
    out = [np.empty((n + 1, len(f.outputs))) for f in fmus]
    for k in range(n + 1):
        for f, res in zip(fmus, out):
            res[k] = f.read()
        if k < n:
            for f in fmus:
                f.step(k * step, step)
    for f in fmus:
        f.close()
    return out


def _libcosim_series(cases: list[dict], step: float, n: int) -> list:
    from libcosimpy.CosimEnums import CosimVariableType
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver
    from libcosimpy.CosimSlave import CosimLocalSlave
    from libcosimpy._internal import get_last_error_message, libcosimc

    log_output_level(CosimLogLevel.ERROR)
    ns = round(step * NS_PER_S)
    ex = CosimExecution.from_step_size(ns)
    slaves, indices = [], []
    for i, case in enumerate(cases):
        slave = CosimLocalSlave(fmu_path=str(Path(case["fmu"]).resolve()), instance_name=f"m{i}")
        idx = ex.add_local_slave(slave) if slave.ptr() else -1
        if idx < 0:
            raise RuntimeError(f"libcosim cannot load {case['fmu']}: {get_last_error_message()}")
        slaves.append(slave)
        indices.append(idx)
    types = {"Real": CosimVariableType.REAL, "Integer": CosimVariableType.INTEGER,
             "Boolean": CosimVariableType.BOOLEAN, "String": CosimVariableType.STRING}
    setters = {CosimVariableType.REAL: ex.real_initial_value, CosimVariableType.INTEGER: ex.integer_initial_value,
               CosimVariableType.BOOLEAN: ex.boolean_initial_value, CosimVariableType.STRING: ex.string_initial_value}
    ts = CosimObserver.create_time_series(buffer_size=n + 1)
    ex.add_observer(ts)
    refs = []
    for case, idx in zip(cases, indices):
        var = {v.name.decode(): (v.reference, CosimVariableType(v.type)) for v in ex.slave_variables(idx)}
        for name, value in case["start"].items():
            ref, typ = var[name]
            if not setters[typ](idx, ref, value):
                raise RuntimeError(f"libcosim: initial value of {name}: {get_last_error_message()}")
        refs.append([var[name][0] for name in case["outputs"]])
        for ref in refs[-1]:
            ts.start_time_series(idx, ref, CosimVariableType.REAL)
    for k in range(n):
        if not ex.step():
            raise RuntimeError(f"libcosim step {k}: {get_last_error_message()}")
    import numpy as np   # only now: a host without numpy gets this far (tests/test_fmu_portable.py)
    get = libcosimc()["cosim_observer_slave_get_real_samples"]   # see tests/test_fmu_standard.py
    m = n + 1
    get.restype = ctypes.c_int64
    get.argtypes = [ctypes.c_void_p, ctypes.c_int, ctypes.c_uint32, ctypes.c_int64, ctypes.c_size_t,
                    ctypes.c_double * m, ctypes.c_int64 * m, ctypes.c_int64 * m]
    out = []
    for idx, case_refs in zip(indices, refs):
        res = np.empty((m, len(case_refs)))
        for j, ref in enumerate(case_refs):
            vals, steps, times = (ctypes.c_double * m)(), (ctypes.c_int64 * m)(), (ctypes.c_int64 * m)()
            if get(ctypes.cast(ts.ptr(), ctypes.c_void_p), idx, ref, 0, m, vals, steps, times) != m:
                raise RuntimeError(f"libcosim: short time series of slave {idx}")
            res[:, j] = vals[:]
        out.append(res)
    del ts, ex, slaves
    return out


def _ecos_series(cases: list[dict], step: float, n: int) -> list:
    from cosim.peers.ecos import import_ecospy
    ecospy = import_ecospy()
    ecospy.EcosLib.set_log_level("warn")
    structure = ecospy.EcosSimulationStructure()
    start = {}
    for i, case in enumerate(cases):
        try:
            structure.add_model(f"m{i}", str(Path(case["fmu"]).resolve()))
        except Exception as exc:
            raise RuntimeError(f"Ecos cannot load {case['fmu']}: {exc}") from None
        start.update({f"m{i}::{name}": value for name, value in case["start"].items()})
    structure.add_parameter_set("start", start)
    try:
        sim = ecospy.EcosSimulation(structure=structure, step_size=step)
    except Exception as exc:
        raise RuntimeError(f"Ecos cannot build the simulation: {exc}") from None
    if not sim.init(parameter_set="start"):
        raise RuntimeError(f"Ecos cannot initialise: {ecospy.EcosLib.get_last_error()}")
    names = [[f"m{i}::{name}" for name in case["outputs"]] for i, case in enumerate(cases)]
    rows = []
    for k in range(n + 1):
        if k:
            sim.step(1)
        rows.append([[sim.get_real(name) for name in group] for group in names])
    sim.terminate()
    sim.free()
    structure.free()
    import numpy as np
    return [np.array([row[i] for row in rows]) for i in range(len(cases))]


def main(spec_path: str, out_path: str) -> None:
    from cosim.exit import hard_exit
    spec = json.loads(Path(spec_path).read_text())
    code = 0
    try:
        runs = _runs(spec, {"fmpy": _fmpy_cases, "libcosim": _libcosim_series, "ecos": _ecos_series}[spec["host"]])
        import numpy as np
        np.savez(out_path, **{f"case{i}": r for i, r in enumerate(runs)})
    except RuntimeError as exc:
        print(exc, file=sys.stderr)
        code = 3
    hard_exit(code)   # pythonfmu 0.7.0's exit bug (cosim/exit.py)


if __name__ == "__main__":
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    main(sys.argv[1], sys.argv[2])
