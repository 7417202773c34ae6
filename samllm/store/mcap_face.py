"""The generic MCAP writing face: channel declarations, samllm's writer settings and message encoding.

It knows nothing of tracks or predictions (the declarations of samllm's channels are data in
`samllm.store.channels`): a `Channel` says topic, schema name, where its schema comes from and how a message
becomes bytes; `open_writer` gives a writer with samllm's settings (zstd chunks, full indexes, chunk and
data CRCs); `Channel.register` binds a declaration to a writer. Encoding names are mcap's well-known ones.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, BinaryIO

from mcap.well_known import MessageEncoding, SchemaEncoding

#: Well-known encoding names (MCAP format registry), re-exported so no samllm module spells them.
JSON = MessageEncoding.JSON
JSON_SCHEMA = SchemaEncoding.JSONSchema
CHUNK_SIZE = 4 << 20  # bytes of uncompressed messages per chunk


def text_bytes(message: str | bytes) -> bytes:
    """Encoder of channels whose messages are already JSON text (built column-wise in Arrow)."""
    return message if isinstance(message, bytes) else message.encode()


def json_bytes(message: Any) -> bytes:
    """Encoder of channels whose messages are Python objects: compact JSON (no spaces)."""
    return json.dumps(message, separators=(",", ":")).encode()


@dataclass(frozen=True)
class Channel:
    """One channel as data: what a reader sees (topic, schema name and encodings) and how to make it.

    Attributes:
        topic: the MCAP topic.
        schema_name: the schema record's name (e.g. `foxglove.SceneUpdate`).
        schema: the schema text, or a function called as `schema(schema_name, **context)` (context: the
            keyword arguments of `register`) returning the schema as text or as a dict (then JSON-encoded).
        encode: message -> bytes (`text_bytes` for ready JSON text, `json_bytes` for objects).
        description: one line for readers of the declaration list (README, `samllm info`).
    """

    topic: str
    schema_name: str
    schema: str | Callable[..., str | dict]
    encode: Callable[[Any], bytes] = text_bytes
    description: str = ""
    message_encoding: str = JSON
    schema_encoding: str = JSON_SCHEMA

    def schema_text(self, **context: Any) -> str:
        """The schema's text; `context` goes to a schema function (e.g. `columns` of `/tracks`)."""
        value = self.schema(self.schema_name, **context) if callable(self.schema) else self.schema
        return value if isinstance(value, str) else json.dumps(value)

    def register(self, writer: Any, **context: Any) -> Registered:
        """Register the schema and the channel in `writer` (anything with mcap Writer's methods)."""
        sid = writer.register_schema(
            name=self.schema_name, encoding=self.schema_encoding, data=self.schema_text(**context).encode()
        )
        cid = writer.register_channel(topic=self.topic, message_encoding=self.message_encoding, schema_id=sid)
        return Registered(self, writer, cid)


@dataclass
class Registered:
    """A channel registered in one writer: `write` encodes a message and adds it."""

    channel: Channel
    writer: Any = field(repr=False)
    id: int

    def write(self, log_time_ns: int, message: Any, sequence: int = 0) -> None:
        """Add `message` at `log_time_ns`; publish time = log time (samllm's time convention)."""
        self.writer.add_message(self.id, log_time_ns, self.channel.encode(message), log_time_ns, sequence)


@contextmanager
def open_writer(fh: BinaryIO | Path) -> Iterator[Any]:
    """An mcap Writer with samllm's settings, started, finished when the block ends without an error.

    Args:
        fh: an open binary file, or a path (opened for writing and closed at the end).
    """
    from mcap.writer import CompressionType, IndexType, Writer

    from samllm.version import __version__

    if isinstance(fh, Path):
        with open(fh, "wb") as opened:
            with open_writer(opened) as writer:
                yield writer
        return
    writer = Writer(
        fh,
        chunk_size=CHUNK_SIZE,
        compression=CompressionType.ZSTD,
        index_types=IndexType.ALL,
        enable_crcs=True,
        enable_data_crcs=True,
    )
    writer.start(profile="", library=f"samllm {__version__}")
    yield writer
    writer.finish()
