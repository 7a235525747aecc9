"""Where one FMI call into a pythonfmu FMU goes, layer by layer (a benchmark part).

A paper-scenario step makes 18 FMI calls (per vehicle: CpfAuv fmi2GetReal, fmi2SetReal,
fmi2DoStep; CpfCoordination the same). This script takes the master's own instances after
`Master.setup()` and one step (as benchmarks/step_floor.py does) and times ONE call of each, in
one run, through each layer (us per call, best of --repeat, the bare loop subtracted):

1. our layer: the master's getter / setter closures and `do_step` (cosim/fmi/fmi2.py);
2. the raw ctypes call: the same fmi2 function pointer with our buffers; 2' the same pointer
   loaded through `ctypes.PyDLL`, which keeps the GIL held across the call;
3. the FMU's Python alone: the very slave object pythonfmu's C++ keeps (found with `gc`: the
   FMU class's instance whose `instance_name` is ours), its get_real / set_real / do_step
   called from Python with the same arguments;
4. the ctypes floor: a no-op C function with the same signature and the same ctypes
   arguments, from a tiny .so compiled with cc into a temporary folder (and libc `labs`).

Derived: our layer's Python (1 - 2), pythonfmu's C++ wrapper + GIL (2 - 3 - 4), the FMU's Python
(3), the GIL hand-off (2 - 2'). The crossing is isolated twice: fmi2GetReal with 0, 1 and all
of CpfAuv's value references, and pythonfmu 0.7.0's own C++ path (PySlaveInstance::GetReal,
SetReal, Step and clearLogBuffer in src/pythonfmu/PySlaveInstance.cpp of NTNU-IHB/PythonFMU,
the source of the export library in the wheel) rebuilt in that .so and driven on the same
slave object, then with the changes proposed below one by one. A step's 18 calls in the master's
order are timed through each layer too (the per-call figures are hot loops of one call), and a
cProfile of each raw call shows what the FMUs' Python does in it.

What costs and what would remove it (pythonfmu 0.7.0's src/pythonfmu/PySlaveInstance.cpp read;
figures of one run on 2 shared cores, docs/performance.md "The per-call cost of a pythonfmu FMU"):
outside the doStep physics a call costs 1.2-1.7 us beyond the FMU's own Python, of which the
C++ wrapper 0.6-1.3 us, ctypes 0.3 us and our layer 0.05-0.4 us. Every PySlaveInstance call
goes through `py_safe_run` (PyGILState_Ensure / Release: with ctypes having let the GIL go,
a hand-off there and back; measured 0.04-0.15 us, not the cost), builds a list element by element
with `Py_BuildValue("i")` / `("d")`, calls `PyObject_CallMethod(pInstance_, "get_real", "O",
vrs)` (the name made a str, the bound method created and the arguments parsed from a format,
every call) and ends in `clearLogBuffer()`, which builds the str objects "msg", "category",
"status" with Py_BuildValue and slices the queue even when it is empty. The rebuilt copy of
that path times within 0.1 us of the real call (get, set, the law's doStep); a patch we could propose upstream (bound
methods looked up once in `initialize()` and called with `PyObject_CallOneArg` /
`PyObject_Vectorcall`, values made with PyLong_FromUnsignedLong / PyFloat_FromDouble, the log
drained only when `PyList_GET_SIZE(pMessages_) > 0`) takes 0.35-0.85 us off a call, 11-12
us off a step's 18 calls (16-20%); reusing the value-reference tuple adds next to nothing.
Calling through PyDLL (GIL held) saves 0.1 us a call. The rest is the FMUs' Python (0.06-1.2
us a get/set, CpfAuv's doStep 9.5 us of which the C kernel 3.7): fewer calls (an AUV FMU with
its law: 3 calls a vehicle, not 6) save the ~1.4 us overhead of each call dropped; a C FMU
over fmus/physics/ckernels.c would cost the ctypes floor plus the kernel per call.

    .venv/bin/python benchmarks/fmi_call.py [--scenario scenarios/paper-fig5.toml] [--build-dir DIR]
        [--calls 1000] [--steps 100] [--repeat 40] [--no-profile]
"""
from __future__ import annotations

import argparse
import cProfile
import ctypes
import gc
import os
import pstats
import shutil
import subprocess
import sys
import sysconfig
import tempfile
import time
from ctypes import c_double, c_int, c_size_t, c_uint, c_void_p, py_object
from itertools import repeat as _repeat
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from cosim.exit import before_loading_fmus, hard_exit  # noqa: E402

