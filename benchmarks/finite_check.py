"""Cost of the master's NaN / infinity check (cosim/engine/master.py): one macro step of a
scenario's System with the check and without it, in the same process, steps interleaved.

    .venv/bin/python benchmarks/finite_check.py [SCENARIO] [--steps N] [--build-dir DIR]

Two Masters drive two sets of the same FMU instances in lockstep: step k of the checked one,
then step k of the unchecked one (the master of before the check: reads and sets as they
were), so machine load hits both alike. The network delivers nothing (it is not what is
timed). Prints the median step of each, their ratio, and the check's own cost per step
(the checks of one step timed alone on the real buffers).
"""
from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from cosim.engine.master import Master, MasterOptions  # noqa: E402


class UncheckedMaster(Master):
    """The master's reads and sets without the check (as before it)."""

    def _read(self, name, keys, getter) -> None:
        self._cache.update(zip(keys, getter()))   # zip over the getter's ctypes buffer

    def _set_inputs(self, name: str) -> None:
        sources, setter, affine = self._inputs[name]
        cache = self._cache
        if affine is None:
            values = [cache[s] for s in sources]
        else:
            values = [a * cache[s] + b for s, (a, b) in zip(sources, affine)]
        setter(values + self._received[name])


class NoNetwork:
    def exchange(self, step, values):
        return {}


class Rows(list):
    pass


def _check_only(master: Master) -> float:
    """Seconds for the finite checks of one step alone (a sum of the values read and of the
    values set, per instance), the expressions of Master._read and Master._set_inputs."""
    from cosim.engine.master import isfinite
    reads = [getter()[:] for _, _, getter in master._reads]
    sets = [[1.0] * len(names) for names in master._set_names.values()]
    n, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < 0.5:
        for values in reads:
            isfinite(sum(values))
        for values in sets:
            isfinite(sum(values))
        n += 1
    return (time.perf_counter() - t0) / n


def main(argv: list[str] | None = None) -> int:
    from cosim.run import default_build_dir, load_run
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("scenario", nargs="?", default=str(ROOT / "scenarios" / "paper-fig5.toml"))
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--build-dir", type=Path, default=default_build_dir())
    args = ap.parse_args(argv)

    fmus, models_by_name, scn, system = load_run(Path(args.scenario), args.build_dir)
    models = {fmus[name]: model for name, model in models_by_name.items()}
    options = MasterOptions(step=scn.step, stop_time=scn.stop_time, extract_dir=args.build_dir / "extracted",
                            progress=False)
    checked = Master(system, options, NoNetwork(), Rows(), models=models)
    unchecked = UncheckedMaster(system, options, NoNetwork(), Rows(), models=models)
    n = min(args.steps, checked.n_steps)
    times: dict[str, list[float]] = {"checked": [], "unchecked": []}
    try:
        checked.setup()
        unchecked.setup()
        for k in range(n):
            for label, master in (("checked", checked), ("unchecked", unchecked)):
                t0 = time.perf_counter()
                master.step_once(k)
                times[label].append(time.perf_counter() - t0)
        alone = _check_only(checked)
    finally:
        checked.close()
        unchecked.close()
    with_check, without = statistics.median(times["checked"]), statistics.median(times["unchecked"])
    print(f"{scn.name}: {len(system.instances)} instances, {n} steps of {scn.step} s, interleaved")
    print(f"  median step with the check    {with_check * 1e6:9.1f} us")
    print(f"  median step without the check {without * 1e6:9.1f} us")
    print(f"  ratio with / without           {with_check / without:9.4f}")
    print(f"  the checks of one step alone  {alone * 1e6:9.2f} us ({alone / without:.2%} of a step)")
    from cosim.exit import hard_exit   # pythonfmu FMUs were loaded (cosim/exit.py)
    sys.stdout.flush()
    hard_exit(0)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
