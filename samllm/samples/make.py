"""`make_samples`: scene features, history and (optionally) ground truth for arbitrary (agent, time) pairs.

Event samples, keep-lane samples and the stream replay's queries all go through this one function, so a
prompt built at replay time is built exactly like a training prompt.
"""

from __future__ import annotations

import numpy as np
import pyarrow as pa

from samllm import schema
from samllm.recording import Recording
from samllm.samples.config import SampleConfig
from samllm.samples.events import LaneChanges, detect_lane_changes, first_change_after
from samllm.samples.neighbours import neighbour_slots
from samllm.samples.slots import SLOTS, slot_column
from samllm.samples.tracks import TrackIndex, rotate_to_target, to_target_frame

F64 = pa.float64()
LIST = pa.list_(pa.float64())


def lane_position(lane: np.ndarray, num_lanes: np.ndarray) -> np.ndarray:
    """'rightmost' (lane 1), 'leftmost' (lane n), 'middle', 'only' (one lane) or None (no lane)."""
    out = np.where(lane == 1, "rightmost", np.where(lane == num_lanes, "leftmost", "middle")).astype(object)
    out[num_lanes == 1] = "only"
    out[lane <= 0] = None
    return out


def _list_array(values: np.ndarray, valid: np.ndarray) -> pa.Array:
    """[n, k] float array -> list<float64> column, null where not valid."""
    n, k = values.shape
    offsets = pa.array(np.arange(n + 1, dtype=np.int32) * k)
    arr = pa.ListArray.from_arrays(offsets, pa.array(values.reshape(-1), F64))
    if valid.all():
        return arr
    return pa.ListArray.from_arrays(offsets, pa.array(values.reshape(-1), F64), mask=pa.array(~valid))