before_loading_fmus()

from benchmarks.step_floor import silent_master  # noqa: E402
from cosim.engine.master import Master  # noqa: E402
from cosim.run import load_run  # noqa: E402

# The floor functions and pythonfmu 0.7.0's call path (PySlaveInstance.cpp) as C, levels:
# 0 as pythonfmu does it; 1 + bound method looked up once, vectorcall, no format strings;
# 2 + the log queue drained only when it holds messages; 3 + the value-reference tuple reused.
C_SOURCE = r"""
#include <Python.h>
#include <string.h>
#define VR_CACHE 64

int noop_get(void *c, const unsigned *vr, size_t n, double *v) { return 0; }
int noop_step(void *c, double t, double h, int flag) { return 0; }
int noop_pf_get(void *a, void *b, void *c, int l, void *cache, const unsigned *vr, size_t n, double *v) { return 0; }
int noop_pf_step(void *a, void *b, void *c, int l, double t, double h) { return 0; }
int gil_only(void *c, const unsigned *vr, size_t n, double *v) {
    PyGILState_STATE g = PyGILState_Ensure(); PyGILState_Release(g); return 0;
}

/* PySlaveInstance::clearLogBuffer without the FMI logger (the queue is empty here) */
static void clear_log(PyObject *messages, int level) {
    if (level >= 2 && (messages == NULL || !PyList_Check(messages) || PyList_GET_SIZE(messages) == 0))
        return;
    PyObject *m = Py_BuildValue("s", "msg"), *c = Py_BuildValue("s", "category"), *s = Py_BuildValue("s", "status");
    if (messages != NULL && PyList_Check(messages)) {
        Py_ssize_t size = PyList_Size(messages);
        for (Py_ssize_t i = 0; i < size; i++) {
            PyObject *msg = PyList_GetItem(messages, i);
            Py_XDECREF(PyObject_GetAttr(msg, m)); Py_XDECREF(PyObject_GetAttr(msg, c));
            Py_XDECREF(PyObject_GetAttr(msg, s));
        }
        PyList_SetSlice(messages, 0, size, NULL);
    }
    Py_DECREF(m); Py_DECREF(c); Py_DECREF(s);
}

/* level 3: the tuple of the last value references of this call site (a member of PySlaveInstance
   upstream, one per FMI function), reused while the array is the same */
typedef struct { PyObject *last; size_t n; unsigned vr[VR_CACHE]; } vr_cache;

static PyObject *vr_tuple(vr_cache *cache, const unsigned *vr, size_t n, int level) {
    if (level >= 3 && cache->last != NULL && n == cache->n && memcmp(vr, cache->vr, n * sizeof(unsigned)) == 0) {
        Py_INCREF(cache->last); return cache->last;
    }
    PyObject *t = PyTuple_New(n);
    for (size_t i = 0; i < n; i++) PyTuple_SET_ITEM(t, i, PyLong_FromUnsignedLong(vr[i]));
    if (level >= 3 && n <= VR_CACHE) {
        Py_XDECREF(cache->last); cache->last = t; Py_INCREF(t);
        memcpy(cache->vr, vr, n * sizeof(unsigned)); cache->n = n;
    }
    return t;
}

int pf_get(PyObject *inst, PyObject *meth, PyObject *messages, int level, vr_cache *cache,
           const unsigned *vr, size_t nvr, double *values) {
    PyGILState_STATE g = PyGILState_Ensure();
    PyObject *refs;
    if (level == 0) {
        PyObject *vrs = PyList_New(nvr);
        for (size_t i = 0; i < nvr; i++) PyList_SetItem(vrs, i, Py_BuildValue("i", vr[i]));
        refs = PyObject_CallMethod(inst, "get_real", "O", vrs);
        Py_DECREF(vrs);
    } else {
        PyObject *vrs;
        if (level >= 3) vrs = vr_tuple(cache, vr, nvr, level);
        else {
            vrs = PyList_New(nvr);
            for (size_t i = 0; i < nvr; i++) PyList_SET_ITEM(vrs, i, PyLong_FromUnsignedLong(vr[i]));
        }
        refs = PyObject_CallOneArg(meth, vrs);
        Py_DECREF(vrs);
    }
    if (refs == NULL) { PyErr_Clear(); PyGILState_Release(g); return 3; }
    for (size_t i = 0; i < nvr; i++) values[i] = PyFloat_AsDouble(PyList_GetItem(refs, i));
    Py_DECREF(refs);
    clear_log(messages, level);
    PyGILState_Release(g);
    return 0;
}

int pf_set(PyObject *inst, PyObject *meth, PyObject *messages, int level, vr_cache *cache,
           const unsigned *vr, size_t nvr, const double *values) {
    PyGILState_STATE g = PyGILState_Ensure();
    PyObject *f;
    if (level == 0) {
        PyObject *vrs = PyList_New(nvr), *refs = PyList_New(nvr);
        for (size_t i = 0; i < nvr; i++) {
            PyList_SetItem(vrs, i, Py_BuildValue("i", vr[i]));
            PyList_SetItem(refs, i, Py_BuildValue("d", values[i]));
        }
        f = PyObject_CallMethod(inst, "set_real", "(OO)", vrs, refs);
        Py_DECREF(vrs); Py_DECREF(refs);
    } else {
        PyObject *args[2];
        if (level >= 3) args[0] = vr_tuple(cache, vr, nvr, level);
        else {
            args[0] = PyList_New(nvr);
            for (size_t i = 0; i < nvr; i++) PyList_SET_ITEM(args[0], i, PyLong_FromUnsignedLong(vr[i]));
        }
        args[1] = PyList_New(nvr);
        for (size_t i = 0; i < nvr; i++) PyList_SET_ITEM(args[1], i, PyFloat_FromDouble(values[i]));
        f = PyObject_Vectorcall(meth, args, 2, NULL);
        Py_DECREF(args[0]); Py_DECREF(args[1]);
    }
    if (f == NULL) { PyErr_Clear(); PyGILState_Release(g); return 3; }
    Py_DECREF(f);
    clear_log(messages, level);
    PyGILState_Release(g);
    return 0;
}

int pf_step(PyObject *inst, PyObject *meth, PyObject *messages, int level, double t, double h) {
    PyGILState_STATE g = PyGILState_Ensure();
    PyObject *f;
    if (level == 0) {
        f = PyObject_CallMethod(inst, "do_step", "(dd)", t, h);
    } else {
        PyObject *args[2] = {PyFloat_FromDouble(t), PyFloat_FromDouble(h)};
        f = PyObject_Vectorcall(meth, args, 2, NULL);
        Py_DECREF(args[0]); Py_DECREF(args[1]);
    }
    if (f == NULL) { PyErr_Clear(); PyGILState_Release(g); return 3; }
    int ok = PyObject_IsTrue(f);
    Py_DECREF(f);
    clear_log(messages, level);
    PyGILState_Release(g);
    return ok ? 0 : 2;
}
"""

