"""Bad input through the real CLI: `cpf run`, `cpf theory`, `cpf sweep`, `cpf check-fmu` and
`cpf run --deployment` end with exit status 2 and one message on stderr naming the file and the
key, no traceback, and no output folder: bad input is rejected before anything is written (a
folder that already holds a run keeps it untouched).  A sample of the in-process fuzz cases of
tests/test_fuzz_scenario.py runs here too.  Slow: each case is a process that loads the FMUs."""
from __future__ import annotations

import tomllib
from pathlib import Path

import pytest
from hypothesis import given
from hypothesis import strategies as st

from tests.conftest import ROOT
from tests.test_fuzz_mutations import dumps, fuzz_settings
from tests.test_fuzz_scenario import SOURCES, _write, scenario_cases

PAPER = ROOT / "scenarios" / "paper-fig5.toml"


def assert_rejected(run, *words: str, command: str = "run") -> str:
    """Exit 2, one `cpf <command>:` line on stderr holding ``words``, no traceback."""
    assert run.returncode == 2, (run.returncode, run.stdout, run.stderr)
    assert "Traceback" not in run.stderr, run.stderr
    messages = [line for line in run.stderr.splitlines() if line.startswith("cpf ")]
    assert len(messages) == 1 and messages[0].startswith(f"cpf {command}: "), run.stderr
    for w in words:
        assert w in messages[0], (w, messages[0])
    return messages[0]


@given(data=st.data())
@fuzz_settings(12)
def test_a_sample_of_the_fuzz_cases_through_cpf_run(cpf, tmp_path_factory, fuzz_counts, data):
    origin, mutation = data.draw(scenario_cases(free=lambda path: False)
                                 .filter(lambda case: case[1].must_reject), label="file, mutation")
    folder = tmp_path_factory.mktemp("cli")
    path = _write(SOURCES[origin], mutation, folder)
    run = cpf("run", str(path), out=folder / "out")
    assert_rejected(run, str(path), *([mutation.key] if mutation.key and mutation.kind != "bytes"
                                      and "[" not in mutation.key else []))
    assert not (folder / "out").exists()
    fuzz_counts.add("scenario files through cpf run", "rejected")


@pytest.mark.parametrize("setting, words", [
    ("vehicles.auv2.pf_type=3", "vehicles.auv2.pf_type: expected 1 (Type I) or 2 (Type II), got 3"),
    ("vehicle_defaults.internal_step=0", "vehicle_defaults.internal_step: expected a positive RK4 sub-step"),
    ("run.stop_time=inf", "run.stop_time: expected a finite number, got inf"),
    ("coordination.v_L=nan", "coordination.v_L: expected a finite number, got nan"),
    ("run.stop_time=1e20", "run.stop_time: stop_time 1e+20 s is 1e+21 steps"),
    ("run.step=0.07", "run.stop_time: 1200.0 s is not a whole number of steps of 0.07 s"),
])
def test_the_known_cases_through_cpf_run_and_cpf_theory(cpf, tmp_path, setting, words):
    run = cpf("run", str(PAPER), "--set", setting, out=tmp_path / "out")
    assert_rejected(run, f"{PAPER}: {words}")
    assert not (tmp_path / "out").exists()
    assert_rejected(cpf("theory", str(PAPER), "--set", setting), f"{PAPER}: {words}", command="theory")


def test_a_non_utf8_scenario_is_named_and_a_previous_run_is_kept(cpf, tmp_path):
    path = tmp_path / "latin1.toml"
    path.write_bytes(PAPER.read_bytes() + "# caf\xe9\n".encode("latin-1"))
    out = tmp_path / "out"
    out.mkdir()
    (out / "summary.json").write_text('{"status": "completed"}\n')   # what an earlier run left
    assert_rejected(cpf("run", str(path), out=out), f"{path}: not UTF-8 text (byte ")
    assert [p.name for p in out.iterdir()] == ["summary.json"]
    assert (out / "summary.json").read_text() == '{"status": "completed"}\n'


def test_a_bad_sweep_file_writes_nothing(cpf, tmp_path):
    doc = tomllib.loads((ROOT / "scenarios" / "sweeps" / "bernoulli-loss-mc.toml").read_text())
    doc["sweep"]["scenario"] = str(ROOT / "scenarios" / "random-loss.toml")
    doc["grid"]["network.loss.p"] = [0.0, 1.5]
    path = tmp_path / "sweep.toml"
    path.write_text(dumps(doc))
    run = cpf("sweep", str(path), "--out", str(tmp_path / "out"), "--no-progress")
    assert_rejected(run, f"{path}: grid.network.loss.p: network.loss.p=1.5: ", "expected a probability in [0, 1]",
                    command="sweep")
    assert not (tmp_path / "out").exists()


def test_a_bad_deployment_file_is_rejected_before_any_node_starts(cpf, tmp_path):
    deployment = tmp_path / "deploy.toml"
    deployment.write_text('[nodes]\nnode1 = ["auv1", "auv2"]\nnode2 = ["auv3", "auv4"]\n')
    run = cpf("run", str(PAPER), "--distributed", "--spawn-local", "--deployment", str(deployment),
              out=tmp_path / "out")
    assert_rejected(run, str(deployment), "nodes.node2: unknown vehicle or FMU instance 'auv4'")
    assert not (tmp_path / "out").exists()


def test_check_fmu_bad_mapping_is_exit_2_and_a_broken_fmu_a_one_line_fail(cpf, tmp_path, fmu_paths):
    mapping = tmp_path / "map.toml"
    mapping.write_text('[mapping]\nyaw = { var = "psi", scale = nan }\n')
    run = cpf("check-fmu", str(fmu_paths["CpfVehicle"]), "--map", str(mapping))
    assert_rejected(run, f"{mapping}: mapping.yaw.scale: expected a finite number, got nan", command="check-fmu")
    broken = tmp_path / "broken.fmu"
    broken.write_bytes(Path(fmu_paths["CpfVehicle"]).read_bytes()[:5000])
    run = cpf("check-fmu", str(broken))
    # check-fmu's answer is its report: FAIL (exit 1) with the one problem on one line
    errors = [line for line in run.stdout.splitlines() if line.startswith("error")]
    assert run.returncode == 1 and "Traceback" not in run.stdout + run.stderr, run.stdout + run.stderr
    assert len(errors) == 1 and f"{broken}: not a valid FMU" in errors[0], run.stdout
