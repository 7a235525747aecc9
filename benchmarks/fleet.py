"""The n-vehicle ring fleet the benchmarks run (generated: n is a benchmark option)."""
from __future__ import annotations


def fleet_toml(n: int, stop_time: float, empty: bool, step: float = 0.1) -> str:
    """n AUVs like scenarios/fleet-ring-8.toml: stacked helices 3 m apart, ring, law 6.9, delay 2 s,
    each link down half of every 20 s, phases staggered over the period (multiples of h)."""
    if n < 3:
        raise ValueError(f"a ring needs at least 3 vehicles, got {n}")
    names = [f"auv{i + 1}" for i in range(n)]
    edges = [(names[i], names[(i + 1) % n]) for i in range(n)]
    lines = ["[run]", f'name = "fleet-ring-{n}{"-nonet" if empty else ""}"', f"stop_time = {stop_time!r}",
             f"step = {step!r}", "transient = 50.0", "",
             "[coordination]", 'law = "6.9"', "k = 0.1", "v_L = 0.5", "", "[network]"]
    if empty:
        lines.append("topology = []")
    else:
        lines.append("topology = [" + ", ".join(f'["{a}", "{b}"]' for a, b in edges) + "]")
    lines += ["delay = 2.0", 'gate = "receive"', ""]
    if not empty:
        for i, (a, b) in enumerate(edges):
            phase = round(i * 20.0 / len(edges) / step) * step
            lines += ["[[network.links]]", f'between = ["{a}", "{b}"]',
                      f"outage = {{ period = 20.0, fraction_down = 0.5, phase = {round(phase, 6)!r} }}", ""]
    lines += ["[vehicle_defaults]", "pf_type = 2", "internal_step = 0.05", "c1 = 20.0", "c2 = 0.05",
              "T = 400.0", "phi_d = -2.356194490192345", ""]
    for i, v in enumerate(names):
        z0 = -12.0 + 3.0 * i
        j = i % 8  # the initial offsets of fleet-ring-8, repeated
        lines += [f"[vehicles.{v}]", f"z0 = {z0!r}", f"init_x = {5.0 + 0.5 * j!r}",
                  f"init_y = {-8.0 - 2.0 * j!r}", f"init_z = {z0 + 4.0!r}", ""]
    return "\n".join(lines)


# -- where a fleet run's time goes ------------------------------------------------------------
CATEGORIES = (   # (category, path fragments of the code it covers), first match wins; an FMU runs
    # its own copy of fmus/ from the extracted FMU's resources/ (cpf_<tag>/physics/, ...)
    ("physics", ("fmus/physics/", "/physics/", "numba", "llvmlite")),
    ("FMU slaves (Python glue)", ("fmus/cpf_", "fmus/contract", "fmus/laws", "resources/", "pythonfmu")),
    ("FMI calls (cosim.fmi, fmpy)", ("cosim/fmi/", "fmpy")),
    ("network (emulator, Zenoh)", ("network/", "zenoh")),
    ("recording (recorder, CSV text)", ("cosim/engine/recorder", "cosim/engine/csvformat", "cosim/summary",
                                        "pyarrow")),
    ("master loop", ("cosim/engine/",)),
)


def _category(filename: str) -> str:
    for name, fragments in CATEGORIES:
        if any(f in filename for f in fragments):
            return name
    return "other"


def profile_shares(stats) -> dict[str, float]:
    """Seconds of own time per category from a pstats.Stats; a C builtin's time goes to the
    category of the Python code that called it (cProfile keeps that per caller)."""
    shares: dict[str, float] = {}
    for (filename, _, _), (_, _, tottime, _, callers) in stats.stats.items():
        if filename != "~":
            shares[_category(filename)] = shares.get(_category(filename), 0.0) + tottime
            continue
        for (caller_file, _, _), (_, _, caller_tt, _) in callers.items():
            cat = "other" if caller_file == "~" else _category(caller_file)
            shares[cat] = shares.get(cat, 0.0) + caller_tt
    return shares


def _child(mode: str, tree: str, scenario: str, build_dir: str, out: str) -> None:
    """Run the scenario as `cpf run` does (run_scenario, in this process, with the code of
    `tree`), timing the set-up (FMUs instantiated and initialised) and the stepping loop apart;
    mode "profile" also runs cProfile around the loop.  Prints one JSON line, then leaves without
    finalisers (pythonfmu, see cosim/cli.py)."""
    import cProfile
    import json
    import os
    import pstats
    import sys
    import time
    from pathlib import Path

    sys.path[0] = tree
    import cosim.run as run
    prof, times = cProfile.Profile(), {}

    def drive(driver) -> None:
        with run._stop_on_sigint(driver):
            t0 = time.perf_counter()
            driver.setup()
            t1 = time.perf_counter()
            if mode == "profile":
                prof.enable()
            try:
                driver.run()
            finally:
                prof.disable()
                times.update(setup_s=t1 - t0, loop_s=time.perf_counter() - t1)
    run._drive = drive
    outcome = run.run_scenario(Path(scenario), run.RunOptions(Path(out), Path(build_dir), progress=False, plots=False))
    result = {**times, "wall_s": outcome.summary["wall_time"], "status": outcome.summary["status"]}
    if mode == "profile":
        result["shares"] = profile_shares(pstats.Stats(prof))
    print(json.dumps(result))
    sys.stdout.flush()
    os._exit(0)


if __name__ == "__main__":   # python benchmarks/fleet.py time|profile TREE SCENARIO BUILD_DIR OUT
    import sys
    _child(*sys.argv[1:6])
