"""Ending a process that loaded pythonfmu FMUs: the one place for the exit workarounds.

pythonfmu 0.7.0's export library (the binary inside every FMU it builds) registers a C
destructor, finalizePythonInterpreter, that runs at process exit after Python has freed
the interpreter's memory: valgrind shows an invalid read of a block freed in
__run_exit_handlers, and glibc then aborts ("corrupted double-linked list", exit 134).
Measured here with our fmpy layer and CpfAuv: 3 aborts in 8 normal exits when numba was first
imported by the FMU, 0 in 8 when the host imported numba first, and about one in three in
`cpf run` even so; 0 in 10 with `os._exit` once every file is closed.

So a process that loaded such FMUs ends with `hard_exit` (the `cpf` CLI, the test session,
the libcosim worker of the tests), and a library caller that ends normally gets the milder
`before_loading_fmus` (numba imported by the host first).  Both are tied to the pythonfmu
version they were measured with: `workaround_applies()` is False for any other version, and
tests/test_fmu_standard.py fails when the installed pythonfmu is not that version, which is
the moment to check again (docs/design.md says how) and to delete this module if it is fixed.
"""
from __future__ import annotations

import os
import sys
from importlib import metadata
from typing import NoReturn

AFFECTED_PYTHONFMU = ("0.7.0",)   # the versions measured with the exit bug (pyproject pins 0.7.0)


def installed_pythonfmu() -> str | None:
    try:
        return metadata.version("pythonfmu")
    except metadata.PackageNotFoundError:
        return None


def workaround_applies() -> bool:
    """True while the installed pythonfmu is one measured with the exit bug."""
    return installed_pythonfmu() in AFFECTED_PYTHONFMU


def fmus_loaded() -> bool:
    """Did this process run a pythonfmu FMU?  Its slave code imports pythonfmu into the host
    interpreter (fmpy loads it through fmpy.fmi2 / fmpy.fmi3)."""
    return "pythonfmu" in sys.modules or any(name.startswith(("fmpy.fmi2", "fmpy.fmi3")) for name in sys.modules)


def before_loading_fmus() -> None:
    """Import numba in the host before an FMU does: a process that then exits normally aborts
    far less often (see the module docstring).  Free in practice: the FMU imports it anyway."""
    if not workaround_applies():
        return
    try:
        import numba  # noqa: F401
    except ImportError:
        pass


def _flush() -> None:
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (BrokenPipeError, OSError, ValueError):  # e.g. `cpf run ... | head`: nobody reads
            pass


def hard_exit(code: int) -> NoReturn:
    """Exit with `code`; without C finalisers if pythonfmu FMUs ran here and the installed
    pythonfmu has the exit bug.  Call it only once every file is written and closed."""
    _flush()
    if workaround_applies() and fmus_loaded():
        os._exit(code)
    sys.exit(code)
