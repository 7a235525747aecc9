"""Pure physics of cpf-cosim: f(t, x, u, params) functions shared by FMUs and reference runs."""
from . import closed_loop, coordination, params, path, pf_controller, vehicle

__all__ = ["closed_loop", "coordination", "params", "path", "pf_controller", "vehicle"]
