"""A sweep's cases: the grid's product times the seeds, each with the overrides that make it and
an id that hashes what it computes (the resolved scenario, external FMUs by content, the seed, the
code version), so a changed grid reuses every case that still applies.
"""
from __future__ import annotations

import hashlib
import itertools
import json
import tomllib
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

from .spec import SUMMARY_OUTPUTS, Sweep, toml_literal

_CODE_PACKAGES = ("fmus", "cosim", "network", "theory")
_CODE_SUFFIXES = (".py", ".c", ".h")


@lru_cache(maxsize=1)
def code_version() -> str:
    """`cpf-cosim <version>+<hash of every source file>`: what a result was computed with."""
    from importlib.metadata import PackageNotFoundError, version
    try:
        release = version("cpf-cosim")
    except PackageNotFoundError:
        release = "unknown"
    root = Path(__file__).resolve().parents[2]
    digest = hashlib.sha256()
    for package in _CODE_PACKAGES:
        for path in sorted((root / package).rglob("*")):
            if path.suffix in _CODE_SUFFIXES and "__pycache__" not in path.parts:
                digest.update(str(path.relative_to(root)).encode())
                digest.update(path.read_bytes())
    return f"{release}+{digest.hexdigest()[:12]}"


@dataclass(frozen=True)
class Case:
    case_id: str
    point: tuple[tuple[str, object], ...]   # (axis key, value) in axis order
    seed: int | None
    overrides: tuple[str, ...]              # --set strings, in order: fixed, record, axes, seed
    external_fmus: tuple[tuple[str, str], ...]   # (vehicle, FMU path) of third-party vehicles


def _record_override(sweep: Sweep, base: dict) -> tuple[str, ...]:
    if sweep.record.outputs is None:
        return ()
    wanted = list(dict.fromkeys([*SUMMARY_OUTPUTS, *sweep.record.outputs]))
    return (f"run.record={toml_literal(wanted)}",)


def resolve(base_text: str, overrides: tuple[str, ...], source: Path) -> dict:
    from ..scenario import apply_overrides
    return apply_overrides(tomllib.loads(base_text), overrides, source)


def _external_fmus(resolved: dict, scenario: Path) -> tuple[tuple[str, str], ...]:
    found = []
    for vehicle, table in sorted(resolved.get("vehicles", {}).items()):
        fmu = table.get("vehicle") if isinstance(table, dict) else None
        if isinstance(fmu, str) and fmu != "CpfVehicle" and not fmu.startswith("example:"):
            path = Path(fmu) if Path(fmu).is_absolute() else scenario.parent / fmu
            found.append((vehicle, str(path.resolve())))
    return tuple(found)


def _file_digest(path: str) -> str:
    try:
        return hashlib.sha256(Path(path).read_bytes()).hexdigest()
    except OSError:
        return f"missing:{path}"   # the case will fail with the scenario's own message


def case_id(resolved: dict, external: tuple[tuple[str, str], ...], seed: int | None) -> str:
    content = json.loads(json.dumps(resolved, sort_keys=True))
    for vehicle, path in external:   # the FMU by content, not by where it lies
        content["vehicles"][vehicle]["vehicle"] = "sha256:" + _file_digest(path)
    text = json.dumps({"scenario": content, "seed": seed, "code": code_version()}, sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def expand(sweep: Sweep) -> list[Case]:
    """Every case, in grid order (the first axis slowest), seeds innermost."""
    base_text = sweep.scenario.read_text(encoding="utf-8")
    base = tomllib.loads(base_text)
    record = _record_override(sweep, base)
    keys = [k for k, _ in sweep.axes]
    cases = []
    for values in itertools.product(*(v for _, v in sweep.axes)):
        point = tuple(zip(keys, values))
        for seed in sweep.seeds:
            overrides = (*sweep.fixed, *record, *(f"{k}={toml_literal(v)}" for k, v in point),
                         *(() if seed is None else (f"{sweep.seed_key}={seed}",)))
            resolved = resolve(base_text, overrides, sweep.scenario)
            external = _external_fmus(resolved, sweep.scenario)
            cases.append(Case(case_id(resolved, external, seed), point, seed, overrides, external))
    ids = [c.case_id for c in cases]
    if len(set(ids)) != len(ids):
        dup = next(i for i in ids if ids.count(i) > 1)
        raise ValueError(f"{sweep.source}: two cases compute the same scenario (case {dup}): "
                         "an axis repeats a value, or sets what another axis sets")
    return cases
