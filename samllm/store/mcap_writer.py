"""Write a unified Recording as an MCAP file that Foxglove-like tools open directly.

The channels are declared in `samllm.store.channels` (RECORDING_CHANNELS): `/tracks` (samllm.TrackFrame,
one message per frame with every agent's state, lossless), `/agents` and `/lanes` (one message at t = 0),
`/scene` (foxglove.SceneUpdate per frame). Metadata records: `samllm.recording` (the recordings row) and
`samllm.schema`. Writer settings: `samllm.store.mcap_face.open_writer`. log_time = publish_time = every
message's own timestamp = time_origin_ns + t in ns.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pyarrow as pa

from samllm import foxglove, schema
from samllm.errors import SamllmError
from samllm.json_rows import json_objects, json_values
from samllm.recording import Recording
from samllm.store import channels
from samllm.store.atomic import atomic_file
from samllm.store.channel_schemas import FRAME_LEVEL
from samllm.store.mcap_face import open_writer
from samllm.store.metadata import encode as encode_metadata

__all__ = ["FRAME_LEVEL", "save_mcap", "table_from_rows", "write_recording_channels"]
FRAMES_PER_SLICE = 1000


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
    with open_writer(Path(path)) as writer:
        write_recording_channels(writer, rec, scene=scene, progress=progress)
        if extra is not None:
            extra(writer)


def time_origin_ns(rec: Recording) -> int:
    """The MCAP clock at the recording's t = 0 (ns): the source clock for ROS bags (meta time_origin_ns),
    0 (the Unix epoch) when the source has none (highD)."""
    value = rec.meta.get("time_origin_ns")
    return int(value) if value is not None else 0


def write_recording_channels(writer, rec: Recording, scene: bool = True, progress=None) -> None:
    """Write the recording's channels (`channels.RECORDING_CHANNELS`; `/scene` only with `scene`) and
    metadata into an open MCAP writer (anything with mcap Writer's methods)."""
    _write_metadata(writer, rec)
    tracks = channels.TRACKS.register(writer, columns=rec.tracks.column_names)
    agents = channels.AGENTS.register(writer)
    lanes = channels.LANES.register(writer)
    scene_ch = channels.SCENE.register(writer) if scene else None
    origin = time_origin_ns(rec)
    t0 = foxglove.time_json(origin)
    agents_json = json.dumps(rec.agents.to_pylist(), separators=(",", ":"))
    agents.write(origin, f'{{"timestamp":{t0},"agents":{agents_json}}}')
    lanes_json = json.dumps(rec.lanes.to_pylist(), separators=(",", ":"))
    lanes.write(origin, f'{{"timestamp":{t0},"lanes":{lanes_json}}}')
    _write_frames(rec, origin, tracks, scene_ch, progress)


def _write_metadata(writer, rec: Recording) -> None:
    """The recordings row, the schema record and the recording's extra records; every value JSON text
    (samllm.store.metadata), so readers json.loads each one."""
    writer.add_metadata(channels.RECORDING_METADATA, {k: json.dumps(v) for k, v in rec.meta.items()})
    time_rule = (
        "log_time = publish_time = message timestamp = time_origin_ns + t * 1e9 ns (t = s since the "
        "first frame; time_origin_ns: the source clock at t = 0, 0 when there is none)"
    )
    record = {
        "name": schema.SCHEMA_NAME,
        "version": schema.version(),
        "tracks_columns": rec.tracks.column_names,
        "time": time_rule,
    }
    writer.add_metadata(channels.SCHEMA_METADATA, encode_metadata(record))
    for key, value in rec.extra_metadata.items():
        writer.add_metadata(key, encode_metadata({"value": value}))


def _write_frames(rec: Recording, origin: int, tracks_ch, scene_ch, progress) -> None:
    """One `/tracks` message (and one `/scene` update when `scene_ch`) per frame, at time_origin_ns + t."""
    tracks = rec.tracks
    columns = tracks.column_names
    frame = tracks.column("frame").to_numpy()
    starts = np.flatnonzero(np.r_[True, frame[1:] != frame[:-1]])
    ends = np.r_[starts[1:], len(frame)]
    rid = json.dumps(rec.recording_id)
    if scene_ch is not None:
        agent_ids = rec.agents.column("agent_id").to_pylist()
        classes = dict(zip(agent_ids, rec.agents.column("class").to_pylist(), strict=True))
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
        entities = foxglove.vehicle_entities(part, classes, ns).to_pylist() if scene_ch is not None else None
        local_starts = (starts[f0:f1] - r0).tolist()
        local_ends = (ends[f0:f1] - r0).tolist()
        for a, b in zip(local_starts, local_ends, strict=True):
            tns = int(ns[a])
            ts = foxglove.time_json(tns)
            msg = (
                f'{{"timestamp":{ts},"recording_id":{rid},"frame":{int(frame[r0 + a])},"t":{float(t[a])!r},'
                f'"agents":[{",".join(rows[a:b])}]}}'
            )
            tracks_ch.write(tns, msg, sequence=seq)
            if entities is not None:
                # Each frame replaces the whole scene: delete every entity, then the lanes and vehicles.
                body = f"{lane_tpl.replace('{{ts}}', ts)},{','.join(entities[a:b])}"
                scene_ch.write(tns, foxglove.scene_update_text(body, delete_all_at=ts), sequence=seq)
            seq += 1
        if progress is not None:
            progress(f1 - f0)


def table_from_rows(table: str, rows: list[dict], columns: list[str]) -> pa.Table:
    """Arrow table of `table` from row dicts (the reader's inverse of the JSON rows)."""
    arrow = schema.arrow_schema(table, columns)
    return pa.Table.from_pydict({c: [r.get(c) for r in rows] for c in arrow.names}, schema=arrow)
