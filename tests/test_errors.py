"""Bad input is rejected with the file and key named; failures and Ctrl-C keep results."""
from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from tests.conftest import ROOT

PAPER = (ROOT / "scenarios" / "paper-fig5.toml").read_text()


def _scenario(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "bad.toml"
    path.write_text(text)
    return path


@pytest.mark.parametrize("edit, key, words", [
    (lambda s: s.replace("step = 0.1", "stepp = 0.1"), "run.stepp", "did you mean step"),
    (lambda s: s.replace("k = 0.1 ", 'k = "fast" '), "coordination.k", "expected a finite number, got 'fast'"),
    (lambda s: s.replace('law = "6.9"', 'law = "6.2"'), "coordination.law", "expected one of"),
    (lambda s: s.replace("fraction_down = 0.75", "fraction_down = 1.5"), "network.outage.fraction_down", "[0, 1]"),
    (lambda s: s.replace("delay = 5.0 ", "delay = -1.0 "), "network.delay", "expected a delay >= 0 s"),
    (lambda s: s.replace('["auv2", "auv3"]]', '["auv2", "auv9"]]'), "network.topology", "auv9"),
    (lambda s: s.replace("z0 = -10.0", "z00 = -10.0"), "vehicles.auv1.z00", "did you mean z0"),
    (lambda s: s.replace("pf_type = 2 ", "pf_type = 2.5 "), "vehicle_defaults.pf_type", "expected Integer"),
    (lambda s: s + "\n[extra]\nx = 1\n", "extra", "unknown key"),
    (lambda s: s.replace("[run]", "[run\n"), "", "not valid TOML"),
])
def test_bad_scenarios_name_file_and_key(cpf, tmp_path, edit, key, words):
    path = _scenario(tmp_path, edit(PAPER))
    run = cpf("run", str(path), out=tmp_path / "out")
    assert run.returncode == 2, run.stdout + run.stderr
    assert str(path) in run.stderr
    assert key in run.stderr and words in run.stderr
    assert not (tmp_path / "out" / "results.csv").exists()  # rejected before the run


def test_missing_scenario_file(cpf, tmp_path):
    run = cpf("run", str(tmp_path / "nope.toml"), out=tmp_path / "out")
    assert run.returncode == 2 and "nope.toml" in run.stderr and "no such scenario file" in run.stderr
    assert "`cpf scenarios` lists them" in run.stderr and "did you mean" not in run.stderr


def test_a_near_miss_of_a_shipped_name_gets_the_nearest_names(cpf, tmp_path):
    run = cpf("run", "paper-fig", out=tmp_path / "out")
    assert run.returncode == 2 and "paper-fig: no such scenario file" in run.stderr
    assert "did you mean paper-fig5" in run.stderr and not (tmp_path / "out").exists()


def test_bad_set_override(cpf, tmp_path):
    run = cpf("run", "scenarios/paper-fig5.toml", "--set", "run.stop_time", out=tmp_path)
    assert run.returncode == 2 and "expected key=value" in run.stderr


def test_failing_fmu_stops_with_name_time_message_and_keeps_results(cpf, tmp_path):
    """RK4 sub-steps of 0.1 s are unstable for this controller: the state blows up."""
    run = cpf("run", "scenarios/paper-fig5.toml", "--set", "vehicle_defaults.internal_step=0.1",
              out=tmp_path)
    assert run.returncode == 1
    assert "FMU instance 'auv" in run.stderr and "at t = " in run.stderr
    assert "state is not finite" in run.stderr            # the FMU's own log message
    summary = run.summary
    assert summary["status"] == "failed" and "not finite" in summary["error"]
    rows = (tmp_path / "results.csv").read_text().strip().split("\n")
    assert len(rows) - 1 == summary["steps"] + 1 or len(rows) - 1 == summary["steps"]
    assert 0 < summary["steps"] < 12000


@pytest.mark.parametrize("setting, words", [
    ("vehicles.auv2.pf_type=3", "vehicles.auv2.pf_type: expected 1 (Type I) or 2 (Type II), got 3"),
    ("vehicle_defaults.internal_step=0", "vehicle_defaults.internal_step: expected a positive RK4 sub-step"),
    ("vehicles.auv1.internal_step=-0.01", "vehicles.auv1.internal_step: expected a positive RK4 sub-step in s, got -0.01"),
    ("vehicles.auv1.init_x=nan", "vehicles.auv1.init_x: expected Real (finite), got float nan"),
])
def test_our_fmus_parameter_domains_are_checked_before_the_run(cpf, tmp_path, setting, words):
    """What our FMUs would reject at initialisation (an FMU error at t = 0 before) is a config
    error naming the key. An FMU's own error at initialisation still reaches the user with its
    message: tests/test_mixed_fleet.py, a failing external FMU."""
    run = cpf("run", "scenarios/paper-fig5.toml", "--set", setting, out=tmp_path)
    assert run.returncode == 2 and "paper-fig5.toml" in run.stderr and words in run.stderr, run.stderr
    assert not (tmp_path / "results.csv").exists()


def test_ctrl_c_keeps_results(build_dir, tmp_path):
    cmd = [sys.executable, "-m", "cosim.cli", "--build-dir", str(build_dir), "run",
           "scenarios/paper-fig5.toml", "--out", str(tmp_path), "--no-progress", "--no-plots"]
    proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    results = tmp_path / "results.csv"
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:  # wait until the run is well under way
        if results.exists() and results.stat().st_size > 200_000:
            break
        time.sleep(0.05)
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["status"] == "interrupted"
    rows = results.read_text().strip().split("\n")[1:]
    assert 0 < summary["steps"] < 12000
    assert len(rows) >= summary["steps"]
    assert all(len(r.split(",")) == len(rows[0].split(",")) for r in rows)  # no torn line
