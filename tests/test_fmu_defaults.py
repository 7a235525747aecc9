"""Every FMU we build gives a sane, finite run with its own defaults (no start value set, inputs
held at their start values) in two independent importers: OSP's libcosim (libcosimpy, the
harness of tests/test_fmu_standard.py) and fmpy's simulate_fmu.

Why CpfAuv's defaults once failed in libcosim (t = 1.4 s, `state is not finite`) but seemed
fine in fmpy: the hosts do not differ, the horizons did. The old default start was the origin,
the axis of the default helix, c1 = 20 m off the path, at rest; the PF transient from there is
too fast for RK4 at the default internal_step of 0.05 s, and the closed loop diverges in the
doStep that ends at 1.4 s, whatever the host, at communication steps of 0.1 and 0.05 s (0.02 s
sub-steps are stable). libcosim ran 100 steps of 0.05 s = 5 s; fmpy's simulate_fmu without a
stop time runs 1 s (no DefaultExperiment: start + 1 s), and with one it stops without an error
at the last good point, as the FMU's failing doStep returns fmi2Discard. Start values, initial
gamma, v_r (0.5) and the call sequence are the same in both. The defaults now start the vehicle
on its default path, at p_d(0) (fmus/physics/params.py, DEFAULT_START).
"""
from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if __name__ == "__main__":   # the worker, run as a script
    sys.path.insert(0, str(ROOT))

import pytest  # noqa: E402

from tests.test_fmu_standard import libcosim  # noqa: E402

STOP = 60.0                  # s of simulated time per run
STEPS = (0.1, 0.05, 0.02)    # s, communication steps
FMUS = ("CpfAuv", "CpfCoordination", "CpfVehicle", "CpfPathFollower")


def _outputs(path: Path) -> list[str]:
    from fmpy import read_model_description
    return [v.name for v in read_model_description(str(path)).modelVariables
            if v.causality == "output" and v.type == "Real"]


@pytest.fixture(scope="module")
def libcosim_runs(fmu_paths, tmp_path_factory):
    """One libcosim process per FMU (our FMUs bundle their physics as one Python package each:
    two of them in one interpreter would share the first one's copy)."""
    runs = {}
    for name in FMUS:
        cases = [dict(fmu_path=str(fmu_paths[name]), step=h, n_steps=round(STOP / h), real_start={}, int_start={},
                      bool_start={}, outputs=_outputs(fmu_paths[name]), instance_name=f"{name}_{i}")
                 for i, h in enumerate(STEPS)]
        runs.update(zip([(name, h) for h in STEPS], libcosim(tmp_path_factory.mktemp(name), cases, timeout=900)))
    return runs


def _fmpy_worker(spec_path: str, out_path: str) -> None:
    """In a subprocess (see fmpy_runs): simulate_fmu for every case of the spec, saved as npz."""
    import json
    from fmpy import simulate_fmu
    code = 0
    try:
        results = {}
        for i, case in enumerate(json.loads(Path(spec_path).read_text())):
            r = simulate_fmu(case["fmu"], step_size=case["step"], stop_time=case["stop"],
                             output_interval=case["step"], output=case["outputs"], start_values=case["start"])
            results[f"case{i}"] = np.array([[row[n] for n in ("time", *case["outputs"])] for row in r])
        np.savez(out_path, **results)
    except Exception:
        import traceback
        traceback.print_exc()
        code = 1
    from cosim.exit import hard_exit
    hard_exit(code)


if __name__ == "__main__" and len(sys.argv) == 4 and sys.argv[1] == "--fmpy-worker":
    _fmpy_worker(sys.argv[2], sys.argv[3])


def fmpy(tmp_path: Path, cases: list[dict]) -> list[np.ndarray]:
    """simulate_fmu on each case (fmu, step, stop, outputs, start) in one subprocess: each
    simulate_fmu unpacks the FMU afresh and deletes it after, and the bundled physics package
    would stay imported from the deleted folder."""
    import json
    import subprocess
    spec, out = tmp_path / "fmpy_spec.json", tmp_path / "fmpy_out.npz"
    spec.write_text(json.dumps(cases))
    proc = subprocess.run([sys.executable, __file__, "--fmpy-worker", str(spec), str(out)], capture_output=True,
                          text=True, timeout=900, cwd=ROOT)
    assert proc.returncode == 0 and out.exists(), proc.stdout + proc.stderr
    with np.load(out) as data:
        return [data[f"case{i}"] for i in range(len(cases))]


