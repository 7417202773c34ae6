"""NGSIM trajectory files streamed into compact numpy columns, with errors naming the file, line and column.

Both file kinds are read block by block, so memory holds the kept columns in their compact dtypes
(`ngsim_layout.KEPT`, about 70 bytes a row) and one block of text, never the whole file: the original
whitespace-separated `.txt` by numpy's C reader (`np.loadtxt` over complete lines), the CSV export by
pyarrow's streaming reader (`pyarrow.csv.open_csv`). Only when a block fails is it read again line by line
to find the exact line and column, so the error path is slow but precise and the happy path is fast.
"""

from __future__ import annotations

import csv
import io
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.csv as pcsv

from samllm.converters import ngsim_layout as layout
from samllm.converters.csv_table import check_decompressed_size, open_binary, read_header
from samllm.errors import SourceError, SourceNotFound

#: Bytes of text parsed at once (txt) and pyarrow's block size (CSV: its streaming reader holds many
#: blocks ahead, ~170 MB at 4 MiB, ~40 MB at 1 MiB, the CPU the same within noise).
BLOCK_BYTES = 16 << 20
CSV_BLOCK_BYTES = 1 << 20
#: The shortest possible row: 18 one-character numbers and 17 separators.
MIN_ROW_BYTES = 2 * 18 - 1
#: A real NGSIM line is ~150 bytes; a "line" longer than this is not one.
MAX_LINE_BYTES = 64 * 1024
TXT, CSV, CSV_NO_HEADER = "txt", "csv", "csv-no-header"
_N = len(layout.NAMES)


@dataclass
class Parsed:
    """The kept columns of one file, rows in file order.

    Attributes:
        path: the file; kind: TXT, CSV or CSV_NO_HEADER; rows: number of data rows.
        cols: `layout.KEPT` name -> array (the file's units).
        locations: `Location` names by code; loc_code: int16 code per row, or None (no Location column).
    """

    path: Path
    kind: str
    rows: int
    cols: dict[str, np.ndarray]
    locations: list[str]
    loc_code: np.ndarray | None


def sniff(path: Path) -> str | None:
    """The file kind from its first line (TXT, CSV, CSV_NO_HEADER), None when it is not NGSIM-like."""
    try:
        with open_binary(path) as fh:
            first = fh.readline(MAX_LINE_BYTES)
        text = first.decode("utf-8-sig").strip()
    except (OSError, EOFError, UnicodeDecodeError):
        return None
    names = [c.strip().strip('"') for c in text.split(",")]
    if "Vehicle_ID" in names and "Frame_ID" in names:
        return CSV
    for kind, cells in ((TXT, text.split()), (CSV_NO_HEADER, names)):
        if len(cells) in (_N, _N + len(layout.EXTRA_COLUMNS)) and _numbers(cells[:_N]):
            return kind
    return None


def _numbers(cells: list[str]) -> bool:
    try:
        [float(c) for c in cells]
    except ValueError:
        return False
    return True


def parse_file(path: Path, block_bytes: int | None = None) -> Parsed:
    """Stream one NGSIM file (either kind, optionally .gz) into compact columns, `block_bytes` at a time
    (default BLOCK_BYTES for .txt, CSV_BLOCK_BYTES for CSV).

    Raises:
        SourceNotFound: no such file.
        SourceError: naming the file, line and column of the first problem (non-numeric or empty cell,
            wrong field count, missing header column, value out of range, non-positive length or width).
    """
    path = Path(path)
    if not path.is_file():
        raise SourceNotFound("file not found", path)
    if path.stat().st_size == 0:
        raise SourceError("file is empty", path)
    check_decompressed_size(path)
    kind = sniff(path)
    if kind is None:
        raise SourceError(
            "not an NGSIM trajectory file: the first line is neither the CSV header "
            f"(Vehicle_ID,Frame_ID,...) nor {_N} numbers",
            path,
            line=1,
        )
    if kind == TXT:
        chunks = _txt_chunks(path, block_bytes or BLOCK_BYTES)
    else:
        chunks = _csv_chunks(path, kind, block_bytes or CSV_BLOCK_BYTES)
    return _gather(path, kind, chunks)


