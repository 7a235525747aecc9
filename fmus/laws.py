"""The coordination laws' names and codes, and v_L*, for code outside the FMUs (no numba).

The one definition is fmus/physics/laws.py, because fmus/physics/ is what every FMU bundles;
fmus/physics/__init__.py loads its submodules lazily, so importing it costs no JIT import
(tests/test_imports.py checks that).
"""
from __future__ import annotations

from .physics.laws import LAWS, delayed_speed

__all__ = ["LAWS", "delayed_speed"]
