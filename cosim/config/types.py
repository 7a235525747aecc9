"""Building blocks of the config models: strict scalars, shaped lists, "a table or none".

TOML gives dicts, lists and scalars. Scalars are strict (an int is fine where a float is
expected; a bool is never a number, a string never a number); lists and tables keep their shape
errors in words of the file format ("expected a pair [time, delay] in s").
"""
from __future__ import annotations

from collections.abc import Callable
from typing import Annotated, Any, ClassVar, Literal, Union

from pydantic import (BaseModel, BeforeValidator, ConfigDict, Discriminator, Field, Tag,
                      model_validator)

from .errors import TAG, fail, unknown_keys_error

# A finite number (s, 1/s, ...): nan and inf are rejected, a TOML int is accepted.
Finite = Annotated[float, Field(strict=True, allow_inf_nan=False)]
Integer = Annotated[int, Field(strict=True)]
Bool = Annotated[bool, Field(strict=True)]
Text = Annotated[str, Field(strict=True)]


class Table(BaseModel):
    """A TOML table: frozen, unknown keys rejected with the nearest known ones suggested."""

    model_config = ConfigDict(extra="forbid", frozen=True, populate_by_name=True)
    open_keys: ClassVar[bool] = False  # True: keys beyond the fields are checked elsewhere

    @model_validator(mode="before")
    @classmethod
    def _known_keys(cls, data: Any) -> Any:
        if isinstance(data, dict) and not cls.open_keys:
            allowed = [f.alias or name for name, f in cls.model_fields.items()]
            unknown = [str(k) for k in data if k not in allowed]
            if unknown:
                raise unknown_keys_error(unknown, allowed)
        return data


def _is_list(value: Any) -> bool:
    return isinstance(value, (list, tuple))


def shaped_list(item: Any, what: str, length: int | None = None, non_empty: bool = False) -> Any:
    """A list (of ``length`` items if given) whose shape errors say ``expected {what}``."""

    def check(value: Any) -> Any:
        if not _is_list(value) or (length is not None and len(value) != length) or (non_empty and not value):
            raise fail(f"expected {what}, got {_show(value)}")
        return value

    inner = tuple[(item,) * length] if length is not None else tuple[item, ...]
    return Annotated[inner, BeforeValidator(check)]


def shaped_table(value_type: Any, what: str) -> Any:
    """A table of arbitrary keys (node names, parameter names) whose values are ``value_type``."""

    def check(value: Any) -> Any:
        if not isinstance(value, dict):
            raise fail(f"expected {what}, got {_show(value)}")
        return value

    return Annotated[dict[str, value_type], BeforeValidator(check)]


def _show(value: Any) -> str:
    return repr(list(value)) if isinstance(value, tuple) else repr(value)


def _tagged(choose: Callable[[Any], str | None], branches: dict[str, Any], **discriminator: Any) -> Any:
    members = tuple(Annotated[t, Tag(TAG + name)] for name, t in branches.items())
    return Annotated[Union[members], Discriminator(choose, **discriminator)]  # noqa: UP007


def or_none(table: Any) -> Any:
    """A table, or the word "none" (this part switched off, also over a default)."""
    return _tagged(lambda v: TAG + ("table" if isinstance(v, (dict, BaseModel)) else "none"),
                   {"table": table, "none": Literal["none"]})


def either(number: Any, pieces: Any) -> Any:
    """A number, or a list (e.g. a delay, or a piecewise delay by send time)."""
    return _tagged(lambda v: TAG + ("list" if _is_list(v) else "number"), {"number": number, "list": pieces})


def by_key(key: str, kinds: dict[str, Any]) -> Any:
    """A table whose ``key`` names its kind, or the word "none" (e.g. the loss model)."""
    choices = ", ".join(kinds)

    def choose(v: Any) -> str | None:
        if isinstance(v, BaseModel):
            return TAG + getattr(v, key)
        if not isinstance(v, dict):
            return TAG + "none"
        kind = v.get(key)
        return TAG + kind if isinstance(kind, str) and kind in kinds else None

    return _tagged(choose, {**kinds, "none": Literal["none"]}, custom_error_type="cpf_choice",
                   custom_error_message=f"{key}: expected one of {choices}",
                   custom_error_context={"key": key, "choices": choices})