LEVELS = ("as in pythonfmu 0.7.0 (PySlaveInstance.cpp)", "+ bound method cached, vectorcall",
          "+ log strings only when the queue has messages", "+ value-reference tuple reused")
OPS = {"get": "get_real", "set": "set_real", "step": "do_step"}   # FMI call -> the slave's method
MODELS = ("CpfAuv", "CpfCoordination")


def _compile(tmp: Path) -> ctypes.CDLL | None:
    cc = os.environ.get("CC") or shutil.which("cc") or shutil.which("gcc")
    if cc is None:
        return None
    src, lib = tmp / "fmi_call_floor.c", tmp / "libfmicallfloor.so"
    src.write_text(C_SOURCE)
    done = subprocess.run([cc, "-O2", "-shared", "-fPIC", f"-I{sysconfig.get_paths()['include']}",
                           str(src), "-o", str(lib)], capture_output=True, text=True)
    if done.returncode:
        print(f"(no floor library: {cc} failed: {done.stderr.strip()[:300]})", file=sys.stderr)
        return None
    return ctypes.CDLL(str(lib))


def _closure(fn) -> dict:
    return dict(zip(fn.__code__.co_freevars, (c.cell_contents for c in fn.__closure__)))


def _slave(instance):
    """The Python object pythonfmu's C++ keeps for `instance` (pInstance_ of PySlaveInstance)."""
    ident, name = instance.model.model_identifier, instance.name
    found = [o for o in gc.get_objects()
             if type(o).__name__ == ident and getattr(o, "instance_name", None) == name]
    if len(found) != 1:
        raise RuntimeError(f"{len(found)} pythonfmu slave objects named {name!r} of class {ident}")
    return found[0]


