"""Distributed runs over Zenoh across real processes: same numbers, and every fault ends
with a clear message within a bounded time, partial results kept, no stray processes."""
from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
import uuid
from pathlib import Path

import pytest

from tests.conftest import ROOT

SCENARIO = "scenarios/paper-fig5.toml"


def _cli(build_dir: Path, *args: str) -> list[str]:
    return [sys.executable, "-m", "cosim.cli", "--build-dir", str(build_dir), *args]


def _popen(cmd, **kw) -> subprocess.Popen:
    return subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, **kw)


def _rows(path: Path) -> int:
    return max(0, path.read_text().count("\n") - 1) if path.exists() else 0


def _wait_rows(path: Path, n: int, timeout: float = 120.0) -> None:
    deadline = time.monotonic() + timeout
    while _rows(path) < n:
        assert time.monotonic() < deadline, f"{path} never reached {n} rows"
        time.sleep(0.02)


def _no_stray(procs) -> None:
    for p in procs:
        try:
            p.wait(timeout=20)
        except subprocess.TimeoutExpired:
            p.kill()
            pytest.fail(f"process {p.args} did not exit by itself")


def test_distributed_run_equals_the_in_process_run(cpf, tmp_path):
    """The whole 1200 s paper scenario: master + emulator in one process, three vehicle
    nodes in three more; results.csv and network.csv equal the in-process run's byte for byte."""
    local = cpf("run", SCENARIO, "--no-plots", out=tmp_path / "local")
    dist = cpf("run", SCENARIO, "--no-plots", "--distributed", "--spawn-local", "3", out=tmp_path / "dist")
    assert local.returncode == 0 and dist.returncode == 0, dist.stderr
    assert (tmp_path / "dist" / "results.csv").read_bytes() == (tmp_path / "local" / "results.csv").read_bytes()
    assert (tmp_path / "dist" / "network.csv").read_bytes() == (tmp_path / "local" / "network.csv").read_bytes()
    meta = json.loads((tmp_path / "dist" / "run.json").read_text())
    assert meta["nodes"] == {"node1": ["auv1"], "node2": ["auv2"], "node3": ["auv3"]}


def _start(build_dir, tmp_path, n_nodes, *, node_names=None, run_id=None, node_run_id=None, extra=()):
    run_id = run_id or f"fault-{uuid.uuid4().hex[:8]}"
    port = __import__("network.zenoh_config", fromlist=["free_tcp_port"]).free_tcp_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    master = _popen(_cli(build_dir, "run", SCENARIO, "--out", str(tmp_path), "--no-progress", "--no-plots",
                         "--distributed", "--nodes", str(n_nodes), "--listen", endpoint, "--run-id", run_id,
                         *extra))
    nodes = [_popen(_cli(build_dir, "node", "--connect", endpoint, "--run-id", node_run_id or run_id,
                         "--name", name, "--wait", "10"))
             for name in (node_names or [f"node{i + 1}" for i in range(n_nodes)])]
    return master, nodes


def test_node_killed_mid_run(build_dir, tmp_path):
    master, nodes = _start(build_dir, tmp_path, 3)
    _wait_rows(tmp_path / "results.csv", 500)
    nodes[1].send_signal(signal.SIGKILL)
    out, err = master.communicate(timeout=120)   # a hang guard only
    assert master.returncode == 1
    # Seen through its dropped liveliness token, not as a step timeout of a silent node.
    assert "node 'node2' is gone" in err and "t = " in err and "did not answer" not in err
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["status"] == "failed" and 500 <= summary["steps"] < 12000
    assert _rows(tmp_path / "results.csv") >= 500
    _no_stray([nodes[0], nodes[2]])


def test_node_stalled(build_dir, tmp_path):
    master, nodes = _start(build_dir, tmp_path, 3, extra=("--step-timeout", "2"))
    _wait_rows(tmp_path / "results.csv", 300)
    nodes[2].send_signal(signal.SIGSTOP)
    try:
        out, err = master.communicate(timeout=60)
        assert master.returncode == 1
        assert "node3" in err and "did not answer step" in err and "within 2.0 s" in err
        assert json.loads((tmp_path / "summary.json").read_text())["status"] == "failed"
    finally:
        nodes[2].send_signal(signal.SIGCONT)
    _no_stray(nodes)  # the stalled one too: it finds the master gone and leaves


