"""The sweep file: a base scenario, a grid of overrides by dotted key, seeds, recording, figures.

```toml
[sweep]
scenario = "../paper-fig5.toml"          # relative to this file
set = { "run.stop_time" = 600.0 }        # overrides every case shares (optional)
replicates = 10                          # seeds 0..9 of `seed_key`, or: seeds = [3, 7, 11]
[grid]                                   # one axis a key: the keys `cpf run --set` takes
"network.outage.fraction_down" = [0.0, 0.25, 0.5]
"network.delay" = [0.0, 2.5, 5.0]
[record]
outputs = ["gamma", "gamma_dot", "e_norm"]   # per vehicle; default: the scenario's [run] record
every = 10                                   # every 10th step (and the last) into results
format = "csv"                               # or "parquet"
[plots]
x = "network.delay"                      # default: the first two axes
y = "network.outage.fraction_down"
```
"""
from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Literal, Union

from pydantic import BaseModel, ConfigDict, Field, StrictBool, StrictFloat, StrictInt, StrictStr, ValidationError

Scalar = Union[StrictBool, StrictInt, StrictFloat, StrictStr]
METRICS = ("measured_rate", "rate_ratio", "final_coordination_error", "max_pf_error", "group_speed_error",
           "delivered_fraction")
SUMMARY_OUTPUTS = ("gamma", "gamma_dot", "e_norm")  # what summary.json needs from every vehicle


class SweepError(ValueError):
    """Bad sweep input; the message names the file and the key."""


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class SweepTable(_Strict):
    scenario: StrictStr
    name: StrictStr | None = None
    set: dict[str, Scalar | list[Scalar]] = Field(default_factory=dict)
    seeds: list[StrictInt] | None = None
    replicates: StrictInt | None = Field(default=None, ge=1)
    seed_key: StrictStr = "network.seed"


class RecordTable(_Strict):
    outputs: list[StrictStr] | None = None
    every: StrictInt = Field(default=1, ge=1)
    format: Literal["csv", "parquet"] = "csv"


class PlotsTable(_Strict):
    x: StrictStr | None = None
    y: StrictStr | None = None
    metrics: list[Literal[METRICS]] = Field(default_factory=lambda: ["measured_rate", "rate_ratio",
                                                                     "final_coordination_error"])


class SweepFile(_Strict):
    sweep: SweepTable
    grid: dict[str, list[Scalar]] = Field(default_factory=dict)
    record: RecordTable = RecordTable()
    plots: PlotsTable = PlotsTable()


@dataclass(frozen=True)
class Sweep:
    source: Path
    name: str
    scenario: Path
    fixed: tuple[str, ...]                      # --set strings every case shares
    axes: tuple[tuple[str, tuple], ...]         # (dotted key, values) in file order
    seeds: tuple[int | None, ...]               # (None,) when the sweep is not seeded
    seed_key: str
    record: RecordTable
    plots: PlotsTable


def toml_literal(value) -> str:
    """A value as `--set` reads it back (TOML)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        if not math.isfinite(value):
            raise ValueError(f"not a finite number: {value}")
        return repr(value)
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(value, list):
        return "[" + ", ".join(toml_literal(v) for v in value) + "]"
    return str(value)


def _format_validation(source: Path, exc: ValidationError) -> str:
    lines = []
    for err in exc.errors():
        where = ".".join(str(p) for p in err["loc"]) or "(top)"
        what = "unknown key" if err["type"] == "extra_forbidden" else err["msg"]
        lines.append(f"{source}: {where}: {what}")
    return "\n".join(lines)


def _check_domain(source: Path, spec: SweepFile) -> None:
    def bad(key: str, what: str) -> SweepError:
        return SweepError(f"{source}: {key}: {what}")
    if spec.sweep.seeds is not None and spec.sweep.replicates is not None:
        raise bad("sweep.seeds", "give seeds or replicates, not both")
    if spec.sweep.seeds is not None and (not spec.sweep.seeds or len(set(spec.sweep.seeds)) != len(spec.sweep.seeds)):
        raise bad("sweep.seeds", "expected a non-empty list of distinct integers")
    for key, values in spec.grid.items():
        if not values:
            raise bad(f"grid.{key}", "expected a non-empty list of values")
        if any(isinstance(v, float) and not math.isfinite(v) for v in values):
            raise bad(f"grid.{key}", "expected finite numbers")
        if key == spec.sweep.seed_key:
            raise bad(f"grid.{key}", "the seed is set by sweep.seeds / sweep.replicates, not by an axis")
    for axis in ("x", "y"):
        chosen = getattr(spec.plots, axis)
        if chosen is not None and chosen not in spec.grid:
            raise bad(f"plots.{axis}", f"{chosen!r} is not an axis of [grid] (axes: {', '.join(spec.grid) or 'none'})")


def load_sweep(path: Path) -> Sweep:
    source = Path(path)
    try:
        raw = tomllib.loads(source.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise SweepError(f"{source}: no such sweep file") from None
    except UnicodeDecodeError:
        raise SweepError(f"{source}: not a UTF-8 text file") from None
    except tomllib.TOMLDecodeError as exc:
        raise SweepError(f"{source}: not valid TOML: {exc}") from None
    try:
        spec = SweepFile.model_validate(raw)
    except ValidationError as exc:
        raise SweepError(_format_validation(source, exc)) from None
    _check_domain(source, spec)
    scenario = (source.parent / spec.sweep.scenario).resolve()
    if not scenario.is_file():
        raise SweepError(f"{source}: sweep.scenario: no such scenario file {scenario}")
    if spec.sweep.seeds is not None:
        seeds: tuple[int | None, ...] = tuple(spec.sweep.seeds)
    elif spec.sweep.replicates is not None:
        seeds = tuple(range(spec.sweep.replicates))
    else:
        seeds = (None,)
    fixed = tuple(f"{k}={toml_literal(v)}" for k, v in spec.sweep.set.items())
    axes = tuple((k, tuple(v)) for k, v in spec.grid.items())
    return Sweep(source, spec.sweep.name or source.stem, scenario, fixed, axes, seeds, spec.sweep.seed_key,
                 spec.record, spec.plots)
