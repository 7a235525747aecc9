"""The project's one "did you mean" rule, for every layer's messages (config, FMI, check).

No project imports: the config layer and the FMI layer both use it without importing each other.
"""
from __future__ import annotations

import difflib
from collections.abc import Iterable


def nearest(word: str, choices: Iterable[str], n: int = 3, cutoff: float = 0.6) -> list[str]:
    """The names in ``choices`` closest to ``word``, closest first (difflib's ratio >= ``cutoff``)."""
    return difflib.get_close_matches(word, list(choices), n=n, cutoff=cutoff)


def did_you_mean(word: str, choices: Iterable[str], n: int = 3, cutoff: float = 0.6) -> str:
    """``"; did you mean a, b?"`` with the nearest names, or ``""`` when none is near."""
    near = nearest(word, choices, n, cutoff)
    return f"; did you mean {', '.join(near)}?" if near else ""


def nearest_note(near: Iterable[str]) -> str:
    """``"; nearest: a, b"`` for names already found, or ``""`` when there are none."""
    near = list(near)
    return f"; nearest: {', '.join(near)}" if near else ""
