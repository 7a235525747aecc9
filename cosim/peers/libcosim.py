"""libcosim (OSP, libcosimpy) as a host of our FMUs: a direct system or an .ssp package."""
from __future__ import annotations

import ctypes
import time
from pathlib import Path

NS_PER_S = 1_000_000_000


def step_ns(step: float) -> int:
    """libcosim counts time in whole nanoseconds."""
    ns = round(step * NS_PER_S)
    if ns <= 0 or abs(ns / NS_PER_S - step) > 1e-12 * max(1.0, step):
        raise ValueError(f"step {step!r} s is not a whole number of nanoseconds")
    return ns


def run(source, record: list[tuple[str, str]], step: float, n_steps: int, timing: dict | None = None) -> dict:
    """Run a direct system (cosim.peers.direct) or an .ssp package in libcosim's fixed-step
    master for `n_steps` of `step`; returns "instance.variable" -> the n_steps + 1 values of a
    recorded Real (row 0 after initialisation).  `timing` gets "steps_s": the seconds of steps
    2..n_steps (the first also initialises), recording by libcosim's observer included."""
    from libcosimpy.CosimEnums import CosimVariableType
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver
    from libcosimpy._internal import get_last_error_message

    from .direct import DirectSystem
    log_output_level(CosimLogLevel.ERROR)
    ns = step_ns(step)
    if isinstance(source, DirectSystem):
        ex, keep = _execution(source, ns)
    else:
        ex, keep = CosimExecution.from_ssp_file(str(Path(source).resolve()), step_size=ns), ()
    index = {info.name.decode(): info.index for info in ex.slave_infos()}
    refs = {}
    for name in dict.fromkeys(inst for inst, _ in record):
        refs[name] = {v.name.decode(): v.reference for v in ex.slave_variables(index[name])}
    series = CosimObserver.create_time_series(buffer_size=n_steps + 1)
    ex.add_observer(series)
    for inst, var in record:
        series.start_time_series(index[inst], refs[inst][var], CosimVariableType.REAL)
    started = None
    for k in range(n_steps):
        if not ex.step():
            raise RuntimeError(f"libcosim step {k}: {get_last_error_message()}")
        if k == 0:
            started = time.perf_counter()
    if timing is not None and started is not None:
        timing["steps_s"] = time.perf_counter() - started
    out = {f"{inst}.{var}": _samples(series, index[inst], refs[inst][var], n_steps + 1) for inst, var in record}
    del series, ex, keep
    return out


def _execution(system, ns: int):
    from libcosimpy.CosimEnums import CosimVariableType
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimSlave import CosimLocalSlave
    from libcosimpy._internal import get_last_error_message

    ex = CosimExecution.from_step_size(ns)
    slaves, index, refs = [], {}, {}
    for inst in system.instances:
        slave = CosimLocalSlave(fmu_path=str(Path(inst.fmu).resolve()), instance_name=inst.name)
        index[inst.name] = ex.add_local_slave(slave) if slave.ptr() else -1
        if index[inst.name] < 0:
            raise RuntimeError(f"libcosim cannot load {inst.fmu}: {get_last_error_message()}")
        slaves.append(slave)
        refs[inst.name] = {v.name.decode(): (v.reference, CosimVariableType(v.type))
                           for v in ex.slave_variables(index[inst.name])}
    initial = {CosimVariableType.REAL: ex.real_initial_value, CosimVariableType.INTEGER: ex.integer_initial_value,
               CosimVariableType.BOOLEAN: ex.boolean_initial_value, CosimVariableType.STRING: ex.string_initial_value}
    for inst in system.instances:
        for name, (_, value) in inst.start.items():
            ref, kind = refs[inst.name][name]
            if not initial[kind](index[inst.name], ref, value):
                raise RuntimeError(f"libcosim: start value of {inst.name}.{name}: {get_last_error_message()}")
    connect = {CosimVariableType.REAL: ex.connect_real_variables,
               CosimVariableType.INTEGER: ex.connect_integer_variables,
               CosimVariableType.BOOLEAN: ex.connect_boolean_variables,
               CosimVariableType.STRING: ex.connect_string_variables}
    for c in system.connections:
        (src, kind), (dst, _) = refs[c.src][c.src_var], refs[c.dst][c.dst_var]
        if connect[kind](index[c.src], src, index[c.dst], dst) != 0:   # the C call's status, 0 = success
            raise RuntimeError(f"libcosim: connection {c.src}.{c.src_var} -> {c.dst}.{c.dst_var}: "
                               f"{get_last_error_message()}")
    return ex, slaves


def _samples(series, index: int, ref: int, m: int) -> list[float]:
    """libcosimpy 0.0.6's time_series_real_samples drops the last sample (it trims by counting
    step numbers equal to 0): read through the C function."""
    from libcosimpy._internal import libcosimc
    get = libcosimc()["cosim_observer_slave_get_real_samples"]
    get.restype = ctypes.c_int64
    get.argtypes = [ctypes.c_void_p, ctypes.c_int, ctypes.c_uint32, ctypes.c_int64, ctypes.c_size_t,
                    ctypes.c_double * m, ctypes.c_int64 * m, ctypes.c_int64 * m]
    values, steps, times = (ctypes.c_double * m)(), (ctypes.c_int64 * m)(), (ctypes.c_int64 * m)()
    got = get(ctypes.cast(series.ptr(), ctypes.c_void_p), index, ref, 0, m, values, steps, times)
    if got != m:
        raise RuntimeError(f"libcosim time series of slave {index}, reference {ref}: {got} samples, expected {m}")
    return list(values)
