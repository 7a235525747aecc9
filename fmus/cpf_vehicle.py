"""Our AUV's dynamics only, (7.1)-(7.2), as an FMI 2.0 co-simulation FMU (pythonfmu).

It satisfies the vehicle interface contract (docs/vehicle-contract.md) as it is:
inputs force_x, torque_x, torque_y, torque_z (the paper's u1 and u2, body frame FRD);
outputs x, y, z (NED), roll, pitch, yaw (ZYX, body -> NED), u, v, w, p, q, r (body).
Parameters: the vehicle's (the same names as CpfAuv's), init_x .. init_r, internal_step.

The forces are held over each communication step (zero-order hold) and the state is
integrated with fixed RK4 sub-steps no longer than internal_step, landing exactly on the
communication point; the quaternion is renormalised after every sub-step, as in CpfAuv.
No output depends on the inputs at the same instant (no direct feed-through).

Ocean current (off by default, fmus/physics/environment.py): current_speed, current_direction
and their Gauss-Markov sigmas, current_tau, current_seed; u, v, w are then relative to the
water (p' = R nu_r + v_c) and the outputs current_n, current_e give the current over the
coming step (beyond the contract's outputs).
"""
from __future__ import annotations

import math

import numpy as np
from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real
from pythonfmu.enums import Fmi2Status

from . import physics  # fmus.physics here, cpf_<tag>.physics in an FMU (fmus/bundle.py)
from .physics import split
from .cpf_fmu_support import (RUNTIME_NEEDS, FastRealGetters, guarded, integer_parameter, list_outputs, real_parameter,
                             register_parameters)

from_params = physics.params
env = physics.environment
CURRENT_OUTPUTS = (("current_n", "ocean current at the vehicle over the coming step, north [m/s]"),
                   ("current_e", "ocean current, east [m/s]"))
_sum = np.add.reduce   # a.sum() without its Python wrapper: the same reduction


class CpfVehicle(FastRealGetters, Fmi2Slave):
    author = "cpf-cosim"
    description = ("Underactuated AUV dynamics only (Ghabcheloo et al. 2009, eqs 7.1-7.2), "
                   "REMUS-100-class parameters; satisfies the cpf-cosim vehicle interface contract"
                   + ". " + RUNTIME_NEEDS)

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self._vehicle_names = register_parameters(self, from_params.VEHICLE_PARAMS)
        for name, default, doc in split.VEHICLE_INITIAL_PARAMS:   # the position: on the default path
            real_parameter(self, name, from_params.DEFAULT_START.get(name, default), doc)
        real_parameter(self, "internal_step", split.DEFAULT_INTERNAL_STEP, "largest RK4 sub-step inside do_step [s]")
        self._setup_names = [*self._vehicle_names, *(n for n, _, _ in split.VEHICLE_INITIAL_PARAMS), "internal_step"]
        self._current_names = [*register_parameters(self, env.CURRENT_PARAMS), env.CURRENT_SEED[0]]
        integer_parameter(self, *env.CURRENT_SEED)
        self._forces = [0.0] * len(split.CONTRACT_INPUTS)
        for i, (name, doc) in enumerate(split.CONTRACT_INPUTS):
            self.register_variable(Real(name, causality=Fmi2Causality.input,
                                        variability=Fmi2Variability.continuous, description=doc, start=0.0,
                                        getter=lambda i=i: self._forces[i],
                                        setter=lambda value, i=i: self._forces.__setitem__(i, value)))
        self._out = [0.0] * (len(split.CONTRACT_OUTPUTS) + len(CURRENT_OUTPUTS))
        list_outputs(self, "_out", split.CONTRACT_OUTPUTS + CURRENT_OUTPUTS)
        self._x = None

    @guarded
    def exit_initialization_mode(self):
        super().exit_initialization_mode()

    def start(self) -> None:
        self._x, self._vp, self._internal_step = split.vehicle_setup({n: getattr(self, n) for n in self._setup_names})
        self._current = env.current_spec({n: getattr(self, n) for n in self._current_names})
        self._speed, self._direction, self._k = self._current.speed, self._current.direction, 0
        self._flow = env.current_vector(self._speed, self._direction)
        self._out = split.contract_outputs(self._x) + [self._flow[0], self._flow[1]]

    @guarded
    def do_step(self, current_time: float, step_size: float) -> bool:
        x, out = split.vehicle_advance(self._x, self._forces, step_size, self._internal_step, self._vp, self._flow)
        if not math.isfinite(_sum(x)):
            self.log(f"state is not finite at t = {current_time + step_size:.6g} s with forces "
                     f"{self._forces}: {x.tolist()}", Fmi2Status.error)
            return False
        if self._current.varying:  # the current of the next step (held over it)
            self._speed, self._direction = env.current_next(self._current, self._speed, self._direction,
                                                            self._k, step_size)
            self._flow = env.current_vector(self._speed, self._direction)
        self._k += 1
        self._x, self._out = x, out + [self._flow[0], self._flow[1]]
        return True
