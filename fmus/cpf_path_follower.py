"""The appendix's backstepping path-following controller as an FMI 2.0 co-simulation FMU.

It drives any vehicle of the interface contract (docs/vehicle-contract.md): its inputs are
the contract's outputs under the same names (x, y, z, roll, pitch, yaw, u, v, w, p, q, r)
plus the reference speed v_r from coordination; its outputs force_x, torque_x, torque_y,
torque_z are the contract's inputs, so vehicle and controller connect name to name.
Also out: gamma, gamma_dot, eta (the virtual target, the coordination state) and the PF
error e_x, e_y, e_z, e_norm.

Parameters: the controller's MODEL of the vehicle (the VEHICLE_PARAMS names of CpfAuv and
CpfVehicle: set them to the vehicle in use; a mismatch makes the PF error ball grow, the
ISS property of the appendix keeps it bounded), the path, the gains, pf_type, init_gamma,
init_gamma_closest, init_x/init_y/init_z, init_eta, internal_step.

Initial gamma: with init_gamma_closest (the default) gamma(0) is the path parameter of the
path point closest to (init_x, init_y, init_z), PARAMETERS that must be set to the
vehicle's initial NED position (a scenario sets both FMUs from the same values).  Taking it
from the first input sample instead would make gamma(0) depend on when a master first sets
the inputs (FMI allows reading outputs right after initialisation, before any input is set);
parameters keep initialisation explicit and the same in every host.

Sampling: the forces have direct feed-through.  They are computed when read, from the
inputs set at t_k (the vehicle state at t_k) and gamma(t_k), and the vehicle holds them
over [t_k, t_k + h]: the controller is sampled at the communication step (zero-order
hold).  In do_step only the virtual target moves: gamma' = v_r (+ eta for Type I), and for
Type I eta' = -alpha3 - k_eta eta with alpha3 from pf_control on the held vehicle state and
the evolving gamma (RK4 sub-steps no longer than internal_step).  The composite CpfAuv
instead evaluates the controller inside every RK4 stage; the difference is O(h) and the
sampled roll loop is unstable for h > ~2 J_xx / k_z (0.05 s with the defaults): use
h <= 0.02 s (tests/test_split_fmus.py measures it).

Navigation (off by default, fmus/physics/environment.py): with nav_fix_period > 0 the
controller acts on an estimate of the position: a noisy fix at t = 0 of (init_x, init_y,
init_z), then at the first communication point at or after each k * period a fix of the
position input, noise nav_fix_sigma per horizontal axis (seed nav_seed); in between, Euler
dead reckoning from the vehicle's own velocities, nav += h R(eta) nu at each do_step.  The
outputs e_x, e_y, e_z, e_norm and cross_track are the TRUE errors; x_nav, y_nav, z_nav the
estimate.  The path: every family of fmus/physics/path.py (String parameter `path`).
"""
from __future__ import annotations

import math

from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real
from pythonfmu.enums import Fmi2Status

from . import physics  # fmus.physics here, cpf_<tag>.physics in an FMU (fmus/bundle.py)
from .physics import split
import numpy as np
from .cpf_fmu_support import (RUNTIME_NEEDS, FastRealGetters, boolean_parameter, choice_parameters, guarded, integer_parameter,
                             real_output, real_parameter, register_parameters)

from_params = physics.params
cl = physics.closed_loop
env = physics.environment

# Initial-condition parameters of the controller (a subset of CpfAuv's, same meaning).
CONTROLLER_INITIAL = ("init_x", "init_y", "init_z", "init_gamma", "init_eta")
OUTPUTS = (
    *split.CONTRACT_INPUTS,
    ("gamma", "path parameter of the virtual target, the coordination state [1]"),
    ("gamma_dot", "d gamma/dt = v_r + eta [1/s]"),
    ("eta", "speed tracking error eta (Type I state; 0 for Type II) [1/s]"),
    ("e_x", "PF error e = R^T (p - p_d), body x [m]"), ("e_y", "PF error, body y [m]"),
    ("e_z", "PF error, body z [m]"), ("e_norm", "|e| [m]"),
    ("x_nav", "navigation estimate, north [m] (= x with perfect navigation)"),
    ("y_nav", "navigation estimate, east [m]"), ("z_nav", "navigation estimate, down [m]"),
    ("cross_track", "signed horizontal offset of the true position from p_d(gamma), to starboard of the path [m]"),
    ("path_leg", "lawnmower leg / spline segment at gamma (0, 1, ...; 0 for other paths) [1]"),
)


