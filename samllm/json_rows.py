"""Vectorised JSON text for Arrow columns: one JSON object per row, built in Arrow's C++ kernels.

json.dumps over hundreds of thousands of row dicts dominates MCAP writing; Arrow's float-to-string cast gives
the shortest round-trip representation, so the text is exact and decodes to the same float64 values.
"""

from __future__ import annotations

import json

import pyarrow as pa
import pyarrow.compute as pc


def json_values(col: pa.ChunkedArray | pa.Array, decimals: int | None = None) -> pa.Array:
    """JSON text of each value of a numeric, boolean or string column; null becomes `null`.

    Args:
        col: the column (floats must be finite: NaN/inf have no JSON form).
        decimals: round floats to this many decimals first (for display channels), None keeps them exact.
    """
    if isinstance(col, pa.ChunkedArray):
        col = col.combine_chunks()
    t = col.type
    if pa.types.is_floating(t):
        if decimals is not None:
            col = pc.round(col, decimals)
        text = col.cast(pa.string())
    elif pa.types.is_integer(t):
        text = col.cast(pa.string())
    elif pa.types.is_boolean(t):
        text = pc.if_else(col, "true", "false")
    elif pa.types.is_string(t) or pa.types.is_large_string(t):
        # Only strings need escaping; they are few and short (ids, classes), so encode the distinct values.
        uniq = pc.unique(col)
        enc = pa.array([None if v is None else json.dumps(v) for v in uniq.to_pylist()], pa.string())
        text = pc.take(enc, pc.index_in(col, uniq))
    else:
        raise TypeError(f"no JSON text for Arrow type {t}")
    return pc.fill_null(text, "null")


def json_objects(columns: dict[str, pa.Array]) -> pa.Array:
    """One JSON object text per row from already JSON-encoded value columns (see `json_values`)."""
    parts: list[object] = []
    for i, (name, text) in enumerate(columns.items()):
        parts.append(pa.scalar(("{" if i == 0 else ",") + json.dumps(name) + ":"))
        parts.append(text)
    parts.append(pa.scalar("}"))
    return pc.binary_join_element_wise(*parts, "")


def template(text: str, **columns: pa.Array) -> pa.Array:
    """Fill `{name}` placeholders of `text` with the JSON value columns given, row by row."""
    parts: list[object] = []
    rest = text
    while rest:
        start = rest.find("{{")
        if start < 0:
            parts.append(pa.scalar(rest))
            break
        end = rest.index("}}", start)
        if start:
            parts.append(pa.scalar(rest[:start]))
        parts.append(columns[rest[start + 2 : end]])
        rest = rest[end + 2 :]
    return pc.binary_join_element_wise(*parts, "")
