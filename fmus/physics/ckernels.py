"""The C backend of the physics kernels: kernels.py's entry points, computed by ckernels.c.

Importing this module compiles ckernels.c if its library is not in the cache yet (cbuild.py:
once per machine and C source version, well under a second) and loads it with ctypes; it
raises cbuild.CompileError when there is no compiler or the compile fails (_jit.py then falls
back to numba, saying why).  The functions below take and return what kernels.py's do (NumPy
float64 arrays in, each call allocating only its result); they hand the C code pointers to the
arrays' data.  Arrays must be float64 and contiguous, as every caller's are (anything else is
converted first, at a cost).
"""
from __future__ import annotations

import ctypes
from ctypes import c_double, c_int, c_void_p

import numpy as np

from . import cbuild
from . import params as P
from . import path as path_

_F8 = np.dtype(np.float64)
_N_CLOSED, _N_STATE = 15, 13
N_OUTPUTS = 30     # len(closed_loop.OUTPUTS), as kernels.N_OUTPUTS
N_CONTRACT = 12    # len(split.CONTRACT_OUTPUTS)
PF_TYPE_I = 1


def layout() -> tuple[int, ...]:
    """The Python side of ckernels.c's LAYOUT (same order): the constants the C code hard-codes."""
    return (P.VZB, P.PC1, P.PZ0, P.CKE, P.CVL, P.CKAPPA, path_.HELIX, path_.WAYPOINTS, path_.PL_Z0, path_.PL_PIECES,
            path_.PS0, path_.PLEG, path_.PIECE, path_.KIND_LINE, path_.KIND_ARC, path_.KIND_RAMP, path_.SP_N,
            path_.SP_BREAKS, PF_TYPE_I, _N_CLOSED, _N_STATE, N_OUTPUTS, N_CONTRACT, len(path_.GL_NODES))


def _load() -> ctypes.CDLL:
    lib_path, _ = cbuild.build()
    lib = ctypes.CDLL(str(lib_path))
    n = lib.cpf_layout(None, 0)
    got = (c_int * n)()
    lib.cpf_layout(got, n)
    if list(got) != list(layout()):
        raise RuntimeError(f"ckernels.c's layout {list(got)} differs from params.py/path.py's {list(layout())}")
    d, i, p = c_double, c_int, c_void_p
    signatures = {
        "cpf_set_gl": [p, p],
        "cpf_closed_loop_advance": [p, p, d, d, i, i, p, p, p, p, p, p],
        "cpf_closed_loop_outputs": [p, d, p, p, p, p, p],
        "cpf_vehicle_advance": [p, p, d, d, d, d, d, i, p, d, d, d, p],
        "cpf_state_control": [p, d, p, p, p, p],
        "cpf_target_advance": [d, d, p, d, d, i, p, p, p, p],
        "cpf_true_errors": [p, d, p, p],
    }
    for name, argtypes in signatures.items():
        fn = getattr(lib, name)
        fn.argtypes, fn.restype = argtypes, None
    nodes, weights = (c_double * 8)(*path_.GL_NODES), (c_double * 8)(*path_.GL_WEIGHTS)
    lib.cpf_set_gl(nodes, weights)  # the very rule path.py and path_kernels.py use
    return lib


_lib = _load()
_advance, _outputs = _lib.cpf_closed_loop_advance, _lib.cpf_closed_loop_outputs
_vehicle, _control = _lib.cpf_vehicle_advance, _lib.cpf_state_control
_target, _errors = _lib.cpf_target_advance, _lib.cpf_true_errors
_frombuffer, _addressof = np.frombuffer, ctypes.addressof
_ClosedBuf, _VehicleBuf = c_double * (_N_CLOSED + N_OUTPUTS), c_double * (_N_STATE + N_CONTRACT)
_Out30, _Out8, _Out5, _Out2 = c_double * N_OUTPUTS, c_double * 8, c_double * 5, c_double * 2

# Data addresses.  `a.ctypes.data` costs ~1 us a call; a writable array's buffer ~0.3 us
# (ctypes' from_buffer, which also refuses a non-contiguous one); a lookup ~0.1 us.  The
# parameter arrays (vehicle, path, gains) come back at every call: their addresses are kept,
# id -> (array, address), holding the array so its id is not reused (and its buffer not
# resized: numpy refuses to resize a referenced array) while it is here.
# Every instance of an FMU in a process shares this module, so the bound is per process: four
# arrays per vehicle, a 100-vehicle fleet 400 (at 64 the cache was emptied all the time and
# every call paid the full check, ~9 us a vehicle-step: benchmarks/scaling.py).
_params: dict[int, tuple[np.ndarray, int]] = {}
_PARAMS_MAX = 1 << 14
_char_view = ctypes.c_char.from_buffer


def _checked(a, n: int) -> int:
    """The address of a's data after the full check (read-only arrays end up here too)."""
    if not (type(a) is np.ndarray and a.dtype == _F8 and a.ndim == 1 and a.flags.c_contiguous):
        raise TypeError(f"expected a contiguous 1-d float64 array, got {type(a).__name__} "
                        f"{getattr(a, 'dtype', '')} {getattr(a, 'shape', '')}")
    if a.shape[0] < n:
        raise ValueError(f"expected at least {n} values, got {a.shape[0]}")
    return a.ctypes.data


