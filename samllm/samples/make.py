"""`make_samples`: scene features, history and (optionally) ground truth for arbitrary (agent, time) pairs.

Event samples, keep-lane samples and the stream replay's queries all go through this one function, so a
prompt built at replay time is built exactly like a training prompt.
"""

from __future__ import annotations

from dataclasses import dataclass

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


@dataclass
class _Targets:
    """Each sample's target at its reference time: arrays of length n, positions in the world frame (m),
    history in the target frame (m), velocities and accelerations rotated to it (m/s, m/s^2)."""

    t: np.ndarray  # reference times (s), snapped back to a frame without the future
    ref_frame: np.ndarray
    apos: np.ndarray  # dense index into the agents table
    reason: np.ndarray  # drop reason or None, object array (updated by _future_columns)
    cw: np.ndarray
    lane: np.ndarray  # 0: off lane
    num_lanes: np.ndarray
    now: dict[str, np.ndarray]  # interpolated x, y, vx, vy, ax, ay at t
    yaw: np.ndarray  # target frame heading (rad)
    hist_dt: np.ndarray
    hx: np.ndarray
    hy: np.ndarray
    rotated: dict[str, np.ndarray]  # vx, vy, ax, ay in the target frame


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
    tg = _targets(index, agent_ids, np.asarray(t, dtype=np.float64), with_future, cfg)
    nb = neighbour_slots(index, agent_ids, tg.ref_frame, tg.yaw, cfg.neighbour_range_m)
    labels = np.full(len(agent_ids), -1, dtype=np.int64)
    gt_cols: dict[str, pa.Array] = {}
    if with_future:
        gt_cols = _future_columns(index, tg, cfg)
        if intention is not None:
            labels = np.asarray(intention, dtype=np.int64)
        else:
            events = events if events is not None else detect_lane_changes(index)
            horizon_end = tg.t + cfg.gap_s + cfg.horizon_s
            labels = first_change_after(events, agent_ids, tg.t, horizon_end).astype(np.int64)
    ok = tg.reason == None  # noqa: E711 (object array)
    cols = _id_columns(rec.recording_id, agent_ids, tg, kind)
    cols["intention"] = pa.array(labels, pa.int8(), mask=(labels < 0) | ~ok)
    cols.update(_target_columns(index, tg, ok))
    cols.update(_neighbour_columns(nb, ok))
    cols.update(gt_cols)
    cols["drop_reason"] = pa.array(tg.reason.tolist(), pa.string())
    return _typed(cols)


def _id_columns(
    recording_id: str, agent_ids: np.ndarray, tg: _Targets, kind: str | np.ndarray
) -> dict[str, pa.Array]:
    """sample_id ('<recording>_<agent>_<t in ms>'), recording, agent, time, frame and kind."""
    n = len(agent_ids)
    return {
        "sample_id": pa.array(
            [f"{recording_id}_{a}_{int(round(tt * 1000))}" for a, tt in zip(agent_ids, tg.t, strict=True)]
        ),
        "recording_id": pa.array([recording_id] * n, pa.string()),
        "agent_id": pa.array(agent_ids),
        "t_ins": pa.array(tg.t),
        "frame": pa.array(tg.ref_frame, pa.int32()),
        "kind": pa.array(np.broadcast_to(np.asarray(kind, dtype=object), (n,)).tolist(), pa.string()),
    }


def _targets(
    index: TrackIndex, agent_ids: np.ndarray, t: np.ndarray, with_future: bool, cfg: SampleConfig
) -> _Targets:
    """The targets' state at `t` and the drop reasons found so far (unknown agent, off lane, history)."""
    ref_frame = np.floor(index.frame_of(t)).astype(np.int64)
    if not with_future:
        t = index.time_of(ref_frame)  # snap back to a frame: nothing after it is read
    apos, known = index.agent_pos(agent_ids)
    reason: np.ndarray = np.full(len(agent_ids), None, dtype=object)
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
    hx, hy = to_target_frame(hist["x"], hist["y"], now["x"][:, None], now["y"][:, None], yaw[:, None])
    vx, vy = rotate_to_target(now["vx"], now["vy"], yaw)
    ax, ay = rotate_to_target(now["ax"], now["ay"], yaw)
    num_lanes = np.array([index.lanes.num_lanes.get(int(c), 0) for c in cw], dtype=np.int64)
    return _Targets(
        t=t,
        ref_frame=ref_frame,
        apos=apos,
        reason=reason,
        cw=cw,
        lane=lane,
        num_lanes=num_lanes,
        now=now,
        yaw=yaw,
        hist_dt=hist_dt,
        hx=hx,
        hy=hy,
        rotated={"vx": vx, "vy": vy, "ax": ax, "ay": ay},
    )


