"""The master's execution order within a macro step on the real paper FMUs, and what it implies
for the numbers (the same order on fake instances, in milliseconds: tests/test_master_order.py)."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from cosim.fmi import load_model
from cosim.engine.master import Master, MasterOptions
from cosim.engine.recorder import NetworkLog, ResultsRecorder
from cosim.scenario import build_system, load_scenario
from cosim.engine.system import Connection, InstanceSpec, System, feedthrough_order
from network.inprocess import InProcessNetwork
from tests.conftest import ROOT

N_STEPS = 20


@pytest.fixture(scope="module")
def traced_run(fmu_paths, build_dir, tmp_path_factory):
    """The paper's three AUVs with zero delay and no losses, 20 steps, every event traced."""
    out = tmp_path_factory.mktemp("master")
    extract = build_dir / "extracted"
    auv = load_model(fmu_paths["CpfAuv"], extract)
    scn = load_scenario(ROOT / "scenarios" / "paper-fig5.toml", auv,
                        ["network.delay=0.0", 'network.outage="none"', f"run.stop_time={N_STEPS * 0.1}"])
    system = build_system(scn, fmu_paths["CpfAuv"], fmu_paths["CpfCoordination"])
    events: list[tuple[str, str, int]] = []
    options = MasterOptions(step=scn.step, stop_time=scn.stop_time, extract_dir=extract, progress=False,
                            trace=lambda event, name, k: events.append((event, name, k)))
    recorder = ResultsRecorder(out / "results.csv", [f"{i}.{v}" for i, v in system.record], N_STEPS + 1)
    netlog = NetworkLog(out / "network.csv", scn.step)
    master = Master(system, options, None, recorder)
    try:
        with InProcessNetwork("master-test", scn.plan, netlog, timeout=5.0) as network:
            master.network = network
            master.setup()
            master.run()
    finally:
        master.close()
        recorder.close()
        netlog.close()
    cols = {name: recorder.rows[:, i] for i, name in enumerate(recorder.columns)}
    return events, cols, scn


def test_order_of_one_macro_step(traced_run):
    events, _, _ = traced_run
    step3 = [(e, n) for e, n, k in events if k == 3]
    assert step3 == [
        ("read", "auv1"), ("read", "auv2"), ("read", "auv3"),          # outputs at t_k
        ("exchange", "network"),                                       # gammas over Zenoh
        ("receive", "auv1_coord"), ("receive", "auv2_coord"), ("receive", "auv3_coord"),
        ("set", "auv1_coord"), ("read", "auv1_coord"),                 # feed-through: Gauss-Seidel
        ("set", "auv2_coord"), ("read", "auv2_coord"),
        ("set", "auv3_coord"), ("read", "auv3_coord"),
        ("set", "auv1"), ("set", "auv2"), ("set", "auv3"),             # v_r(t_k) to the AUVs
        ("step", "auv1"), ("step", "auv1_coord"), ("step", "auv2"), ("step", "auv2_coord"),
        ("step", "auv3"), ("step", "auv3_coord"),
    ]
    last = [(e, n) for e, n, k in events if k == N_STEPS]
    assert ("step", "auv1") not in last and last[-1] == ("set", "auv3")  # t_N: recorded, not stepped


def test_v_r_at_t_k_sees_gamma_at_t_k(traced_run):
    """Zero delay: v_r_2(t_k) = v_L + (k/2)(gamma_1(t_k) + gamma_3(t_k) - 2 gamma_2(t_k)) in the same row."""
    _, cols, scn = traced_run
    g1, g2, g3 = cols["auv1.gamma"], cols["auv2.gamma"], cols["auv3.gamma"]
    expected = scn.v_L + scn.k / 2 * (g1 + g3 - 2 * g2)
    assert np.allclose(cols["auv2_coord.v_r"], expected, rtol=0, atol=1e-13)
    assert np.allclose(cols["auv1_coord.v_r"], scn.v_L + scn.k * (g2 - g1), rtol=0, atol=1e-13)
    # ...and the AUV integrated exactly that v_r over the step (Type II).
    assert np.allclose(np.diff(g2), 0.1 * cols["auv2_coord.v_r"][:-1], rtol=0, atol=1e-12)


def test_feedthrough_order_and_algebraic_loops():
    a, b, c = (InstanceSpec(n, Path("x.fmu"), feedthrough=True) for n in "abc")
    chain = System((a, b, c), (Connection("c", "y", "b", "u"), Connection("b", "y", "a", "u")))
    assert feedthrough_order(chain) == ["c", "b", "a"]
    loop = System((a, b), (Connection("a", "y", "b", "u"), Connection("b", "y", "a", "u")))
    with pytest.raises(ValueError, match="algebraic loop"):
        feedthrough_order(loop)