_LOOPS: dict[int, object] = {}


def _loop(arity: int):
    """run(n, f, *args): seconds for n calls of f(*args), the arguments passed as locals."""
    if arity not in _LOOPS:
        names = ", ".join(f"a{i}" for i in range(arity))
        src = (f"def run(n, f{', ' if arity else ''}{names}):\n    t = perf_counter()\n"
               f"    for _ in repeat(None, n):\n        f({names})\n    return perf_counter() - t\n")
        space = {"perf_counter": time.perf_counter, "repeat": _repeat}
        exec(compile(src, "<timing loop: the ctypes call and pythonfmu's C++>", "exec"), space)
        _LOOPS[arity] = space["run"]
    return _LOOPS[arity]


def _bare_loop(n: int) -> float:
    t = time.perf_counter()
    for _ in _repeat(None, n):
        pass
    return time.perf_counter() - t


def _instance_cases(master: Master, name: str, floor, t: float, h: float) -> dict:
    """{(op, layer): (f, args)} for one instance: its read, write and doStep in every layer."""
    inst, slave = master.instances[name], _slave(master.instances[name])
    read = {r[0]: r[2] for r in master._reads + list(master._ft_reads.values())}[name]
    pick, write, _ = master._inputs[name]
    values = pick(master._vals) + master._received[name]
    g, s = _closure(read), _closure(write)
    s["buf"][:] = values
    pydll = ctypes.PyDLL(inst._fmu.dll._name)   # the same library (dlopen: the same handle)
    step_fn, comp = inst._bare("fmi2DoStep")
    ct, ch = c_double(t), c_double(h)
    get_args, set_args, step_args = (g["comp"], g["vr"], g["n"], g["out"]), (s["comp"], s["vr"], s["n"], s["buf"]), \
        (comp, ct, ch, 1)
    cases = {("get", 1): (read, ()), ("get", 2): (g["get"], get_args),
             ("get", "2'"): (pydll.fmi2GetReal, get_args), ("get", 3): (slave.get_real, (list(g["vr"]),)),
             ("set", 1): (write, (values,)), ("set", 2): (s["set_"], set_args),
             ("set", "2'"): (pydll.fmi2SetReal, set_args), ("set", 3): (slave.set_real, (list(s["vr"]), list(values))),
             ("step", 1): (inst.do_step, (t, h)), ("step", 2): (step_fn, step_args),
             ("step", "2'"): (pydll.fmi2DoStep, step_args), ("step", 3): (slave.do_step, (t, h))}
    if floor is not None:
        cases.update({("get", 4): (floor.noop_get, get_args), ("set", 4): (floor.noop_get, set_args),
                      ("step", 4): (floor.noop_step, step_args)})
        pslave, msgs = py_object(slave), py_object(slave._get_log_queue())
        meth = {op: py_object(getattr(slave, m)) for op, m in OPS.items()}
        caches = {op: (ctypes.c_char * 1024)() for op in ("get", "set")}   # vr_cache, zeroed
        tail = {"get": (caches["get"], *get_args[1:]), "set": (caches["set"], *set_args[1:]), "step": (ct, ch)}
        fn = {"get": floor.pf_get, "set": floor.pf_set, "step": floor.pf_step}
        for op in OPS:
            cases[op, "pf_floor"] = (floor.noop_pf_step if op == "step" else floor.noop_pf_get,
                                     (pslave, meth[op], msgs, c_int(0), *tail[op]))
            for level in range(len(LEVELS)):
                cases[op, f"pf{level}"] = (fn[op], (pslave, meth[op], msgs, c_int(level), *tail[op]))
    if inst.model.model_identifier == "CpfAuv":   # the crossing with 0, 1 and all value references
        for k in (0, 1, len(g["vr"])):
            vr = (c_uint * max(k, 1))(*list(g["vr"])[:k])
            cases[f"get{k}", 2] = (g["get"], (g["comp"], vr, c_size_t(k), g["out"]))
            cases[f"get{k}", 3] = (slave.get_real, (list(g["vr"])[:k],))
            if floor is not None:
                cases[f"get{k}", 4] = (floor.noop_get, (g["comp"], vr, c_size_t(k), g["out"]))
    return cases


