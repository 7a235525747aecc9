"""AUV + path-following controller as one FMI 2.0 co-simulation FMU (pythonfmu).

A thin wrapper: the physics lives in fmus/physics (cpf_<tag>/physics inside the FMU, fmus/bundle.py),
bundled into the FMU's resources.  Input: the reference speed v_r from coordination.
The closed loop is integrated in do_step with fixed RK4 sub-steps no longer than
`internal_step`, landing exactly on the communication point.
Paths (String parameter `path`: helix, line, circle, lawnmower, waypoints), ocean current and
navigation (off by default): docs/paths.md; outputs x_nav .. current_e beside the true state.
"""
from __future__ import annotations

import math

import numpy as np
from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real
from pythonfmu.enums import Fmi2Status

from . import physics  # fmus.physics here, cpf_<tag>.physics in an FMU (fmus/bundle.py)
from .cpf_fmu_support import (RUNTIME_NEEDS, FastRealGetters, boolean_parameter, choice_parameters, guarded, integer_parameter,
                             list_outputs, real_parameter, register_parameters)

from_params = physics.params
_sum = np.add.reduce   # a.sum() without its Python wrapper: the same reduction
cl = physics.closed_loop

class CpfAuv(FastRealGetters, Fmi2Slave):
    author = "cpf-cosim"
    description = ("Underactuated AUV (Ghabcheloo et al. 2009, eqs 7.1-7.2) with the backstepping "
                   "path-following controller of the appendix; REMUS-100-class parameters"
                   + ". " + RUNTIME_NEEDS)

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self._vehicle_names = register_parameters(self, from_params.VEHICLE_PARAMS)
        self._path_names = register_parameters(self, from_params.PATH_PARAMS)
        self._control_names = register_parameters(self, from_params.CONTROL_PARAMS)
        env = physics.environment
        self._mission_names = [*choice_parameters(self, from_params.PATH_CHOICES),
                               *register_parameters(self, env.CURRENT_PARAMS + env.NAV_PARAMS),
                               *choice_parameters(self, [(*env.CURRENT_SEED[:2], "Integer", env.CURRENT_SEED[2]),
                                                         (*env.NAV_SEED[:2], "Integer", env.NAV_SEED[2])])]
        for name, default, doc in cl.INITIAL_PARAMS:   # the position: on the default path
            real_parameter(self, name, from_params.DEFAULT_START.get(name, default), doc)
        boolean_parameter(self, "init_gamma_closest", cl.SETUP_DEFAULTS["init_gamma_closest"],
                          "start gamma at the path point closest to the initial position")
        integer_parameter(self, "pf_type", cl.SETUP_DEFAULTS["pf_type"],
                          "PF strategy: 2 = Type II (gamma_dot = v_r), 1 = Type I (eta dynamics of step 4)")
        real_parameter(self, "internal_step", cl.SETUP_DEFAULTS["internal_step"],
                       "largest RK4 sub-step inside do_step [s]")
        self._setup_names = ([*self._vehicle_names, *self._path_names, *self._control_names]
                             + [n for n, _, _ in cl.INITIAL_PARAMS] + list(cl.SETUP_DEFAULTS) + self._mission_names)
        self.v_r = 0.5
        self.register_variable(Real("v_r", causality=Fmi2Causality.input,
                                    variability=Fmi2Variability.continuous,
                                    description="reference speed of the virtual target [1/s]"))
        self._out = [0.0] * len(cl.OUTPUTS)
        list_outputs(self, "_out", cl.OUTPUTS)
        self._y = None

    @guarded
    def exit_initialization_mode(self):
        super().exit_initialization_mode()

    def start(self) -> None:
        setup = cl.auv_setup({n: getattr(self, n) for n in self._setup_names})
        self._setup, self._y = setup, setup.y0
        self._out = cl.outputs(self._y, self.v_r, setup)
        self._steppers = {}

    def _stepper(self, step_size: float):
        """(y, v_r) -> (y, outputs) over one step of `step_size`: closed_loop.advance with
        the sub-steps and the kernel looked up once per step size, not at every call."""
        setup = self._setup
        if not cl.JIT_ENABLED or setup.mission:  # current or navigation: their slots too
            return lambda y, v_r: cl.advance(y, v_r, step_size, setup)
        kernels = cl.compiled_kernels()   # C or numba
        n, dt = cl.sub_steps(step_size, setup.internal_step)
        args = (setup.pf_type, setup.vehicle, setup.vehicle, setup.path, setup.control, cl.ENV_ZERO)
        bound = getattr(kernels, "closed_loop_stepper", None)   # C: the parameters bound once
        if bound is not None:
            return bound(dt, n, *args)
        closed_loop_advance = kernels.closed_loop_advance

        def advance(y, v_r):
            y, out = closed_loop_advance(y, float(v_r), dt, n, *args)
            return y, out.tolist()
        return advance

    @guarded
    def do_step(self, current_time: float, step_size: float) -> bool:
        advance = self._steppers.get(step_size)
        if advance is None:
            advance = self._steppers[step_size] = self._stepper(step_size)
        y, out = advance(self._y, self.v_r)  # outputs computed in the same kernel call
        if not math.isfinite(_sum(y)):
            self.log(f"state is not finite at t = {current_time + step_size:.6g} s: {y.tolist()}",
                     Fmi2Status.error)
            return False
        self._y, self._out = y, out
        return True
