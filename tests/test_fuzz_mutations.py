"""The mutation library of the fuzz tests (tests/test_fuzz_*.py), and tests of it.

A valid TOML file is read into a dict; a `Mutation` changes one key (a wrong type, a missing or
unknown key, a negative, zero, huge or non-finite number, an unknown vehicle, a step that does
not divide) or the bytes (empty, non-UTF-8, truncated); `dumps` writes the dict back as TOML.
Each mutation says whether a loader must reject it (`must_reject`) and which key path the
message must then name (`key`); the rest may be valid and must then load, or be rejected with
one message: never an exception of another kind.

Determinism: the examples are derandomized (the same cases on every run, CI is stable);
CPF_FUZZ_RANDOM=1 draws new ones, CPF_FUZZ_EXAMPLES=N scales every count (default 1).
"""
from __future__ import annotations

import copy
import json
import math
import os
import tomllib
from dataclasses import dataclass
from collections.abc import Callable
from typing import Any

from hypothesis import HealthCheck, settings
from hypothesis import strategies as st

Path_ = tuple[Any, ...]   # a key path: str keys and int list indices

SCALE = float(os.environ.get("CPF_FUZZ_EXAMPLES", "1"))


def fuzz_settings(examples: int) -> settings:
    """Hypothesis settings of a fuzz test: ``examples`` cases (times CPF_FUZZ_EXAMPLES)."""
    return settings(max_examples=max(1, int(examples * SCALE)), deadline=None,
                    derandomize=os.environ.get("CPF_FUZZ_RANDOM") != "1", database=None,
                    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture,
                                           HealthCheck.filter_too_much])


# ---------------------------------------------------------------- TOML out
def _key(k: str) -> str:
    return json.dumps(k)


def _value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        return ("inf" if v > 0 else "-inf") if math.isinf(v) else repr(v)
    if isinstance(v, int):
        return str(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, list):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{_key(k)} = {_value(x)}" for k, x in v.items()) + "}"
    raise TypeError(f"no TOML for {v!r}")


def dumps(doc: dict) -> str:
    """``doc`` as TOML: top-level scalars first, then one [table] per top-level table."""
    lines = [f"{_key(k)} = {_value(v)}" for k, v in doc.items() if not isinstance(v, dict)]
    for k, v in doc.items():
        if isinstance(v, dict):
            lines.append(f"[{_key(k)}]")
            lines += [f"{_key(kk)} = {_value(vv)}" for kk, vv in v.items()]
    return "\n".join(lines) + "\n"


# ---------------------------------------------------------------- key paths
def key_paths(doc: Any, prefix: Path_ = ()) -> list[Path_]:
    """Every path to a value (tables, lists and their items, scalars), depth first."""
    out: list[Path_] = []
    items = doc.items() if isinstance(doc, dict) else enumerate(doc) if isinstance(doc, list) else ()
    for k, v in items:
        out.append((*prefix, k))
        out += key_paths(v, (*prefix, k))
    return out


def show(path: Path_) -> str:
    """A key path as the loaders write it: network.links[0].delay."""
    out = ""
    for p in path:
        out += f"[{p}]" if isinstance(p, int) else (f".{p}" if out else str(p))
    return out


def get(doc: Any, path: Path_) -> Any:
    for p in path:
        doc = doc[p]
    return doc


def _parent(doc: Any, path: Path_) -> Any:
    return get(doc, path[:-1])


def kind_of(v: Any) -> str:
    if isinstance(v, bool):
        return "bool"
    if isinstance(v, (int, float)):
        return "number"
    if isinstance(v, str):
        return "string"
    return "list" if isinstance(v, list) else "table"


# A value of each kind that no field of another kind accepts ("none" and a delay's list are
# avoided: a string where a table was is "zz", a list where a number was is [[1]]).
WRONG = {"bool": True, "number": 1.5, "string": "zz", "list": [[1]], "table": {"zz": 1}}

