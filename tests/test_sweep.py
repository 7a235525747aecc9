"""Sweeps: the sweep file's validation, case ids, a 2 x 2 sweep on a 2-worker Dask LocalCluster
against `cpf run --set` of the same points, and resuming after an interruption."""
from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from cosim.sweep.cases import expand
from cosim.sweep.spec import SweepError, load_sweep
from cosim.sweep.tables import aggregate, run_metrics

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT / "scenarios" / "paper-fig5.toml"


def _write(tmp_path: Path, text: str, name: str = "sweep.toml") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def _small(tmp_path: Path, grid: str, extra: str = "", name: str = "sweep.toml") -> Path:
    return _write(tmp_path, f"""
[sweep]
scenario = "{PAPER}"
set = {{ "run.stop_time" = 40.0, "run.transient" = 10.0 }}
{extra}
[grid]
{grid}
[record]
every = 5
""", name)


@pytest.mark.parametrize("body, key", [
    ('[sweep]\nscenario = "x.toml"\nbogus = 1\n', "sweep.bogus: unknown key"),
    (f'[sweep]\nscenario = "{PAPER}"\nseeds = [1]\nreplicates = 2\n', "sweep.seeds"),
    (f'[sweep]\nscenario = "{PAPER}"\n[grid]\n"network.delay" = []\n', "grid.network.delay"),
    (f'[sweep]\nscenario = "{PAPER}"\n[grid]\n"network.delay" = [1.0]\n[plots]\nx = "network.dleay"\n',
     "plots.x"),
    (f'[sweep]\nscenario = "{PAPER}"\n[record]\nevery = 0\n', "record.every"),
    ('[sweep]\nscenario = "no-such.toml"\n', "sweep.scenario"),
    (f'[sweep]\nscenario = "{PAPER}"\nreplicates = 2\n[grid]\n"network.seed" = [1, 2]\n', "grid.network.seed"),
])
def test_bad_sweep_files_name_the_file_and_key(tmp_path, body, key):
    path = _write(tmp_path, body)
    with pytest.raises(SweepError) as err:
        load_sweep(path)
    assert str(path) in str(err.value) and key in str(err.value)


def test_non_utf8_sweep_file_is_named(tmp_path):
    path = tmp_path / "latin1.toml"
    path.write_bytes(b'[sweep]\nscenario = "caf\xe9.toml"\n')
    with pytest.raises(SweepError, match="latin1.toml: not a UTF-8"):
        load_sweep(path)


def test_cases_are_the_product_with_seeds_innermost_and_ids_reused_by_a_changed_grid(tmp_path):
    one = load_sweep(_small(tmp_path, '"network.delay" = [0.0, 5.0]\n"network.outage.fraction_down" = [0.5]',
                            "replicates = 2", name="a.toml"))
    cases = expand(one)
    assert [(dict(c.point)["network.delay"], c.seed) for c in cases] == [(0.0, 0), (0.0, 1), (5.0, 0), (5.0, 1)]
    assert cases[0].overrides[-3:] == ("network.delay=0.0", "network.outage.fraction_down=0.5", "network.seed=0")
    assert len({c.case_id for c in cases}) == 4
    # Another grid that still contains delay 5.0 at fraction 0.5: the same cases, the same ids.
    two = load_sweep(_small(tmp_path, '"network.delay" = [5.0, 10.0]\n"network.outage.fraction_down" = [0.5]',
                            "replicates = 2", name="b.toml"))
    shared = {c.case_id for c in expand(two)} & {c.case_id for c in cases}
    assert shared == {c.case_id for c in cases[2:]}


def test_aggregate_gives_mean_and_student_t_interval():
    rows = [{"a": 1, "status": "completed", "measured_rate": r} for r in (0.1, 0.2, 0.3)]
    rows.append({"a": 1, "status": "failed", "measured_rate": 9.0})   # not completed: not averaged
    (agg,) = aggregate(rows, ["a"])
    assert agg["cases"] == 4 and agg["completed"] == 3 and agg["measured_rate_n"] == 3
    assert agg["measured_rate_mean"] == pytest.approx(0.2)
    assert agg["measured_rate_ci95"] == pytest.approx(4.302652729911275 * 0.1 / 3 ** 0.5)


def _read_runs(path: Path) -> list[dict]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def _as_number(text: str):
    return None if text == "" else float(text)


@pytest.mark.slow
def test_sweep_on_a_local_cluster_matches_cpf_run_of_each_point(tmp_path, cpf):
    sweep = _small(tmp_path, '"network.outage.fraction_down" = [0.0, 0.5]\n"network.delay" = [0.0, 5.0]')
    out = tmp_path / "sweep-out"
    proc = cpf("sweep", str(sweep), "--out", str(out), "--workers", "2", "--no-progress", timeout=900)
    assert proc.returncode == 0, proc.stderr
    assert "dashboard http://127.0.0.1:" in proc.stderr
    rows = _read_runs(out / "runs.csv")
    assert len(rows) == 4 and all(r["status"] == "completed" for r in rows)
    meta = json.loads((out / "sweep.json").read_text())
    assert meta["scheduler"].startswith("tcp://127.0.0.1:") and meta["completed"] == 4
    for row in rows:
        sets = ["run.stop_time=40.0", "run.transient=10.0", f"network.outage.fraction_down={row['network.outage.fraction_down']}",
                f"network.delay={row['network.delay']}"]
        single = tmp_path / f"single-{row['case_id']}"
        run = cpf("run", str(PAPER), *[a for s in sets for a in ("--set", s)], "--no-plots", out=single)
        assert run.returncode == 0, run.stderr
        expected = run_metrics(run.summary, json.loads((single / "theory.json").read_text()))
        for name, value in expected.items():
            if name != "wall_time":
                got = row[name]
                assert (got if isinstance(value, str) else _as_number(got)) == value, (name, row["case_id"])
        # The case folder holds the same run: the decimated results are rows of the full one.
        full = (single / "results.csv").read_text().splitlines()
        kept = (out / "cases" / row["case_id"] / "results.csv").read_text().splitlines()
        assert kept[0] == full[0] and kept[1:] == full[1::5]
    assert (out / "heatmap_measured_rate.png").stat().st_size > 0
    summary = _read_runs(out / "summary.csv")
    assert len(summary) == 4 and {s["completed"] for s in summary} == {"1"}