def test_node_for_another_run(build_dir, tmp_path):
    master, nodes = _start(build_dir, tmp_path, 1, node_run_id="some-other-run", extra=("--join-timeout", "3"))
    out, err = master.communicate(timeout=60)
    assert master.returncode == 1 and "node(s) node1 did not join run" in err and "within 3.0 s" in err
    node_out, node_err = nodes[0].communicate(timeout=30)
    assert nodes[0].returncode == 3 and "no set-up from a master of run 'some-other-run'" in node_err


def test_node_without_a_master_gives_up_after_its_wait(tmp_path):
    port = __import__("network.zenoh_config", fromlist=["free_tcp_port"]).free_tcp_port()
    node = _popen(_cli(tmp_path, "node", "--connect", f"tcp/127.0.0.1:{port}", "--run-id", "nobody",
                       "--name", "node1", "--wait", "1.5"))
    _, err = node.communicate(timeout=30)
    assert node.returncode == 3 and f"cannot reach the master at tcp/127.0.0.1:{port} within 1.5 s" in err


def test_master_with_a_node_missing(build_dir, tmp_path):
    master, nodes = _start(build_dir, tmp_path, 2, node_names=["node1"], extra=("--join-timeout", "3"))
    out, err = master.communicate(timeout=60)
    assert master.returncode == 1 and "node(s) node2 did not join" in err
    assert "start each with: cpf node --connect tcp/127.0.0.1:" in err   # the master says how
    assert json.loads((tmp_path / "summary.json").read_text())["status"] == "failed"
    _no_stray(nodes)


def test_nodes_leave_when_the_master_dies(build_dir, tmp_path):
    master, nodes = _start(build_dir, tmp_path, 2)
    _wait_rows(tmp_path / "results.csv", 200)
    master.send_signal(signal.SIGKILL)
    master.wait(timeout=10)
    _no_stray(nodes)
    for node in nodes:
        assert "master is gone" in node.stderr.read()


def _can_make_namespaces() -> str | None:
    if os.geteuid() != 0:
        return "needs root to create network namespaces"
    if shutil.which("ip") is None:
        return "needs iproute2 (ip)"
    probe = subprocess.run(["ip", "netns", "add", "cpf-probe"], capture_output=True, text=True)
    if probe.returncode != 0:
        return f"cannot create a network namespace: {probe.stderr.strip()}"
    subprocess.run(["ip", "netns", "del", "cpf-probe"], capture_output=True)
    return None


@pytest.mark.skipif(_can_make_namespaces() is not None, reason=str(_can_make_namespaces()))
def test_nodes_in_another_network_namespace(build_dir, tmp_path):
    """Two hosts on a veth pair made here: the master in one namespace, the nodes in the
    other, joining it over TCP at the master's own address (no loopback shortcut)."""
    a, b = f"cpfa{os.getpid() % 10000}", f"cpfb{os.getpid() % 10000}"
    addr_a, addr_b = "10.211.7.1", "10.211.7.2"
    setup = [["ip", "netns", "add", a], ["ip", "netns", "add", b],
             ["ip", "link", "add", f"v{a}", "type", "veth", "peer", "name", f"v{b}"],
             ["ip", "link", "set", f"v{a}", "netns", a], ["ip", "link", "set", f"v{b}", "netns", b],
             ["ip", "-n", a, "addr", "add", f"{addr_a}/24", "dev", f"v{a}"],
             ["ip", "-n", b, "addr", "add", f"{addr_b}/24", "dev", f"v{b}"],
             ["ip", "-n", a, "link", "set", f"v{a}", "up"], ["ip", "-n", b, "link", "set", f"v{b}", "up"],
             ["ip", "-n", a, "link", "set", "lo", "up"], ["ip", "-n", b, "link", "set", "lo", "up"]]
    try:
        for cmd in setup:
            subprocess.run(cmd, check=True, capture_output=True)
        endpoint, run_id = f"tcp/{addr_a}:7447", f"netns-{uuid.uuid4().hex[:6]}"
        master = _popen(["ip", "netns", "exec", a] + _cli(build_dir, "run", SCENARIO, "--out", str(tmp_path),
                        "--no-progress", "--no-plots", "--set", "run.stop_time=60", "--distributed",
                        "--nodes", "3", "--listen", endpoint, "--run-id", run_id))
        nodes = [_popen(["ip", "netns", "exec", b] + _cli(build_dir, "node", "--connect", endpoint,
                        "--run-id", run_id, "--name", f"node{i + 1}", "--wait", "30")) for i in range(3)]
        out, err = master.communicate(timeout=180)
        assert master.returncode == 0, err
        _no_stray(nodes)
        summary = json.loads((tmp_path / "summary.json").read_text())
        assert summary["status"] == "completed" and summary["steps"] == 600
    finally:
        subprocess.run(["ip", "netns", "del", a], capture_output=True)
        subprocess.run(["ip", "netns", "del", b], capture_output=True)