def _sane(name: str, h: float, res: np.ndarray, outputs: list[str]) -> None:
    """res: (time, outputs...) at t_k = k h, k = 0 .. STOP / h."""
    n = round(STOP / h)
    assert res.shape == (n + 1, len(outputs) + 1), (name, h, res.shape)
    np.testing.assert_allclose(res[:, 0], np.arange(n + 1) * h, atol=1e-9)
    assert np.isfinite(res).all(), (name, h)
    col = {o: res[:, i + 1] for i, o in enumerate(outputs)}
    t = res[:, 0]
    if name in ("CpfAuv", "CpfPathFollower"):      # Type II: gamma_dot = v_r = 0.5 exactly
        np.testing.assert_allclose(col["gamma"], col["gamma"][0] + 0.5 * t, atol=1e-9)
    if name == "CpfAuv":                            # starts on its path and stays close to it
        assert col["e_norm"][0] < 1e-9 and col["e_norm"].max() < 1.0
        assert np.abs(col["u1"]).max() < 20.0       # N: a sane thrust, not a start transient
    if name == "CpfPathFollower":   # the vehicle held at the path's start point: no error at first
        assert col["e_norm"][0] < 1e-9 and abs(col["force_x"][0]) < 20.0
    if name == "CpfVehicle":                        # no force: it stays where it starts
        assert np.ptp(col["x"]) == 0.0 and np.ptp(col["y"]) == 0.0 and col["x"][0] == pytest.approx(-20 / math.sqrt(2))
    if name == "CpfCoordination":                   # no neighbour: v_L / (1 + k tau), constant
        assert np.ptp(col["v_r"]) == 0.0 and 0.0 < col["v_r"][0] <= 0.5


@pytest.mark.parametrize("h", STEPS)
@pytest.mark.parametrize("name", FMUS)
def test_defaults_give_a_sane_finite_run_in_libcosim(libcosim_runs, fmu_paths, name, h):
    res = libcosim_runs[(name, h)]
    t = np.arange(len(res)) * h
    _sane(name, h, np.column_stack([t, res]), _outputs(fmu_paths[name]))


@pytest.fixture(scope="module")
def fmpy_runs(fmu_paths, tmp_path_factory):
    runs = {}
    for name in FMUS:   # one process per FMU, as for libcosim
        cases = [dict(fmu=str(fmu_paths[name]), step=h, stop=STOP, outputs=_outputs(fmu_paths[name]), start={})
                 for h in STEPS]
        runs.update(zip([(name, h) for h in STEPS], fmpy(tmp_path_factory.mktemp(name), cases)))
    return runs


@pytest.mark.parametrize("h", STEPS)
@pytest.mark.parametrize("name", FMUS)
def test_defaults_give_a_sane_finite_run_in_fmpy(fmpy_runs, fmu_paths, name, h):
    _sane(name, h, fmpy_runs[(name, h)], _outputs(fmu_paths[name]))


def test_the_old_default_start_fails_alike_in_both_hosts_fmpy_only_stops_quietly(fmu_paths, tmp_path):
    """The regression: from the helix axis, at rest, both hosts see the closed loop diverge in
    the doStep ending at t = 1.4 s (h = 0.05 s); fmpy's simulate_fmu returns what it had."""
    path, old = str(fmu_paths["CpfAuv"]), {"init_x": 0.0, "init_y": 0.0, "init_z": 0.0}
    to_5s, no_stop = fmpy(tmp_path, [dict(fmu=path, step=0.05, stop=5.0, outputs=["gamma"], start=old),
                                     dict(fmu=path, step=0.05, stop=None, outputs=["gamma"], start=old)])
    assert to_5s[-1, 0] == pytest.approx(1.35) and np.isfinite(to_5s).all()   # no error, 1.35 s of 5
    assert no_stop[-1, 0] == pytest.approx(1.0) and np.isfinite(no_stop).all()  # no stop time: 1 s
    with pytest.raises(AssertionError, match=r"step 27 failed"):
        libcosim(tmp_path, [dict(fmu_path=path, step=0.05, n_steps=100, real_start=old, int_start={},
                                 bool_start={}, outputs=["gamma"])])
