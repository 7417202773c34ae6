"""Read a samllm MCAP file back into a unified Recording, validating CRCs and the schema."""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pyarrow as pa

from samllm import jsontext, schema
from samllm.errors import SourceError, SourceNotFound
from samllm.recording import Recording
from samllm.store.channel_schemas import FRAME_LEVEL
from samllm.store.channels import AGENTS, LANES, RECORDING_METADATA, SCHEMA_METADATA, TRACKS
from samllm.store.metadata import decode_text, decode_value


def open_reader(fh, validate_crcs: bool = True):
    """An MCAP reader that checks chunk CRCs (the Python reader returns corrupted data silently otherwise) and
    decompresses chunks within the limit of `samllm.store.mcap_limits`. `validate_crcs=False` only for a
    second pass over a file whose CRCs were checked and that has not changed since (replay's copy)."""
    from mcap.reader import SeekingReader, make_reader

    from samllm.store import mcap_limits

    mcap_limits.install()
    reader = make_reader(fh, validate_crcs=validate_crcs)
    if type(reader) is SeekingReader and validate_crcs:
        summary = reader.get_summary()
        if summary is None or not summary.chunk_indexes:
            return _linear_reader_class()(fh, validate_crcs=True)
    return reader


def _linear_reader_class():
    """_LinearReader, defined on first use (mcap is imported lazily)."""
    from mcap.reader import NonSeekingReader, SeekingReader

    class LinearReader(SeekingReader):
        """A file without a summary (or without chunk indexes) read front to back with CRCs checked: the
        library's own fallback for such files reads without them, so a changed digit went unnoticed."""

        def _linear(self):
            self._stream.seek(0)
            return NonSeekingReader(self._stream, validate_crcs=True)

        def iter_messages(self, topics=None, **kw):
            if isinstance(topics, str):
                topics = [topics]
            yield from self._linear().iter_messages(topics, **kw)

        def iter_metadata(self):
            yield from self._linear().iter_metadata()

        def iter_attachments(self):
            yield from self._linear().iter_attachments()

    return LinearReader


_AGENTS_KEY = b'"agents":['


def _split_track_frame(data: bytes) -> tuple[dict, bytes, int]:
    """(frame-level fields, the agent objects as NDJSON lines, number of agents) of one /tracks message.

    Agent objects are flat (numbers and nulls only), so `},{` only ever separates two of them; the frame
    header is decoded with json. Decoding the agents all at once in Arrow is ~10x faster than json.loads.
    """
    i = data.find(_AGENTS_KEY)
    body = data[i + len(_AGENTS_KEY) : -2] if i >= 0 and data.endswith(b"]}") else None
    n = body.count(b"},{") + 1 if body else 0
    # our writer's layout: flat objects only, so exactly n '{' and n '}', the body starting and ending with
    # them; anything else (a null agent, nested values) goes the slow way, which checks each agent (pyarrow's
    # JSON reader crashes the process on a line that is a bare null)
    if body is not None and (
        not body or (body[:1] == b"{" and body[-1:] == b"}" and body.count(b"{") == n == body.count(b"}"))
    ):
        head = jsontext.loads(data[:i] + b'"agents":[]}', what="/tracks message")
        return head, body.replace(b"},{", b"}\n{"), n
    msg = jsontext.loads(data, what="/tracks message")  # not our writer's layout: the slow, general way
    if not isinstance(msg, dict) or not isinstance(msg.get("agents"), list):
        raise SourceError("/tracks message: expected an object with an 'agents' list")
    for a in msg["agents"]:
        if not isinstance(a, dict) or not all(
            v is None or (isinstance(v, int | float) and not isinstance(v, bool)) for v in a.values()
        ):
            raise SourceError(f"/tracks message: an agent state is not an object of numbers: {str(a)[:80]}")
    body = b"\n".join(json.dumps(a, separators=(",", ":")).encode() for a in msg["agents"])
    return msg, body, len(msg["agents"])


def _agent_rows(bodies: list[bytes], agent_schema: pa.Schema, path: Path) -> pa.Table:
    import io

    import pyarrow.json as pj

    blob = b"\n".join(b for b in bodies if b)
    if not blob:
        return agent_schema.empty_table()
    try:
        return pj.read_json(
            io.BytesIO(blob),
            read_options=pj.ReadOptions(block_size=max(1 << 20, min(len(blob) + 1, 64 << 20))),
            parse_options=pj.ParseOptions(explicit_schema=agent_schema, unexpected_field_behavior="error"),
        )
    except pa.ArrowInvalid as exc:
        raise SourceError(f"/tracks: agent states do not match the declared columns: {exc}", path) from None