# Keys that are required where they are (deleting them must be rejected).
REQUIRED = {("run",), ("run", "stop_time"), ("run", "step"), ("coordination",), ("coordination", "k"),
            ("coordination", "v_L"), ("network", "topology"), ("network", "outage", "period"),
            ("network", "outage", "fraction_down"), ("sweep",), ("sweep", "scenario"), ("nodes",), ("fleet", "n")}
# Keys whose value must be > 0 (a zero or a negative must be rejected) or >= 0 (a negative).
POSITIVE = {"stop_time", "step", "k", "period", "internal_step", "replicates", "every", "n"}
NON_NEGATIVE = POSITIVE | {"delay", "transient", "fraction_down", "max", "p", "freshness", "tau"}
# Durations that must be whole steps (fraction_down: of its period); + 0.013 s is none (h = 0.1, 0.02).
WHOLE_STEPS = {"stop_time", "step", "delay", "period", "phase", "max", "freshness", "offset", "fraction_down"}  # phase: a shift


@dataclass(frozen=True)
class Mutation:
    """One change to a valid file; ``apply`` gives the new bytes."""
    kind: str
    path: Path_ = ()
    value: Any = None
    must_reject: bool = True
    key: str | None = None      # the key path the message must name

    def apply(self, doc: dict, text: bytes) -> bytes:
        if self.kind == "bytes":
            return self.value(text)
        doc = copy.deepcopy(doc)
        if self.kind == "delete":
            del _parent(doc, self.path)[self.path[-1]]
        elif self.kind == "add":
            get(doc, self.path[:-1])[self.path[-1]] = self.value
        else:
            _parent(doc, self.path)[self.path[-1]] = self.value
        return dumps(doc).encode()

    def __str__(self) -> str:
        return f"{self.kind} {show(self.path)} = {self.value!r}" if self.kind != "bytes" else f"bytes {self.key}"


@st.composite
def mutations(draw, doc: dict, *, free: Callable[[Path_], bool] = lambda path: False,
              vehicles: tuple[str, ...] = (), skip: tuple[Path_, ...] = ()) -> Mutation:
    """One mutation of ``doc``.  ``free(path)``: is the key at ``path`` one the loader under test
    does not know (FMU parameters before the FMU is read)? A change there need not be rejected.
    ``vehicles``: names whose use may be replaced by an unknown one; ``skip``: subtrees not to touch."""
    paths = [p for p in key_paths(doc) if not any(p[:len(s)] == s for s in skip)]
    path = draw(st.sampled_from(paths))
    value = get(doc, path)
    kind = kind_of(value)
    free_here = free(path)
    name, where = path[-1], show(path)
    choices = ["wrong_type", "delete", "unknown_key"]
    if kind == "number":
        choices += ["non_finite", "negative", "zero", "huge", "not_whole_steps"]
    if kind == "string" and value in vehicles:
        choices += ["unknown_vehicle"]
    how = draw(st.sampled_from(choices))
    if how == "wrong_type":
        other = draw(st.sampled_from([k for k in WRONG if k != kind]))
        return Mutation("set", path, WRONG[other], not free_here, where)
    if how == "delete":
        required = isinstance(name, str) and tuple(p for p in path if not isinstance(p, int)) in REQUIRED \
            and not free_here
        return Mutation("delete", path, None, required, where if required else None)
    if how == "unknown_key":   # into the table at the path, or the nearest one above it
        table = path if kind == "table" else path[:-1]
        while not isinstance(get(doc, table), dict):
            table = table[:-1]
        target = (*table, "zz_unknown")
        return Mutation("add", target, 1, not free(target), show(target))
    if how == "non_finite":
        v = draw(st.sampled_from([math.nan, math.inf, -math.inf]))
        return Mutation("set", path, v, not free_here, where)
    if how == "negative":
        v = -abs(value) - 1.0 if isinstance(value, float) else -abs(value) - 1
        must = isinstance(name, str) and name in NON_NEGATIVE and not free_here
        return Mutation("set", path, v, must, where if must else None)
    if how == "zero":
        v = 0.0 if isinstance(value, float) else 0
        must = isinstance(name, str) and name in POSITIVE and not free_here
        return Mutation("set", path, v, must, where if must else None)
    if how == "not_whole_steps":
        must = isinstance(name, str) and name in WHOLE_STEPS and not free_here
        return Mutation("set", path, value + 0.013, must, where if must and name != "step" else None)
    if how == "huge":
        v = draw(st.sampled_from([1e300, 1e20, 2 ** 62])) * (1 if value >= 0 else -1)
        return Mutation("set", path, v, False, None)
    return Mutation("set", path, "auv99", True, None)   # unknown_vehicle: any key may say so


