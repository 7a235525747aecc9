"""Real runs over the acoustic channel: paper-tdma in-process and distributed give the same
files; every packet of a TDMA run is delivered with the theory's delay; vehicles that drift
apart lose their links exactly when their recorded distance leaves the range model's ranges;
age compensation changes the run (and only when asked); a third-party vehicle FMU (split from its
path follower) reports its true position to the channel."""
from __future__ import annotations

import csv
import json
import math

from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]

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
    summaries = [json.loads((tmp_path / side / "summary.json").read_text()) for side in ("local", "dist")]
    assert summaries[0]["channel"]["delivered_fraction"] == 1.0
    # freshness 12 s = the frame: every neighbour present from the step its first packet lands
    # (auv3 -> auv2 at 11.8 s) to the end: the graph the laws had is connected 1 - 118/1200
    first_all = max(min(float(r["delivery_time"]) for r in rows if (r["src"], r["dst"]) == link)
                    for link in {(r["src"], r["dst"]) for r in rows})
    assert first_all == pytest.approx(11.8)
    assert summaries[0]["delivered_connected_fraction"] == summaries[1]["delivered_connected_fraction"] \
        == pytest.approx(1 - 118 / 1200)
    assert summaries[0]["graph_connected_fraction"] is None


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


SURVEY_C = "scenarios/survey-c-vehicle.toml"
RANGE_CHANNEL = """[network]
freshness = 1.5
seed = 0

[network.channel]
modem = "micromodem-psk5400"
mac = "tdma"

[network.channel.tdma]
frame = 1.5

[network.channel.range]
comm_range = 200.0
detection_range = 250.0
interference_range = 600.0
p_success = 1.0
"""


def test_a_third_party_vehicle_reports_its_true_position_to_the_channel(cpf, tmp_path):
    # survey-c-vehicle's auv3 is the C vehicle FMU (its own frames) with our path follower: its
    # position reaches the channel through the split path (mapped contract outputs), not the
    # composite AUV's outputs.  Every record's distance must be the recorded positions' (NED).
    text = (ROOT / SURVEY_C).read_text()
    assert "[network]\ndelay = 1.0\n" in text
    scenario = tmp_path / "split-channel.toml"
    scenario.write_text(text.replace("[network]\ndelay = 1.0\n", RANGE_CHANNEL)
                        .replace('name = "survey-c-vehicle"', 'name = "split-channel"'))
    run = cpf("run", str(scenario), "--set", "run.stop_time=60.0", "--no-plots", out=tmp_path / "out")
    assert run.returncode == 0, run.stderr
    res, step = run.results(), 0.02
    rows = _packets(tmp_path / "out")
    assert {r["status"] for r in rows} == {"delivered"} and len(rows) == 40 * 4 + 1   # 40 frames of 1.5 s
    with_auv3 = 0
    for r in rows:
        k = int(round(float(r["tx_time"]) / step))   # slot starts fall on steps
        pa, pb = (np.array([res[f"{n}.{c}"][k] for c in "xyz"]) for n in (r["src"], r["dst"]))
        # transmitter at tx to receiver at the arrival 0.05 s later: vehicles at <= 1 m/s move < 5 cm
        assert float(r["distance"]) == pytest.approx(float(np.linalg.norm(pa - pb)), abs=0.02), r
        assert float(r["delay"]) == pytest.approx(float(r["airtime"]) + 0.5 + float(r["distance"]) / 1500.0, abs=1e-6)
        with_auv3 += "auv3" in (r["src"], r["dst"])
    assert with_auv3 == 80
    # the fleet moved (about 15 m): a position stuck at the start would miss by metres
    assert np.hypot(res["auv3.x"][-1] - res["auv3.x"][0], res["auv3.y"][-1] - res["auv3.y"][0]) > 10.0
