"""Soak check (a script, not CI): one long `cpf run` of the paper fleet with its resident memory
sampled from outside, then the output files checked for completeness.

    python benchmarks/soak.py                      # a simulated day: 86400 s at h = 0.1 s
    python benchmarks/soak.py --stop-time 7200     # two simulated hours

The run is `python -m cosim.cli run scenarios/paper-fig5.toml --set run.stop_time=T` in a child
process; every --interval s the parent reads VmRSS from /proc/<pid>/status and the size of
results.csv.  Growth is measured after the start (the FMUs loaded, numba's cache read, the
first rows written): from the sample at --settle of the samples taken once results.csv has
rows (default 10%) to the last
sample and to the peak; target < 10%.  A least-squares slope of RSS against simulated time says
how much memory a simulated hour costs, and what a day would take at that rate.
Then: results.csv has steps + 1 rows of the header's width, summary.json says completed with
that many steps, network.csv is there.  Exit status 0 when every check passes, 1 otherwise.

Measured on the 2-core machine (loaded: the test suite ran beside the day run):
- a simulated day (864000 steps): 315 s wall; RSS 233 MB after the start, 660 MB at the end
  (+183%, FAIL); 7200 s: 60 s wall, 193 -> 227 MB (+17.6%, FAIL). Outputs complete both times
  (864001 and 72001 rows, summary completed; results.csv 1.18 GB for the day).
- The slope, 19.3 MiB per simulated hour in both runs, is exactly the results kept in memory:
  cosim/engine/recorder.py holds every row (70 columns x 8 bytes = 560 B a step, 36000 steps an
  hour) for the summary. With rows streamed to disk the memory should stay flat; rerun this then.
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SCENARIO = ROOT / "scenarios" / "paper-fig5.toml"
TARGET_GROWTH = 0.10


@dataclass(frozen=True)
class Sample:
    wall: float          # s since the start of the child
    rss: int             # bytes resident
    results: int         # bytes of results.csv so far


def rss_bytes(pid: int) -> int | None:
    """VmRSS of a live process, or None once it is gone."""
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) * 1024
    except (FileNotFoundError, ProcessLookupError):
        return None
    return None


def run_sampled(cmd: list[str], results: Path, interval: float) -> tuple[int, list[Sample], str]:
    """Run ``cmd``; sample it every ``interval`` s.  (exit status, samples, stderr)."""
    started = time.monotonic()
    with tempfile.TemporaryFile("w+") as err:
        proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=err, text=True)
        samples: list[Sample] = []
        while proc.poll() is None:
            rss = rss_bytes(proc.pid)
            if rss is not None:
                size = results.stat().st_size if results.exists() else 0
                samples.append(Sample(time.monotonic() - started, rss, size))
            time.sleep(interval)
        err.seek(0)
        return proc.returncode, samples, err.read()


def slope(xs: list[float], ys: list[float]) -> float:
    n = len(xs)
    mx, my = sum(xs) / n, sum(ys) / n
    sxx = sum((x - mx) ** 2 for x in xs)
    return sum((x - mx) * (y - my) for x, y in zip(xs, ys)) / sxx if sxx else 0.0


def check_outputs(out: Path, steps: int) -> list[str]:
    """What is missing or wrong in the run's folder (empty: complete)."""
    problems = []
    results = out / "results.csv"
    if not results.is_file():
        return [f"{results}: missing"]
    with results.open() as f:
        width = len(f.readline().split(","))
        rows, torn = 0, 0
        for line in f:
            rows += 1
            torn += len(line.split(",")) != width
    if rows != steps + 1:
        problems.append(f"results.csv: {rows} rows, expected steps + 1 = {steps + 1}")
    if torn:
        problems.append(f"results.csv: {torn} rows not {width} columns wide")
    try:
        summary = json.loads((out / "summary.json").read_text())
    except (OSError, ValueError) as exc:
        return problems + [f"summary.json: {exc}"]
    if summary.get("status") != "completed" or summary.get("steps") != steps:
        problems.append(f"summary.json: status {summary.get('status')!r}, steps {summary.get('steps')!r} "
                        f"(expected completed, {steps}); error {summary.get('error')!r}")
    if not (out / "network.csv").is_file() or (out / "network.csv").stat().st_size == 0:
        problems.append("network.csv: missing or empty")
    return problems


