"""What to predict: the dataset's event samples, or every visible vehicle every N seconds (stream).

Predictor inputs never carry the future: `strip_future` removes every samples field the unified schema marks
`"future": true` (ground truth, labels, fits, answers), and stream
queries are built with `make_samples(..., with_future=False)`, which reads no row after the query time.
The ground truth is built separately (where the recording holds the future) and only joined to the
predictions afterwards, for the error figures.
"""

from __future__ import annotations

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc

from samllm import schema
from samllm.recording import Recording
from samllm.samples.build import build_recording_samples
from samllm.samples.config import SampleConfig
from samllm.samples.events import detect_lane_changes, first_change_after
from samllm.samples.make import make_samples
from samllm.samples.tracks import TrackIndex, to_target_frame


def strip_future(table: pa.Table) -> pa.Table:
    """The predictor's view of samples: every field marked `"future": true` in the samples table of
    schemas/unified.json removed (`schema.future_fields`), whatever its name."""
    future = schema.future_fields("samples")
    return table.select([c for c in table.column_names if c not in future])


def event_queries(rec: Recording, cfg: SampleConfig | None = None) -> tuple[pa.Table, pa.Table, dict]:
    """The dataset's samples of `rec` (lane-change insertion points and keep-lane samples).

    Returns:
        (inputs, truth, stats): inputs without future columns; truth with sample_id, intention and the
        full-rate ground truth (gt_t, gt_x, gt_y); the sampling stats.
    """
    table, stats = build_recording_samples(rec, cfg)
    truth = table.select(["sample_id", "intention", "gt_t", "gt_x", "gt_y"])
    return strip_future(table), truth, stats


def stream_times(rec: Recording, every: float, cfg: SampleConfig) -> tuple[np.ndarray, np.ndarray]:
    """(agent_id, t) for every agent at every multiple of `every` seconds at which it is visible with its
    full history; t on the recording clock (s)."""
    ag = rec.agents
    fps = rec.frame_rate
    f0 = float(rec.meta["first_frame"])
    t_first = (ag.column("first_frame").to_numpy() - f0) / fps + cfg.history_s
    t_last = (ag.column("last_frame").to_numpy() - f0) / fps
    eps = 1e-9
    k0 = np.ceil(t_first / every - eps).astype(np.int64)
    k1 = np.floor(t_last / every + eps).astype(np.int64)
    n = np.clip(k1 - k0 + 1, 0, None)
    ids = np.repeat(ag.column("agent_id").to_numpy(), n)
    starts = np.repeat(k0, n)
    offset = np.arange(n.sum()) - np.repeat(np.cumsum(n) - n, n)
    t = np.round((starts + offset) * every, 9)
    order = np.lexsort((ids, t))
    return ids[order], t[order]


def future_truth(index: TrackIndex, inputs: pa.Table, cfg: SampleConfig) -> pa.Table:
    """Ground truth of queries (sample_id, intention, gt_t, gt_x, gt_y), in each query's own target frame.

    The same definitions as `make_samples(with_future=True)` (full-rate positions over gap + (0, T_p], the
    intention of the first lane change in that window) without rebuilding the scene: only the future
    positions are read. Queries whose future leaves the track get nulls.
    """
    agent = inputs.column("agent_id").to_numpy()
    t = inputs.column("t_ins").to_numpy()
    apos, _known = index.agent_pos(agent)
    gt_t = cfg.gt_times(index.fps)
    fut, ok = index.interpolate(apos[:, None], t[:, None] + gt_t[None, :], ("x", "y"))
    ox, oy = inputs.column("origin_x").to_numpy()[:, None], inputs.column("origin_y").to_numpy()[:, None]
    fx, fy = to_target_frame(fut["x"], fut["y"], ox, oy, inputs.column("yaw").to_numpy()[:, None])
    valid = ok.all(axis=1)
    labels = first_change_after(detect_lane_changes(index), agent, t, t + cfg.gap_s + cfg.horizon_s).astype(
        np.int64
    )
    n, k = len(agent), len(gt_t)

    def lists(values: np.ndarray) -> pa.Array:
        offsets = pa.array(np.arange(n + 1, dtype=np.int32) * k)
        return pa.ListArray.from_arrays(offsets, pa.array(values.reshape(-1)), mask=pa.array(~valid))

    return pa.table(
        {
            "sample_id": inputs.column("sample_id"),
            "intention": pa.array(labels, pa.int8(), mask=~valid),
            "gt_t": lists(np.broadcast_to(gt_t, (n, k)).copy()),
            "gt_x": lists(fx),
            "gt_y": lists(fy),
        }
    )


def stream_queries(
    rec: Recording, every: float = 0.4, cfg: SampleConfig | None = None
) -> tuple[pa.Table, pa.Table, dict]:
    """Online queries: each visible vehicle every `every` s, built from the past only.

    Returns:
        (inputs, truth, stats): inputs are usable queries (no future read); truth holds the ground truth
        and the intention for the queries whose future lies inside the recording (others: nulls).
    """
    cfg = cfg or SampleConfig()
    ids, t = stream_times(rec, every, cfg)
    index = TrackIndex(rec)
    inputs = make_samples(rec, ids, t, with_future=False, config=cfg, kind="query", index=index)
    reasons = inputs.column("drop_reason")
    dropped = pc.value_counts(reasons.drop_null()).to_pylist()
    ok = pc.is_null(reasons)
    inputs = inputs.filter(ok)
    truth = future_truth(index, inputs, cfg)
    stats = {
        "queries": int(len(ids)),
        "usable": int(inputs.num_rows),
        "with_ground_truth": int(pc.sum(pc.is_valid(truth.column("gt_x"))).as_py() or 0),
        "dropped": {d["values"]: int(d["counts"]) for d in dropped},
    }
    return strip_future(inputs), truth, stats
