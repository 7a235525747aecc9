"""Fly a scenario's direct system, or an SSP package, in another master; write results.csv.

    python -m cosim.peers {libcosim,ecos} SOURCE --out results.csv [--step H] [--stop-time T]
                          [--record inst.var,...] [--build-dir DIR] [--set KEY=VALUE ...]

SOURCE: a scenario file (its FMUs wired directly, cosim.peers.direct) or an .ssp package
(`cpf export-ssp`).  --step and --stop-time default to the scenario's (for a package: its
DefaultExperiment's stop time; the step is required).  Recorded by default: every gamma,
gamma_dot, e_norm and v_r of the system.  Columns as `cpf run` names them: time, then
<instance>.<variable>; floats as repr writes them.  Ends without C finalisers (cosim/exit.py).
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

DEFAULT_RECORD = ("gamma", "gamma_dot", "e_norm", "v_r")


def _ssp_outline(path: Path) -> tuple[list[tuple[str, str]], float | None]:
    """(instance, output connector) pairs and the DefaultExperiment's stop time of a package,
    read and checked (cosim.ssp.read_ssp: SspError names the file and the element)."""
    from ..ssp import read_ssp
    ssp = read_ssp(path)
    return [(c.name, o) for c in ssp.components for o in c.outputs], ssp.stop_time


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m cosim.peers", description=__doc__.split("\n\n")[0])
    p.add_argument("master", choices=("libcosim", "ecos"))
    p.add_argument("source", type=Path)
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--step", type=float)
    p.add_argument("--stop-time", type=float)
    p.add_argument("--record", help="comma-separated instance.variable names")
    p.add_argument("--build-dir", type=Path)
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    args = p.parse_args(argv)
    if args.source.suffix == ".ssp":
        from ..ssp import SspError
        try:
            source, (outputs, stop) = args.source, _ssp_outline(args.source)
        except SspError as exc:
            print(f"python -m cosim.peers: {exc}", file=sys.stderr)
            return 2
        step, stop = args.step, args.stop_time if args.stop_time is not None else stop
        if step is None or stop is None:
            p.error("an .ssp package needs --step (and --stop-time unless its DefaultExperiment has one)")
    else:
        from ..run import default_build_dir
        from .direct import scenario_direct_system
        source, _ = scenario_direct_system(args.source, args.build_dir or default_build_dir(), tuple(args.set))
        outputs = list(source.record)
        step = args.step or source.step
        stop = args.stop_time if args.stop_time is not None else source.stop_time
    if args.record:
        record = [tuple(item.split(".", 1)) for item in args.record.split(",")]
    else:
        record = [(inst, var) for inst, var in outputs if var in DEFAULT_RECORD]
    n_steps = round(stop / step)
    from . import ecos, libcosim
    series = {"libcosim": libcosim.run, "ecos": ecos.run}[args.master](source, record, step, n_steps)
    write_results(args.out, step, n_steps, series)
    return 0


def write_results(path: Path, step: float, n_steps: int, series: dict[str, list[float]]) -> None:
    names = list(series)
    with open(path, "w") as f:
        f.write(",".join(["time", *names]) + "\n")
        for k in range(n_steps + 1):
            f.write(",".join([repr(k * step), *(repr(float(series[n][k])) for n in names)]) + "\n")


if __name__ == "__main__":
    from ..exit import hard_exit
    hard_exit(main())
