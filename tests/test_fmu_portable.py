"""Our FMUs in other hosts: each runs its own code whatever else the process has loaded.

Every FMU alone in a fresh process gives the reference numbers; then all four in sequence
(each freed, its folder deleted, before the next: what fmpy.simulate_fmu does) and all four
together in one process, in FMPy and in libcosim, must give exactly those numbers.  Two
builds whose physics differ by a constant run side by side, each with its own physics.
A missing dependency fails fmi2Instantiate with a message naming it and the Python.
"""
from __future__ import annotations

import importlib.util
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from fmus import build, bundle

pytestmark = pytest.mark.slow
# The other masters run when installed (the test extra installs them; CI does).
HOST_NAMES = ("fmpy", *(h for h, module in (("libcosim", "libcosimpy"), ("ecos", "ecospy"))
                        if importlib.util.find_spec(module) is not None))
ROOT = Path(__file__).resolve().parents[1]
HOSTS = Path(__file__).resolve().parent / "fmu_hosts.py"
STEP, N_STEPS = 0.1, 20

# Start values (inputs held there) and the outputs read, per FMU.
CASES = {
    "CpfAuv": ({"v_r": 0.4, "pf_type": 2, "init_x": 5.0, "init_y": -10.0, "init_z": -5.0},
               ["gamma", "e_norm", "x", "y", "z", "u1"]),
    "CpfCoordination": ({"law": 51, "k": 0.1, "v_L": 0.5, "gamma": 1.0, "nbr1_gamma": 2.0, "nbr1_valid": True},
                        ["v_r"]),
    "CpfVehicle": ({"force_x": 20.0, "torque_z": 1.0}, ["x", "y", "u", "yaw"]),
    "CpfPathFollower": ({"v_r": 0.5, "x": 1.0, "y": -2.0, "u": 1.0}, ["gamma", "force_x", "torque_z", "e_norm"]),
}


def run_host(tmp_path: Path, host: str, mode: str, fmus: list[tuple[Path, str]],
             env: dict | None = None, python: list[str] | None = None) -> subprocess.CompletedProcess:
    spec = {"host": host, "mode": mode, "step": STEP, "n_steps": N_STEPS,
            "cases": [{"fmu": str(path), "start": CASES[kind][0], "outputs": CASES[kind][1]} for path, kind in fmus]}
    tag = f"{host}-{mode}-{len(list(tmp_path.glob('spec-*')))}"
    spec_path, out = tmp_path / f"spec-{tag}.json", tmp_path / f"out-{tag}.npz"
    spec_path.write_text(json.dumps(spec))
    proc = subprocess.run([*(python or [sys.executable]), str(HOSTS), str(spec_path), str(out)], cwd=tmp_path,
                          capture_output=True, text=True, timeout=300, env=env)
    proc.out = out
    return proc


def series(tmp_path: Path, host: str, mode: str, fmus: list[tuple[Path, str]]) -> list[np.ndarray]:
    proc = run_host(tmp_path, host, mode, fmus)
    assert proc.returncode == 0 and proc.out.exists(), (
        f"{host} {mode} failed (exit {proc.returncode}):\n{proc.stdout}\n{proc.stderr}")
    with np.load(proc.out) as data:
        return [data[f"case{i}"] for i in range(len(fmus))]


@pytest.fixture(scope="module")
def fresh(fmu_paths, tmp_path_factory) -> dict[tuple[str, str], np.ndarray]:
    """Each FMU alone in a process of its own, per host: the reference numbers."""
    tmp = tmp_path_factory.mktemp("fresh")
    return {(host, kind): series(tmp, host, "sequence", [(fmu_paths[kind], kind)])[0]
            for host in HOST_NAMES for kind in CASES}


def test_the_reference_numbers_are_physics(fresh) -> None:
    v_r = fresh[("fmpy", "CpfCoordination")][:, 0]
    np.testing.assert_allclose(v_r, 0.5 + 0.1 * (2.0 - 1.0), rtol=0, atol=1e-15)   # law 5.1
    gamma = fresh[("fmpy", "CpfAuv")][:, 0]
    np.testing.assert_allclose(np.diff(gamma), 0.4 * STEP, rtol=1e-12)   # Type II: gamma' = v_r
    assert np.all(np.diff(fresh[("fmpy", "CpfVehicle")][:, 2]) > 0)     # pushed forward: it speeds up
    for host in HOST_NAMES:
        for kind in CASES:
            assert np.all(np.isfinite(fresh[(host, kind)])), (host, kind)


@pytest.mark.parametrize("host", HOST_NAMES)
@pytest.mark.parametrize("mode", ["sequence", "together"])
def test_every_fmu_in_one_process_gives_the_fresh_process_numbers(host, mode, fresh, fmu_paths, tmp_path) -> None:
    kinds = [*CASES] * 3   # thrice each: later loads of a kind meet the earlier ones' leftovers
    runs = series(tmp_path, host, mode, [(fmu_paths[k], k) for k in kinds])
    for kind, got in zip(kinds, runs):
        np.testing.assert_array_equal(got, fresh[(host, kind)], err_msg=f"{kind} in {host}, {mode}")


CONSTANT = 0.125   # added to law 5.1's v_r in the variant build