@dataclass
class _Chunk:
    cols: dict[str, np.ndarray]
    loc_names: list[str] | None = None  # names of this chunk's codes
    loc_code: np.ndarray | None = None


def _gather(path: Path, kind: str, chunks: Iterator[_Chunk]) -> Parsed:
    """The chunks written into one array per column as they come (no list of chunks, no concatenation:
    the peak is the kept columns once), Location names given one code across the file."""
    cap = _capacity(path)
    cols = {name: np.empty(cap, dtype) for name, dtype in layout.KEPT.items()}
    loc: np.ndarray | None = None
    names: list[str] = []
    n = 0
    for ch in chunks:
        m = len(ch.cols["Vehicle_ID"])
        if n + m > cap:  # only a .gz file can hold more rows than its size allows: grow
            cap = max(2 * cap, n + m)
            cols = {k: _grown(v, n, cap) for k, v in cols.items()}
            loc = None if loc is None else _grown(loc, n, cap)
        for name, v in ch.cols.items():
            cols[name][n : n + m] = v
        if ch.loc_names is not None and ch.loc_code is not None:
            loc = np.empty(cap, np.int16) if loc is None else loc
            remap = np.array([_code(names, x) for x in ch.loc_names] or [0], dtype=np.int16)
            loc[n : n + m] = remap[ch.loc_code]
        n += m
    if n == 0:
        raise SourceError("file has no data rows", path)
    return Parsed(path, kind, n, {k: v[:n] for k, v in cols.items()}, names, None if loc is None else loc[:n])


def _capacity(path: Path) -> int:
    """Rows a file can hold at most: a row is 18 numbers and 17 separators, at least 35 bytes, so the
    arrays are allocated once (np.empty: pages untouched beyond the rows written cost no memory); a .gz
    file starts at 10 rows per compressed row's bytes and grows."""
    size = Path(path).stat().st_size
    return size * 10 // MIN_ROW_BYTES + 1 if str(path).endswith(".gz") else size // MIN_ROW_BYTES + 1


def _grown(v: np.ndarray, n: int, cap: int) -> np.ndarray:
    out = np.empty(cap, v.dtype)
    out[:n] = v[:n]
    return out


def _code(names: list[str], name: str) -> int:
    if name not in names:
        names.append(name)
    return names.index(name)


def _keep(path: Path, table: dict[str, np.ndarray], lines: np.ndarray | int) -> dict[str, np.ndarray]:
    """The kept columns of a block, checked (finite, integral, within bounds, positive sizes) and cast to
    their compact dtypes. `lines` is the first row's line number, or every row's."""

    def line_of(i: int) -> int:
        return int(lines[i]) if isinstance(lines, np.ndarray) else lines + i

    out = {}
    for name, dtype in layout.KEPT.items():
        v = np.ascontiguousarray(table[name])  # a .txt block's columns are strided views
        lo, hi = layout.BOUNDS[name]
        ok = (v > 0 if name in layout.POSITIVE else v >= lo) & (v <= hi)  # NaN fails every comparison
        if layout.COLUMNS[name][1] and v.dtype.kind == "f":
            ok &= v == np.floor(v)
        if not ok.all():
            i = int(np.argmin(ok))
            raise SourceError(_why(name, float(v[i]), lo, hi), path, line=line_of(i), column=name)
        out[name] = v.astype(dtype)
    return out


def _why(name: str, value: float, lo: float, hi: float) -> str:
    if not np.isfinite(value):
        return f"value {value} is not a finite number"
    if name in layout.POSITIVE and value <= 0:
        return f"value {value:g} must be positive (a vehicle's {name[2:].lower()} in feet)"
    if layout.COLUMNS[name][1] and value != np.floor(value):
        return f"value {value:g} is not an integer"
    return f"value {value:g} is outside {lo:g}..{hi:g} (not plausible for {name})"


