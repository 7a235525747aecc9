"""`cpf sweep`: plan the cases, skip those already completed, run the rest on Dask, write the tables.

A LocalCluster of worker processes by default (one thread each: pythonfmu embeds an interpreter
per process), or an existing scheduler by address. Every finished case is written at once
(`cases/<case-id>/`, a row appended to runs.csv), so an interruption loses only running cases;
the same command afterwards runs only the cases without a completed result.
"""
from __future__ import annotations

import json
import sys
import time
import zlib
from dataclasses import dataclass
from pathlib import Path

from .cases import Case, code_version, expand
from .spec import Sweep, load_sweep
from .tables import RUN_FIELDS, aggregate, cell, run_metrics, summary_fields, write_csv, write_parquet
from .worker import CasePayload, CaseResult, run_case


@dataclass(frozen=True)
class SweepOptions:
    out_dir: Path
    build_dir: Path
    workers: int = 2                 # LocalCluster worker processes
    scheduler: str | None = None     # e.g. tcp://HOST:8786: an existing cluster instead
    progress: bool = True


@dataclass(frozen=True)
class SweepOutcome:
    completed: int
    failed: int
    skipped: int                     # already completed before this command
    out_dir: Path

    @property
    def ok(self) -> bool:
        return self.failed == 0


def _case_dir(out: Path, case: Case) -> Path:
    return out / "cases" / case.case_id


def is_done(out: Path, case: Case) -> bool:
    path = _case_dir(out, case) / "summary.json"
    try:
        return json.loads(path.read_text()).get("status") == "completed"
    except (OSError, ValueError):
        return False


def _row(case: Case, summary: dict, theory: dict, status: str, error: str | None) -> dict:
    row = {"case_id": case.case_id, "seed": case.seed, "status": status,
           "error": None if error is None else error.splitlines()[0][:500]}
    row.update(dict(case.point))
    row.update(run_metrics(summary, theory))
    return row


def _stored_row(out: Path, case: Case) -> dict | None:
    folder = _case_dir(out, case)
    try:
        summary = json.loads((folder / "summary.json").read_text())
    except (OSError, ValueError):
        try:
            info = json.loads((folder / "case.json").read_text())
        except (OSError, ValueError):
            return None
        return _row(case, {}, {}, info.get("status", "error"), info.get("error"))
    theory_path = folder / "theory.json"
    theory = json.loads(theory_path.read_text()) if theory_path.is_file() else {}
    return _row(case, summary, theory, summary.get("status", "failed"), summary.get("error"))


def _store(out: Path, case: Case, result: CaseResult) -> None:
    folder = _case_dir(out, case)
    folder.mkdir(parents=True, exist_ok=True)
    # summary.json marks a case done: written last, atomically, so a killed sweep leaves none half-stored.
    for name, blob in sorted(result.files.items(), key=lambda item: item[0] == "summary.json"):
        tmp = folder / f".{name}.tmp"
        tmp.write_bytes(zlib.decompress(blob))
        tmp.replace(folder / name)
    (folder / "case.json").write_text(json.dumps(
        {"case_id": case.case_id, "point": dict(case.point), "seed": case.seed, "overrides": list(case.overrides),
         "status": result.status, "error": result.error, "code_version": code_version()}, indent=2) + "\n")


def _payload(sweep: Sweep, case: Case, build_dir: str | None) -> CasePayload:
    return CasePayload(case.case_id, code_version(), sweep.scenario.name, sweep.scenario.read_text(encoding="utf-8"),
                       case.overrides, tuple((v, Path(p).read_bytes()) for v, p in case.external_fmus if Path(p).is_file()),
                       build_dir, sweep.record.every, sweep.record.format)


def _client(options: SweepOptions):
    from dask.distributed import Client, LocalCluster
    if options.scheduler:
        return Client(options.scheduler, timeout="30s"), None
    cluster = LocalCluster(n_workers=options.workers, threads_per_worker=1, processes=True, host="127.0.0.1",
                           dashboard_address="127.0.0.1:0")
    return Client(cluster), cluster


def _prebuild_here(build_dir: Path) -> None:
    """Local workers share this build folder: build before they start, not in each of them."""
    from fmus.build import build_all
    build_all(build_dir)


