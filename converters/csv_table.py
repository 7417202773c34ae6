"""Typed CSV reading with errors that name the file, the line and the column.

The fast path is pyarrow's multi-threaded reader with explicit column types. Only when it fails do we
spend time finding the exact line, so the error path is slow but precise and the happy path is fast.
"""

from __future__ import annotations

import csv
import gzip
import os
import re
import zlib
from collections import Counter
from collections.abc import Mapping
from collections.abc import Set as AbstractSet
from pathlib import Path
from typing import IO, Any

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.csv as pcsv

from samllm.errors import SourceError, SourceNotFound

_INT_RE = r"^\s*[-+]?\d+\s*$"
_FLOAT_RE = (
    r"^\s*[-+]?((\d+\.?\d*)|(\.\d+))([eE][-+]?\d+)?\s*$"
    r"|^\s*[-+]?(nan|NaN|NAN|inf|Inf|INF|infinity|Infinity)\s*$"
)
_COL_RE = re.compile(r"In CSV column #(\d+): CSV conversion error to (\w+): invalid value '(.*)'", re.S)


#: A highD header is ~300 bytes; anything near this is not a header.
MAX_HEADER_BYTES = 64 * 1024
#: 20x the largest real highD tracks file (~200 MB uncompressed); overridable by
#: SAMLLM_MAX_DECOMPRESSED_BYTES.
MAX_DECOMPRESSED_BYTES = 4 * 1024**3


def read_typed_csv(
    path: Path, column_types: Mapping[str, pa.DataType], optional: AbstractSet[str] | None = None
) -> pa.Table:
    """Read a CSV file whose header must contain every column of `column_types` (extra columns are ignored).

    Args:
        path: the CSV file.
        column_types: column name -> Arrow type; all are required unless listed in `optional`.
        optional: columns that may be absent.

    Returns:
        Arrow table with the columns of `column_types` that the file has, typed. Empty cells are errors.

    Raises:
        SourceError: missing file, empty file, missing column, bad cell (with line and column), ragged line.
    """
    optional = optional or frozenset()
    if not path.is_file():
        raise SourceNotFound("file not found", path)
    if path.stat().st_size == 0:
        raise SourceError("file is empty", path)
    garbage = check_decompressed_size(path)
    header = _header(path)
    missing = [c for c in column_types if c not in header and c not in optional]
    if missing:
        raise SourceError(
            f"missing column(s) {', '.join(missing)} (header has: {', '.join(header)})", path, line=1
        )
    present = [c for c in column_types if c in header]
    source: Any = path
    if garbage:
        # gzip's own rule: the data is read, the bytes after it are ignored with a warning (pyarrow would
        # refuse the file); the data is inflated here once, within the limit checked above
        import warnings

        warnings.warn(f"{path}: trailing bytes after the gzip data were ignored (as gzip does)", stacklevel=2)
        source = pa.BufferReader(_inflate(path))
    try:
        table = pcsv.read_csv(
            source,
            read_options=pcsv.ReadOptions(use_threads=True, block_size=8 << 20),
            convert_options=pcsv.ConvertOptions(
                column_types={c: column_types[c] for c in present},
                include_columns=present,
                null_values=[],
                strings_can_be_null=False,
                quoted_strings_can_be_null=False,
            ),
        )
    except pa.ArrowInvalid as exc:
        raise _locate(path, header, column_types, str(exc)) from None
    if table.num_rows == 0:
        raise SourceError("file has a header but no data rows", path)
    return table


def _inflate(path: Path) -> bytes:
    """The data of every gzip member of `path`, the bytes after the last one left out."""
    out, data = [], Path(path).read_bytes()
    while data[:2] == b"\x1f\x8b":
        d = zlib.decompressobj(wbits=31)
        out.append(d.decompress(data))
        if not d.eof:
            break
        data = d.unused_data
    return b"".join(out)


def open_binary(path: Path) -> IO[bytes]:
    """Open a CSV file for reading bytes, transparently decompressing `.gz` files."""
    if str(path).endswith(".gz"):
        return gzip.open(path, "rb")  # type: ignore[return-value]  # GzipFile is a binary IO
    return open(path, "rb")


def read_header(path: Path) -> list[str]:
    """The column names of a CSV file's header line (checked: bounded, UTF-8, no NUL, no spaces around
    names, no duplicates).

    Raises:
        SourceError: naming the file and line 1.
    """
    return _header(path)


def _header(path: Path) -> list[str]:
    try:
        with open_binary(path) as fh:
            first = fh.readline(MAX_HEADER_BYTES + 1)
    except (OSError, EOFError, gzip.BadGzipFile) as exc:
        raise SourceError(f"cannot read: {exc}", path) from None
    if len(first) > MAX_HEADER_BYTES or (first and not first.endswith(b"\n") and b"\r" in first):
        raise SourceError(
            f"header line longer than {MAX_HEADER_BYTES} bytes, or without a line end (LF)", path, line=1
        )
    if b"\x00" in first:
        raise SourceError("header line holds a NUL byte (a binary file?)", path, line=1)
    try:
        text = first.decode("utf-8-sig").strip("\r\n")
    except UnicodeDecodeError:
        raise SourceError("header line is not UTF-8 text", path, line=1) from None
    # the header as a CSV line: names may be quoted ("frame","id",...), as pyarrow reads them
    try:
        raw = next(csv.reader([text]), [""])
    except csv.Error as exc:
        raise SourceError(f"header line is not a CSV line ({exc})", path, line=1) from None
    names = [h.strip() for h in raw]
    if not text or not any(names):
        raise SourceError("header line is empty", path, line=1)
    spaced = [r for r, n in zip(raw, names, strict=True) if r != n]
    if spaced:
        raise SourceError(f"column name {spaced[0]!r} has spaces around it", path, line=1)
    dup = sorted(n for n, k in Counter(names).items() if k > 1)
    if dup:
        raise SourceError(f"duplicate column name(s) {', '.join(dup)}", path, line=1)
    return names