def test_deployment_file_places_vehicles(cpf, tmp_path):
    deploy = tmp_path / "deploy.toml"
    deploy.write_text('[nodes]\nnode1 = ["auv1", "auv3"]\nnode2 = ["auv2"]\n')
    local = cpf("run", SCENARIO, "--no-plots", "--set", "run.stop_time=60", out=tmp_path / "local")
    dist = cpf("run", SCENARIO, "--no-plots", "--set", "run.stop_time=60", "--distributed", "--spawn-local",
               "--deployment", str(deploy), out=tmp_path / "dist")
    assert local.returncode == 0 and dist.returncode == 0, dist.stderr
    assert json.loads((tmp_path / "dist" / "run.json").read_text())["nodes"] == {"node1": ["auv1", "auv3"],
                                                                                 "node2": ["auv2"]}
    assert (tmp_path / "dist" / "results.csv").read_bytes() == (tmp_path / "local" / "results.csv").read_bytes()


@pytest.mark.parametrize("text, words", [
    ('[nodes]\nnode1 = ["auv1", "auv9"]\n', "unknown vehicle or FMU instance 'auv9'"),
    ('[nodes]\nnode1 = ["auv1", "auv2", "auv3"]\nnode2 = ["auv2_coord"]\n',
     "auv2 (sends auv2's gamma) and auv2_coord (receives auv2's messages) must be on one node"),
    ('[nodes]\nnode1 = ["auv1", "auv2"]\nnode2 = ["auv2", "auv3"]\n', "'auv2' is already on node 'node1'"),
    ('[nodes]\nnode1 = ["auv1"]\n', "auv2, auv3 are on no node"),
    ('[nodes]\nnode1 = ["auv1", "auv2", "auv3"]\nnode2 = []\n', "nodes.node2: expected at least one vehicle"),
    ('[node]\nnode1 = ["auv1"]\n', "unknown key(s) node"),
])
def test_bad_deployment_is_rejected_before_the_run(cpf, tmp_path, text, words):
    deploy = tmp_path / "deploy.toml"
    deploy.write_text(text)
    run = cpf("run", SCENARIO, "--distributed", "--spawn-local", "--deployment", str(deploy), out=tmp_path / "o")
    assert run.returncode == 2 and str(deploy) in run.stderr and words in run.stderr


def test_zenoh_config_file_is_passed_through(cpf, tmp_path):
    """A user's Zenoh configuration (TLS, authentication, ACL live there) reaches master and nodes."""
    good = tmp_path / "zenoh.json5"
    good.write_text('{ mode: "peer", scouting: { multicast: { enabled: false }, gossip: { enabled: false } } }')
    ok = cpf("run", SCENARIO, "--no-plots", "--set", "run.stop_time=20", "--distributed", "--spawn-local", "2",
             "--zenoh-config", str(good), out=tmp_path / "ok")
    assert ok.returncode == 0, ok.stderr
    bad = tmp_path / "bad.json5"
    bad.write_text('{ mode: "teleport" }')
    failed = cpf("run", SCENARIO, "--no-plots", "--set", "run.stop_time=20", "--distributed", "--spawn-local", "2",
                 "--zenoh-config", str(bad), out=tmp_path / "bad")
    assert failed.returncode == 1 and "teleport" in failed.stderr


def _tls_files(tmp_path: Path) -> tuple[Path, Path, Path]:
    """A throw-away CA and a certificate for 127.0.0.1 signed by it (openssl)."""
    def ssl(*args: str) -> None:
        proc = subprocess.run(["openssl", *args], cwd=tmp_path, capture_output=True, text=True)
        assert proc.returncode == 0, proc.stderr
    ssl("req", "-x509", "-newkey", "rsa:2048", "-nodes", "-keyout", "ca.key", "-out", "ca.pem", "-days", "2",
        "-subj", "/CN=cpf-test-ca")
    ssl("req", "-newkey", "rsa:2048", "-nodes", "-keyout", "key.pem", "-out", "host.csr", "-subj", "/CN=localhost")
    (tmp_path / "ext.cnf").write_text("subjectAltName=IP:127.0.0.1,DNS:localhost\n")
    ssl("x509", "-req", "-in", "host.csr", "-CA", "ca.pem", "-CAkey", "ca.key", "-CAcreateserial", "-out",
        "cert.pem", "-days", "2", "-extfile", "ext.cnf")
    return tmp_path / "ca.pem", tmp_path / "key.pem", tmp_path / "cert.pem"