def read_mcap(path: Path, copy_to: Callable | None = None) -> Recording:
    """Load a recording written by `save_mcap`.

    Args:
        path: the MCAP file.
        copy_to: optional `copy_to(schema, channel, message)` called for EVERY message of the file, and
            `copy_to(None, None, metadata_record)` for each metadata record, in the same single pass (replay
            copies the input channels this way without reading the file twice).

    Raises:
        SourceError: not an MCAP file, a CRC mismatch, missing samllm channels/metadata, schema mismatch.
    """
    path = Path(path)
    if not path.is_file():
        raise SourceNotFound("file not found", path)
    from samllm.store.mcap_limits import budget

    try:
        with budget(path), open(path, "rb") as fh:
            reader = open_reader(fh)
            meta_records, columns = _read_metadata(reader, copy_to, path)
            ch = _read_channels(reader, copy_to)
            if copy_to is None:
                _say_what_is_dropped(reader, path)
    except SourceError as exc:
        if exc.path is None:
            raise SourceError(exc.reason, path) from None
        raise
    except Exception as exc:  # the mcap library raises several unrelated types for damaged files
        raise SourceError(f"cannot read MCAP file ({type(exc).__name__}: {exc})", path) from None
    if ch.agents_rows is None or ch.lanes_rows is None:
        raise SourceError("missing /agents or /lanes channel", path)
    meta = _decode_metadata(meta_records[RECORDING_METADATA], RECORDING_METADATA, path)
    try:
        schema.check_recording_id(meta.get("recording_id"))
    except schema.SchemaError as exc:
        raise SourceError(f"metadata 'samllm.recording': {exc}", path) from None
    ch.sort_by_frame()
    agent_cols = [c for c in columns if c not in FRAME_LEVEL]
    try:
        tracks, agents, lanes = _tables(columns, agent_cols, ch, meta, path)
    except SourceError:
        raise
    except (pa.ArrowException, TypeError, ValueError, KeyError, AttributeError) as exc:
        # A crafted file can hold rows of the wrong shape or type in /agents, /lanes or /tracks.
        raise SourceError(
            f"channel contents do not match the unified schema ({type(exc).__name__}: {exc})", path
        ) from None
    extra = {
        k: decode_text(v["value"])
        for k, v in meta_records.items()
        if k not in (RECORDING_METADATA, SCHEMA_METADATA) and "value" in v
    }
    try:
        return Recording(meta, tracks, agents, lanes, extra).validated()
    except Exception as exc:
        raise SourceError(str(exc), path) from None


def _read_metadata(reader, copy_to: Callable | None, path: Path) -> tuple[dict[str, dict], list[str]]:
    """(every metadata record by name, the tracks columns): the records are handed to copy_to as they are
    read; the file must be a samllm recording of a readable schema version."""
    meta_records = {}
    for m in reader.iter_metadata():
        if m.name in (RECORDING_METADATA, SCHEMA_METADATA) and m.name in meta_records:
            # which one holds? (the last one silently won)
            raise SourceError(f"two {m.name!r} metadata records: a samllm recording has one", path)
        meta_records[m.name] = dict(m.metadata)
        if copy_to is not None:
            copy_to(None, None, m)
    if RECORDING_METADATA not in meta_records:
        raise SourceError("not a samllm recording: no 'samllm.recording' metadata record", path)
    sch = meta_records.get(SCHEMA_METADATA, {})
    version = _schema_version(sch.get("version", "0"), path)
    if version not in schema.readable_versions():
        raise SourceError(
            f"written with unified schema v{version}, this samllm reads "
            + ", ".join(f"v{v}" for v in schema.readable_versions()),
            path,
        )
    columns = _decode_metadata({"tracks_columns": sch.get("tracks_columns", "null")}, SCHEMA_METADATA, path)[
        "tracks_columns"
    ]
    if not isinstance(columns, list) or not all(isinstance(c, str) for c in columns):
        raise SourceError("metadata 'samllm.schema' field 'tracks_columns' is not a list of names", path)
    return meta_records, columns


@dataclass
class _Channels:
    """The /tracks frames (their agent objects as NDJSON, frame numbers, agent counts, times in s) and the
    /agents and /lanes rows, in file order."""

    bodies: list[bytes] = field(default_factory=list)
    frames: list[int] = field(default_factory=list)
    counts: list[int] = field(default_factory=list)
    ts: list[float] = field(default_factory=list)
    agents_rows: list | None = None
    lanes_rows: list | None = None

    def sort_by_frame(self) -> None:
        if len(self.frames) > 1 and not (np.diff(self.frames) > 0).all():
            # Messages were read in file order; a writer may have stored frames out of order.
            order = np.argsort(self.frames, kind="stable")
            self.bodies, self.frames = [self.bodies[i] for i in order], [self.frames[i] for i in order]
            self.counts, self.ts = [self.counts[i] for i in order], [self.ts[i] for i in order]


def _say_what_is_dropped(reader, path: Path) -> None:
    """A note naming the channels a Recording does not hold (a replay's /samllm/*, /scene, a bag's others),
    so `load_recording(replay.mcap)` says what it left out."""
    import logging

    summary = reader.get_summary()
    if summary is None:
        return
    from samllm.store.channels import SCENE

    kept = {TRACKS.topic, AGENTS.topic, LANES.topic, SCENE.topic}  # /scene is drawn from the tables
    dropped = sorted({c.topic for c in summary.channels.values()} - kept)
    if dropped:
        hint = (
            " (a replay's predictions: samllm.load_predictions reads them)"
            if any(t.startswith("/samllm/") for t in dropped)
            else ""
        )
        logging.getLogger("samllm").info(
            "%s: read as a recording; not part of it: %s%s", path, ", ".join(dropped), hint
        )