# ---- the original .txt: whitespace-separated, no header ---------------------------------------------------


def _txt_chunks(path: Path, block_bytes: int) -> Iterator[_Chunk]:
    """Blocks of complete lines, parsed by numpy; line numbers carried across blocks."""
    line, rest = 1, b""
    with open_binary(path) as fh:
        while True:
            data = fh.read(block_bytes)
            buf = rest + data
            cut = buf.rfind(b"\n") + 1 if data else len(buf)
            if cut == 0 and data:
                if len(buf) > MAX_LINE_BYTES:
                    raise SourceError(
                        f"line longer than {MAX_LINE_BYTES} bytes: not NGSIM text", path, line=line
                    )
                rest = buf
                continue
            block, rest = buf[:cut], buf[cut:]
            if block.strip():
                yield _Chunk(_txt_block(path, block, line))
            line += block.count(b"\n")
            if not data:
                return


def _txt_block(path: Path, block: bytes, line0: int) -> dict[str, np.ndarray]:
    n_lines = block.count(b"\n") + (0 if block.endswith(b"\n") else 1)
    try:  # numpy's C reader (1.8x np.fromstring's speed); any run of whitespace separates
        arr = np.loadtxt(io.BytesIO(block), dtype=np.float64, comments=None, ndmin=2)
    except ValueError:  # a cell that is not a number, a line of another length
        arr = np.zeros((0, _N))
    lines: np.ndarray | int = line0
    if arr.shape != (n_lines, _N):  # blank lines too: their numbers are counted on the slow path
        arr, lines = _txt_slow(path, block, line0)
    return _keep(path, {name: arr[:, k] for k, name in enumerate(layout.NAMES)}, lines)


def _txt_slow(path: Path, block: bytes, line0: int) -> tuple[np.ndarray, np.ndarray]:
    """A block numpy could not read as n x 18 numbers, line by line: blank lines skipped (their numbers
    kept), the first bad line or cell raised."""
    rows, lines = [], []
    for k, raw in enumerate(block.split(b"\n")):
        cells = raw.split()
        if not cells:
            continue
        if len(cells) != _N:
            raise SourceError(
                f"line has {len(cells)} fields, expected {_N} (truncated or ragged line)",
                path,
                line=line0 + k,
            )
        try:
            rows.append([float(c) for c in cells])
        except ValueError:
            j = next(j for j, c in enumerate(cells) if not _numbers([c.decode("utf-8", "replace")]))
            shown = cells[j][:40].decode("utf-8", "replace")
            raise SourceError(
                f"{shown!r} is not a number", path, line=line0 + k, column=layout.NAMES[j]
            ) from None
        lines.append(line0 + k)
    return np.array(rows, dtype=np.float64).reshape(-1, _N), np.array(lines, dtype=np.int64)


# ---- the CSV export: a header (or none), maybe extra columns ---------------------------------------------