def _zenoh_tls_config(path: Path, ca: Path | None, key: Path | None = None, cert: Path | None = None) -> Path:
    tls = {"root_ca_certificate": ca, "listen_private_key": key, "listen_certificate": cert}
    tls_text = ", ".join(f'{k}: "{v}"' for k, v in tls.items() if v is not None)
    path.write_text('{ mode: "peer", scouting: { multicast: { enabled: false }, gossip: { enabled: false } }, '
                    f"transport: {{ link: {{ tls: {{ {tls_text} }} }} }} }}")
    return path


@pytest.mark.skipif(shutil.which("openssl") is None, reason="needs openssl to make a test CA")
def test_run_over_tls_with_a_zenoh_config_file(cpf, build_dir, tmp_path):
    """Master and nodes on a tls/ endpoint with certificates from --zenoh-config: the same numbers
    as in one process; a node that trusts another CA cannot join."""
    ca, key, cert = _tls_files(tmp_path)
    config = _zenoh_tls_config(tmp_path / "tls.json5", ca, key, cert)
    free_port = __import__("network.zenoh_config", fromlist=["free_tcp_port"]).free_tcp_port
    args = ("run", SCENARIO, "--no-plots", "--set", "run.stop_time=20")
    local = cpf(*args, out=tmp_path / "local")
    tls = cpf(*args, "--distributed", "--spawn-local", "2", "--zenoh-config", str(config),
              "--listen", f"tls/127.0.0.1:{free_port()}", out=tmp_path / "tls")
    assert local.returncode == 0 and tls.returncode == 0, tls.stderr
    assert (tls.out / "results.csv").read_bytes() == (local.out / "results.csv").read_bytes()

    (tmp_path / "other").mkdir()
    untrusting = _zenoh_tls_config(tmp_path / "untrusting.json5", _tls_files(tmp_path / "other")[0])
    run_id, endpoint = f"tls-{uuid.uuid4().hex[:8]}", f"tls/127.0.0.1:{free_port()}"
    master = _popen(_cli(build_dir, "run", SCENARIO, "--out", str(tmp_path / "refused"), "--no-progress",
                         "--no-plots", "--distributed", "--nodes", "1", "--listen", endpoint, "--run-id", run_id,
                         "--zenoh-config", str(config), "--join-timeout", "4"))
    node = _popen(_cli(build_dir, "node", "--connect", endpoint, "--run-id", run_id, "--name", "node1",
                       "--zenoh-config", str(untrusting), "--wait", "4"))
    _, err = master.communicate(timeout=60)
    node.communicate(timeout=60)
    assert master.returncode == 1 and "node(s) node1 did not join" in err


def test_mixed_fleet_distributed_equals_in_process(cpf, tmp_path):
    """A vehicle with its own C dynamics FMU: its three FMUs stay together on one node."""
    args = ("run", "scenarios/mixed-fleet.toml", "--no-plots", "--set", "run.stop_time=10")
    local = cpf(*args, out=tmp_path / "local")
    dist = cpf(*args, "--distributed", "--spawn-local", "3", out=tmp_path / "dist")
    assert local.returncode == 0 and dist.returncode == 0, dist.stderr
    assert (tmp_path / "dist" / "results.csv").read_bytes() == (tmp_path / "local" / "results.csv").read_bytes()


@pytest.mark.parametrize(("scenario", "window"), [("scenarios/random-loss.toml", "1"),
                                                  ("scenarios/random-loss.toml", "50"),
                                                  ("scenarios/section5-example.toml", "4")])
def test_commanding_ahead_changes_no_number(cpf, tmp_path, scenario, window):
    """The master commands up to --window steps ahead (capped at the minimum delay: 20 steps
    here, 0 in section 5, where every step waits for every node): same files as in-process."""
    args = ("run", scenario, "--no-plots", "--set", "run.stop_time=60")
    local = cpf(*args, out=tmp_path / "local")
    dist = cpf(*args, "--distributed", "--spawn-local", "3", "--window", window, out=tmp_path / "dist")
    assert local.returncode == 0 and dist.returncode == 0, dist.stderr
    for name in ("results.csv", "network.csv"):
        assert (dist.out / name).read_bytes() == (local.out / name).read_bytes(), name
    capped = {"1": 1, "50": 20, "4": 1}[window]
    assert json.loads((dist.out / "run.json").read_text())["window"] == capped