def _kernel_case(slave, h: float):
    """(f, args): CpfAuv's C kernel of one do_step (cpf_closed_loop_advance of
    fmus/physics/ckernels.c, the RK4 sub-steps and the outputs) on the slave's state, through a
    ctypes function without argtypes given ctypes objects; None when the FMU runs other kernels."""
    try:
        advance = slave._steppers.get(h) or slave._stepper(h)
        cell = _closure(advance)
        p = c_void_p
        if "fixed" in cell:   # ckernels.closed_loop_stepper: the parameters' addresses bound once
            ck = sys.modules[advance.__module__]
            pf_type, *addresses = cell["fixed"]
            buf = ck._ClosedBuf()
            args = (p(ck._addr(slave._y, ck._N_CLOSED)), buf, c_double(float(slave.v_r)), c_double(cell["dt"]),
                    c_int(cell["n_sub"]), c_int(pf_type), *(p(a) for a in addresses),
                    p(ctypes.addressof(buf) + 8 * ck._N_CLOSED))
            return ck._lib["cpf_closed_loop_advance"], args   # a new function object: no argtypes
        ck = sys.modules[cell["closed_loop_advance"].__module__]
        if not ck.__name__.endswith(".ckernels"):
            return None
        pf_type, vp_plant, vp_model, pp, cp, env = cell["args"]
        buf = ck._ClosedBuf()
        fn = ck._lib["cpf_closed_loop_advance"]   # a new function object: no argtypes
        args = (p(ck._addr(slave._y, ck._N_CLOSED)), buf, c_double(float(slave.v_r)), c_double(cell["dt"]),
                c_int(cell["n"]), c_int(pf_type), p(ck._ptr(vp_plant, ck.P.N_VEHICLE_ARRAY)),
                p(ck._ptr(vp_model, ck.P.N_VEHICLE_ARRAY)), p(ck._ptr(pp, 1)), p(ck._ptr(cp, ck.P.N_CONTROL)),
                p(ck._addr(env, 6)), p(ctypes.addressof(buf) + 8 * ck._N_CLOSED))
        return fn, args
    except (AttributeError, KeyError, TypeError, ValueError) as exc:
        print(f"(no kernel row: {type(exc).__name__}: {exc})", file=sys.stderr)
        return None


def _cases(master: Master, floor) -> tuple[dict, dict, dict]:
    """Every instance's cases; the cases of the first CpfAuv and CpfCoordination as
    {(model, op, layer): (f, args)} (and the floor's), and those instances' names."""
    master.step_once(0)   # real values in the buffers and the slaves
    h = master.options.step
    every = {name: _instance_cases(master, name, floor, h, h) for name in master.instances}
    cases, names = {}, {}
    for model in MODELS:
        name = next(n for n, i in master.instances.items() if i.model.model_identifier == model)
        names[model] = name
        cases.update({(model, *key): case for key, case in every[name].items()})
    kernel = _kernel_case(_slave(master.instances[names["CpfAuv"]]), h)
    if kernel is not None:
        cases["CpfAuv", "kernel", "c"] = kernel
    if floor is not None:
        cases["floor", "labs", 4] = (ctypes.CDLL(None).labs, (ctypes.c_long(-3),))
        cases["floor", "noop", 4] = (floor.noop_get, (None, None, c_size_t(0), None))
        cases["floor", "gil", 4] = (floor.gil_only, (None, None, c_size_t(0), None))
    return cases, names, every


def _step_loop(calls: list, steps: int) -> float:
    """Seconds for `steps` steps of `calls` [(f, args)] in their order."""
    t = time.perf_counter()
    for _ in _repeat(None, steps):
        for f, args in calls:
            f(*args)
    return time.perf_counter() - t


def measure(master: Master, floor, calls: int, repeat: int, steps: int) -> tuple[dict, dict, float, dict]:
    """us per call of every case and us per step of a step's calls in each layer, best of
    `repeat` rounds (cases interleaved), the bare loop subtracted from the single calls."""
    cases, names, every = _cases(master, floor)
    # a step in the master's order (as step_floor.fmi_calls): every read, every input, every doStep
    order = [name for name in master.instances]
    layers = [layer for layer in (1, 2, "2'", 3, *(f"pf{level}" for level in range(len(LEVELS))))
              if all((op, layer) in every[n] for n in order for op in OPS)]
    in_step = {layer: [every[n][op, layer] for op in OPS for n in order] for layer in layers}
    best = {k: float("inf") for k in cases}
    best_step = {layer: float("inf") for layer in layers}
    bare = float("inf")
    for f, args in cases.values():   # warm every path (plans, caches) once
        _loop(len(args))(100, f, *args)
    for _ in range(repeat):
        bare = min(bare, _bare_loop(calls))
        for key, (f, args) in cases.items():
            best[key] = min(best[key], _loop(len(args))(calls, f, *args))
        for layer, seq in in_step.items():
            best_step[layer] = min(best_step[layer], _step_loop(seq, steps))
    loop_us = bare / calls * 1e6
    per_step = {layer: v / steps * 1e6 for layer, v in best_step.items()}
    per_step["n_calls"] = len(in_step[1])
    return {k: v / calls * 1e6 - loop_us for k, v in best.items()}, names, loop_us, per_step