def _future_columns(index: TrackIndex, tg: _Targets, cfg: SampleConfig) -> dict[str, pa.Array]:
    """Ground truth in the target frame at the frame rate and at the answer points; marks
    `horizon_outside_track` in tg.reason. Lists are null where the sample is dropped."""
    n = len(tg.t)
    gt_t = cfg.gt_times(index.fps)
    a4, a20 = cfg.answer_times(cfg.answer_points), cfg.answer_times(cfg.answer_points_20)
    all_t = np.concatenate([gt_t, a4, a20])
    fut, fut_ok = index.interpolate(tg.apos[:, None], tg.t[:, None] + all_t[None, :], ("x", "y"))
    ox, oy = tg.now["x"][:, None], tg.now["y"][:, None]
    fx, fy = to_target_frame(fut["x"], fut["y"], ox, oy, tg.yaw[:, None])
    gt_valid = np.asarray(fut_ok.all(axis=1), dtype=bool)
    tg.reason[(tg.reason == None) & ~gt_valid] = "horizon_outside_track"  # noqa: E711
    ng, n4 = len(gt_t), len(a4)
    gt_valid &= tg.reason == None  # noqa: E711
    return {
        "gt_t": _list_array(np.broadcast_to(gt_t, (n, ng)).copy(), gt_valid),
        "gt_x": _list_array(fx[:, :ng], gt_valid),
        "gt_y": _list_array(fy[:, :ng], gt_valid),
        "ans4_x": _list_array(fx[:, ng : ng + n4], gt_valid),
        "ans4_y": _list_array(fy[:, ng : ng + n4], gt_valid),
        "ans20_x": _list_array(fx[:, ng + n4 :], gt_valid),
        "ans20_y": _list_array(fy[:, ng + n4 :], gt_valid),
    }


def _target_columns(index: TrackIndex, tg: _Targets, ok: np.ndarray) -> dict[str, pa.Array]:
    """The target's lane, class, size, state at t and history; state and history null where not ok."""
    cols: dict[str, pa.Array] = {
        "carriageway": pa.array(tg.cw, pa.int8()),
        "lane_id": pa.array(tg.lane, pa.int16(), mask=tg.lane == 0),
        "num_lanes": pa.array(tg.num_lanes, pa.int16()),
        "lane_position": pa.array(lane_position(tg.lane, tg.num_lanes).tolist(), pa.string()),
        "class": pa.array(index.agent_class[tg.apos].tolist(), pa.string()),
        "length": pa.array(index.agent_length[tg.apos]),
        "width": pa.array(index.agent_width[tg.apos]),
    }
    state = {"origin_x": tg.now["x"], "origin_y": tg.now["y"], "yaw": tg.yaw, **tg.rotated}
    for name, v in state.items():
        cols[name] = pa.array(np.where(ok, v, np.nan), F64, mask=~ok)
    cols["hist_t"] = _list_array(np.broadcast_to(tg.hist_dt, (len(ok), len(tg.hist_dt))).copy(), ok)
    cols["hist_x"] = _list_array(tg.hx, ok)
    cols["hist_y"] = _list_array(tg.hy, ok)
    return cols


def _neighbour_columns(nb: dict[str, np.ndarray], ok: np.ndarray) -> dict[str, pa.Array]:
    """Each neighbour slot's id, class, vx, dx, dy and gap; null where the slot is empty or not ok."""
    cols: dict[str, pa.Array] = {}
    for slot in SLOTS:
        ids = nb[f"{slot}_id"]
        has = (ids >= 0) & ok
        cols[slot_column(slot, "id")] = pa.array(ids, pa.int64(), mask=~has)
        cols[slot_column(slot, "class")] = pa.array(nb[f"{slot}_class"].tolist(), pa.string(), mask=~has)
        for fld in ("vx", "dx", "dy", "gap"):
            cols[slot_column(slot, fld)] = pa.array(nb[f"{slot}_{fld}"], F64, mask=~has)
    return cols


def _typed(cols: dict[str, pa.Array]) -> pa.Table:
    """The columns with the schema's types, so tables of any length (zero rows too) concatenate."""
    types = {f.name: f.type for f in schema.arrow_schema("samples", list(cols))}
    return pa.table({name: arr.cast(types[name]) if name in types else arr for name, arr in cols.items()})