def test_two_vehicle_fmus_with_one_file_name(cpf, build_dir, fmu_paths, tmp_path):
    """Two vendors' vehicle.fmu: different files, one name.  Each node gets the right one."""
    from fmus.external.build_c import build_c_vehicle
    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    shutil.copy(fmu_paths["CpfVehicle"], tmp_path / "a" / "vehicle.fmu")
    shutil.copy(build_c_vehicle(build_dir / "external", "cs"), tmp_path / "b" / "vehicle.fmu")
    text = (ROOT / "scenarios" / "mixed-fleet.toml").read_text()
    text = text.replace('vehicle = "example:CVehicleCS"', 'vehicle = "b/vehicle.fmu"')
    text = text.replace("[vehicles.auv2]\n", '[vehicles.auv2]\nvehicle = "a/vehicle.fmu"\n')
    text += "\n[vehicles.auv2.vehicle_parameters]\ninit_x = 5.0\ninit_y = -15.0\ninit_z = 0.0\n"
    scenario = tmp_path / "two-vendors.toml"
    scenario.write_text(text)
    args = ("run", str(scenario), "--no-plots", "--set", "run.stop_time=4")
    local = cpf(*args, out=tmp_path / "local")
    dist = cpf(*args, "--distributed", "--spawn-local", "3", out=tmp_path / "dist")
    assert local.returncode == 0 and dist.returncode == 0, dist.stderr
    assert (dist.out / "results.csv").read_bytes() == (local.out / "results.csv").read_bytes()


def test_vehicle_fmu_on_a_node_of_its_own(cpf, tmp_path):
    """A licence-bound vehicle FMU alone on its host: the C vehicle of auv3 on node
    'licence_host', its path follower and coordination on node2.  The contract signals cross
    between the two nodes every step (relayed by the master): same numbers as in one process."""
    deploy = tmp_path / "deploy.toml"
    deploy.write_text('[nodes]\nnode1 = ["auv1", "auv2"]\nnode2 = ["auv3"]\nlicence_host = ["auv3_vehicle"]\n')
    args = ("run", "scenarios/mixed-fleet.toml", "--no-plots", "--set", "run.stop_time=10")
    local = cpf(*args, out=tmp_path / "local")
    dist = cpf(*args, "--distributed", "--spawn-local", "--deployment", str(deploy), out=tmp_path / "dist")
    assert local.returncode == 0 and dist.returncode == 0, dist.stderr
    for name in ("results.csv", "network.csv"):
        assert (dist.out / name).read_bytes() == (local.out / name).read_bytes(), name
    assert json.loads((dist.out / "run.json").read_text())["instances"] == {
        "node1": ["auv1", "auv1_coord", "auv2", "auv2_coord"], "node2": ["auv3", "auv3_coord"],
        "licence_host": ["auv3_vehicle"]}


def test_vehicle_node_killed_while_another_node_waits_for_it(build_dir, tmp_path):
    """node2's path follower waits each step for the forces' counterpart, the vehicle states
    from 'licence_host': SIGKILL that node and the master names it, keeps the rows, and node2,
    blocked in that wait, leaves as soon as the master is gone."""
    deploy = tmp_path / "deploy.toml"
    deploy.write_text('[nodes]\nnode1 = ["auv1", "auv2"]\nnode2 = ["auv3"]\nlicence_host = ["auv3_vehicle"]\n')
    run_id = f"fault-{uuid.uuid4().hex[:8]}"
    endpoint = f"tcp/127.0.0.1:{__import__('network.zenoh_config', fromlist=['x']).free_tcp_port()}"
    out = tmp_path / "out"
    master = _popen(_cli(build_dir, "run", "scenarios/mixed-fleet.toml", "--out", str(out), "--no-progress",
                         "--no-plots", "--distributed", "--deployment", str(deploy), "--listen", endpoint,
                         "--run-id", run_id))
    nodes = [_popen(_cli(build_dir, "node", "--connect", endpoint, "--run-id", run_id, "--name", name,
                         "--wait", "10")) for name in ("node1", "node2", "licence_host")]
    try:
        _wait_rows(out / "results.csv", 300)
        nodes[2].send_signal(signal.SIGKILL)
        _, err = master.communicate(timeout=120)   # a hang guard only
        assert master.returncode == 1 and "node 'licence_host' is gone" in err and "did not answer" not in err
        assert _rows(out / "results.csv") >= 300
        _no_stray(nodes[:2])
        waiting = nodes[1].stderr.read()
        assert "the master is gone" in waiting and "within" not in waiting, waiting   # not its own timeout
    finally:
        for proc in [master, *nodes]:
            if proc.poll() is None:
                proc.kill()
                proc.communicate()


