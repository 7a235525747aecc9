"""A block of float rows as CSV text, exactly as `",".join(map(repr, row))` writes each row.

repr per float costs about 0.5 us; Arrow's cast of doubles to strings gives the same shortest
round-trip digits at a quarter of the cost but lays some of them out differently (no ".0" on
integral values, positional notation down to 1e-6, scientific notation from 1e10 on, one-digit
exponents).  So Arrow formats the values where its text is repr's text (1e-4 <= |x| < 1e9, with
".0" added to the integral ones) and repr the rest (tests/test_recorder.py checks the two agree
on random bit patterns, magnitudes, integers and the special values).
"""
from __future__ import annotations

import numpy as np

try:
    import pyarrow as pa
    import pyarrow.compute as pc
except ImportError:    # pyarrow is a dependency; without it, repr per float
    pa = pc = None

_SEPARATORS: dict[int, object] = {}   # width -> ["," ... "\n"] per value of many rows (sliced)


def format_rows_repr(rows: np.ndarray) -> str:
    """The definition: repr of every value, comma-separated, a line per row."""
    return "".join(",".join(map(repr, row)) + "\n" for row in rows.tolist())


def format_rows(rows: np.ndarray) -> str:
    rows = np.ascontiguousarray(rows, dtype=float)
    if rows.ndim != 2 or not rows.size:
        return "" if rows.ndim == 2 else format_rows_repr(np.atleast_2d(rows))
    if pa is None or rows.size < 64:    # a few values: repr is as quick
        return format_rows_repr(rows)
    lines = pc.binary_join_element_wise(repr_texts(rows.ravel()), _separators(*rows.shape), "")
    return joined(lines)


def repr_texts(flat: np.ndarray):
    """repr of each value of a 1-D float array, as an Arrow string array (needs pyarrow)."""
    magnitude = np.abs(flat)
    with np.errstate(invalid="ignore"):
        integral = (flat == np.floor(flat)) & (magnitude < 1e9)
        arrow_ok = ((magnitude >= 1e-4) & (magnitude < 1e9)) | integral
    text = pc.cast(pa.array(flat), pa.string())
    if integral.any():
        text = pc.if_else(pa.array(integral), pc.binary_join_element_wise(text, ".0", ""), text)
    if not arrow_ok.all():
        others = flat[~arrow_ok].tolist()
        text = pc.replace_with_mask(text, pa.array(~arrow_ok), pa.array([repr(x) for x in others], pa.string()))
    return text


def joined(texts) -> str:
    """The concatenation of an Arrow string array's values (one copy of its data buffer)."""
    if not len(texts) or texts.buffers()[2] is None:    # nothing, or only empty strings
        return ""
    offsets = np.frombuffer(texts.buffers()[1], dtype=np.int32)
    start, end = offsets[texts.offset], offsets[texts.offset + len(texts)]
    return texts.buffers()[2].to_pybytes()[start:end].decode("utf-8")


def _separators(n: int, width: int):
    have = _SEPARATORS.get(width)
    if have is None or len(have) < n * width:
        _SEPARATORS[width] = have = pa.array(([","] * (width - 1) + ["\n"]) * max(n, 256), pa.string())
    return have.slice(0, n * width)