@pytest.fixture(scope="module")
def variant(tmp_path_factory) -> dict[str, Path]:
    """A second build whose physics differs by a constant: law 5.1 returns v_L + k sum + 0.125."""
    tmp = tmp_path_factory.mktemp("variant")
    root = tmp / "fmus"
    shutil.copytree(bundle.SOURCE_ROOT, root, ignore=shutil.ignore_patterns("__pycache__"))
    law = root / "physics" / "coordination.py"
    text = law.read_text()
    assert text.count("return v_L + k * total\n") == 1
    law.write_text(text.replace("return v_L + k * total\n", f"return v_L + k * total + {CONSTANT!r}\n"))
    assert bundle.package_name(root) != bundle.package_name()
    return {kind: build.build_one(build.FmuSource(kind, script), tmp / "build", root)
            for kind, script in [("CpfCoordination", "cpf_coordination.py"), ("CpfAuv", "cpf_auv.py")]}


@pytest.mark.parametrize("host", HOST_NAMES)
@pytest.mark.parametrize("mode", ["sequence", "together"])
def test_two_builds_in_one_process_each_run_their_own_physics(host, mode, variant, fresh, fmu_paths,
                                                              tmp_path) -> None:
    ours, theirs = fmu_paths["CpfCoordination"], variant["CpfCoordination"]
    fmus = [(ours, "CpfCoordination"), (theirs, "CpfCoordination"), (fmu_paths["CpfAuv"], "CpfAuv"),
            (variant["CpfAuv"], "CpfAuv"), (ours, "CpfCoordination")]
    a, b, auv_a, auv_b, a_again = series(tmp_path, host, mode, fmus)
    reference = fresh[(host, "CpfCoordination")]
    np.testing.assert_array_equal(a, reference)
    np.testing.assert_array_equal(a_again, reference)
    np.testing.assert_allclose(b - a, CONSTANT, rtol=0, atol=1e-15)
    # The AUVs' physics is the same in both builds: the same numbers from either.
    np.testing.assert_array_equal(auv_a, fresh[(host, "CpfAuv")])
    np.testing.assert_array_equal(auv_b, fresh[(host, "CpfAuv")])


def test_the_model_description_and_documentation_say_what_the_fmu_needs(fmu_paths) -> None:
    import zipfile
    from fmpy import read_model_description
    for kind, path in fmu_paths.items():
        assert build.RUNTIME_NEEDS in read_model_description(path).description, kind
        with zipfile.ZipFile(path) as z:
            html = z.read("documentation/index.html").decode()
            names = z.namelist()
        assert "numpy" in html and kind in html
        package = bundle.package_name()
        assert f"resources/{package}/physics/coordination.py" in names       # the bundle, under its own name
        assert not any(n.startswith(("resources/cpf_physics", "resources/cpf_fmu_support")) for n in names)


def numpy_free_python(tmp_path: Path, *packages: str) -> tuple[list[str], dict]:
    """A new virtual environment without numpy that holds only `packages` (links to this
    environment's copies) and, for Ecos, the TBB runtime in its lib/ as the `tbb` wheel puts it;
    this project on PYTHONPATH (the worker and cosim.peers)."""
    import importlib.util
    import venv
    env_dir = tmp_path / "venv"
    venv.EnvBuilder(with_pip=False, symlinks=True).create(env_dir)
    python = env_dir / "bin" / "python"
    site = Path(subprocess.run([str(python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                               capture_output=True, text=True, check=True).stdout.strip())
    for name in packages:
        (site / name).symlink_to(Path(importlib.util.find_spec(name).origin).parent)
    for lib in (Path(sys.prefix) / "lib").glob("libtbb*.so*"):
        (env_dir / "lib" / lib.name).symlink_to(lib)
    env = {k: v for k, v in os.environ.items() if not k.startswith(("PYTHON", "VIRTUAL_ENV"))}
    env["PYTHONPATH"] = str(ROOT)
    check = subprocess.run([str(python), "-c", "import numpy"], env=env, capture_output=True)
    assert check.returncode != 0, "numpy is importable: the test would prove nothing"
    return [str(python)], env


@pytest.mark.parametrize("host, packages", [(h, (m,)) for h, m in (("libcosim", "libcosimpy"), ("ecos", "ecospy"))
                                            if h in HOST_NAMES])
def test_a_missing_numpy_is_said_at_instantiation(host, packages, fmu_paths, tmp_path) -> None:
    python, env = numpy_free_python(tmp_path, *packages)
    proc = run_host(tmp_path, host, "sequence", [(fmu_paths["CpfAuv"], "CpfAuv")], env=env, python=python)
    said = proc.stdout + proc.stderr
    assert "CpfAuv (cpf-cosim build" in said and "cannot import 'numpy'" in said, said
    assert f"Python {sys.version.split()[0]} at {tmp_path / 'venv'}" in said and "Needs on the target" in said
    if host == "libcosim":
        assert proc.returncode == 3, said   # libcosim reports the failed instantiation: the worker says so
    else:
        # Ecos 0.7.2 goes on to call fmi2SetupExperiment on the NULL instance and crashes in it
        # (gdb: fmi2SetupExperiment <- fmilibcpp::fmi2_slave::enter_initialization_mode): the
        # message above, on stderr before the crash, is what the user gets.
        assert proc.returncode != 0


def test_a_missing_numpy_is_said_at_instantiation_in_fmpy(fmu_paths, tmp_path) -> None:
    """FMPy itself needs numpy, so the host hides it from the FMU (sys.modules['numpy'] = None
    while instantiating): the FMU's import fails as it would without numpy."""
    spec_env = {**os.environ, "CPF_TEST_HIDE_MODULES": "numpy"}
    proc = run_host(tmp_path, "fmpy", "sequence", [(fmu_paths["CpfAuv"], "CpfAuv")], env=spec_env)
    said = proc.stdout + proc.stderr
    assert proc.returncode == 3, said
    assert "CpfAuv (cpf-cosim build" in said and "cannot import 'numpy'" in said, said
