"""One compile per machine and physics source version, shared by every FMU copy.

A fresh build folder and an empty numba cache: the first `cpf run` compiles into the
shared cache folder (fmus/physics/jit_cache.py), nothing beside the extracted FMU; the
second run of the same build folder compiles nothing (no cache file written or changed);
and the sources' cache folder does not depend on where they were extracted."""
from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from fmus import bundle
from fmus.physics import jit_cache

ROOT = Path(__file__).resolve().parents[1]


def cache_files(folder: Path) -> dict[str, int]:
    return {str(p): p.stat().st_mtime_ns for p in folder.rglob("*") if p.is_file()}


def test_cache_folder_is_keyed_by_sources_not_by_place(tmp_path, monkeypatch) -> None:
    copy = tmp_path / "elsewhere" / "physics"
    shutil.copytree(jit_cache.HERE, copy, ignore=shutil.ignore_patterns("__pycache__"))
    monkeypatch.setenv(jit_cache.CACHE_ENV, str(tmp_path / "numba"))
    assert jit_cache.cache_dir(copy) == jit_cache.cache_dir()
    (copy / "vehicle.py").write_text((copy / "vehicle.py").read_text() + "\n# changed\n")
    assert jit_cache.cache_dir(copy) != jit_cache.cache_dir()  # a new source version compiles anew
    monkeypatch.delenv(jit_cache.CACHE_ENV)
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path / "nb"))
    assert jit_cache.cache_dir().is_relative_to(tmp_path / "nb")


def test_importing_parameters_or_the_package_imports_no_numba() -> None:
    code = ("import sys; import fmus.physics, fmus.physics.params, fmus.physics.closed_loop, fmus.physics.split; "
            "print('numba' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


@pytest.mark.slow
@pytest.mark.skipif(not jit_cache.jit_enabled(), reason="numba is off: nothing compiles")
def test_second_run_of_a_fresh_build_compiles_nothing(tmp_path, monkeypatch) -> None:
    cache = tmp_path / "numba"
    monkeypatch.setenv(jit_cache.CACHE_ENV, str(cache))  # here too: cache_dir() below reads it
    monkeypatch.setenv(jit_cache.KERNELS_ENV, "numba")  # the numba backend (the C one: test_ckernels.py)
    env = dict(os.environ)

    def run(i: int) -> subprocess.CompletedProcess:
        return subprocess.run([sys.executable, "-m", "cosim.cli", "--build-dir", str(tmp_path / "build"), "run",
                               "scenarios/paper-fig5.toml", "--set", "run.stop_time=1.0", "--no-plots",
                               "--no-progress", "--out", str(tmp_path / f"out{i}")],
                              cwd=ROOT, env=env, capture_output=True, text=True, check=True)
    run(1)
    first = cache_files(cache)
    extracted = tmp_path / "build" / "extracted"
    auv = next(extracted.glob("CpfAuv-*")) / "resources" / bundle.package_name() / "physics"
    assert any(Path(f).suffix == ".nbc" for f in first)  # it compiled, into the shared folder
    assert not list(extracted.rglob("*.nbi"))
    assert all(Path(f).is_relative_to(jit_cache.cache_dir(auv, f"{bundle.package_name()}.physics")) for f in first)
    run(2)
    assert cache_files(cache) == first
