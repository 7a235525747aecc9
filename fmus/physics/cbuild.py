"""Compile the C kernels (ckernels.c) once per machine and C source version; stdlib only.

The shared library lives in $CPF_C_CACHE_DIR if set, else $XDG_CACHE_HOME (or ~/.cache)
/cpf-cosim/c; then /<hash of the C source, the flags and the machine>/libcpfkernels.so.  The
source tree and every FMU's bundled copy (`cpf_<tag>/physics`) carry the same ckernels.c, so they
share one compile.  A build writes a temporary file beside the library and renames it into
place (atomic on POSIX): processes racing on an empty cache each compile, and every one of
them loads a complete library.

Flags: -O2 and no -ffast-math; -ffp-contract=off, so the compiler fuses no multiply-add and
every operation rounds as written (the results match the readable Python to round-off, and
the co-simulation and the monolithic reference, both on these kernels, stay byte-identical).
"""
from __future__ import annotations

import hashlib
import os
import platform
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
SOURCE = HERE / "ckernels.c"
CACHE_ENV = "CPF_C_CACHE_DIR"
LIBRARY = "libcpfkernels.so"
FLAGS = ("-O2", "-fPIC", "-shared", "-std=c99", "-ffp-contract=off", "-Wall", "-Wextra")


class CompileError(RuntimeError):
    """No C compiler, or the compiler failed (the message says which, with its output)."""


def compiler() -> str | None:
    """$CC when set (a name on PATH or a path), else cc, else gcc; None when there is none."""
    names = [os.environ["CC"]] if os.environ.get("CC") else ["cc", "gcc"]
    for name in names:
        found = shutil.which(name)
        if found:
            return found
    return None


def source_hash(source: Path = SOURCE) -> str:
    digest = hashlib.sha256(Path(source).read_bytes())
    digest.update(" ".join(FLAGS).encode())
    digest.update(f"{sys.platform} {platform.machine()}".encode())
    return digest.hexdigest()


def cache_root() -> Path:
    if os.environ.get(CACHE_ENV):
        return Path(os.environ[CACHE_ENV]).expanduser()
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base).expanduser() / "cpf-cosim" / "c"


def library_path(source: Path = SOURCE) -> Path:
    return cache_root() / source_hash(source)[:20] / LIBRARY


def build(source: Path = SOURCE) -> tuple[Path, bool]:
    """(the library of `source`, whether this call compiled it); CompileError if it cannot."""
    target = library_path(source)
    if target.exists():
        return target, False
    cc = compiler()
    if cc is None:
        raise CompileError("no C compiler found (set CC, or put cc or gcc on PATH)")
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=".build-", suffix=".so", dir=target.parent)
    except OSError as exc:
        raise CompileError(f"cannot write the C kernels' cache folder {target.parent}: {exc}") from None
    os.close(fd)
    try:
        cmd = [cc, *FLAGS, "-o", tmp, str(source), "-lm"]
        try:
            proc = subprocess.run(cmd, capture_output=True, text=True)
        except OSError as exc:  # CC names something that does not run
            raise CompileError(f"cannot run the C compiler {cc}: {exc}") from None
        if proc.returncode != 0:
            raise CompileError(f"{Path(cc).name} failed ({proc.returncode}): {' '.join(cmd)}\n{proc.stderr}")
        os.chmod(tmp, 0o755)
        os.replace(tmp, target)  # atomic: a reader sees no library or a whole one
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return target, True
