"""A stranger on a running run's Zenoh endpoint changes nothing and is counted.

A foreign session joins the endpoint named in run.json as soon as it appears and, until the
run ends, forges gamma for the coordination laws (tx and rx), a watermark far ahead,
handshakes, node commands, replies and set-ups, and replays every genuine sample it sees.
The run's results.csv and network.csv are byte for byte those of the undisturbed run, and
summary.json counts what was dropped."""
from __future__ import annotations

import json
import subprocess
import sys

import pytest

from tests.conftest import ROOT
from tests.stranger import Stranger, wait_for_run

SCENARIO = "scenarios/paper-fig5.toml"
SETS = ("--set", "run.stop_time=300")


def _disturbed_run(build_dir, out, *extra: str, mode: str) -> tuple[dict, Stranger]:
    cmd = [sys.executable, "-m", "cosim.cli", "--build-dir", str(build_dir), "run", SCENARIO, *SETS,
           "--no-plots", "--no-progress", "--out", str(out), *extra]
    run = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        meta = wait_for_run(out)
        stranger = Stranger(meta["zenoh_endpoint"], meta["run_id"], mode=mode).start()
        try:
            _, stderr = run.communicate(timeout=300)
        finally:
            stranger.stop()
    finally:
        if run.poll() is None:
            run.kill()
            run.wait()
    assert run.returncode == 0, stderr
    assert "cpf: dropped a sample on" in stderr    # said, once per key
    return json.loads((out / "summary.json").read_text()), stranger


@pytest.fixture(scope="module")
def clean(cpf, tmp_path_factory):
    out = tmp_path_factory.mktemp("clean")
    run = cpf("run", SCENARIO, *SETS, "--no-plots", out=out)
    assert run.returncode == 0, run.stderr
    assert run.summary["intrusions"] == {"dropped": 0, "keys": {}}
    return out


def _same_outputs(a, b) -> None:
    for name in ("results.csv", "network.csv"):
        assert (a / name).read_bytes() == (b / name).read_bytes(), name


def test_stranger_in_process(clean, build_dir, tmp_path):
    summary, stranger = _disturbed_run(build_dir, tmp_path, mode="peer")
    _same_outputs(clean, tmp_path)
    rid = json.loads((tmp_path / "run.json").read_text())["run_id"]
    keys = summary["intrusions"]["keys"]
    assert summary["intrusions"]["dropped"] == sum(keys.values()) > 0 and stranger.forged > 0
    base = f"cpf/{rid}/net"
    # Forged batches at the emulator (from the run's one station, from one that is not of the
    # run) and at the station (gamma and a watermark far ahead), a forged hello; replays of
    # genuine batches each way are dropped there too.
    assert {f"{base}/tx/local", f"{base}/tx/intruder", f"{base}/tx/node1", f"{base}/rx/local",
            f"{base}/hello/local", f"{base}/hello/node1"} <= set(keys)
    assert stranger.replayed > 0


def test_stranger_distributed(clean, build_dir, tmp_path):
    summary, stranger = _disturbed_run(build_dir, tmp_path, "--distributed", "--spawn-local", "3",
                                       mode="client")
    _same_outputs(clean, tmp_path)
    rid = json.loads((tmp_path / "run.json").read_text())["run_id"]
    keys = summary["intrusions"]["keys"]
    assert summary["intrusions"]["dropped"] == sum(keys.values()) > 0
    base = f"cpf/{rid}"
    # At the master: forged gamma, replies and set-up failures; at the nodes (reported as they
    # stop): forged deliveries, watermarks, commands and set-ups.
    assert {f"{base}/net/tx/node1", f"{base}/net/tx/intruder", f"{base}/node/node1/reply",
            f"{base}/node/node1/ready"} <= set(keys)
    assert {f"{base}/net/rx/node1", f"{base}/node/node1/cmd", f"{base}/node/node1/setup"} <= set(keys)
    assert stranger.replayed > 0
