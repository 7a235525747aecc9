"""A user's first alternative to the co-simulation: the paper scenario as one plain NumPy RK4 loop.

    .venv/bin/python benchmarks/numpy_rk4.py [--numpy-time 10] [--build-dir build/bench]

The same model class as scenarios/paper-fig5.toml: three AUVs with their PF controllers (the
readable NumPy functions of fmus/physics, closed_loop_rhs, which is what CPF_NO_JIT=1 runs),
coordination law (6.9) on the path graph 1-2-3 with the 5 s delay kept as a history buffer of the
gammas, both links down the first 7.5 s of every 10 s; one fixed step dt = 0.01 s for everything
(the coordination input held over each step), as one would write it by hand.

Both sides are timed in this run: `cpf run` of the 1200 s scenario (its own wall time from
summary.json, FMUs built, physics compiled) and the NumPy loop over --numpy-time simulated
seconds; the loop's cost per step is constant, so its 1200 s wall is that rate times 1200 s (the
full loop would take tens of minutes).  Target (issue 9): co-simulation / NumPy RK4 <= 1/100.
A sanity line compares the loop's state at its end with the co-simulation's results.csv.
"""
from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
import tempfile
import time
import tomllib
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path[0] = str(ROOT)
PAPER = ROOT / "scenarios" / "paper-fig5.toml"

from fmus.laws import LAWS, delayed_speed  # noqa: E402
from fmus.physics import closed_loop as cl  # noqa: E402
from fmus.physics.coordination import reference_speed  # noqa: E402


def paper_model(path: Path = PAPER) -> dict:
    """The scenario file's numbers (the loop below hard-codes the model class, not the values)."""
    doc = tomllib.loads(path.read_text())
    defaults = doc["vehicle_defaults"]
    vehicles = {name: cl.auv_setup({**defaults, **table}) for name, table in doc["vehicles"].items()}
    net, coord = doc["network"], doc["coordination"]
    return {"vehicles": vehicles, "edges": [tuple(e) for e in net["topology"]], "delay": float(net["delay"]),
            "period": float(net["outage"]["period"]), "down": float(net["outage"]["fraction_down"]),
            "phase": float(net["outage"].get("phase", 0.0)), "k": float(coord["k"]), "v_L": float(coord["v_L"]),
            "law": LAWS[coord["law"]], "stop_time": float(doc["run"]["stop_time"])}


def numpy_rk4(model: dict, sim_time: float, dt: float = 0.01) -> tuple[np.ndarray, float]:
    """Run the loop over sim_time seconds; (the final fleet state, wall seconds)."""
    setups = list(model["vehicles"].values())
    names = list(model["vehicles"])
    n_v, n_steps = len(setups), int(round(sim_time / dt))
    neighbours = [[names.index(b if a == n else a) for a, b in model["edges"] if n in (a, b)] for n in names]
    delay_steps = int(round(model["delay"] / dt))
    history = np.zeros((delay_steps + 1, n_v))      # gamma(t - tau) is history[(k - D) % (D + 1)]
    k_c, v_L, law, tau = model["k"], model["v_L"], model["law"], model["delay"]
    period, down, phase = model["period"], model["down"] * model["period"], model["phase"]
    Y = np.array([s.y0 for s in setups])
    rhs = cl.closed_loop_rhs

    def f(Y: np.ndarray, v_r: np.ndarray) -> np.ndarray:
        return np.array([rhs(Y[i], v_r[i], s.pf_type, s.vehicle, s.vehicle, s.path, s.control)
                         for i, s in enumerate(setups)])

    started = time.perf_counter()
    for k in range(n_steps):
        t = k * dt
        history[k % (delay_steps + 1)] = Y[:, cl.I_GAMMA]
        up = k >= delay_steps and ((t - phase) % period) >= down - 1e-9   # gated at delivery time
        delayed = history[(k - delay_steps) % (delay_steps + 1)]
        v_r = np.array([reference_speed(law, Y[i, cl.I_GAMMA], [delayed[j] for j in neighbours[i]],
                                        [up] * len(neighbours[i]), k_c, v_L, tau) for i in range(n_v)])
        k1 = f(Y, v_r)
        k2 = f(Y + 0.5 * dt * k1, v_r)
        k3 = f(Y + 0.5 * dt * k2, v_r)
        k4 = f(Y + dt * k3, v_r)
        Y = Y + (dt / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        Y[:, 3:7] /= np.linalg.norm(Y[:, 3:7], axis=1, keepdims=True)   # the unit quaternion
    return Y, time.perf_counter() - started


def cosim_run(build_dir: Path, out: Path) -> tuple[float, Path]:
    """`cpf run` of the paper scenario, warm; (its wall time from summary.json, results.csv)."""
    base = [sys.executable, "-m", "cosim.cli", "--build-dir", str(build_dir), "run", str(PAPER), "--no-plots",
            "--no-progress"]
    for folder, extra in ((out / "warm", ["--set", "run.stop_time=1.0"]), (out / "run", [])):
        proc = subprocess.run([*base, "--out", str(folder), *extra], cwd=ROOT, capture_output=True, text=True)
        if proc.returncode != 0:
            raise SystemExit(f"cpf run failed:\n{proc.stderr}")
    return json.loads((out / "run" / "summary.json").read_text())["wall_time"], out / "run" / "results.csv"


def _compare(Y: np.ndarray, results: Path, names: list[str], t_end: float) -> str:
    header = results.open().readline().strip().split(",")
    data = np.loadtxt(results, delimiter=",", skiprows=1, ndmin=2, max_rows=int(round(t_end / 0.1)) + 1)
    row = data[-1]
    pos = max(math.dist(Y[i, 0:3], [row[header.index(f"{n}.{c}")] for c in "xyz"]) for i, n in enumerate(names))
    gam = max(abs(Y[i, cl.I_GAMMA] - row[header.index(f"{n}.gamma")]) for i, n in enumerate(names))
    return f"at t = {row[0]:g} s the two differ by {pos:.2e} m in position, {gam:.2e} in gamma (dt 0.01 vs h 0.1)"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--numpy-time", type=float, default=10.0, help="simulated seconds of the NumPy loop")
    ap.add_argument("--build-dir", type=Path, default=ROOT / "build" / "bench")
    args = ap.parse_args()
    model = paper_model()
    with tempfile.TemporaryDirectory() as tmp:
        wall_cosim, results = cosim_run(args.build_dir, Path(tmp))
        Y, wall_np = numpy_rk4(model, args.numpy_time)
        sanity = _compare(Y, results, list(model["vehicles"]), args.numpy_time)
    full = wall_np * model["stop_time"] / args.numpy_time
    steps = int(round(args.numpy_time / 0.01))
    print(f"paper scenario, {model['stop_time']:g} s simulated (v_L* = "
          f"{delayed_speed(model['v_L'], model['k'], model['delay']):.4f})")
    print(f"  co-simulation (cpf run, h = 0.1 s, RK4 sub-step 0.05 s): {wall_cosim:8.2f} s")
    print(f"  plain NumPy RK4, dt = 0.01 s: {wall_np:.2f} s for {args.numpy_time:g} s simulated "
          f"({1e3 * wall_np / steps:.2f} ms a step) -> {full:8.1f} s for {model['stop_time']:g} s")
    print(f"  ratio co-simulation / NumPy RK4: 1/{full / wall_cosim:.0f} (target <= 1/100)")
    print(f"  sanity: {sanity}")
    sys.stdout.flush()


if __name__ == "__main__":
    main()
