"""MCAP metadata values in one encoding: every value of every samllm record is JSON text.

An MCAP metadata record maps strings to strings. samllm writes each value as JSON (`"cv"`, `98`, `null`,
`{"horizon_s": 4.0}`), so a reader applies `json.loads` to every value of a record, never guessing which
are JSON and which plain text. Files written before this rule mixed plain strings into some records
(`predictor: cv`, `version: 1`); `decode_value` reads those too.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from typing import Any


def _finite(value: Any) -> Any:
    """`value` with NaN/inf floats (not JSON) replaced by None, inside lists and dicts too."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, Mapping):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_finite(v) for v in value]
    return value


def encode(record: Mapping[str, Any]) -> dict[str, str]:
    """A metadata record with every value as JSON text (non-JSON objects, such as paths, as their str;
    NaN and infinities, which JSON cannot hold, as null)."""
    return {str(k): json.dumps(_finite(v), default=str, allow_nan=False) for k, v in record.items()}


def decode_value(text: str) -> Any:
    """The value of one metadata field: its JSON, or (a file written before every value was JSON) the text."""
    try:
        return json.loads(text)
    except (json.JSONDecodeError, TypeError):
        return text


def decode(record: Mapping[str, str]) -> dict[str, Any]:
    """Every value of a metadata record decoded with `decode_value`."""
    return {k: decode_value(v) for k, v in record.items()}


def decode_text(text: str) -> str:
    """A field whose value is a string: JSON-quoted now, plain in older files (where `1234` or `{...}` were
    the text itself, so a JSON value that is not a string means the raw text)."""
    value = decode_value(text)
    return value if isinstance(value, str) else text
