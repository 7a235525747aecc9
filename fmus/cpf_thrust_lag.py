"""A propeller's thrust lag as an FMI 2.0 co-simulation FMU: the surge force follows its command
through a first-order lag (fmus/physics/thrust_lag.py).  A part of a vehicle system: the
example vehicle LaggedVehicle.ssp puts it before CpfVehicle's force_x (docs/other-masters.md).

Input force_x_cmd [N]; output force_x [N], a state (no direct feed-through); parameters tau,
init_force.
"""
from __future__ import annotations

from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real

from . import physics  # fmus.physics here, cpf_<tag>.physics in an FMU (fmus/bundle.py)
from .cpf_fmu_support import RUNTIME_NEEDS, FastRealGetters, guarded, real_output, register_parameters

lag = physics.thrust_lag


class CpfThrustLag(FastRealGetters, Fmi2Slave):
    author = "cpf-cosim"
    description = ("Propeller thrust lag: the surge force follows its command through a first-order lag "
                   "(Fossen 2011, 6.7)" + ". " + RUNTIME_NEEDS)

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        register_parameters(self, lag.LAG_PARAMS)
        self.force_x_cmd = 0.0
        self.register_variable(Real("force_x_cmd", causality=Fmi2Causality.input,
                                    variability=Fmi2Variability.continuous, start=0.0,
                                    description="commanded surge force [N]"))
        real_output(self, "force_x", "surge force the propeller gives [N]")

    def start(self) -> None:
        self.force_x = float(self.init_force)

    @guarded
    def exit_initialization_mode(self):
        super().exit_initialization_mode()

    def do_step(self, current_time: float, step_size: float) -> bool:
        self.force_x = lag.lagged(self.force_x, self.force_x_cmd, step_size, self.tau)
        return True