RACE = """
import sys, time
from pathlib import Path
from cosim.engine.distributed import fmu_cache_path
from cosim.fmi import load_model
fmu, root, go = Path(sys.argv[1]), Path(sys.argv[2]), Path(sys.argv[3])
while not go.exists():
    time.sleep(0.0005)
cached = fmu_cache_path(root, fmu.name, fmu.read_bytes())
print(cached.read_bytes() == fmu.read_bytes(), load_model(cached, root / "unzipped").unzip_dir)
"""


def test_nodes_on_one_host_fill_the_fmu_caches_at_once(fmu_paths, tmp_path):
    """Local nodes receive the same FMU at the same moment and share one cache folder (the CI
    failure of a fixed temporary name): every process gets a whole copy and one extraction."""
    go = tmp_path / "go"
    procs = [subprocess.Popen([sys.executable, "-c", RACE, str(fmu_paths["CpfAuv"]), str(tmp_path), str(go)],
                              cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
             for _ in range(6)]
    time.sleep(1.0)   # let them all reach the start line
    go.touch()
    outputs = [proc.communicate(timeout=60) for proc in procs]
    assert all(proc.returncode == 0 for proc in procs), [err for _, err in outputs]
    assert {out.split()[0] for out, _ in outputs} == {"True"}
    assert len({out.split()[1] for out, _ in outputs}) == 1
    assert not list(tmp_path.rglob("*.tmp*")), "temporary copies left behind"


def test_a_node_step_costs_a_fraction_of_a_sample_each_way(build_dir, tmp_path):
    """A watcher on the master's endpoint counts what crosses: per node, commands ranges (one per
    half window, not one per step), replies of up to REPLY_ROWS rows, and its station's tx samples
    held between replies (not one per step); the run's numbers stay those of one process."""
    import zenoh

    from cosim.engine.distributed import REPLY_ROWS
    from network.zenoh_config import session_config
    from tests.stranger import wait_for_run
    steps = 2000
    out = tmp_path / "dist"
    run = _popen(_cli(build_dir, "run", SCENARIO, "--set", f"run.stop_time={steps / 10}", "--distributed",
                      "--spawn-local", "3", "--no-plots", "--no-progress", "--out", str(out)))
    try:
        meta = wait_for_run(out)
        seen: dict[str, int] = {}
        with zenoh.open(session_config("client", connect=[meta["zenoh_endpoint"]])) as session:
            base = f"cpf/{meta['run_id']}"

            def count(sample) -> None:
                key = str(sample.key_expr).removeprefix(base + "/")
                seen[key] = seen.get(key, 0) + 1
            subs = [session.declare_subscriber(f"{base}/node/*/cmd", count),
                    session.declare_subscriber(f"{base}/node/*/reply", count),
                    session.declare_subscriber(f"{base}/net/tx/*", count)]
            _, stderr = run.communicate(timeout=300)
            for sub in subs:
                sub.undeclare()
    finally:
        if run.poll() is None:
            run.kill()
            run.wait()
    assert run.returncode == 0, stderr
    local = tmp_path / "local"
    assert subprocess.run(_cli(build_dir, "run", SCENARIO, "--set", f"run.stop_time={steps / 10}", "--no-plots",
                               "--no-progress", "--out", str(local)), cwd=ROOT, capture_output=True).returncode == 0
    assert (out / "results.csv").read_bytes() == (local / "results.csv").read_bytes()
    # Seen in a run of 2001 steps: 85 commands, 251 replies and 251 tx samples per node (before
    # this batching: 2001 of each).
    for node in ("node1", "node2", "node3"):
        # The watcher joins while the nodes start: it may miss the first samples, never see more.
        assert 0 < seen.get(f"node/{node}/cmd", 0) <= steps / 8
        assert steps / REPLY_ROWS / 2 < seen.get(f"node/{node}/reply", 0) <= steps / REPLY_ROWS + steps / 16 + 2
        assert 0 < seen.get(f"net/tx/{node}", 0) <= steps / REPLY_ROWS + steps / 16 + 2
