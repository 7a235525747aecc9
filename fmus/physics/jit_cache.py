"""Which kernels the physics runs, and where numba's compiled code lives, without importing numba.

The backend (kernels_backend): C (ckernels.c via ckernels.py, cached by cbuild.py), numba
(kernels.py, cached here) or the readable Python; CPF_KERNELS = c | numba | python chooses.

One folder per user and physics source version, independent of where the package sits:
the source tree, and every FMU's bundled copy (`cpf_<tag>.physics`, extracted anywhere), hash to
the same stamp, so they share one compile per machine.  numba names a cache entry by file
stem, qualname and first line, and keys it by signature, CPU and bytecode hash; the index
carries the source stamp (here: the hash of every source of this package, so a change in
any file invalidates all of them).  None of these depend on the package's path; but an entry
names the module whose globals it uses (numba's environment), and loading it imports that
module by name, so entries are kept apart per package name: every FMU of one build imports
`cpf_<tag>.physics` (one compile for all FMU kinds and nodes), the source tree `fmus.physics`.

Folder: $CPF_NUMBA_CACHE_DIR if set, else $NUMBA_CACHE_DIR/cpf-cosim if numba's own cache
override is set, else $XDG_CACHE_HOME (or ~/.cache)/cpf-cosim/numba; then
/<source stamp>/<package name>.
"""
from __future__ import annotations

import hashlib
import importlib.util
import os
from pathlib import Path

HERE = Path(__file__).resolve().parent
PACKAGE = __package__  # fmus.physics in the source tree, cpf_<tag>.physics in an FMU (fmus/bundle.py)
CACHE_ENV = "CPF_NUMBA_CACHE_DIR"
# The compiled entry points the FMUs call (fmus/physics/kernels.py); precompile covers them.
ENTRY_POINTS = ("closed_loop_advance", "closed_loop_outputs", "vehicle_advance", "state_control",
                "target_advance", "true_errors")


KERNELS_ENV = "CPF_KERNELS"
BACKENDS = ("c", "numba", "python")


def _no_jit() -> bool:
    return os.environ.get("CPF_NO_JIT", "") in ("1", "true", "yes")


def jit_enabled() -> bool:
    """kernels.py compiles with numba when imported: numba is installed and neither CPF_NO_JIT
    nor CPF_KERNELS=python says otherwise (checked without importing numba)."""
    if os.environ.get(KERNELS_ENV, "").strip().lower() == "python":
        return False
    if _no_jit() and not os.environ.get(KERNELS_ENV, "").strip():
        return False
    return importlib.util.find_spec("numba") is not None


def kernels_backend() -> str:
    """The kernels the physics runs: $CPF_KERNELS (c, numba or python) when set; else python
    with CPF_NO_JIT=1; else c when a C compiler is on hand (cc/gcc on PATH or $CC) or the C
    library is already cached (measured: the same step cost as numba, and a first compile of
    well under a second against ~11 s of CPU; docs/performance.md); else numba if installed."""
    choice = os.environ.get(KERNELS_ENV, "").strip().lower()
    if choice:
        if choice not in BACKENDS:
            raise ValueError(f"{KERNELS_ENV}: expected one of {', '.join(BACKENDS)}, got {choice!r}")
        if choice == "numba" and importlib.util.find_spec("numba") is None:
            return "python"
        return choice
    if _no_jit():
        return "python"
    from . import cbuild
    if cbuild.compiler() is not None or cbuild.library_path().exists():
        return "c"
    return "numba" if importlib.util.find_spec("numba") is not None else "python"


def source_stamp(package_dir: Path = HERE) -> str:
    digest = hashlib.sha256()
    for source in sorted(Path(package_dir).glob("*.py")):
        digest.update(source.name.encode())
        digest.update(source.read_bytes())
    return digest.hexdigest()


def cache_root() -> Path:
    if os.environ.get(CACHE_ENV):
        return Path(os.environ[CACHE_ENV]).expanduser()
    if os.environ.get("NUMBA_CACHE_DIR"):
        return Path(os.environ["NUMBA_CACHE_DIR"]).expanduser() / "cpf-cosim"
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base).expanduser() / "cpf-cosim" / "numba"


def cache_dir(package_dir: Path = HERE, package: str = PACKAGE) -> Path:
    """The compiled code of the physics sources in package_dir imported as `package`."""
    return cache_root() / source_stamp(package_dir)[:20] / package


def is_warm(package_dir: Path = HERE, package: str = PACKAGE) -> bool:
    """True when running the numba kernels in package_dir (e.g. an extracted FMU's
    resources/cpf_<tag>/physics) will not compile: numba is off, or every entry point has a cache
    index in the shared folder (written when it was compiled)."""
    if not jit_enabled():
        return True
    folder = cache_dir(package_dir, package)
    return all(any(folder.glob(f"kernels.{name}-*.nbi")) for name in ENTRY_POINTS)