def _done(out: Path) -> list[Path]:
    return [p for p in (out / "cases").glob("*/summary.json")] if (out / "cases").is_dir() else []


@pytest.mark.slow
@pytest.mark.parametrize("how", [signal.SIGINT, signal.SIGKILL])
def test_an_interrupted_sweep_reruns_only_the_missing_cases(tmp_path, cpf, build_dir, how):
    sweep = _write(tmp_path, f"""
[sweep]
scenario = "{PAPER}"
set = {{ "run.stop_time" = 200.0, "run.transient" = 10.0 }}
[grid]
"network.delay" = [0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0]
""")
    # Ten cases: under load the client may write several finished cases at once; with eight still
    # to run after the second, the interrupt lands before the sweep ends.
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "cosim.cli", "--build-dir", str(build_dir), "sweep", str(sweep), "--out", str(out),
           "--workers", "1", "--no-progress"]
    proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    try:
        deadline = time.monotonic() + 600   # a hang guard, not a measurement
        while len(_done(out)) < 2 and proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.05)
        assert proc.poll() is None, "the sweep ended before it could be interrupted"
        if how == signal.SIGKILL:   # the client and its scheduler die at once
            os.killpg(proc.pid, signal.SIGKILL)
        else:
            proc.send_signal(signal.SIGINT)
        _, stderr = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    if how == signal.SIGINT:
        assert proc.returncode == 130, stderr
    before = {p.parent.name: p.stat().st_mtime_ns for p in _done(out)}
    assert 2 <= len(before) < 10
    rerun = cpf("sweep", str(sweep), "--out", str(out), "--workers", "1", "--no-progress", timeout=900)
    assert rerun.returncode == 0, rerun.stderr
    assert f"{len(before)} of 10 case(s) already completed" in rerun.stderr
    assert f"{10 - len(before)} case(s) completed, 0 not completed, {len(before)} already done" in rerun.stdout
    after = {p.parent.name: p.stat().st_mtime_ns for p in _done(out)}
    assert len(after) == 10 and all(after[c] == t for c, t in before.items())   # the done ones untouched
    assert len(_read_runs(out / "runs.csv")) == 10


def _start(cmd: list[str], env: dict) -> subprocess.Popen:
    return subprocess.Popen(cmd, cwd=ROOT, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)


def _stop(procs: list[subprocess.Popen]) -> None:
    for proc in procs:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGTERM)
    for proc in procs:
        try:
            proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)


@pytest.mark.slow
def test_a_sweep_runs_unchanged_on_an_existing_scheduler(tmp_path, cpf, build_dir):
    """`dask scheduler` and a `dask worker` started by hand (on 127.0.0.1): the scenario travels
    with the case, which runs in the worker's own folder, and the numbers are the local ones."""
    from network.zenoh_config import free_tcp_port
    dask = str(Path(sys.executable).parent / "dask")
    port = free_tcp_port()
    address = f"tcp://127.0.0.1:{port}"
    env = {**os.environ, "CPF_BUILD_DIR": str(build_dir)}   # the worker's default build folder
    procs = [_start([dask, "scheduler", "--host", "127.0.0.1", "--port", str(port), "--no-dashboard"], env)]
    try:
        procs.append(_start([dask, "worker", address, "--nthreads", "1", "--nworkers", "1", "--host", "127.0.0.1",
                             "--no-dashboard"], env))
        sweep = _small(tmp_path, '"network.delay" = [0.0, 5.0]')
        remote, local = tmp_path / "remote", tmp_path / "local"
        proc = cpf("sweep", str(sweep), "--out", str(remote), "--scheduler", address, "--no-progress", timeout=600)
        assert proc.returncode == 0, proc.stderr
        assert json.loads((remote / "sweep.json").read_text())["scheduler"] == address
        for case in (remote / "cases").iterdir():   # run where the worker put it, not from our file
            assert json.loads((case / "run.json").read_text())["scenario"] != str(PAPER)
        assert cpf("sweep", str(sweep), "--out", str(local), "--workers", "1", "--no-progress").returncode == 0
        drop = {"wall_time"}
        strip = lambda rows: [{k: v for k, v in r.items() if k not in drop} for r in rows]  # noqa: E731
        assert strip(_read_runs(remote / "runs.csv")) == strip(_read_runs(local / "runs.csv"))
    finally:
        _stop(procs)