def profile(master: Master, calls: int, say=print, top: int = 4) -> None:
    """cProfile of each raw ctypes call (layer 2), `calls` times: the Python the FMU runs in it
    (own time per FMI call; a ctypes call's time lands in its Python caller)."""
    cases, _, _ = _cases(master, None)
    say(f"cProfile of the raw calls ({calls} of each; own time, us per FMI call, profiler overhead included):")
    for model in MODELS:
        for op in OPS:
            f, args = cases[model, op, 2]
            prof = cProfile.Profile()
            prof.enable()
            _loop(len(args))(calls, f, *args)
            prof.disable()
            stats = pstats.Stats(prof).stats
            timing = [fn for fn in stats if fn[0].startswith("<timing loop")]
            loop = sum(stats[fn][2] for fn in timing)
            python = sum(st[2] for st in stats.values()) - loop
            rows = sorted(((tt, nc, fn) for fn, (_, nc, tt, _, _) in stats.items()
                           if fn not in timing and nc >= calls), reverse=True)
            say(f"  {model} {op}: Python {python / calls * 1e6:.2f}, outside it (ctypes, pythonfmu's C++) "
                f"{loop / calls * 1e6:.2f}\n    " + "; ".join(
                    f"{func if line == 0 else f'{func} ({Path(file).name}:{line})'} {tt / calls * 1e6:.2f}"
                    + (f" x{nc / calls:.0f}" if nc != calls else "")
                    for tt, nc, (file, line, func) in rows[:top]))


