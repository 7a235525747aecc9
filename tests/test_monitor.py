"""`cpf monitor` watches a running co-simulation from another process over Zenoh."""
from __future__ import annotations

import json
import re
import subprocess
import sys

from tests.conftest import ROOT


def test_monitor_sees_the_delivered_messages_of_a_live_run(build_dir, tmp_path):
    base = [sys.executable, "-m", "cosim.cli", "--build-dir", str(build_dir)]
    run = subprocess.Popen(base + ["run", "scenarios/paper-fig5.toml", "--out", str(tmp_path), "--no-progress",
                                   "--no-plots", "--set", "run.stop_time=300"],
                           cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    monitor = subprocess.run(base + ["monitor", str(tmp_path), "--idle", "3", "--wait", "120"],
                             cwd=ROOT, capture_output=True, text=True, timeout=180)
    run.communicate(timeout=180)
    assert run.returncode == 0 and monitor.returncode == 0, monitor.stderr
    summary = json.loads((tmp_path / "summary.json").read_text())
    seen = int(re.search(r"done: (\d+) messages delivered", monitor.stdout).group(1))
    watermark = int(re.search(r"last watermark step (\d+)", monitor.stdout).group(1))
    # The monitor joins while the FMUs start; it may miss the first messages, never invent any.
    assert 0.5 * summary["messages"]["delivered"] < seen <= summary["messages"]["delivered"]
    assert watermark >= 3000
    # Names from the emulator's roster: the paper's links, by name.
    assert {"auv1->auv2", "auv2->auv1", "auv2->auv3", "auv3->auv2"} <= set(re.findall(r"(auv\d->auv\d) \d+", monitor.stdout))
    meta = json.loads((tmp_path / "run.json").read_text())
    assert meta["zenoh_endpoint"].startswith("tcp/127.0.0.1:") and meta["run_id"].startswith("paper-fig5-")


def test_monitor_without_a_run_times_out_with_a_message(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "cosim.cli", "monitor", str(tmp_path), "--wait", "1"],
                          cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2 and "no running run found" in proc.stderr