class CpfPathFollower(FastRealGetters, Fmi2Slave):
    author = "cpf-cosim"
    description = ("Backstepping path-following controller of Ghabcheloo et al. 2009 (appendix) for "
                   "any vehicle of the cpf-cosim interface contract; sampled at the communication step"
                   + ". " + RUNTIME_NEEDS)

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self._vehicle_names = register_parameters(self, from_params.VEHICLE_PARAMS)
        self._path_names = register_parameters(self, from_params.PATH_PARAMS)
        self._control_names = register_parameters(self, from_params.CONTROL_PARAMS)
        self._mission_names = [*choice_parameters(self, from_params.PATH_CHOICES),
                               *register_parameters(self, env.NAV_PARAMS),
                               *choice_parameters(self, [(*env.NAV_SEED[:2], "Integer", env.NAV_SEED[2])])]
        docs = {n: doc for n, _, doc in cl.INITIAL_PARAMS}
        defaults = {n: d for n, d, _ in cl.INITIAL_PARAMS} | from_params.DEFAULT_START   # on the default path
        docs.update(init_x="initial north position of the vehicle, for init_gamma_closest [m]",
                    init_y="initial east position of the vehicle [m]", init_z="initial down position of the vehicle [m]")
        for name in CONTROLLER_INITIAL:
            real_parameter(self, name, defaults[name], docs[name])
        boolean_parameter(self, "init_gamma_closest", cl.SETUP_DEFAULTS["init_gamma_closest"],
                          "start gamma at the path point closest to (init_x, init_y, init_z)")
        integer_parameter(self, "pf_type", cl.SETUP_DEFAULTS["pf_type"],
                          "PF strategy: 2 = Type II (gamma_dot = v_r), 1 = Type I (eta dynamics of step 4)")
        real_parameter(self, "internal_step", cl.SETUP_DEFAULTS["internal_step"],
                       "largest RK4 sub-step of the (gamma, eta) integration inside do_step [s]")
        self._setup_names = [*self._vehicle_names, *self._path_names, *self._control_names,
                             *CONTROLLER_INITIAL, "init_gamma_closest", "pf_type", "internal_step",
                             *self._mission_names]
        # Until a master sets them, the vehicle is where its FMU starts it by default.
        at_start = {c: from_params.DEFAULT_START[f"init_{c}"] for c in ("x", "y", "z")}
        self._in = [at_start.get(name, 0.0) for name, _ in split.CONTRACT_OUTPUTS]
        for i, (name, doc) in enumerate(split.CONTRACT_OUTPUTS):
            self.register_variable(Real(name, causality=Fmi2Causality.input,
                                        variability=Fmi2Variability.continuous,
                                        description=f"vehicle {doc}", start=self._in[i],
                                        getter=lambda i=i: self._in[i],
                                        setter=lambda value, i=i: self._set_input(i, value)))
        self.v_r = 0.5
        self.register_variable(Real("v_r", causality=Fmi2Causality.input,
                                    variability=Fmi2Variability.continuous,
                                    description="reference speed of the virtual target [1/s]"))
        self._gamma = self._eta = 0.0
        self._dirty = True
        self._forces, self._e, self._x = [0.0] * 4, [0.0] * 5, None
        self._nav, self._next_fix, self._t, self._fix_pending = None, 0, 0.0, False
        self._seen = np.zeros(13)  # the vehicle state as the controller sees it
        getters = ([lambda i=i: self._evaluated()._forces[i] for i in range(4)]
                   + [lambda: self._gamma, lambda: self.v_r + self._eta, lambda: self._eta]
                   + [lambda i=i: self._evaluated()._e[i] for i in range(3)]
                   + [lambda: math.sqrt(sum(v * v for v in self._evaluated()._e[0:3]))]
                   + [lambda i=i: self._evaluated()._seen[i] for i in range(3)]
                   + [lambda i=i: self._evaluated()._e[i] for i in (3, 4)])
        for (name, doc), getter in zip(OUTPUTS, getters):
            real_output(self, name, doc, getter=getter)
        self._setup = None

    def _set_input(self, i: int, value: float) -> None:
        self._in[i] = value
        self._dirty = True

    def _evaluated(self) -> "CpfPathFollower":
        """Forces and PF error at the current inputs and gamma (once per change)."""
        if self._dirty and self._setup is not None:
            s = self._setup
            self._x = split.state_from_contract(self._in)
            if self._fix_pending:  # the first inputs after a step that ends at a fix
                self._nav, self._next_fix = env.fix(s.nav, self._x[0:3], self._t, self._next_fix)
                self._fix_pending = False
            self._seen = self._x
            if self._nav is not None:
                self._seen = cl.controller_view(self._x, np.concatenate([np.zeros(3), self._nav - self._x[0:3]]))
            self._forces, _, _ = split.controller_forces(self._seen, self._gamma, s.vehicle, s.path, s.control)
            self._e = split.true_errors(self._x, self._gamma, s.path)
            self._dirty = False
        return self

    @guarded
    def exit_initialization_mode(self):
        super().exit_initialization_mode()

    def start(self) -> None:
        # auv_setup packs the same names as CpfAuv's (defaults for the vehicle's own initial
        # attitude and velocities, which only CpfAuv integrates) and gives gamma(0), eta(0).
        setup = cl.auv_setup({n: getattr(self, n) for n in self._setup_names})
        self._setup = setup
        self._gamma, self._eta = float(setup.y0[cl.I_GAMMA]), float(setup.y0[cl.I_ETA])
        if setup.nav.active:  # the fix at t = 0, of the vehicle's initial position (parameters)
            self._nav, self._next_fix = env.fix(setup.nav, setup.y0[0:3], 0.0, 0)
        self._dirty = True
        self._evaluated()

    @guarded
    def do_step(self, current_time: float, step_size: float) -> bool:
        s = self._setup
        self._evaluated()
        if not all(math.isfinite(f) for f in self._forces):
            self.log(f"forces are not finite at t = {current_time:.6g} s for vehicle state {self._in} "
                     f"and gamma = {self._gamma!r}: {self._forces}", Fmi2Status.error)
            return False
        gamma, eta = split.target_advance(self._gamma, self._eta, self._seen, self.v_r, step_size,
                                          s.internal_step, s.pf_type, s.vehicle, s.path, s.control)
        if not (math.isfinite(gamma) and math.isfinite(eta)):
            self.log(f"gamma/eta not finite at t = {current_time + step_size:.6g} s: {gamma}, {eta}",
                     Fmi2Status.error)
            return False
        self._gamma, self._eta = gamma, eta
        if self._nav is not None:  # dead reckoning from the state at t_k; a fix when one is due
            self._nav = env.dead_reckon(self._nav, physics.vehicle.quat_to_rot(self._x[3:7]), self._x[7:10], step_size)
            self._t = current_time + step_size
            self._fix_pending = env.fix_due(s.nav, self._t, self._next_fix)
        self._dirty = True
        return True