def _read_channels(reader, copy_to: Callable | None) -> _Channels:
    """The samllm channels of the file; with copy_to every message is handed to it and read (one pass)."""
    ch = _Channels()
    topics = None if copy_to is not None else [TRACKS.topic, AGENTS.topic, LANES.topic]
    for msg_schema, channel, message in reader.iter_messages(topics=topics, log_time_order=False):
        if copy_to is not None:
            copy_to(msg_schema, channel, message)
        if channel.topic == TRACKS.topic:
            head, body, n = _split_track_frame(message.data)
            frame, t = _frame_head(head, len(ch.frames))
            ch.bodies.append(body)
            ch.frames.append(frame)
            ch.ts.append(t)
            ch.counts.append(n)
        elif channel.topic == AGENTS.topic:
            ch.agents_rows = _rows(message.data, "agents")
        elif channel.topic == LANES.topic:
            ch.lanes_rows = _rows(message.data, "lanes")
    return ch


def _frame_head(head: object, k: int) -> tuple[int, float]:
    """(frame, t) of the k-th /tracks message, checked: an integer frame in [0, 2^31) and a finite t (s).

    Raises:
        SourceError: naming the message and the field.
    """
    if not isinstance(head, dict):
        raise SourceError(f"/tracks message {k}: not a JSON object")
    frame, t = head.get("frame"), head.get("t")
    if isinstance(frame, bool) or not isinstance(frame, int) or not 0 <= frame < 2**31:
        raise SourceError(
            f"/tracks message {k}: 'frame' must be an integer in [0, 2^31), got {str(frame)[:40]!r}"
        )
    if isinstance(t, bool) or not isinstance(t, int | float) or not math.isfinite(t):
        raise SourceError(f"/tracks message {k}: 't' must be a finite number of seconds, got {str(t)[:40]!r}")
    return frame, float(t)


def _rows(data: bytes, key: str) -> list:
    """The row list of an /agents or /lanes message: a JSON object whose `key` is a list of objects."""
    msg = jsontext.loads(data, what=f"/{key} message")
    rows = msg.get(key) if isinstance(msg, dict) else None
    if not isinstance(rows, list) or not all(isinstance(r, dict) for r in rows):
        raise SourceError(f"/{key} message: expected {{{key!r}: [objects]}}")
    return rows


def _schema_version(text: str, path: Path) -> int:
    """samllm.schema's version: JSON `1` (or, from older files, the same digits as plain text)."""
    value = decode_value(text)
    if isinstance(value, bool) or not isinstance(value, int | str):
        raise SourceError(f"metadata 'samllm.schema' field 'version' is not a number: {text[:40]!r}", path)
    try:
        return int(value)
    except ValueError:
        raise SourceError(
            f"metadata 'samllm.schema' field 'version' is not a number: {text[:40]!r}", path
        ) from None


def _decode_metadata(record: dict[str, str], name: str, path: Path) -> dict:
    """The JSON-encoded values of a samllm metadata record; a value that is not JSON names its field."""
    out = {}
    for key, value in record.items():
        if not isinstance(value, str):
            raise SourceError(f"metadata {name!r} field {key!r} is not text", path)
        out[key] = jsontext.loads(value, path, what=f"metadata {name!r} field {key!r}")
    return out


def _tables(
    columns: list[str], agent_cols: list[str], ch: _Channels, meta: dict, path: Path
) -> tuple[pa.Table, pa.Table, pa.Table]:
    """The tracks, agents and lanes tables of the decoded channels."""
    n = np.asarray(ch.counts, dtype=np.int64)
    arrow = schema.arrow_schema("tracks", columns)
    agent_schema = pa.schema([arrow.field(c) for c in agent_cols])
    rows = _agent_rows(ch.bodies, agent_schema, path)
    if rows.num_rows != int(n.sum()):
        raise SourceError(
            f"/tracks holds {rows.num_rows} agent states but the frames announce {int(n.sum())}", path
        )
    data = {c: rows.column(c) for c in agent_cols}
    data["recording_id"] = pa.repeat(pa.scalar(meta["recording_id"], pa.string()), rows.num_rows)
    data["frame"] = pa.array(np.repeat(np.asarray(ch.frames, dtype=np.int32), n))
    data["t"] = pa.array(np.repeat(np.asarray(ch.ts, dtype=np.float64), n))
    tracks = pa.Table.from_arrays([data[c] for c in arrow.names], schema=arrow)
    agents = pa.Table.from_pylist(ch.agents_rows or [], schema=schema.arrow_schema("agents"))
    lanes = pa.Table.from_pylist(ch.lanes_rows or [], schema=schema.arrow_schema("lanes"))
    return tracks, agents, lanes