def _csv_chunks(path: Path, kind: str, block_bytes: int) -> Iterator[_Chunk]:
    """Record batches of pyarrow's streaming reader, typed; a failing batch is located line by line."""
    if kind == CSV:
        header = _canonical(path, read_header(path))
        missing = [c for c in layout.KEPT if c not in header]
        if missing:
            raise SourceError(
                f"missing column(s) {', '.join(missing)} (header has: {', '.join(header)})", path, line=1
            )
        # the names as spelled here (exports write v_length): the header line is skipped
        read = pcsv.ReadOptions(block_size=block_bytes, use_threads=True, column_names=header, skip_rows=1)
        first_line = 2
    else:
        header = list(layout.NAMES) + list(layout.EXTRA_COLUMNS)
        with open_binary(path) as fh:
            n = len(fh.readline(MAX_LINE_BYTES).split(b","))
        header = header[:n]
        read = pcsv.ReadOptions(block_size=block_bytes, use_threads=True, column_names=header)
        first_line = 1
    with_loc = layout.LOCATION_COLUMN in header
    types = {c: pa.int64() if layout.COLUMNS[c][1] else pa.float64() for c in layout.KEPT}
    if with_loc:
        types[layout.LOCATION_COLUMN] = pa.string()
    convert = pcsv.ConvertOptions(
        column_types=types,
        include_columns=list(types),
        null_values=[],
        strings_can_be_null=False,
        quoted_strings_can_be_null=False,
    )
    compression = "gzip" if str(path).endswith(".gz") else None
    done = 0
    try:
        with pa.input_stream(str(path), compression=compression) as stream:
            reader = pcsv.open_csv(stream, read_options=read, convert_options=convert)
            for batch in reader:
                cols = {c: batch.column(c).to_numpy() for c in layout.KEPT}
                yield _Chunk(_keep(path, cols, first_line + done), *_locations(batch, with_loc))
                done += batch.num_rows
    except pa.ArrowInvalid as exc:
        raise _locate(path, header, first_line + done, str(exc)) from None


def _canonical(path: Path, header: list[str]) -> list[str]:
    """The header with the published columns spelled as `ngsim_layout` does, matched case-insensitively
    (the CSV export writes `v_length`); other names are kept.

    Raises:
        SourceError: two names that are one column (`v_Length` and `v_length`).
    """
    known = {n.lower(): n for n in (*layout.NAMES, *layout.EXTRA_COLUMNS)}
    out = [known.get(h.lower(), h) for h in header]
    dup = sorted({n for n in out if out.count(n) > 1})
    if dup:
        raise SourceError(
            f"column(s) {', '.join(dup)} appear twice (names compared ignoring case)", path, line=1
        )
    return out


def _locations(batch: pa.RecordBatch, with_loc: bool) -> tuple[list[str] | None, np.ndarray | None]:
    """The batch's Location cells as (names, int16 code per row), lower-case and stripped."""
    if not with_loc:
        return None, None
    enc = pc.dictionary_encode(pc.utf8_lower(pc.utf8_trim_whitespace(batch.column(layout.LOCATION_COLUMN))))
    return enc.dictionary.to_pylist(), enc.indices.to_numpy().astype(np.int16)


def _locate(path: Path, header: list[str], from_line: int, message: str) -> SourceError:
    """The first bad line or cell at or after `from_line` (the failing batch's first line), read with the
    csv module; bounded to one batch's lines past it."""
    index = {name: k for k, name in enumerate(header)}
    with open_binary(path) as fh:
        for lineno, raw in enumerate(fh, start=1):
            if lineno < from_line:
                continue
            if lineno > from_line + BLOCK_BYTES // 16:
                break
            try:
                text = raw.decode("utf-8")
            except UnicodeDecodeError:
                return SourceError("line is not UTF-8 text", path, line=lineno)
            try:
                cells = next(csv.reader(io.StringIO(text)), [])
            except csv.Error as exc:  # a carriage return inside the line, found by tests/fuzz
                return SourceError(f"line is not CSV: {exc}", path, line=lineno)
            if not cells:
                continue
            if len(cells) != len(header):
                return SourceError(
                    f"line has {len(cells)} fields, the header has {len(header)} (truncated or ragged line)",
                    path,
                    line=lineno,
                )
            for name in layout.KEPT:
                cell = cells[index[name]]
                if not _parses(cell.strip(), layout.COLUMNS[name][1]):
                    what = (
                        "empty cell"
                        if not cell.strip()
                        else f"{cell[:40]!r} is not "
                        + ("an integer" if layout.COLUMNS[name][1] else "a number")
                    )
                    return SourceError(what, path, line=lineno, column=name)
    return SourceError(f"cannot parse CSV: {message}", path, line=from_line)


def _parses(cell: str, integer: bool) -> bool:
    try:
        int(cell) if integer else float(cell)
    except ValueError:
        return False
    return True
