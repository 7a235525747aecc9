"""The network scenarios end to end: determinism of seeded loss, and what the theory says."""
from __future__ import annotations

import json

import pytest


def test_same_seed_same_network_log_other_seed_other(cpf, tmp_path):
    args = ("run", "scenarios/random-loss.toml", "--no-plots", "--set", "run.stop_time=100")
    a = cpf(*args, out=tmp_path / "a")
    b = cpf(*args, out=tmp_path / "b")
    c = cpf(*args, "--set", "network.seed=8", out=tmp_path / "c")
    assert a.returncode == b.returncode == c.returncode == 0, c.stderr
    log_a, log_b, log_c = ((tmp_path / x / "network.csv").read_bytes() for x in "abc")
    assert log_a == log_b and log_a != log_c
    assert (tmp_path / "a" / "results.csv").read_bytes() == (tmp_path / "b" / "results.csv").read_bytes()
    m = a.summary["messages"]
    assert 0.25 < m["dropped"] / m["link_messages"] < 0.35  # p = 0.3, ~4000 messages


def test_session_layouts_give_the_same_bytes(cpf, tmp_path):
    """Ports on the emulator's session or one session each (TCP loopback): same run, same files."""
    args = ("run", "scenarios/bursty-loss.toml", "--no-plots", "--set", "run.stop_time=100")
    shared = cpf(*args, out=tmp_path / "shared")
    per_port = cpf(*args, "--network-sessions", "per-port", out=tmp_path / "per-port")
    assert shared.returncode == per_port.returncode == 0, per_port.stderr
    for name in ("results.csv", "network.csv"):
        assert (shared.out / name).read_bytes() == (per_port.out / name).read_bytes(), name
    assert json.loads((per_port.out / "run.json").read_text())["network_sessions"] == "per-port"
    assert shared.summary["messages"]["dropped"] > 0


def test_ucm_switching_agrees_although_no_graph_is_connected(cpf, tmp_path):
    theory = cpf("theory", "scenarios/ucm-switching.toml", "--json", str(tmp_path / "t.json"))
    result = json.loads((tmp_path / "t.json").read_text())
    assert theory.returncode == 0 and result["ucm"]["holds"] and result["lemma_6_2"]["holds"]
    assert result["connected_fraction"] == 0.0 and result["bcl"]["alpha"] == 1.0
    run = cpf("run", "scenarios/ucm-switching.toml", "--no-plots", "--set", "run.stop_time=400", out=tmp_path)
    assert run.returncode == 0, run.stderr
    assert run.summary["max_final_coordination_error"] < 1e-3
    for value in run.summary["final_gamma_dot"].values():
        assert value == pytest.approx(0.5 / 1.2, rel=1e-4)


def test_nonhomogeneous_delays_fall_outside_the_lemmas(cpf, tmp_path):
    theory = cpf("theory", "scenarios/nonhomogeneous-delays.toml", "--json", str(tmp_path / "t.json"))
    result = json.loads((tmp_path / "t.json").read_text())
    assert theory.returncode == 0 and not result["lemma_6_2"]["holds"]
    assert not result["lemma_6_2"]["conditions"]["homogeneous_delay"]["holds"]
