"""Where the compiled physics lives, without importing numba.

One folder per user and physics source version, independent of where the package sits:
the source tree, and every FMU's bundled copy (`cpf_physics`, extracted anywhere), hash to
the same stamp, so they share one compile per machine.  numba names a cache entry by file
stem, qualname and first line, and keys it by signature, CPU and bytecode hash; the index
carries the source stamp (here: the hash of every source of this package, so a change in
any file invalidates all of them).  None of these depend on the package's path; but an entry
names the module whose globals it uses (numba's environment), and loading it imports that
module by name, so entries are kept apart per package name: every FMU's copy is
`cpf_physics` (one compile for all FMU kinds and nodes), the source tree `fmus.physics`.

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
FMU_PACKAGE = "cpf_physics"  # the name fmus/build.py bundles the physics under
CACHE_ENV = "CPF_NUMBA_CACHE_DIR"
# The compiled entry points the FMUs call (fmus/physics/kernels.py); precompile covers them.
ENTRY_POINTS = ("closed_loop_advance", "closed_loop_outputs", "vehicle_advance", "state_control",
                "target_advance", "true_errors")


def jit_enabled() -> bool:
    """numba is installed and CPF_NO_JIT is not set (checked without importing numba)."""
    if os.environ.get("CPF_NO_JIT", "") in ("1", "true", "yes"):
        return False
    return importlib.util.find_spec("numba") is not None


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


def cache_dir(package_dir: Path = HERE, package: str = FMU_PACKAGE) -> Path:
    """The compiled code of the physics sources in package_dir imported as `package`."""
    return cache_root() / source_stamp(package_dir)[:20] / package


def is_warm(package_dir: Path = HERE, package: str = FMU_PACKAGE) -> bool:
    """True when running the physics in package_dir (e.g. an extracted FMU's
    resources/cpf_physics) will not compile: numba is off, or every entry point has a cache
    index in the shared folder (written when it was compiled)."""
    if not jit_enabled():
        return True
    folder = cache_dir(package_dir, package)
    return all(any(folder.glob(f"kernels.{name}-*.nbi")) for name in ENTRY_POINTS)
