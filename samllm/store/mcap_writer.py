"""Write a unified Recording as an MCAP file that Foxglove-like tools open directly.

Channels (all JSON-encoded with JSON schemas): `/tracks` (samllm.TrackFrame, one message per frame with every
agent's state, lossless), `/agents` and `/lanes` (one message at t = 0), `/scene` (foxglove.SceneUpdate per
frame). Metadata records: `samllm.recording` (the recordings row) and `samllm.schema`. zstd chunks, full
message indexes, chunk and data CRCs. log_time = publish_time = every message's own timestamp = t in ns.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pyarrow as pa

from samllm import foxglove, schema
from samllm.errors import SamllmError
from samllm.recording import Recording
from samllm.store.atomic import atomic_file
from samllm.store.json_rows import json_objects, json_values
from samllm.store.metadata import encode as encode_metadata

TRACK_FRAME_SCHEMA = "samllm.TrackFrame"
AGENTS_SCHEMA = "samllm.Agents"
LANES_SCHEMA = "samllm.Lanes"
# Per-frame fields live at the message level; everything else of the tracks row is per agent.
FRAME_LEVEL = ("recording_id", "frame", "t")
CHUNK_SIZE = 4 << 20
FRAMES_PER_SLICE = 1000


def _time_schema() -> dict:
    return {
        "type": "object",
        "properties": {"sec": {"type": "integer", "minimum": 0}, "nsec": {"type": "integer", "minimum": 0}},
        "required": ["sec", "nsec"],
    }


def track_frame_schema(columns: list[str]) -> dict:
    """JSON schema of a `/tracks` message for a recording holding `columns` of the tracks table."""
    agent_cols = [c for c in columns if c not in FRAME_LEVEL]
    row = schema.json_schema_for_rows(
        "tracks", agent_cols, "agent state", "One agent in one frame (map frame)."
    )
    row.pop("$schema")
    return {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": TRACK_FRAME_SCHEMA,
        "description": f"Every agent's state in one frame, unified schema v{schema.version()}. Units in field descriptions.",
        "type": "object",
        "properties": {
            "timestamp": _time_schema(),
            "recording_id": {"type": "string"},
            "frame": {"type": "integer"},
            "t": {"type": "number", "description": "Time since the recording's first frame [s]."},
            "agents": {"type": "array", "items": row},
        },
        "required": ["timestamp", "recording_id", "frame", "t", "agents"],
    }


def _table_schema(table: str, title: str, key: str) -> dict:
    cols = schema.field_names(table)
    row = schema.json_schema_for_rows(table, cols, table, schema.load()["tables"][table]["description"])
    row.pop("$schema")
    for f in schema.fields(table):
        if f["type"].startswith("list<"):
            row["properties"][f["name"]]["type"] = "array"
            row["properties"][f["name"]]["items"] = {"type": "number"}
    return {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": title,
        "type": "object",
        "properties": {"timestamp": _time_schema(), key: {"type": "array", "items": row}},
        "required": ["timestamp", key],
    }


def save_mcap(
    rec: Recording,
    path: Path,
    scene: bool = True,
    progress: Callable[[int], None] | None = None,
    extra: Callable[..., None] | None = None,
) -> Path:
    """Write `rec` to `path` atomically (temporary file, then rename).

    Args:
        rec: a validated recording.
        path: the output `.mcap` file.
        scene: also write the `/scene` channel (foxglove.SceneUpdate).
        progress: called with the number of frames written since the last call.
        extra: called as `extra(writer, register)` before finishing, to add more channels (replay).

    Returns:
        `path`.
    """
    path = Path(path)
    if path.is_dir():
        raise SamllmError(f"{path} is a folder; an MCAP file cannot replace it")
    with atomic_file(path) as tmp:
        write_mcap_file(rec, tmp, scene=scene, progress=progress, extra=extra)
    return path


def write_mcap_file(
    rec: Recording,
    path: Path,
    scene: bool = True,
    progress: Callable[[int], None] | None = None,
    extra: Callable[..., None] | None = None,
) -> None:
    """Write the MCAP of `rec` to the (temporary) file `path`, as `save_mcap` describes; not atomic itself."""
    from mcap.writer import CompressionType, IndexType, Writer

    with open(path, "wb") as fh:
        writer = Writer(
            fh,
            chunk_size=CHUNK_SIZE,
            compression=CompressionType.ZSTD,
            index_types=IndexType.ALL,
            enable_crcs=True,
            enable_data_crcs=True,
        )
        from samllm import __version__

        writer.start(profile="", library=f"samllm {__version__}")
        write_recording_channels(writer, rec, scene=scene, progress=progress)
        if extra is not None:
            extra(writer)
        writer.finish()


def time_origin_ns(rec: Recording) -> int:
    """The MCAP clock at the recording's t = 0 (ns): the source clock for ROS bags (meta time_origin_ns),
    0 (the Unix epoch) when the source has none (highD)."""
    value = rec.meta.get("time_origin_ns")
    return int(value) if value is not None else 0


def register_json_channel(writer, topic: str, schema_name: str, schema_json: str | dict) -> int:
    """Register a JSON channel with a JSON schema; returns the channel id."""
    data = schema_json if isinstance(schema_json, str) else json.dumps(schema_json)
    sid = writer.register_schema(name=schema_name, encoding="jsonschema", data=data.encode())
    return writer.register_channel(topic=topic, message_encoding="json", schema_id=sid)


def write_recording_channels(writer, rec: Recording, scene: bool = True, progress=None) -> None:
    """Write the recording's channels and metadata into an open MCAP writer."""
    tracks = rec.tracks
    columns = tracks.column_names
    meta_text = {k: json.dumps(v) for k, v in rec.meta.items()}
    writer.add_metadata("samllm.recording", meta_text)
    # Every value JSON (samllm.store.metadata), so readers json.loads each one.
    writer.add_metadata(
        "samllm.schema",
        encode_metadata(
            {
                "name": schema.SCHEMA_NAME,
                "version": schema.version(),
                "tracks_columns": columns,
                "time": "log_time = publish_time = message timestamp = time_origin_ns + t * 1e9 ns (t = s since the "
                "first frame; time_origin_ns: the source clock at t = 0, 0 when there is none)",
            }
        ),
    )
    for key, value in rec.extra_metadata.items():
        writer.add_metadata(key, encode_metadata({"value": value}))

    ch_tracks = register_json_channel(writer, "/tracks", TRACK_FRAME_SCHEMA, track_frame_schema(columns))
    ch_agents = register_json_channel(
        writer, "/agents", AGENTS_SCHEMA, _table_schema("agents", AGENTS_SCHEMA, "agents")
    )
    ch_lanes = register_json_channel(
        writer, "/lanes", LANES_SCHEMA, _table_schema("lanes", LANES_SCHEMA, "lanes")
    )
    ch_scene = (
        register_json_channel(writer, "/scene", "foxglove.SceneUpdate", foxglove.schema_text("SceneUpdate"))
        if scene
        else None
    )

    origin = time_origin_ns(rec)
    t0 = foxglove.time_json(origin)
    agents_json = json.dumps(rec.agents.to_pylist(), separators=(",", ":"))
    writer.add_message(ch_agents, origin, f'{{"timestamp":{t0},"agents":{agents_json}}}'.encode(), origin)
    lanes_json = json.dumps(rec.lanes.to_pylist(), separators=(",", ":"))
    writer.add_message(ch_lanes, origin, f'{{"timestamp":{t0},"lanes":{lanes_json}}}'.encode(), origin)

    frame = tracks.column("frame").to_numpy()
    starts = np.flatnonzero(np.r_[True, frame[1:] != frame[:-1]])
    ends = np.r_[starts[1:], len(frame)]
    rid = json.dumps(rec.recording_id)
    if scene:
        classes = dict(
            zip(
                rec.agents.column("agent_id").to_pylist(), rec.agents.column("class").to_pylist(), strict=True
            )
        )
        lane_tpl = foxglove.lane_entity_template(rec.lanes)
    # Work through the frames in slices so memory stays bounded whatever the recording's length.
    seq = 0
    for f0 in range(0, len(starts), FRAMES_PER_SLICE):
        f1 = min(f0 + FRAMES_PER_SLICE, len(starts))
        r0, r1 = int(starts[f0]), int(ends[f1 - 1])
        part = tracks.slice(r0, r1 - r0)
        t = part.column("t").to_numpy()
        ns = origin + np.round(t * 1e9).astype(np.int64)
        rows = json_objects(
            {c: json_values(part.column(c)) for c in columns if c not in FRAME_LEVEL}
        ).to_pylist()
        entities = foxglove.vehicle_entities(part, classes, ns).to_pylist() if scene else None
        local_starts = (starts[f0:f1] - r0).tolist()
        local_ends = (ends[f0:f1] - r0).tolist()
        for a, b in zip(local_starts, local_ends, strict=True):
            tns = int(ns[a])
            ts = foxglove.time_json(tns)
            msg = (
                f'{{"timestamp":{ts},"recording_id":{rid},"frame":{int(frame[r0 + a])},"t":{float(t[a])!r},'
                f'"agents":[{",".join(rows[a:b])}]}}'
            )
            writer.add_message(ch_tracks, tns, msg.encode(), tns, sequence=seq)
            if entities is not None:
                upd = (
                    f'{{"deletions":[{{"timestamp":{ts},"type":1,"id":""}}],"entities":['
                    f"{lane_tpl.replace('{{ts}}', ts)},{','.join(entities[a:b])}]}}"
                )
                writer.add_message(ch_scene, tns, upd.encode(), tns, sequence=seq)
            seq += 1
        if progress is not None:
            progress(f1 - f0)


def table_from_rows(table: str, rows: list[dict], columns: list[str]) -> pa.Table:
    """Arrow table of `table` from row dicts (the reader's inverse of the JSON rows)."""
    arrow = schema.arrow_schema(table, columns)
    return pa.Table.from_pydict({c: [r.get(c) for r in rows] for c in arrow.names}, schema=arrow)
