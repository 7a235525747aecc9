"""The coordination laws' names and codes, and v_L*, for code outside the FMUs (no numba).

The definition is fmus/physics/laws.py, because fmus/physics/ is what every FMU bundles.
Importing it as ``fmus.physics.laws`` would run fmus/physics/__init__.py, which imports the
jitted physics modules (numba, seconds of start-up); this module loads that one file alone.
"""
from __future__ import annotations

import importlib.util
from pathlib import Path

_SOURCE = Path(__file__).resolve().parent / "physics" / "laws.py"
_spec = importlib.util.spec_from_file_location("fmus._physics_laws", _SOURCE)
assert _spec is not None and _spec.loader is not None
_laws = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(_laws)

LAWS: dict[str, int] = _laws.LAWS
delayed_speed = _laws.delayed_speed

__all__ = ["LAWS", "delayed_speed"]