def make_samples(
    rec: Recording,
    agent_ids: np.ndarray,
    t: np.ndarray,
    with_future: bool,
    config: SampleConfig | None = None,
    intention: np.ndarray | None = None,
    kind: str | np.ndarray = "query",
    index: TrackIndex | None = None,
    events: LaneChanges | None = None,
) -> pa.Table:
    """Samples for the targets `agent_ids` at reference times `t` (s, recording clock).

    The reference time is the last observation: history points at t + config.history_times(), target
    frame at the target's position at t (see samllm.samples.tracks). With `with_future=False` each t is
    first moved back to the frame at or before it and no row after that frame is read: no ground truth,
    no intention label. With `with_future=True` the ground truth covers t + gap + (0, T_p] at the frame
    rate and at the answer points, and the intention is `intention` or else derived from the first lane
    change within the horizon.

    Args:
        rec: the recording.
        agent_ids, t: one target and time per sample.
        with_future: read the future (training, evaluation) or not (online prediction).
        config: windows (SampleConfig defaults).
        intention: labels to use (0 keep, 1 left, 2 right), with_future only.
        kind: "lane_change", "keep" or "query", one for all or per sample.
        index, events: precomputed TrackIndex / lane changes of `rec` (built when None).

    Returns:
        One row per input pair with the `samples` table's scene and ground-truth columns (no split,
        texts or SAM fit) plus `drop_reason` (null when the sample is usable: unknown_agent, off_lane,
        history_outside_track, horizon_outside_track).
    """
    cfg = config or SampleConfig()
    index = index or TrackIndex(rec)
    agent_ids = np.asarray(agent_ids, dtype=np.int64)
    t = np.asarray(t, dtype=np.float64)
    n = len(agent_ids)
    fps = index.fps
    ref_frame = np.floor(index.frame_of(t)).astype(np.int64)
    if not with_future:
        t = index.time_of(ref_frame)  # snap back to a frame: nothing after it is read
    apos, known = index.agent_pos(agent_ids)
    reason: np.ndarray = np.full(n, None, dtype=object)
    reason[~known] = "unknown_agent"

    ref_row, ref_found = index.rows(apos, ref_frame)
    cw = index.agent_dir[apos]
    lane = np.where(ref_found, index.lane[ref_row], 0)
    reason[(reason == None) & (lane == 0)] = "off_lane"  # noqa: E711 (object array)

    now, now_ok = index.interpolate(apos, t)
    hist_dt = cfg.history_times()
    hist, hist_ok = index.interpolate(apos[:, None], t[:, None] + hist_dt[None, :], ("x", "y"))
    reason[(reason == None) & ~(hist_ok.all(axis=1) & now_ok)] = "history_outside_track"  # noqa: E711
    yaw = index.lanes.yaw(cw, now["x"])
    ox, oy = now["x"][:, None], now["y"][:, None]
    hx, hy = to_target_frame(hist["x"], hist["y"], ox, oy, yaw[:, None])
    vx, vy = rotate_to_target(now["vx"], now["vy"], yaw)
    ax, ay = rotate_to_target(now["ax"], now["ay"], yaw)
    num_lanes = np.array([index.lanes.num_lanes.get(int(c), 0) for c in cw], dtype=np.int64)
    nb = neighbour_slots(index, agent_ids, ref_frame, yaw, cfg.neighbour_range_m)

    cols: dict[str, pa.Array] = {
        "sample_id": pa.array(
            [f"{rec.recording_id}_{a}_{int(round(tt * 1000))}" for a, tt in zip(agent_ids, t, strict=True)]
        ),
        "recording_id": pa.array([rec.recording_id] * n, pa.string()),
        "agent_id": pa.array(agent_ids),
        "t_ins": pa.array(t),
        "frame": pa.array(ref_frame, pa.int32()),
        "kind": pa.array(np.broadcast_to(np.asarray(kind, dtype=object), (n,)).tolist(), pa.string()),
    }
    gt_valid: np.ndarray = np.zeros(n, dtype=bool)
    labels = np.full(n, -1, dtype=np.int64)
    gt_cols: dict[str, pa.Array] = {}
    if with_future:
        gt_t = cfg.gt_times(fps)
        a4, a20 = cfg.answer_times(cfg.answer_points), cfg.answer_times(cfg.answer_points_20)
        all_t = np.concatenate([gt_t, a4, a20])
        fut, fut_ok = index.interpolate(apos[:, None], t[:, None] + all_t[None, :], ("x", "y"))
        fx, fy = to_target_frame(fut["x"], fut["y"], ox, oy, yaw[:, None])
        gt_valid = np.asarray(fut_ok.all(axis=1), dtype=bool)
        reason[(reason == None) & ~gt_valid] = "horizon_outside_track"  # noqa: E711
        ng, n4 = len(gt_t), len(a4)
        gt_valid &= reason == None  # noqa: E711
        gt_cols = {
            "gt_t": _list_array(np.broadcast_to(gt_t, (n, ng)).copy(), gt_valid),
            "gt_x": _list_array(fx[:, :ng], gt_valid),
            "gt_y": _list_array(fy[:, :ng], gt_valid),
            "ans4_x": _list_array(fx[:, ng : ng + n4], gt_valid),
            "ans4_y": _list_array(fy[:, ng : ng + n4], gt_valid),
            "ans20_x": _list_array(fx[:, ng + n4 :], gt_valid),
            "ans20_y": _list_array(fy[:, ng + n4 :], gt_valid),
        }
        if intention is not None:
            labels = np.asarray(intention, dtype=np.int64)
        else:
            events = events if events is not None else detect_lane_changes(index)
            labels = first_change_after(events, agent_ids, t, t + cfg.gap_s + cfg.horizon_s).astype(np.int64)
    ok = reason == None  # noqa: E711
    cols["intention"] = pa.array(labels, pa.int8(), mask=(labels < 0) | ~ok)
    cols["carriageway"] = pa.array(cw, pa.int8())
    cols["lane_id"] = pa.array(lane, pa.int16(), mask=lane == 0)
    cols["num_lanes"] = pa.array(num_lanes, pa.int16())
    cols["lane_position"] = pa.array(lane_position(lane, num_lanes).tolist(), pa.string())
    cols["class"] = pa.array(index.agent_class[apos].tolist(), pa.string())
    cols["length"] = pa.array(index.agent_length[apos])
    cols["width"] = pa.array(index.agent_width[apos])
    for name, v in (
        ("origin_x", now["x"]),
        ("origin_y", now["y"]),
        ("yaw", yaw),
        ("vx", vx),
        ("vy", vy),
        ("ax", ax),
        ("ay", ay),
    ):
        cols[name] = pa.array(np.where(ok, v, np.nan), F64, mask=~ok)
    cols["hist_t"] = _list_array(np.broadcast_to(hist_dt, (n, len(hist_dt))).copy(), ok)
    cols["hist_x"] = _list_array(hx, ok)
    cols["hist_y"] = _list_array(hy, ok)
    for slot in SLOTS:
        ids = nb[f"{slot}_id"]
        has = (ids >= 0) & ok
        cols[slot_column(slot, "id")] = pa.array(ids, pa.int64(), mask=~has)
        cols[slot_column(slot, "class")] = pa.array(nb[f"{slot}_class"].tolist(), pa.string(), mask=~has)
        for fld in ("vx", "dx", "dy", "gap"):
            cols[slot_column(slot, fld)] = pa.array(nb[f"{slot}_{fld}"], F64, mask=~has)
    cols.update(gt_cols)
    cols["drop_reason"] = pa.array(reason.tolist(), pa.string())
    return _typed(cols)


def _typed(cols: dict[str, pa.Array]) -> pa.Table:
    """The columns with the schema's types, so tables of any length (zero rows too) concatenate."""
    types = {f.name: f.type for f in schema.arrow_schema("samples", list(cols))}
    return pa.table({name: arr.cast(types[name]) if name in types else arr for name, arr in cols.items()})
