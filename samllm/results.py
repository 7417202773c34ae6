"""Results as a table: `load_predictions(path)` reads a replay MCAP (`samllm replay`, with or without
`--predictions-only`) or a predictions Parquet (`samllm predict`) into one Arrow table, a row per prediction.

Columns are those of the schema's `predictions` table (schemas/README.md: sample_id, predictor, intention,
probs, representation, sam_W/D/v0/dvx, points_x/y, traj_t/x/y in the target frame, thought, raw_text, tokens,
latency_s, parse_ok, parse_reason, attempts). A replay adds what it knows of each prediction: recording_id,
agent_id, t0 (s, recording clock), true_intention (null where the future is not in the recording) and the
target frame's origin_x/origin_y (m, map frame) and yaw (rad). The predictor's description (model, adapter
sha256, options) is in the table's schema metadata under b"samllm.predictor" (JSON).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pyarrow as pa

from samllm.errors import SourceError, SourceNotFound
from samllm.predictors.table import META_KEY

#: Columns a replay adds to the predictions table's.
REPLAY_COLUMNS = ("recording_id", "agent_id", "t0", "true_intention", "origin_x", "origin_y", "yaw")


def load_predictions(path: str | Path) -> pa.Table:
    """The predictions in `path` (a replay `.mcap` or a predictions `.parquet`) as an Arrow table.

    Raises:
        SourceError: no such file, not one samllm wrote, or a damaged one (the message names it).
    """
    path = Path(path)
    if not path.is_file():
        raise SourceNotFound("file not found", path)
    if path.suffix == ".mcap":
        return _from_replay(path)
    from samllm.predictors.table import read_predictions_table

    return read_predictions_table(path)


def _target_frame(traj: dict | None, frame: dict) -> tuple[list | None, list | None, list | None]:
    """A map-frame path as (t, x, y) in the target frame (x along yaw, y to the left), or Nones."""
    if not traj:
        return None, None, None
    dx = np.asarray(traj["x"], float) - frame["origin_x"]
    dy = np.asarray(traj["y"], float) - frame["origin_y"]
    c, s = np.cos(frame["yaw"]), np.sin(frame["yaw"])
    return list(traj["t"]), (c * dx + s * dy).round(6).tolist(), (-s * dx + c * dy).round(6).tolist()


def _from_replay(path: Path) -> pa.Table:
    from samllm import schema
    from samllm.evaluate.load import replay_predictions
    from samllm.store.channels import PREDICTION, REPLAY_METADATA

    meta, items = replay_predictions(path)
    rows: list[dict] = []
    for p in items:
        tf = p.get("target_frame")
        frame: dict = tf if isinstance(tf, dict) else {}
        t, x, y = _target_frame(p.get("trajectory"), frame)
        row = {k: v for k, v in p.items() if not isinstance(v, dict)}
        row.update(traj_t=t, traj_x=x, traj_y=y, **{k: frame.get(k) for k in ("origin_x", "origin_y", "yaw")})
        rows.append(row)
    names = [f["name"] for f in schema.fields("predictions")]
    columns = [*names, *REPLAY_COLUMNS]
    arrow = schema.arrow_schema("predictions", names)
    fields = [
        *arrow,
        pa.field("recording_id", pa.string()),
        pa.field("agent_id", pa.int64()),
        pa.field("t0", pa.float64()),
        pa.field("true_intention", pa.int8()),
        pa.field("origin_x", pa.float64()),
        pa.field("origin_y", pa.float64()),
        pa.field("yaw", pa.float64()),
    ]
    try:
        table = pa.Table.from_pydict({c: [r.get(c) for r in rows] for c in columns}, schema=pa.schema(fields))
    except (pa.ArrowException, TypeError, OverflowError) as exc:
        raise SourceError(f"{PREDICTION.topic}: predictions not in samllm's layout ({exc})", path) from None
    from samllm.store.metadata import decode

    desc = json.dumps(decode(meta[REPLAY_METADATA]), default=str)  # predictor, model, adapter_sha256, ...
    return table.replace_schema_metadata({META_KEY: desc.encode()})