def check_decompressed_size(path: Path, limit: int | None = None) -> bool:
    """Refuse a `.gz` file that inflates past `limit` bytes (default: $SAMLLM_MAX_DECOMPRESSED_BYTES or
    MAX_DECOMPRESSED_BYTES), reading it once in 1 MiB blocks, before anything holds it in memory.

    Returns True when bytes that are not gzip data follow the last complete member (trailing garbage,
    which gzip itself ignores with a warning; Python's gzip and pyarrow refuse the whole file).
    """
    if not str(path).endswith(".gz"):
        return False
    limit = limit or int(os.environ.get("SAMLLM_MAX_DECOMPRESSED_BYTES", MAX_DECOMPRESSED_BYTES))
    total, members, started = 0, 0, False
    d = zlib.decompressobj(wbits=31)
    try:
        with open(path, "rb") as fh:
            while block := fh.read(1 << 20):
                buf = block
                while buf:
                    try:
                        out = d.decompress(buf, 1 << 20)  # bounded output per call
                    except zlib.error as exc:
                        if members and not started:
                            return True  # complete members, then bytes that are not gzip
                        raise SourceError(f"damaged gzip file: {exc}", path) from None
                    started = True
                    total += len(out)
                    if total > limit:
                        raise SourceError(
                            f"decompresses to more than {limit} bytes (a gzip bomb?); raise the limit with "
                            "SAMLLM_MAX_DECOMPRESSED_BYTES if the file is genuine",
                            path,
                        )
                    if d.eof:
                        members += 1
                        buf = d.unused_data
                        d, started = zlib.decompressobj(wbits=31), False
                    else:
                        buf = d.unconsumed_tail
    except OSError as exc:
        raise SourceError(f"damaged gzip file: {exc}", path) from None
    if started or members == 0:
        raise SourceError("damaged gzip file: the compressed data ends early (truncated?)", path)
    return False


def _locate(
    path: Path, header: list[str], column_types: Mapping[str, pa.DataType], message: str
) -> SourceError:
    """Turn a pyarrow CSV error into a SourceError with the line and column."""
    if "invalid UTF8" in message:
        return _locate_non_utf8(path, header)
    m = _COL_RE.search(message)
    if m:
        col = header[int(m.group(1))]
        target = column_types.get(col)
        try:
            as_text = pcsv.read_csv(
                path,
                convert_options=pcsv.ConvertOptions(
                    column_types={col: pa.string()},
                    include_columns=[col],
                    null_values=[],
                    strings_can_be_null=False,
                ),
            ).column(col)
        except pa.ArrowInvalid:  # the bad cell is not even UTF-8 text
            return _locate_non_utf8(path, header)
        pattern = _INT_RE if target is not None and pa.types.is_integer(target) else _FLOAT_RE
        ok = pc.match_substring_regex(as_text, pattern).to_numpy(zero_copy_only=False)
        bad = np.flatnonzero(~ok)
        if len(bad):
            row = int(bad[0])
            value = as_text[row].as_py()
            kind = "an integer" if pattern == _INT_RE else "a number"
            what = "empty cell" if value.strip() == "" else f"{value!r} is not {kind}"
            return SourceError(what, path, line=row + 2, column=col)
        return SourceError(f"cannot read column: {message}", path, column=col)
    if "Expected" in message and "columns" in message:
        expected = len(header)
        with open_binary(path) as fh:
            for lineno, raw in enumerate(fh, start=1):
                n = raw.rstrip(b"\r\n").count(b",") + 1
                if n != expected and raw.strip():
                    return SourceError(
                        f"line has {n} fields, the header has {expected} (truncated or ragged line)",
                        path,
                        line=lineno,
                    )
    return SourceError(f"cannot parse CSV: {message}", path)


def _locate_non_utf8(path: Path, header: list[str]) -> SourceError:
    """The first cell that is not UTF-8 text (read line by line: only on this error path)."""
    with open_binary(path) as fh:
        for lineno, raw in enumerate(fh, start=1):
            try:
                raw.decode("utf-8")
            except UnicodeDecodeError:
                for k, cell in enumerate(raw.rstrip(b"\r\n").split(b",")):
                    try:
                        cell.decode("utf-8")
                    except UnicodeDecodeError:
                        col = header[k] if k < len(header) else f"#{k + 1}"
                        shown = cell[:40].decode("utf-8", "replace")
                        return SourceError(f"{shown!r} is not UTF-8 text", path, line=lineno, column=col)
                return SourceError("line is not UTF-8 text", path, line=lineno)
    return SourceError("not UTF-8 text", path)
