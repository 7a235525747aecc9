"""The acoustic channel through Zenoh: the same seed gives the same records, with the nodes in
one station on the emulator's session, in stations on sessions of their own, and in stations in
another process (real Zenoh on 127.0.0.1, scouting off); each node sees exactly the deliveries
the records say, at their step."""
from __future__ import annotations

import json
import subprocess
import sys
import time
import uuid

import pytest
import zenoh

from network.emulator import Emulator
from network.inprocess import SESSION_LAYOUTS, InProcessNetwork
from network.auth import RunKey
from network.zenoh_config import free_tcp_port, loopback_endpoint, peer_config
from tests.acoustic_cases import CASES, circling, run_engine, run_zenoh, stations_of
from tests.conftest import ROOT

STEPS = 900


def receipts(records) -> dict:
    """What each port must report at each step (freshness 1: the delivery step only)."""
    seen: dict[str, list] = {}
    for r in records:
        if r.delivered:
            seen.setdefault(r.dst, []).append((r.deliver_step, r.src, r.value, r.send_step))
    return {dst: sorted(v) for dst, v in seen.items()}


@pytest.mark.parametrize("sessions", SESSION_LAYOUTS)
@pytest.mark.parametrize("case", ["aloha", "tdma"])
def test_same_seed_same_records_in_process(case: str, sessions: str) -> None:
    plan = CASES[case]()
    expected = run_engine(plan, STEPS, circling)
    records: list = []
    with InProcessNetwork(f"ac-{uuid.uuid4().hex[:8]}", plan, records.append, sessions=sessions) as net:
        seen = run_zenoh(net, plan, STEPS, circling)
    # Packets still in the water at the end are decided at close (network/acoustic/engine.py).
    assert records == expected
    assert {k: sorted(v) for k, v in seen.items() if v} == {
        dst: [x for x in v if x[0] < STEPS] for dst, v in receipts(expected).items()}
    assert sum(r.delivered for r in records) > 20
    if case == "aloha":
        assert {"collision", "half-duplex"} <= {r.cause for r in records}


@pytest.mark.parametrize("layout", ["shared", "per-port"])
def test_same_seed_same_records_with_the_stations_in_another_process(layout: str) -> None:
    """One station hosting every node on one session, or a station per node each on its own."""
    plan = CASES["aloha"]()
    expected = run_engine(plan, STEPS, circling)
    run_id, key, records = f"ac-{uuid.uuid4().hex[:8]}", RunKey.fresh(), []
    endpoint = loopback_endpoint(free_tcp_port())
    hosted = stations_of(plan, layout)
    with zenoh.open(peer_config(listen=[endpoint])) as session:
        emulator = Emulator(session, run_id, plan, hosted, records.append, key=key)
        try:
            proc = subprocess.Popen([sys.executable, "-m", "tests.acoustic_cases", endpoint, run_id,
                                     key.secret.hex(), "aloha", str(STEPS), layout],
                                    cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
            try:
                emulator.await_stations(hosted, timeout=30.0)
                deadline = time.monotonic() + 120.0
                while proc.poll() is None and time.monotonic() < deadline:
                    emulator.pump()
                    time.sleep(0.0005)
                emulator.pump(until_step=STEPS, timeout=10.0)
                out, err = proc.communicate(timeout=30.0)
            finally:
                if proc.poll() is None:
                    proc.kill()
                    proc.communicate()
        finally:
            emulator.close()
    assert proc.returncode == 0, err
    assert records == expected
    seen = {dst: sorted(tuple(x) for x in v) for dst, v in json.loads(out).items() if v}
    assert seen == {dst: [x for x in v if x[0] < STEPS] for dst, v in receipts(expected).items()}


@pytest.mark.parametrize("sessions", SESSION_LAYOUTS)
def test_a_batch_without_positions_is_a_protocol_error(sessions: str) -> None:
    """A genuine station's batch without positions is too short for an acoustic channel: the
    error names the station, the step and the nodes whose positions are missing."""
    from network.wire import NetworkProtocolError
    plan = CASES["tdma"]()
    with InProcessNetwork(f"ac-{uuid.uuid4().hex[:8]}", plan, lambda r: None, timeout=2.0,
                          sessions=sessions) as net:
        # The watermark starts at 0 (a packet needs airtime): with the stations on sessions of
        # their own the bad batches of step 0 may first be read when step 1 needs them.
        with pytest.raises(NetworkProtocolError) as info:
            for k in range(2):
                net.exchange(k, {n: 0.0 for n in plan.nodes})
    message = str(info.value)
    hosts = {name: station.ports for name, station in net.stations.items()}
    station = next(name for name in hosts if f"station {name!r}'s batch of step 0 is " in message)
    assert f"an entry for each of {list(hosts[station])} with its position" in message
    assert "an acoustic channel needs every node's position every step" in message
