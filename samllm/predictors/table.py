"""Predictions <-> the "predictions" Parquet table of schemas/unified.json."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from samllm import schema
from samllm.errors import SourceError
from samllm.predictors.base import Prediction
from samllm.vocab import SAM_PARAMS

META_KEY = b"samllm.predictor"


def predictions_table(preds: list[Prediction], predictor: str, describe: dict | None = None) -> pa.Table:
    """A conformed "predictions" table; `describe` goes into the file metadata as JSON."""

    def sam(p: Prediction, k: str):
        return None if p.sam_params is None else float(p.sam_params[k])

    def pts(p: Prediction, j: int):
        return None if p.points is None else np.asarray(p.points, float)[:, j].tolist()

    cols = {
        "sample_id": [p.sample_id for p in preds],
        "predictor": [predictor] * len(preds),
        "intention": pa.array([p.intention for p in preds], pa.int8()),
        "probs": pa.array(
            [None if p.probs is None else list(map(float, p.probs)) for p in preds], pa.list_(pa.float64())
        ),
        "representation": [p.representation for p in preds],
        **{f"sam_{k}": pa.array([sam(p, k) for p in preds], pa.float64()) for k in SAM_PARAMS},
        "points_x": pa.array([pts(p, 0) for p in preds], pa.list_(pa.float64())),
        "points_y": pa.array([pts(p, 1) for p in preds], pa.list_(pa.float64())),
        "traj_t": [np.asarray(p.traj_t, float).tolist() for p in preds],
        "traj_x": [np.asarray(p.traj_xy, float)[:, 0].tolist() for p in preds],
        "traj_y": [np.asarray(p.traj_xy, float)[:, 1].tolist() for p in preds],
        "thought": pa.array([p.thought for p in preds], pa.string()),
        "raw_text": pa.array([p.raw_text for p in preds], pa.string()),
        "tokens": pa.array([int(p.tokens) for p in preds], pa.int32()),
        "latency_s": [float(p.latency_s) for p in preds],
        "parse_ok": [bool(p.parse_ok) for p in preds],
        "parse_reason": pa.array([p.parse_reason for p in preds], pa.string()),
        "attempts": pa.array([int(p.attempts) for p in preds], pa.int8()),
    }
    table = schema.conform("predictions", pa.table(cols))
    meta = dict(table.schema.metadata or {})
    meta[META_KEY] = json.dumps(describe or {"predictor": predictor}, default=str).encode()
    return table.replace_schema_metadata(meta)


def write_predictions(
    path: str | Path, preds: list[Prediction], predictor: str, describe: dict | None = None
) -> Path:
    """Write the table to `path` (a unique temporary file, then rename: concurrent runs to one path each
    leave a whole table, the last one wins)."""
    from samllm.store.atomic import atomic_file

    path = Path(path)
    with atomic_file(path) as tmp:
        pq.write_table(predictions_table(preds, predictor, describe), tmp, compression="zstd")
    return path


def read_predictions_table(path: str | Path) -> pa.Table:
    """The predictions Parquet at `path` as it is (the predictor's description in its schema metadata).

    Raises:
        SourceError: not a Parquet file, or not a predictions table.
    """
    try:
        table = pq.read_table(path)
    except (OSError, pa.ArrowException) as exc:
        raise SourceError(
            f"not a predictions table written by `samllm predict` ({str(exc)[:200]})", path
        ) from None
    if "sample_id" not in table.column_names or "intention" not in table.column_names:
        raise SourceError("not a predictions table (no sample_id / intention columns)", path)
    return table


def read_predictions(path: str | Path) -> tuple[list[Prediction], dict]:
    """(predictions, the predictor's describe() dict) from a predictions Parquet file."""
    table = read_predictions_table(path)
    desc = json.loads((table.schema.metadata or {}).get(META_KEY, b"{}"))
    out = []
    for r in table.to_pylist():
        sam_params = None if r["sam_W"] is None else {k: r[f"sam_{k}"] for k in SAM_PARAMS}
        points = None if r["points_x"] is None else np.column_stack([r["points_x"], r["points_y"]])
        out.append(
            Prediction(
                sample_id=r["sample_id"],
                intention=r["intention"],
                probs=r["probs"],
                representation=r["representation"],
                sam_params=sam_params,
                points=points,
                traj_t=np.asarray(r["traj_t"]),
                traj_xy=np.column_stack([r["traj_x"], r["traj_y"]]),
                thought=r["thought"],
                raw_text=r["raw_text"],
                tokens=r["tokens"],
                latency_s=r["latency_s"],
                parse_ok=r["parse_ok"],
                parse_reason=r["parse_reason"],
                attempts=r["attempts"],
            )
        )
    return out, desc
