"""AUV + path-following controller as one FMI 2.0 co-simulation FMU (pythonfmu).

A thin wrapper: the physics lives in cpf_physics (fmus/physics in the source tree),
bundled into the FMU's resources.  Input: the reference speed v_r from coordination.
The closed loop is integrated in do_step with fixed RK4 sub-steps no longer than
`internal_step`, landing exactly on the communication point.
"""
from __future__ import annotations

import math

import numpy as np
from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real
from pythonfmu.enums import Fmi2Status

try:
    import cpf_physics as physics  # inside the FMU (resources/cpf_physics)
except ImportError:  # in the source tree
    from fmus import physics
from cpf_fmu_support import (boolean_parameter, guarded, integer_parameter, real_output,
                             real_parameter, register_parameters)

from_params = physics.params
cl = physics.closed_loop
veh = physics.vehicle

OUTPUTS = (
    ("gamma", "path parameter of the virtual target, the coordination state [1]"),
    ("gamma_dot", "d gamma/dt = v_r + eta [1/s]"),
    ("eta", "speed tracking error eta (Type I state; 0 for Type II) [1/s]"),
    ("x", "north position [m]"), ("y", "east position [m]"), ("z", "down position [m]"),
    ("roll", "roll angle (ZYX) [rad]"), ("pitch", "pitch angle (ZYX) [rad]"),
    ("yaw", "yaw angle (ZYX) [rad]"),
    ("u", "surge velocity [m/s]"), ("v", "sway velocity [m/s]"), ("w", "heave velocity [m/s]"),
    ("p", "roll rate [rad/s]"), ("q", "pitch rate [rad/s]"), ("r", "yaw rate [rad/s]"),
    ("e_x", "PF error e = R^T (p - p_d), body x [m]"), ("e_y", "PF error, body y [m]"),
    ("e_z", "PF error, body z [m]"), ("e_norm", "|e| [m]"),
    ("u1", "surge force [N]"), ("u2_x", "roll torque [N m]"), ("u2_y", "pitch torque [N m]"),
    ("u2_z", "yaw torque [N m]"),
)
class CpfAuv(Fmi2Slave):
    author = "cpf-cosim"
    description = ("Underactuated AUV (Ghabcheloo et al. 2009, eqs 7.1-7.2) with the backstepping "
                   "path-following controller of the appendix; REMUS-100-class parameters")

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self._vehicle_names = register_parameters(self, from_params.VEHICLE_PARAMS)
        self._path_names = register_parameters(self, from_params.PATH_PARAMS)
        self._control_names = register_parameters(self, from_params.CONTROL_PARAMS)
        for name, default, doc in cl.INITIAL_PARAMS:
            real_parameter(self, name, default, doc)
        boolean_parameter(self, "init_gamma_closest", cl.SETUP_DEFAULTS["init_gamma_closest"],
                          "start gamma at the path point closest to the initial position")
        integer_parameter(self, "pf_type", cl.SETUP_DEFAULTS["pf_type"],
                          "PF strategy: 2 = Type II (gamma_dot = v_r), 1 = Type I (eta dynamics of step 4)")
        real_parameter(self, "internal_step", cl.SETUP_DEFAULTS["internal_step"],
                       "largest RK4 sub-step inside do_step [s]")
        self._setup_names = ([*self._vehicle_names, *self._path_names, *self._control_names]
                             + [n for n, _, _ in cl.INITIAL_PARAMS] + list(cl.SETUP_DEFAULTS))
        self.v_r = 0.5
        self.register_variable(Real("v_r", causality=Fmi2Causality.input,
                                    variability=Fmi2Variability.continuous,
                                    description="reference speed of the virtual target [1/s]"))
        self._out = dict.fromkeys((name for name, _ in OUTPUTS), 0.0)
        for name, doc in OUTPUTS:
            real_output(self, name, doc, getter=lambda n=name: self._out[n])
        self._y = None

    @guarded
    def exit_initialization_mode(self):
        setup = cl.auv_setup({n: getattr(self, n) for n in self._setup_names})
        self._setup = setup
        self._y, self._vp, self._pp, self._cp = setup.y0, setup.vehicle, setup.path, setup.control
        self._publish(self.v_r)

    @guarded
    def do_step(self, current_time: float, step_size: float) -> bool:
        n, dt = cl.sub_steps(step_size, self._setup.internal_step)
        v_r = self.v_r
        y = cl.closed_loop_step(self._y, v_r, dt, n, self._setup.pf_type, self._vp, self._vp, self._pp, self._cp)
        if not np.all(np.isfinite(y)):
            self.log(f"state is not finite at t = {current_time + step_size:.6g} s: {y.tolist()}",
                     Fmi2Status.error)
            return False
        self._y = y
        self._publish(v_r)
        return True

    def _publish(self, v_r: float) -> None:
        y, out = self._y, self._out
        u1, u2, _, e = physics.pf_controller.pf_control(y[0:13], y[cl.I_GAMMA], self._vp, self._pp, self._cp)
        roll, pitch, yaw = veh.rot_to_euler(veh.quat_to_rot(y[3:7]))
        eta = y[cl.I_ETA]
        out.update(gamma=y[cl.I_GAMMA], eta=eta, gamma_dot=v_r + eta,
                   x=y[0], y=y[1], z=y[2], roll=roll, pitch=pitch, yaw=yaw,
                   u=y[7], v=y[8], w=y[9], p=y[10], q=y[11], r=y[12],
                   e_x=e[0], e_y=e[1], e_z=e[2], e_norm=math.sqrt(e[0] ** 2 + e[1] ** 2 + e[2] ** 2),
                   u1=u1, u2_x=u2[0], u2_y=u2[1], u2_z=u2[2])
