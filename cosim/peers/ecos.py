"""Ecos (ecospy) as a host of our FMUs.

ecospy 0.7.2's library links libtbb.so.12 and finds it only on the loader's path; the `tbb`
wheel puts it in the environment's lib/ folder, which is not on that path.  Loading it by
its full path first (RTLD_GLOBAL) lets ecospy's own load resolve against it.
"""
from __future__ import annotations

import ctypes
import sys
from pathlib import Path
from types import ModuleType

TBB = "libtbb.so.12"


def import_ecospy() -> ModuleType:
    """ecospy, with libtbb.so.12 loaded from this environment's lib/ (the `tbb` wheel) if there."""
    for prefix in dict.fromkeys((sys.prefix, sys.base_prefix)):
        candidate = Path(prefix) / "lib" / TBB
        if candidate.exists():
            ctypes.CDLL(str(candidate), mode=ctypes.RTLD_GLOBAL)
            break
    try:
        import ecospy
    except OSError as exc:
        raise ImportError(f"ecospy cannot load its library ({exc}); Ecos needs {TBB}: "
                          f"pip install tbb (into {sys.prefix})") from None
    return ecospy
