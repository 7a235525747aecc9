"""Real runs over the acoustic channel: paper-tdma in-process and distributed give the same
files; every packet of a TDMA run is delivered with the theory's delay; vehicles that drift
apart lose their links exactly when their recorded distance leaves the range model's ranges;
age compensation changes the run (and only when asked)."""
from __future__ import annotations

import csv
import json
import math

import numpy as np
import pytest

TDMA = "scenarios/paper-tdma.toml"
DRIFT = "scenarios/drift-out-of-range.toml"


def _packets(out):
    with (out / "network.csv").open(newline="") as f:
        return list(csv.DictReader(f))


def test_paper_tdma_in_process_equals_distributed(cpf, tmp_path):
    short = ("--set", "run.stop_time=120.0", "--no-plots")
    local = cpf("run", TDMA, *short, out=tmp_path / "local")
    dist = cpf("run", TDMA, *short, "--distributed", "--spawn-local", "3", out=tmp_path / "dist")
    assert local.returncode == 0, local.stderr
    assert dist.returncode == 0, dist.stderr
    for name in ("results.csv", "network.csv"):
        assert (tmp_path / "dist" / name).read_bytes() == (tmp_path / "local" / name).read_bytes(), name
    rows = _packets(tmp_path / "local")
    # 12 s frame, 3 slots: auv1 and auv3 one link each, auv2 two; 10 frames in 120 s, and
    # auv1's packet of the last step (t = 120 s: its slot starts the 11th frame)
    assert len(rows) == 10 * 4 + 1 and all(r["cause"] == "" and r["status"] == "delivered" for r in rows)
    for r in rows:   # airtime 3.2 s + r/c + 0.5 s processing -> the next step: 3.8 s (cpf theory)
        assert float(r["delivery_time"]) - float(r["send_time"]) == pytest.approx(3.8)
        assert float(r["airtime"]) == pytest.approx(3.2)
        assert float(r["delay"]) == pytest.approx(3.2 + 0.5 + float(r["distance"]) / 1500.0, abs=1e-6)
    assert json.loads((tmp_path / "local" / "summary.json").read_text())["channel"]["delivered_fraction"] == 1.0


def test_age_compensation_changes_the_run_only_when_on(cpf, tmp_path):
    short = ("--set", "run.stop_time=120.0", "--no-plots")
    off = cpf("run", TDMA, *short, out=tmp_path / "off")
    on = cpf("run", TDMA, *short, "--set", "coordination.age_compensation=true", out=tmp_path / "on")
    assert off.returncode == 0 and on.returncode == 0, on.stderr
    assert (tmp_path / "on" / "network.csv").read_bytes() != b""
    g_off, g_on = off.results()["auv1.gamma"], on.results()["auv1.gamma"]
    t = off.results()["time"]
    first = int(np.argmax(t >= 3.8))   # before the first delivery (auv1 -> auv2 at 3.8 s) the runs are one
    assert np.array_equal(g_off[:first], g_on[:first])
    assert not np.allclose(g_off[-100:], g_on[-100:])
    # compensated, the group runs faster: gamma_j + v_L* age pulls every vehicle forward
    assert g_on[-1] > g_off[-1]


def test_drift_out_of_range_against_the_recorded_positions(cpf, tmp_path):
    run = cpf("run", DRIFT, "--set", "run.stop_time=800.0", "--no-plots", out=tmp_path / "drift")
    assert run.returncode == 0, run.stderr
    res = run.results()
    t = res["time"]
    rows = _packets(tmp_path / "drift")
    causes = {r["cause"] for r in rows}
    assert causes == {"", "out-of-range"}, causes
    comm, detection = 20.0, 25.0
    checked = 0
    for r in rows:
        a, b = r["src"], r["dst"]
        k = int(round(float(r["tx_time"]) / 0.1))   # slot starts fall on steps here
        pa = np.array([res[f"{a}.{c}"][k] for c in "xyz"])
        pb = np.array([res[f"{b}.{c}"][k] for c in "xyz"])
        d = float(np.linalg.norm(pa - pb))
        # the record's distance: transmitter at tx to receiver at the arrival (< 0.3 s later)
        assert float(r["distance"]) == pytest.approx(d, abs=1.0)
        if d > detection:   # nothing beyond the detection range (by the recorded positions)
            assert r["cause"] == "out-of-range" and r["status"] == "dropped", (r, d)
            checked += 1
        # p_success = 1: decoded exactly within comm_range (the record's own distance)
        assert (r["cause"] == "out-of-range") == (float(r["distance"]) > comm), r
    assert checked > 100   # the links do leave the range within the run
    out_times = [float(r["tx_time"]) for r in rows if r["cause"] == "out-of-range" and r["src"] == "auv2"
                 and r["dst"] == "auv3"]
    assert 350.0 < min(out_times) < 550.0   # 20 m apart near g = 160, ~0.38 1/s (the scenario file)
