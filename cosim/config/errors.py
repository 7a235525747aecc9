"""One error type and one formatter for every configuration file (scenario, mapping, deployment).

A message names the file, the key path (``network.outage.period``), what was expected and what
was given, and for an unknown name the nearest known ones ("did you mean ...?").
"""
from __future__ import annotations

import re
import tomllib
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from pydantic import ValidationError
from pydantic_core import PydanticCustomError

from ..suggest import did_you_mean, nearest

__all__ = ["ConfigError", "DeploymentError", "MappingError", "NetworkConfigError", "ScenarioError",
           "describe", "did_you_mean", "fail", "from_validation", "join_path", "nearest", "read_toml",
           "unknown_keys", "unknown_keys_error", "validated"]

TAG = "~"  # loc elements of our tagged unions start with this; they are not keys of the file


class ConfigError(ValueError):
    """A configuration value is invalid: ``[source: ]path: what``."""

    def __init__(self, path: str, what: str, source: Path | str | None = None) -> None:
        self.path, self.what, self.source = path, what, source
        text = f"{path}: {what}" if path else what
        super().__init__(f"{source}: {text}" if source is not None else text)

    def located(self, source: Path | str, cls: type[ConfigError] | None = None) -> ConfigError:
        """The same error, naming the file (as ``cls``, default this error's class)."""
        return (cls or type(self))(self.path, self.what, source)


class NetworkConfigError(ConfigError):
    """The [network] table is invalid."""


class ScenarioError(ConfigError):
    """A scenario file is invalid."""


class MappingError(ConfigError):
    """A mapping onto the vehicle contract is invalid."""


class DeploymentError(ConfigError):
    """A deployment file is invalid."""


def unknown_keys(keys: Sequence[str], allowed: Sequence[str], table: str = "") -> str:
    """What to say about the unknown ``keys`` of the table at path ``table``."""
    full = ", ".join(join_path(table, k) for k in keys)
    return f"unknown key(s) {full}{did_you_mean(keys[0], allowed)} (allowed: {', '.join(allowed)})"


def unknown_keys_error(keys: Sequence[str], allowed: Sequence[str]) -> PydanticCustomError:
    """Raised by a table's validator; the formatter adds the table's key path."""
    return PydanticCustomError("cpf_unknown", "unknown key(s)", {"keys": list(keys), "allowed": list(allowed)})


def fail(what: str, key: str | int | None = None) -> PydanticCustomError:
    """An error to raise inside a validator; ``key`` extends the key path of the value."""
    return PydanticCustomError("cpf", "{what}", {"what": what, "key": key})


def join_path(*parts: Any) -> str:
    out = ""
    for p in parts:
        if p is None or p == "" or (isinstance(p, str) and (p.startswith(TAG) or p == "[key]")):
            continue
        out += f"[{p}]" if isinstance(p, int) else (f".{p}" if out else str(p))
    return out


def _choices(expected: str) -> str:
    return ", ".join(re.findall(r"'([^']*)'", expected)) or expected


_TYPE_WORDS = {
    "float_type": "a finite number", "finite_number": "a finite number", "float_parsing": "a finite number",
    "int_type": "an integer", "int_from_float": "an integer", "int_parsing": "an integer",
    "bool_type": "true or false", "bool_parsing": "true or false",
    "string_type": "a string", "model_type": "a table", "model_attributes_type": "a table",
    "dict_type": "a table", "list_type": "a list", "tuple_type": "a list",
}


def describe(err: Any, prefix: str = "") -> tuple[str, str]:
    """(key path, what was wrong) of one pydantic error; ``prefix``: the path of the validated table."""
    loc, kind, ctx, got = (prefix, *err["loc"]), err["type"], err.get("ctx") or {}, err.get("input")
    if kind == "cpf":
        return join_path(*loc, ctx.get("key")), ctx["what"]
    if kind == "cpf_unknown":
        return join_path(*loc), unknown_keys(ctx["keys"], ctx["allowed"], join_path(*loc))
    if kind == "cpf_choice":  # a table whose `key` picks its kind (loss.model)
        key = ctx["key"]
        if not isinstance(got, dict) or key not in got:
            return join_path(*loc, key), f"required key is missing (one of {ctx['choices']})"
        return join_path(*loc, key), f"expected one of {ctx['choices']}, got {got[key]!r}"
    if kind == "missing":
        return join_path(*loc), "required key is missing"
    if kind == "extra_forbidden":
        return join_path(*loc), "unknown key"
    if kind == "literal_error":
        if loc and loc[-1] == f"{TAG}none":
            return join_path(*loc), f'expected a table or "none", got {got!r}'
        return join_path(*loc), f"expected one of {_choices(ctx.get('expected', ''))}, got {got!r}"
    if kind in _TYPE_WORDS:
        return join_path(*loc), f"expected {_TYPE_WORDS[kind]}, got {got!r}"
    return join_path(*loc), f"{err['msg']}, got {got!r}"


def from_validation(exc: ValidationError, prefix: str = "", cls: type[ConfigError] = ConfigError,
                    source: Path | str | None = None) -> ConfigError:
    """The first error of a pydantic validation, as one of ours (the file stops at one error)."""
    path, what = describe(exc.errors(include_url=False)[0], prefix)
    return cls(path, what, source)


def validated(model: Any, table: Any, where: str, cls: type[ConfigError] = ConfigError) -> Any:
    """``model`` (a pydantic model class) validated from ``table``; an unknown key names itself
    (``where.key: unknown key, did you mean ...``), any other error as from_validation says it."""
    try:
        return model.model_validate(table)
    except ValidationError as exc:
        err = exc.errors()[0]
        if err["type"] == "cpf_unknown":
            key = err["ctx"]["keys"][0]
            raise cls(f"{where}.{key}", f"unknown key{did_you_mean(key, err['ctx']['allowed'])}") from None
        raise from_validation(exc, where, cls) from None


def read_toml(path: Path | str, what: str, cls: type[ConfigError] = ConfigError) -> dict[str, Any]:
    """A TOML file as a dict; a missing, non-UTF-8 or malformed file is an error naming it."""
    path = Path(path)
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        raise cls("", f"no such {what} file", path) from None
    except IsADirectoryError:
        raise cls("", f"no such {what} file (a directory)", path) from None
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise cls("", f"not UTF-8 text (byte {exc.start}): a TOML file must be UTF-8", path) from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise cls("", f"not valid TOML: {exc}", path) from None
