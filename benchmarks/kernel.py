"""Physics kernel cost: compiled (C and numba) against the pure-Python statement of the same physics.

    .venv/bin/python benchmarks/kernel.py [--before REV] [--first-run] [--json FILE]

1. One communication step (h = 0.1 s, two RK4 sub-steps) of one AUV with its PF controller,
   as CpfAuv's do_step calls it (cl.advance: new state and outputs), with the C kernels and
   with numba's, against the readable functions CPF_KERNELS=python runs (closed_loop_step_py
   + outputs_py), all timed in this process.
   Also the split FMUs' step (vehicle_advance + controller_forces, and target_advance for
   Type I).  Goal: compiled / pure Python <= 1/300.  Also a lawnmower AUV (docs/paths.md), in still
   water and with a current and noisy fixes (the mission slots advanced in Python).
2. --before REV: the same figures for the code at git revision REV (a temporary worktree;
   its numba cache compiles there first), so before and after are timed in one run.
3. --first-run: for each backend (CPF_KERNELS = c, numba), `cpf run` of the paper scenario with
   a fresh build folder and empty C and numba caches, then again: wall of both, their ratio
   (goal <= 1.5) and whether each compiled anything (new or changed files in a cache folder).
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PAPER_AUV2 = {"z0": -5.0, "init_x": 5.0, "init_y": -15.0, "init_z": 0.0}  # scenarios/paper-fig5.toml


def per_call(fn, min_time: float = 0.5) -> float:
    """Best of 5 timings of fn, each repeated to last about min_time / 5 s (seconds per call)."""
    fn()
    n, t0 = 1, time.perf_counter()
    while time.perf_counter() - t0 < min_time / 5:
        fn()
        n += 1
    best = float("inf")
    for _ in range(5):
        t0 = time.perf_counter()
        for _ in range(n):
            fn()
        best = min(best, (time.perf_counter() - t0) / n)
    return best


def _backends() -> list[tuple[str, object]]:
    """(name, kernels module) of each compiled backend of this tree: C and numba (one, unnamed,
    for code before the C kernels)."""
    from fmus.physics import _jit
    if not hasattr(_jit, "compiled_kernels"):
        return [("compiled", None)]
    from fmus.physics import kernels
    out = [("numba", kernels)]
    try:
        from fmus.physics import ckernels
        out.insert(0, ("c", ckernels))
    except (RuntimeError, OSError) as exc:
        print(f"no C kernels: {exc}", file=sys.stderr)
    return out


def _use(module) -> None:
    """Make `module` the kernels closed_loop and split call (None: the tree's own choice)."""
    if module is not None:
        from fmus.physics import _jit
        _jit._compiled = module


def kernel_figures() -> dict:
    """Microseconds per communication step, every backend and pure Python timed in this process
    (the tree on sys.path[0]: this one or --before's)."""
    from fmus.physics import closed_loop as cl
    from fmus.physics import split
    figures = {}
    for label, start in (("type_II", PAPER_AUV2), ("type_I", {**PAPER_AUV2, "pf_type": 1})):
        setup = cl.auv_setup(start)
        y = cl.step(setup.y0, 0.5, 10.0, setup)  # a state on the way to the path
        n, dt = cl.sub_steps(0.1, setup.internal_step)
        s = (setup.vehicle, setup.path, setup.control)
        py_step = getattr(cl, "closed_loop_step_py", None)
        py_out = getattr(cl, "outputs_py", None)
        x = y[0:13].copy()
        forces = split.controller_forces(x, y[13], *s)[0]
        row = {}
        for name, module in _backends():
            _use(module)
            if hasattr(cl, "advance"):
                compiled = lambda: cl.advance(y, 0.5, 0.1, setup)  # noqa: E731
            else:  # before: CpfAuv called step, then outputs
                compiled = lambda: cl.outputs(cl.step(y, 0.5, 0.1, setup), 0.5, setup)  # noqa: E731
            row[f"{name}_us"] = per_call(compiled) * 1e6
            if hasattr(split, "contract_outputs"):
                def split_step():
                    split.vehicle_advance(x, forces, 0.1, 0.05, setup.vehicle)
                    split.controller_forces(x, y[13], *s)
                    split.target_advance(y[13], 0.0, x, 0.5, 0.1, 0.05, setup.pf_type, *s)
                row[f"split_{name}_us"] = per_call(split_step) * 1e6
        if py_step is not None:
            row["python_us"] = per_call(lambda: py_out(py_step(y, 0.5, dt, n, setup.pf_type, setup.vehicle,
                                                              *s), 0.5, setup), 2.0) * 1e6
        if hasattr(split, "vehicle_step_py"):
            def split_py():
                split.contract_outputs(split.vehicle_step_py(x, forces[0], x[0:3] * 0.0 + forces[1:], 0.05, 2,
                                                             setup.vehicle))
                split.controller_forces_py(x, y[13], *s)
                split.target_advance_py(y[13], 0.0, x, 0.5, 0.1, 0.05, setup.pf_type, *s)
            row["split_python_us"] = per_call(split_py, 2.0) * 1e6
        figures[label] = row
    mission = mission_figures(cl)
    if mission:
        figures["lawnmower"] = mission
    return figures


LAWNMOWER = {"path": "lawnmower", "v_L": 0.8, "delta1": -1.0, "k_e": 40.0, "init_x": -3.0, "init_u": 0.8,
             "current_speed": 0.2, "current_direction": 1.0, "nav_fix_period": 1.0, "nav_fix_sigma": 0.3}


def mission_figures(cl) -> dict:
    """The same step on a lawnmower, in still water and perfect navigation, then with a current and
    noisy fixes (the mission slots: Python around the kernel); none for code without the families."""
    try:
        still = cl.auv_setup({k: v for k, v in LAWNMOWER.items() if not k.startswith(("current", "nav"))})
    except KeyError:
        return {}
    mission = cl.auv_setup(LAWNMOWER)
    row = {}
    for name, module in _backends():
        _use(module)
        for key, setup in ((f"{name}_us", still), (f"mission_{name}_us", mission)):
            y = cl.step(setup.y0, 0.8, 10.0, setup)
            row[key] = per_call(lambda: cl.advance(y, 0.8, 0.1, setup)) * 1e6  # noqa: B023
    py_step, py_out = cl.closed_loop_step_py, cl.outputs_py
    y = cl.step(still.y0, 0.8, 10.0, still)
    row["python_us"] = per_call(lambda: py_out(py_step(y, 0.8, 0.05, 2, still.pf_type, still.vehicle, still.vehicle,
                                                       still.path, still.control), 0.8, still), 2.0) * 1e6
    return row


def run_child(tree: Path, env: dict | None = None) -> dict:
    code = (f"import sys, json; sys.path.insert(0, {str(tree)!r}); sys.path.insert(0, {str(ROOT / 'benchmarks')!r}); "
            "import kernel; print(json.dumps(kernel.kernel_figures()))")
    out = subprocess.run([sys.executable, "-c", code], cwd=tree, env={**os.environ, **(env or {})},
                         capture_output=True, text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def before_figures(rev: str) -> dict:
    with tempfile.TemporaryDirectory(prefix="cpf-bench-before-") as tmp:
        tree = Path(tmp) / "tree"
        subprocess.run(["git", "worktree", "add", "--detach", str(tree), rev], cwd=ROOT, check=True,
                       capture_output=True)
        try:
            jit = run_child(tree)
            py = run_child(tree, {"CPF_NO_JIT": "1", "CPF_KERNELS": "python"})
            return {label: {"compiled_us": next(v for k, v in jit[label].items() if k.endswith("_us")
                                                and not k.startswith(("split", "mission", "python"))),
                            "python_us": py[label]["python_us"]} for label in jit}
        finally:
            subprocess.run(["git", "worktree", "remove", "--force", str(tree)], cwd=ROOT, check=True)


def cache_files(folder: Path) -> dict[str, float]:
    return {str(p): p.stat().st_mtime_ns for p in folder.rglob("*") if p.is_file()}


def first_run_figures(backend: str) -> dict:
    """`cpf run` of the paper twice with `backend`'s kernels, from a fresh build folder and empty
    C and numba caches: the walls, their ratio, and whether each run wrote to a cache."""
    with tempfile.TemporaryDirectory(prefix="cpf-bench-first-") as tmp:
        caches = [Path(tmp) / "numba", Path(tmp) / "c"]
        env = {**os.environ, "CPF_NUMBA_CACHE_DIR": str(caches[0]), "CPF_C_CACHE_DIR": str(caches[1]),
               "CPF_KERNELS": backend}
        walls, compiled = [], []
        for i in range(2):
            before = [cache_files(c) for c in caches]
            t0 = time.perf_counter()
            subprocess.run([sys.executable, "-m", "cosim.cli", "--build-dir", f"{tmp}/build", "run",
                            "scenarios/paper-fig5.toml", "--out", f"{tmp}/out{i}", "--no-plots", "--no-progress"],
                           cwd=ROOT, env=env, check=True, capture_output=True)
            walls.append(time.perf_counter() - t0)
            compiled.append([cache_files(c) for c in caches] != before)
    return {"first_s": walls[0], "warm_s": walls[1], "ratio": walls[0] / walls[1],
            "first_compiled": compiled[0], "second_compiled": compiled[1]}


def report(figures: dict) -> None:
    for when in ("before", "after"):
        for label, row in figures.get(when, {}).items():
            names = [k[:-3] for k in row if k.endswith("_us") and not k.startswith(("split", "mission", "python"))]
            for name in names:
                print(f"{when:6s} {label:9s} AUV step: {name:8s} {row[f'{name}_us']:8.1f} us, pure Python "
                      f"{row['python_us']:8.1f} us: 1/{row['python_us'] / row[f'{name}_us']:.0f} (goal 1/300)")
                if f"mission_{name}_us" in row:
                    print(f"{'':6s} {label:9s} with a current and noisy fixes: {name:8s} "
                          f"{row[f'mission_{name}_us']:8.1f} us")
                if f"split_{name}_us" in row and "split_python_us" in row:
                    print(f"{'':6s} {label:9s} split step: {name:8s} {row[f'split_{name}_us']:6.1f} us, pure Python "
                          f"{row['split_python_us']:8.1f} us: 1/{row['split_python_us'] / row[f'split_{name}_us']:.0f}")
            if "c_us" in row and "numba_us" in row:
                print(f"{'':6s} {label:9s} numba / C per step: {row['numba_us'] / row['c_us']:.2f}"
                      + (f", split {row['split_numba_us'] / row['split_c_us']:.2f}" if "split_c_us" in row else ""))
    for backend, f in figures.get("first_run", {}).items():
        print(f"first run ({backend}): {f['first_s']:.1f} s (compiled: {f['first_compiled']}), warm run "
              f"{f['warm_s']:.1f} s (compiled: {f['second_compiled']}): ratio {f['ratio']:.2f} (goal 1.5)")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--before", metavar="REV", help="also time the code at this git revision")
    ap.add_argument("--first-run", action="store_true", help="time a cold and a warm `cpf run` of the paper")
    ap.add_argument("--json", type=Path)
    args = ap.parse_args()
    from fmus.build import precompile
    for backend in ("c", "numba"):
        precompile(lambda line: print(line, flush=True), backend)
    figures = {"cpu_count": os.cpu_count(), "loadavg": os.getloadavg(), "after": kernel_figures()}
    if args.before:
        figures["before"] = before_figures(args.before)
    if args.first_run:
        figures["first_run"] = {backend: first_run_figures(backend) for backend in ("c", "numba")}
    report(figures)
    if args.json:
        args.json.write_text(json.dumps(figures, indent=2) + "\n")


if __name__ == "__main__":
    main()
