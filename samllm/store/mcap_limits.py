"""Bounded decompression of MCAP chunks: a crafted chunk cannot inflate past a limit.

The mcap library trusts a zstd frame's own content size (a 2 KB chunk may allocate 50 MB, a 1 MB file
tens of GB) and decompresses lz4 without any bound. Every MCAP samllm opens goes through `open_reader`,
which installs a bounded chunk decoder: a chunk's data is decompressed by streaming, at most its declared
`uncompressed_size` (+1 byte to detect a lie), and the declared sizes of one file's chunks together may not
exceed $SAMLLM_MAX_DECOMPRESSED_BYTES (the limit `.csv.gz` files have, 4 GiB by default).
"""

from __future__ import annotations

import contextvars
import dataclasses
import io
import os
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from samllm.errors import SourceError

#: Same default as highD's `.csv.gz` (converters.csv_table.MAX_DECOMPRESSED_BYTES).
DEFAULT_LIMIT = 4 * 1024**3

_budget: contextvars.ContextVar[list | None] = contextvars.ContextVar("samllm_mcap_budget", default=None)
_installed = False


def limit() -> int:
    """The decompression limit in bytes ($SAMLLM_MAX_DECOMPRESSED_BYTES, default 4 GiB)."""
    return int(os.environ.get("SAMLLM_MAX_DECOMPRESSED_BYTES", DEFAULT_LIMIT))


class ChunkTooLarge(Exception):
    """A chunk inflates (or claims to) past the limit."""


class ChunkLies(Exception):
    """A chunk holds more (or less) data than it declares."""


@contextmanager
def budget(path: Path) -> Iterator[None]:
    """Count every chunk decompressed inside the block against one file's limit; errors name `path`."""
    token = _budget.set([limit(), Path(path)])
    try:
        yield
    except ChunkTooLarge as exc:
        raise SourceError(
            f"{exc}; raise SAMLLM_MAX_DECOMPRESSED_BYTES if the file is genuine", path
        ) from None
    except ChunkLies as exc:
        raise SourceError(f"damaged MCAP: {exc}", path) from None
    finally:
        _budget.reset(token)


def _inflate(compression: str, data: bytes, declared: int) -> bytes:
    if compression == "zstd":
        import zstandard

        with zstandard.ZstdDecompressor().stream_reader(io.BytesIO(data)) as reader:
            out = reader.read(declared + 1)
    elif compression == "lz4":
        import lz4.frame

        out = lz4.frame.LZ4FrameDecompressor().decompress(data, max_length=declared + 1)
    else:
        return data
    if len(out) != declared:
        raise ChunkLies(
            f"a {compression} chunk declares {declared} bytes but holds "
            f"{'more' if len(out) > declared else len(out)}"
        )
    return out


def _bounded_chunk_data_stream(chunk, validate_crc: bool = False):
    declared = int(chunk.uncompressed_size)
    state = _budget.get()
    remaining = state[0] if state is not None else limit()
    if declared > remaining:
        raise ChunkTooLarge(f"MCAP chunks inflate past the decompression limit of {limit()} bytes")
    if state is not None:
        state[0] -= declared
    if chunk.compression in ("zstd", "lz4"):
        chunk = dataclasses.replace(
            chunk, compression="", data=_inflate(chunk.compression, chunk.data, declared)
        )
    assert _original is not None  # install() ran: it is what routes chunks here
    return _original(chunk, validate_crc=validate_crc)


def install() -> None:
    """Replace the mcap library's chunk decoder by the bounded one (once per process)."""
    global _installed, _original
    if _installed:
        return
    import mcap.stream_reader as stream_reader

    _original = stream_reader.get_chunk_data_stream
    stream_reader.get_chunk_data_stream = _bounded_chunk_data_stream
    _installed = True


_original: Callable[..., Any] | None = None