BAD_UTF8 = b"\xff\xfe\xe9"


@st.composite
def byte_mutations(draw, text: bytes) -> Mutation:
    """The file's bytes: empty, a non-UTF-8 byte at some place, or cut short."""
    how = draw(st.sampled_from(["empty", "not_utf8", "truncate"]))
    if how == "empty":
        return Mutation("bytes", (), lambda t: b"", True, "empty")
    at = draw(st.integers(0, len(text)))
    if how == "not_utf8":
        return Mutation("bytes", (), lambda t: t[:at] + BAD_UTF8[at % 3:at % 3 + 1] + t[at:], True, "not_utf8")
    return Mutation("bytes", (), lambda t: t[:at], at == 0, f"truncate at {at}")


# ---------------------------------------------------------------- checks
def assert_one_message(exc: BaseException, source: Any, mutation: Mutation | None = None) -> str:
    """A rejection: one line, naming the file first and, if the mutation says, the key."""
    msg = str(exc)
    assert msg.startswith(f"{source}: "), f"{mutation}: message does not start with the file: {msg!r}"
    assert "\n" not in msg.strip(), f"{mutation}: more than one line: {msg!r}"
    assert "Traceback" not in msg
    if mutation is not None and mutation.key and mutation.kind != "bytes":
        assert mutation.key in msg or _prefix_named(mutation.key, msg), f"{mutation}: key not named: {msg!r}"
    return msg


def _prefix_named(key: str, msg: str) -> bool:
    """A wrong list item may be reported at its list (network.topology for topology[0][1])."""
    base = key.split("[", 1)[0]
    return "[" in key and base in msg


# ---------------------------------------------------------------- tests of the library
def test_dumps_round_trips_every_shipped_file():
    from tests.conftest import ROOT
    files = [*sorted((ROOT / "scenarios").glob("*.toml")), *sorted((ROOT / "scenarios" / "sweeps").glob("*.toml"))]
    for path in files:
        doc = tomllib.loads(path.read_text())
        assert tomllib.loads(dumps(doc)) == doc, path


def test_dumps_writes_non_finite_numbers_and_quoted_keys():
    doc = {"a": {"x.y": [math.inf, -math.inf, 1e300], "b": {"c": "zz"}}}
    back = tomllib.loads(dumps(doc))
    assert back["a"]["x.y"] == [math.inf, -math.inf, 1e300] and back["a"]["b"] == {"c": "zz"}
    assert math.isnan(tomllib.loads(dumps({"t": {"v": math.nan}}))["t"]["v"])


def test_a_mutation_changes_the_one_key():
    doc = {"run": {"step": 0.1, "stop_time": 10.0}}
    m = Mutation("set", ("run", "step"), "zz")
    assert tomllib.loads(m.apply(doc, b"").decode()) == {"run": {"step": "zz", "stop_time": 10.0}}
    assert doc["run"]["step"] == 0.1
    assert tomllib.loads(Mutation("delete", ("run", "step")).apply(doc, b"").decode()) == {"run": {"stop_time": 10.0}}
    assert show(("network", "links", 0, "delay")) == "network.links[0].delay"