def report(samples: list[Sample], settle: float, stop_time: float, wall: float) -> tuple[float, list[str]]:
    """Print the figures; (growth after the start, lines)."""
    mb = 1 / 2 ** 20
    first = samples[0]
    samples = [s for s in samples if s.results > 0] or samples   # the step loop under way
    base_i = min(int(len(samples) * settle), len(samples) - 1)
    base, last = samples[base_i], samples[-1]
    peak = max(s.rss for s in samples[base_i:])
    growth = (last.rss - base.rss) / base.rss
    # Simulated time of a sample from the share of results.csv written (rows are of near-equal length).
    final_size = max(last.results, 1)
    sim = [stop_time * s.results / final_size for s in samples[base_i:]]
    per_hour = slope(sim, [s.rss for s in samples[base_i:]]) * 3600
    lines = [
        f"samples            {len(samples)} over {wall:.1f} s wall ({stop_time:g} s simulated)",
        f"RSS first sample   {first.rss * mb:8.1f} MB (the process starting)",
        f"RSS after start    {base.rss * mb:8.1f} MB (sample {base_i}, t = {base.wall:.1f} s wall)",
        f"RSS last / peak    {last.rss * mb:8.1f} / {peak * mb:.1f} MB",
        f"growth after start {growth * 100:8.1f} % (peak {100 * (peak - base.rss) / base.rss:.1f} %; "
        f"target < {TARGET_GROWTH * 100:.0f} %)",
        f"slope              {per_hour * mb:8.2f} MB per simulated hour "
        f"(a simulated day at this rate: +{per_hour * 24 * mb:.0f} MB)",
        f"results.csv        {last.results * mb:8.1f} MB",
    ]
    return growth, lines


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--stop-time", type=float, default=86400.0, help="s simulated (default: a day, 86400)")
    p.add_argument("--interval", type=float, default=2.0, help="s between memory samples (default 2)")
    p.add_argument("--settle", type=float, default=0.1,
                   help="share of the samples taken as the start (default 0.1)")
    p.add_argument("--out", type=Path, help="run folder (default: a temporary one, removed)")
    p.add_argument("--build-dir", type=Path, help="cpf --build-dir (default: cpf's)")
    p.add_argument("--scenario", type=Path, default=SCENARIO)
    args = p.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="cpf-soak-") as tmp:
        out = args.out or Path(tmp) / "run"
        cmd = [sys.executable, "-m", "cosim.cli"] + (["--build-dir", str(args.build_dir)] if args.build_dir else [])
        cmd += ["run", str(args.scenario), "--set", f"run.stop_time={args.stop_time!r}", "--out", str(out),
                "--no-progress", "--no-plots"]
        print("soak:", " ".join(cmd), flush=True)
        started = time.monotonic()
        code, samples, stderr = run_sampled(cmd, out / "results.csv", args.interval)
        wall = time.monotonic() - started
        if code != 0:
            print(f"soak: cpf run exited {code}:\n{stderr}", file=sys.stderr)
            return 1
        if sum(s.results > 0 for s in samples) < 3:
            print("soak: the run ended before 3 samples; use a longer --stop-time or a shorter --interval")
            return 1
        step = json.loads((out / "run.json").read_text())["step"]
        steps = round(args.stop_time / step)
        growth, lines = report(samples, args.settle, args.stop_time, wall)
        print("\n".join(lines))
        problems = check_outputs(out, steps)
        print(f"outputs            {'complete' if not problems else 'INCOMPLETE'}: results.csv rows = steps + 1 = "
              f"{steps + 1}, summary completed" if not problems else "\n".join(problems))
        ok = not problems and growth < TARGET_GROWTH
        print("PASS" if ok else "FAIL")
        return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