def report(us: dict, names: dict, loop_us: float, per_step: dict, calls: int, repeat: int, steps: int,
           say=print) -> None:
    cols = [(m, op) for m in MODELS for op in OPS]
    has = lambda layer: all((m, op, layer) in us for m, op in cols)  # noqa: E731

    def row(label, get):
        vals = [get(m, op) for m, op in cols]
        say(f"  {label:<46}" + "".join(f"{v:7.2f}" for v in vals) + f"{3 * sum(vals):9.1f}")

    say(f"one FMI call of a pythonfmu FMU, us per call ({calls} calls, best of {repeat}, "
        f"the bare loop's {loop_us * 1e3:.0f} ns subtracted)")
    say(f"  {'':<46}{'CpfAuv (' + names['CpfAuv'] + ')':^21}{'CpfCoord. (' + names['CpfCoordination'] + ')':^21}"
        f"{'x 3':>9}")
    say(f"  {'layer':<46}" + "".join(f"{op:>7}" for _, op in cols) + f"{'= 18':>9}")
    layers = [(1, "1 our layer (cosim/fmi/fmi2.py)"), (2, "2 raw ctypes call into the FMU"),
              ("2'", "2' the same, GIL held (ctypes.PyDLL)"), (3, "3 the slave's method from Python"),
              (4, "4 ctypes floor (no-op C, same arguments)")]
    for layer, label in layers:
        if has(layer):
            row(label, lambda m, op, layer=layer: us[m, op, layer])
    if ("floor", "labs", 4) in us:
        say(f"  {'   labs(c_long); a PyGILState pair (beyond no-op)':<46}{us['floor', 'labs', 4]:7.2f}"
            f"{us['floor', 'gil', 4] - us['floor', 'noop', 4]:7.2f}")
    if ("CpfAuv", "kernel", "c") in us:
        say(f"  {'   CpfAuv do_step: the C kernel alone':<46}{'':14}{us['CpfAuv', 'kernel', 'c']:7.2f}"
            "  (cpf_closed_loop_advance, ctypes objects)")
    f4 = (lambda m, op: us[m, op, 4]) if has(4) else (lambda m, op: 0.0)
    say("derived:")
    row("our layer's Python (1 - 2)", lambda m, op: us[m, op, 1] - us[m, op, 2])
    row("pythonfmu's C++ wrapper + GIL (2 - 3 - 4)", lambda m, op: us[m, op, 2] - us[m, op, 3] - f4(m, op))
    row("  of which the GIL hand-off (2 - 2')", lambda m, op: us[m, op, 2] - us[m, op, "2'"])
    row("the FMU's Python (3)", lambda m, op: us[m, op, 3])
    row("ctypes (4)", f4)
    rebuilt = None
    if has("pf0"):
        say("pythonfmu's C++ path rebuilt, on the same slave object, called like 2 (the 7-argument")
        say("ctypes floor of the rebuilt functions replaced by the real call's, 4):")
        rebuilt = lambda m, op, level: us[m, op, f"pf{level}"] - us[m, op, "pf_floor"] + us[m, op, 4]  # noqa: E731
        for level, label in enumerate(LEVELS):
            row(f"{label[:46]}", lambda m, op, level=level: rebuilt(m, op, level))
        row("saving per call (0.7.0 - all changes)", lambda m, op: rebuilt(m, op, 0) - rebuilt(m, op, len(LEVELS) - 1))
        row("the rebuilt 0.7.0 path - the real call (2)", lambda m, op: rebuilt(m, op, 0) - us[m, op, 2])
    ks = sorted(int(op[3:]) for m, op, layer in us if m == "CpfAuv" and op.startswith("get") and op != "get"
                and layer == 2)
    if ks:
        say(f"the crossing: CpfAuv fmi2GetReal with {' / '.join(map(str, ks))} value references")
        for layer, label in ((2, "raw ctypes call (2)"), (3, "get_real from Python (3)")):
            say(f"  {label:<46}" + "".join(f"{us['CpfAuv', f'get{k}', layer]:7.2f}" for k in ks))
        if all(("CpfAuv", f"get{k}", 4) in us for k in ks):
            say(f"  {'C++ -> Python crossing (2 - 3 - 4)':<46}" + "".join(
                f"{us['CpfAuv', f'get{k}', 2] - us['CpfAuv', f'get{k}', 3] - us['CpfAuv', f'get{k}', 4]:7.2f}"
                for k in ks))
    n = per_step["n_calls"]
    say(f"a step's {n} calls in the master's order (all reads, inputs, doSteps; {steps} steps, best of {repeat}), "
        "us per step:")
    labels = {1: "1 our layer", 2: "2 raw ctypes calls", "2'": "2' the same, GIL held (PyDLL)",
              3: "3 the slaves' methods from Python"}
    adjust = 3 * sum(us[m, op, "pf_floor"] - us[m, op, 4] for m, op in cols) if rebuilt else 0.0
    for layer, value in per_step.items():
        if layer == "n_calls":
            continue
        label = labels.get(layer) or f"rebuilt: {LEVELS[int(layer[2:])]}"
        say(f"  {label[:46]:<46}{value - (adjust if str(layer).startswith('pf') else 0.0):9.1f}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--scenario", type=Path, default=ROOT / "scenarios" / "paper-fig5.toml")
    ap.add_argument("--build-dir", type=Path, default=Path(os.environ.get("CPF_BUILD_DIR", ROOT / "build")))
    ap.add_argument("--calls", type=int, default=1000, help="calls per timing of one call (default 1000)")
    ap.add_argument("--steps", type=int, default=100, help="steps per timing of a step's calls (default 100)")
    ap.add_argument("--repeat", type=int, default=40, help="timings of each, interleaved, the best kept (default 40)")
    ap.add_argument("--no-profile", action="store_true", help="skip the cProfile part")
    args = ap.parse_args()
    build_dir = args.build_dir.resolve()
    fmus, models_by_name, scn, system = load_run(args.scenario, build_dir)
    models = {fmus[name]: model for name, model in models_by_name.items()}
    with tempfile.TemporaryDirectory(prefix="cpf-fmicall-") as tmp:
        floor = _compile(Path(tmp))
        master = silent_master(system, scn, build_dir, models)
        try:
            us, names, loop_us, per_step = measure(master, floor, args.calls, args.repeat, args.steps)
            report(us, names, loop_us, per_step, args.calls, args.repeat, args.steps)
            if not args.no_profile:
                profile(master, max(args.calls, 1000))
        finally:
            master.close()


if __name__ == "__main__":
    try:
        main()
    finally:
        sys.stdout.flush()
        hard_exit(0)
