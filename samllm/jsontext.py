"""JSON from files and messages that strangers wrote: one decoder whose every failure is a SourceError that
names the file (or message) and, where known, the line and column.

`json.loads` alone lets through what samllm cannot use and fails in ways a user cannot act on: bytes that are
not UTF-8 (UnicodeDecodeError), 100,000 nested brackets (RecursionError), and the non-standard tokens NaN and
Infinity, which then travel into outputs that promise finite numbers.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from samllm.errors import SourceError


def _no_constant(token: str):
    raise ValueError(token)


def loads(data: bytes | str, where: object = None, *, allow_nan: bool = False, what: str = "") -> Any:
    """The JSON value of `data` (bytes are UTF-8); `where` (a path or a message's name) and `what` (e.g.
    "/tracks message 12") go into the error.

    Raises:
        SourceError: not UTF-8 (with the byte offset), invalid JSON (line and column), nested too deeply, or
            (unless `allow_nan`) a NaN / Infinity token.
    """
    prefix = f"{what}: " if what else ""
    if isinstance(data, bytes | bytearray | memoryview):
        try:
            text = bytes(data).decode("utf-8")
        except UnicodeDecodeError as exc:
            raise SourceError(
                f"{prefix}not UTF-8 text (byte 0x{bytes(data)[exc.start]:02x} at offset {exc.start})", where
            ) from None
    else:
        text = data
    try:
        return json.loads(text, parse_constant=None if allow_nan else _no_constant)
    except json.JSONDecodeError as exc:
        raise SourceError(
            f"{prefix}invalid JSON: {exc.msg} (column {exc.colno})", where, line=exc.lineno
        ) from None
    except RecursionError:
        raise SourceError(f"{prefix}JSON nested too deeply", where) from None
    except ValueError as exc:  # a NaN / Infinity token, refused by _no_constant
        raise SourceError(
            f"{prefix}{exc.args[0]} is not a JSON number (use null for a missing value)", where
        ) from None


def read(path: Path, *, allow_nan: bool = False) -> Any:
    """The JSON value of the file at `path` (as `loads`, the file named in every error)."""
    try:
        data = Path(path).read_bytes()
    except OSError as exc:
        raise SourceError(f"cannot read: {exc.strerror or exc}", path) from None
    return loads(data, path, allow_nan=allow_nan)
