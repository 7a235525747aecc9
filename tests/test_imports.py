"""Loading a scenario, validating a config, parsing the CLI, the theory and the network plan cost
no JIT and no FMI import: none of these modules imports numba, fmpy or pythonfmu.

Each module is imported in a fresh interpreter (a test process has long imported everything).
Modules that drive FMUs (cosim.run, cosim.check, cosim.engine.master) import fmpy, which is
fine; one of them and the compiled kernels serve as controls that the check sees an import.
"""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
HEAVY = ("numba", "fmpy", "pythonfmu")


def _heavy_imports(module: str) -> list[str]:
    code = f"import sys, {module}; print(','.join(m for m in {HEAVY!r} if m in sys.modules))"
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, check=True)
    return [m for m in out.stdout.strip().split(",") if m]


@pytest.mark.parametrize("module", ["cosim.scenario", "cosim.config", "cosim.cli", "cosim.suggest", "theory",
                                    "network.schedule", "fmus.contract", "fmus.laws"])
def test_module_imports_neither_numba_nor_fmpy(module):
    assert _heavy_imports(module) == [], f"importing {module} pulls in a JIT or FMI package"


@pytest.mark.parametrize("module, heavy", [("cosim.engine.master", "fmpy"), ("fmus.physics.kernels", "numba")])
def test_the_check_sees_a_heavy_import(module, heavy):
    assert heavy in _heavy_imports(module)
