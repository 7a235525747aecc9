"""The C kernels' library cache (fmus/physics/cbuild.py) and the backend choice.

One compile per machine and C source: a second process compiles nothing; processes racing on
an empty cache all load a whole library; the folder follows CPF_C_CACHE_DIR and the source;
a missing compiler falls back to numba with a message saying why; a failing compile says what
the compiler said.  Each process here gets its own empty cache folder (tmp_path)."""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from fmus.physics import cbuild, jit_cache

ROOT = Path(__file__).resolve().parents[1]
pytestmark = pytest.mark.skipif(cbuild.compiler() is None, reason="no C compiler")
# One paper AUV step through whatever kernels the process picks; prints the backend's module
# and the new state's first value (bit-exact repr).
STEP = ("import fmus.physics.closed_loop as cl, fmus.physics._jit as j; "
        "s = cl.auv_setup({'pf_type': 1}); y, out = cl.advance(s.y0, 0.5, 0.1, s); "
        "print(j.compiled_kernels().__name__, repr(float(y[0])), repr(out[19]))")


def python(code: str, env: dict[str, str]) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", code], cwd=ROOT, env={**os.environ, **env}, capture_output=True,
                          text=True, check=True)


def files(folder: Path) -> dict[str, int]:
    return {str(p.relative_to(folder)): p.stat().st_mtime_ns for p in folder.rglob("*") if p.is_file()}


def test_the_cache_folder_follows_the_env_var_and_the_source(tmp_path, monkeypatch) -> None:
    monkeypatch.setenv(cbuild.CACHE_ENV, str(tmp_path / "c"))
    assert cbuild.library_path().is_relative_to(tmp_path / "c")
    changed = tmp_path / "ckernels.c"
    changed.write_text(cbuild.SOURCE.read_text() + "\n/* changed */\n")
    assert cbuild.library_path(changed) != cbuild.library_path()  # a new source version compiles anew


def test_a_second_process_compiles_nothing(tmp_path) -> None:
    env = {cbuild.CACHE_ENV: str(tmp_path / "c"), jit_cache.KERNELS_ENV: "c"}
    first = python(STEP, env)
    built = files(tmp_path / "c")
    assert list(built) == [str(cbuild.library_path().relative_to(cbuild.cache_root()))]  # one library, no temp
    second = python(STEP, env)
    assert files(tmp_path / "c") == built
    assert first.stdout == second.stdout and first.stdout.split()[0].endswith("ckernels")
    assert first.stderr == second.stderr == ""


def test_processes_racing_on_an_empty_cache_all_succeed(tmp_path) -> None:
    env = {**os.environ, cbuild.CACHE_ENV: str(tmp_path / "c"), jit_cache.KERNELS_ENV: "c"}
    procs = [subprocess.Popen([sys.executable, "-c", STEP], cwd=ROOT, env=env, stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True) for _ in range(4)]
    results = [p.communicate(timeout=120) + (p.returncode,) for p in procs]
    assert [r[2] for r in results] == [0] * 4, [r[1] for r in results]
    assert len({r[0] for r in results}) == 1 and results[0][0].split()[0].endswith("ckernels")
    assert len(files(tmp_path / "c")) == 1  # every temporary file renamed into place or removed


def test_a_missing_compiler_falls_back_to_numba_with_a_message(tmp_path) -> None:
    env = {cbuild.CACHE_ENV: str(tmp_path / "c"), "CC": str(tmp_path / "no-such-cc")}
    chosen = python("from fmus.physics import jit_cache; print(jit_cache.kernels_backend())", env)
    expected = "numba" if jit_cache.jit_enabled() else "python"
    assert chosen.stdout.strip() == expected  # the default without a compiler
    forced = python(STEP, {**env, jit_cache.KERNELS_ENV: "c"})
    assert forced.stdout.split()[0].endswith(".kernels")  # numba's kernels ran
    assert "C kernels are unavailable (no C compiler found" in forced.stderr and "numba" in forced.stderr
    with_c = python(STEP, {cbuild.CACHE_ENV: str(tmp_path / "c2"), jit_cache.KERNELS_ENV: "c"})
    assert with_c.stdout.split()[1:] == forced.stdout.split()[1:] or _close(with_c.stdout, forced.stdout)
    assert not (tmp_path / "c").exists()


def _close(a: str, b: str) -> bool:
    """The two processes' printed values agree to round-off (C and numba may differ in the last bits)."""
    va, vb = [float(v) for v in a.split()[1:]], [float(v) for v in b.split()[1:]]
    return all(abs(x - y) <= 1e-12 * max(1.0, abs(y)) for x, y in zip(va, vb))


def test_a_failing_compile_says_what_the_compiler_said(tmp_path, monkeypatch) -> None:
    monkeypatch.setenv(cbuild.CACHE_ENV, str(tmp_path / "c"))
    broken = tmp_path / "ckernels.c"
    broken.write_text("int cpf_layout(int *out, int n) { return }\n")
    with pytest.raises(cbuild.CompileError, match="error"):
        cbuild.build(broken)
    assert not any(cbuild.library_path(broken).parent.glob("*"))  # no library, no temporary left


def test_the_backend_is_chosen_by_cpf_kernels(monkeypatch) -> None:
    for value, expected in (("c", "c"), ("python", "python"), (" Numba ", "numba" if jit_cache.jit_enabled()
                                                                 else "python")):
        monkeypatch.setenv(jit_cache.KERNELS_ENV, value)
        assert jit_cache.kernels_backend() == expected
    monkeypatch.setenv(jit_cache.KERNELS_ENV, "fortran")
    with pytest.raises(ValueError, match="CPF_KERNELS"):
        jit_cache.kernels_backend()
    monkeypatch.delenv(jit_cache.KERNELS_ENV)
    monkeypatch.setenv("CPF_NO_JIT", "1")
    assert jit_cache.kernels_backend() == "python" and not jit_cache.jit_enabled()


@pytest.mark.slow
def test_a_fresh_build_runs_on_the_c_library_and_its_second_run_compiles_nothing(tmp_path) -> None:
    """The paper scenario from a fresh build folder, empty C and numba caches: the first run
    compiles the C library once (every FMU kind shares it) and nothing with numba; the second
    compiles nothing."""
    env = {**os.environ, cbuild.CACHE_ENV: str(tmp_path / "c"), jit_cache.CACHE_ENV: str(tmp_path / "numba"),
           jit_cache.KERNELS_ENV: "c"}

    def run(i: int) -> subprocess.CompletedProcess:
        return subprocess.run([sys.executable, "-m", "cosim.cli", "--build-dir", str(tmp_path / "build"), "run",
                               "scenarios/paper-fig5.toml", "--set", "run.stop_time=1.0", "--no-plots",
                               "--no-progress", "--out", str(tmp_path / f"out{i}")],
                              cwd=ROOT, env=env, capture_output=True, text=True, check=True)
    first = run(1)
    built = files(tmp_path / "c")
    assert len(built) == 1 and "compiling the physics (C" in first.stderr
    assert not files(tmp_path / "numba")  # numba compiled nothing
    assert not list((tmp_path / "build" / "extracted").rglob(cbuild.LIBRARY))  # nothing beside the FMUs
    second = run(2)
    assert files(tmp_path / "c") == built and not files(tmp_path / "numba")
    assert "compiling" not in second.stderr