def _run_pending(sweep: Sweep, pending: list[Case], options: SweepOptions, out: Path, runs_csv, meta: dict) -> tuple[int, int]:
    from dask.distributed import as_completed
    from tqdm import tqdm
    client, cluster = _client(options)
    completed = failed = 0
    try:
        meta["scheduler"] = client.scheduler.address
        meta["dashboard"] = client.dashboard_link
        (out / "sweep.json").write_text(json.dumps(meta, indent=2) + "\n")
        print(f"cpf sweep: {len(pending)} case(s) on {meta['scheduler']}; dashboard {meta['dashboard']}",
              file=sys.stderr, flush=True)
        build_dir = None if options.scheduler else str(options.build_dir)
        by_key = {}
        futures = []
        for case in pending:
            future = client.submit(run_case, _payload(sweep, case, build_dir), key=f"cpf-case-{case.case_id}",
                                   pure=False, retries=1)
            by_key[future.key] = case
            futures.append(future)
        bar = tqdm(total=len(pending), unit="case", disable=not options.progress, file=sys.stderr)
        for future in as_completed(futures):
            case = by_key[future.key]
            try:
                result = future.result()
            except Exception as exc:   # a lost worker beyond its retry, a crash in the worker
                result = CaseResult(case.case_id, "error", f"{type(exc).__name__}: {exc}")
            _store(out, case, result)
            row = _row(case, result.summary, result.theory, result.status, result.error)
            runs_csv.append(row)
            completed += result.status == "completed"
            failed += result.status != "completed"
            bar.update(1)
        bar.close()
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
    return completed, failed


class _RunsLog:
    """runs.csv grows a row per finished case (flushed), and is rewritten complete at the end."""

    def __init__(self, path: Path, header: list[str]):
        self.path, self.header = path, header
        self._file = open(path, "a", encoding="utf-8", newline="")
        if path.stat().st_size == 0:
            self._write(header)

    def _write(self, cells) -> None:
        import csv
        csv.writer(self._file).writerow(cells)
        self._file.flush()

    def append(self, row: dict) -> None:
        self._write([cell(row.get(h)) for h in self.header])

    def close(self) -> None:
        self._file.close()


def run_sweep(path: Path, options: SweepOptions) -> SweepOutcome:
    sweep = load_sweep(path)
    cases = expand(sweep)
    out = Path(options.out_dir)
    (out / "cases").mkdir(parents=True, exist_ok=True)
    axes = [k for k, _ in sweep.axes]
    header = ["case_id", *axes, *RUN_FIELDS[1:]]
    pending = [c for c in cases if not is_done(out, c)]
    skipped = len(cases) - len(pending)
    meta = {"sweep": str(sweep.source), "name": sweep.name, "scenario": str(sweep.scenario),
            "code_version": code_version(), "axes": {k: list(v) for k, v in sweep.axes},
            "seeds": list(sweep.seeds), "seed_key": sweep.seed_key, "fixed": list(sweep.fixed),
            "record": sweep.record.model_dump(), "cases": [
                {"case_id": c.case_id, "point": dict(c.point), "seed": c.seed} for c in cases],
            "workers": None if options.scheduler else options.workers, "scheduler": options.scheduler,
            "started": time.strftime("%Y-%m-%dT%H:%M:%S%z")}
    if skipped:
        print(f"cpf sweep: {skipped} of {len(cases)} case(s) already completed in {out}", file=sys.stderr)
    started = time.perf_counter()
    completed = failed = 0
    interrupted = False
    if pending:
        if not options.scheduler:
            _prebuild_here(options.build_dir)
        (out / "runs.csv").unlink(missing_ok=True)   # rewritten complete below; meanwhile a row per case
        runs_csv = _RunsLog(out / "runs.csv", header)
        for case in cases:
            if case not in pending and (row := _stored_row(out, case)) is not None:
                runs_csv.append(row)
        try:
            completed, failed = _run_pending(sweep, pending, options, out, runs_csv, meta)
        except KeyboardInterrupt:
            interrupted = True
        finally:
            runs_csv.close()
    rows = [r for r in (_stored_row(out, c) for c in cases) if r is not None]
    write_csv(out / "runs.csv", header, rows)
    summary_rows = aggregate(rows, axes)
    write_csv(out / "summary.csv", summary_fields(axes), summary_rows)
    if sweep.record.format == "parquet":
        write_parquet(out / "runs.parquet", header, rows)
    from .figures import plot_sweep
    figures = plot_sweep(out, summary_rows, axes, sweep.plots.x, sweep.plots.y, sweep.plots.metrics, sweep.name)
    not_done = [c for c in cases if not is_done(out, c)]
    meta.update(wall_time=time.perf_counter() - started, completed=len(cases) - len(not_done),
                not_completed=len(not_done), interrupted=interrupted, figures=[f.name for f in figures])
    (out / "sweep.json").write_text(json.dumps(meta, indent=2) + "\n")
    if interrupted:
        raise KeyboardInterrupt
    return SweepOutcome(completed, len(not_done), skipped, out)
