"""Read a samllm MCAP file back into a unified Recording, validating CRCs and the schema."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pyarrow as pa

from samllm import schema
from samllm.errors import SourceError
from samllm.recording import Recording
from samllm.store.mcap_writer import FRAME_LEVEL


def open_reader(fh):
    """An MCAP reader that checks chunk CRCs (the Python reader returns corrupted data silently otherwise)."""
    from mcap.reader import make_reader

    return make_reader(fh, validate_crcs=True)


def read_mcap(path: Path) -> Recording:
    """Load a recording written by `save_mcap`.

    Raises:
        SourceError: not an MCAP file, a CRC mismatch, missing samllm channels/metadata, schema mismatch.
    """
    path = Path(path)
    if not path.is_file():
        raise SourceError("file not found", path)
    try:
        with open(path, "rb") as fh:
            reader = open_reader(fh)
            meta_records = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
            if "samllm.recording" not in meta_records:
                raise SourceError("not a samllm recording: no 'samllm.recording' metadata record", path)
            sch = meta_records.get("samllm.schema", {})
            version = int(sch.get("version", "0"))
            if version != schema.version():
                raise SourceError(
                    f"written with unified schema v{version}, this samllm reads v{schema.version()}", path
                )
            columns = json.loads(sch["tracks_columns"])
            agent_cols = [c for c in columns if c not in FRAME_LEVEL]
            rows: list[dict] = []
            frames: list[int] = []
            counts: list[int] = []
            ts: list[float] = []
            agents_rows = lanes_rows = None
            for _schema, channel, message in reader.iter_messages(topics=["/tracks", "/agents", "/lanes"]):
                msg = json.loads(message.data)
                if channel.topic == "/tracks":
                    got = msg["agents"]
                    rows.extend(got)
                    frames.append(msg["frame"])
                    ts.append(msg["t"])
                    counts.append(len(got))
                elif channel.topic == "/agents":
                    agents_rows = msg["agents"]
                else:
                    lanes_rows = msg["lanes"]
    except SourceError:
        raise
    except Exception as exc:  # the mcap library raises several unrelated types for damaged files
        raise SourceError(f"cannot read MCAP file ({type(exc).__name__}: {exc})", path) from None
    if agents_rows is None or lanes_rows is None:
        raise SourceError("missing /agents or /lanes channel", path)
    meta = {k: json.loads(v) for k, v in meta_records["samllm.recording"].items()}
    n = np.asarray(counts, dtype=np.int64)
    data = {c: [r.get(c) for r in rows] for c in agent_cols}
    data["recording_id"] = [meta["recording_id"]] * len(rows)
    data["frame"] = np.repeat(np.asarray(frames, dtype=np.int32), n)
    data["t"] = np.repeat(np.asarray(ts, dtype=np.float64), n)
    arrow = schema.arrow_schema("tracks", columns)
    tracks = pa.Table.from_pydict({c: data[c] for c in arrow.names}, schema=arrow)
    agents = pa.Table.from_pylist(agents_rows, schema=schema.arrow_schema("agents"))
    lanes = pa.Table.from_pylist(lanes_rows, schema=schema.arrow_schema("lanes"))
    extra = {k[len("") :]: v["value"] for k, v in meta_records.items() if k not in ("samllm.recording", "samllm.schema") and "value" in v}
    try:
        return Recording(meta, tracks, agents, lanes, extra).validated(str(path))
    except Exception as exc:
        raise SourceError(str(exc), path) from None
