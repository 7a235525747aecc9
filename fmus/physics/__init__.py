"""Pure physics of cpf-cosim: f(t, x, u, params) functions shared by FMUs and reference runs.

Submodules load on first use (`physics.params` imports no numba; only kernels.py compiles).
"""
from __future__ import annotations

import importlib

__all__ = ["closed_loop", "coordination", "environment", "kernels", "params", "path", "path_build", "path_kernels",
           "pf_controller", "split", "thrust_lag", "vehicle"]


def __getattr__(name: str):
    if name in __all__:
        return importlib.import_module(f"{__name__}.{name}")
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