def _addr(a, n: int) -> int:
    """The address of the data of a, a contiguous 1-d float64 array of at least n values (as every
    caller passes: a converted copy would not outlive this call)."""
    if type(a) is np.ndarray and a.dtype is _F8 and a.ndim == 1 and a.shape[0] >= n:
        try:
            return _addressof(_char_view(a))
        except (TypeError, ValueError, BufferError):
            pass  # read-only, or not contiguous
    return _checked(a, n)


def _ptr(a, n: int) -> int:
    """_addr of a parameter array, remembered."""
    hit = _params.get(id(a))
    if hit is not None and hit[0] is a:
        return hit[1]
    address = _checked(a, n)
    if len(_params) >= _PARAMS_MAX:
        _params.clear()
    _params[id(a)] = (a, address)
    return address


def closed_loop_advance(y, v_r, dt, n_sub, pf_type, vp_plant, vp_model, pp, cp, env):
    """(y after n_sub RK4 sub-steps of size dt, the outputs there): kernels.closed_loop_advance."""
    buf = _ClosedBuf()
    _advance(_addr(y, _N_CLOSED), buf, v_r, dt, n_sub, pf_type, _ptr(vp_plant, P.N_VEHICLE_ARRAY),
             _ptr(vp_model, P.N_VEHICLE_ARRAY), _ptr(pp, 1), _ptr(cp, P.N_CONTROL), _addr(env, 6),
             _addressof(buf) + 8 * _N_CLOSED)
    return _frombuffer(buf, _F8, _N_CLOSED), _frombuffer(buf, _F8, N_OUTPUTS, 8 * _N_CLOSED)


def closed_loop_stepper(dt, n_sub, pf_type, vp_plant, vp_model, pp, cp, env):
    """closed_loop_advance with everything but (y, v_r) bound: a function (y, v_r) -> (y after the
    step, its outputs as a list).  The parameters' addresses are found once (the closure holds
    the arrays), and the state and outputs go to two buffers in turn whose NumPy views exist
    already: a step costs the C call and no allocation.  The y it returns stays valid until the
    call after next (what an FMU keeps: its state, and the previous one for a failed step)."""
    fixed = (pf_type, _checked(vp_plant, P.N_VEHICLE_ARRAY), _checked(vp_model, P.N_VEHICLE_ARRAY),
             _checked(pp, 1), _checked(cp, P.N_CONTROL), _checked(env, 6))
    held = (vp_plant, vp_model, pp, cp, env)   # alive while the stepper is
    bufs = (_ClosedBuf(), _ClosedBuf())
    addrs = tuple(_addressof(b) for b in bufs)
    views = tuple((_frombuffer(b, _F8, _N_CLOSED), _frombuffer(b, _F8, N_OUTPUTS, 8 * _N_CLOSED)) for b in bufs)
    turn = [0]
    advance, out_at = _advance, 8 * _N_CLOSED

    def step(y, v_r):
        i = turn[0] = 1 - turn[0]
        state, out = views[i]
        mine = views[1 - i][0]
        source = addrs[1 - i] if y is mine else _addr(y, _N_CLOSED)
        advance(source, addrs[i], v_r, dt, n_sub, *fixed, addrs[i] + out_at)
        return state, out.tolist()
    step.held = held
    return step


def closed_loop_outputs(y, v_r, vp_model, pp, cp, env):
    out = _Out30()
    _outputs(_addr(y, _N_CLOSED), v_r, _ptr(vp_model, P.N_VEHICLE_ARRAY), _ptr(pp, 1), _ptr(cp, P.N_CONTROL),
             _addr(env, 6), out)
    return _frombuffer(out, _F8)


def vehicle_advance(x, u1, u2x, u2y, u2z, dt, n_sub, vp, cur_n, cur_e, cur_d):
    """(x after the RK4 sub-steps, its 12 contract outputs): kernels.vehicle_advance."""
    buf = _VehicleBuf()
    _vehicle(_addr(x, _N_STATE), buf, u1, u2x, u2y, u2z, dt, n_sub, _ptr(vp, P.N_VEHICLE_ARRAY), cur_n, cur_e, cur_d,
             _addressof(buf) + 8 * _N_STATE)
    return _frombuffer(buf, _F8, _N_STATE), _frombuffer(buf, _F8, N_CONTRACT, 8 * _N_STATE)


def state_control(x, gamma, vp, pp, cp):
    """[force_x, torque_x, torque_y, torque_z, alpha3, e_x, e_y, e_z]: kernels.state_control."""
    out = _Out8()
    _control(_addr(x, _N_STATE), gamma, _ptr(vp, P.N_VEHICLE_ARRAY), _ptr(pp, 1), _ptr(cp, P.N_CONTROL), out)
    return _frombuffer(out, _F8)


def target_advance(gamma, eta, x, v_r, dt, n_sub, vp, pp, cp):
    """(gamma, eta) of the Type I target, the vehicle held at x: kernels.target_advance."""
    ge = _Out2()
    _target(gamma, eta, _addr(x, _N_STATE), v_r, dt, n_sub, _ptr(vp, P.N_VEHICLE_ARRAY), _ptr(pp, 1),
            _ptr(cp, P.N_CONTROL), ge)
    return ge[0], ge[1]


def true_errors(x, gamma, pp):
    """[e_x, e_y, e_z, cross_track, path_leg]: kernels.true_errors."""
    out = _Out5()
    _errors(_addr(x, _N_STATE), gamma, _ptr(pp, 1), out)
    return _frombuffer(out, _F8)
