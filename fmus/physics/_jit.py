"""Optional numba compilation for the hot physics functions.

The physics must run without numba (same results, slower); set CPF_NO_JIT=1 to force
the pure-Python path, e.g. to debug or to compare.

Compiled code is cached on disk (a cold compile takes tens of seconds).  numba keys its
cache on the source of the one file that holds a function, so a jitted function that
calls jitted code from another file would keep a stale copy after that file changes.
`_PackageCacheLocator` keys every function of this package on the hash of *all* its
sources instead.  The master extracts FMUs to a persistent folder so the cache survives.
"""
from __future__ import annotations

import hashlib
import os
from pathlib import Path
from typing import Callable, TypeVar

F = TypeVar("F", bound=Callable)

_HERE = Path(__file__).resolve().parent
JIT_ENABLED = False
if os.environ.get("CPF_NO_JIT", "") not in ("1", "true", "yes"):
    try:
        from numba import njit as _njit
        from numba.core.caching import CacheImpl, InTreeCacheLocator

        JIT_ENABLED = True
    except ImportError:  # numba is optional: fall back to plain Python
        _njit = None


def _package_stamp() -> bytes:
    digest = hashlib.sha256()
    for source in sorted(_HERE.glob("*.py")):
        digest.update(source.name.encode())
        digest.update(source.read_bytes())
    return digest.digest()


if JIT_ENABLED:
    class _PackageCacheLocator(InTreeCacheLocator):
        _stamp = _package_stamp()

        def get_source_stamp(self):
            return self._stamp

        @classmethod
        def from_function(cls, py_func, py_file):
            if Path(py_file).resolve().parent != _HERE:
                return None  # not ours: leave other numba users alone
            return super().from_function(py_func, py_file)

    if _PackageCacheLocator not in CacheImpl._locator_classes:
        CacheImpl._locator_classes.insert(0, _PackageCacheLocator)


def jit(fn: F) -> F:
    """Compile `fn` with numba when available, else return it unchanged."""
    if JIT_ENABLED:
        return _njit(cache=True, fastmath=False, error_model="numpy")(fn)
    return fn
