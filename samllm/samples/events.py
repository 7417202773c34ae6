"""Lane-change events: where tracks.lane_id changes, with the boundary-crossing time interpolated.

Between the last frame k in the old lane and the first frame k+1 in the new one, the signed lateral
offset of the vehicle centre from the marking between the two lanes, f = y - y_marking(x), changes sign;
the insertion time is t_ins = t_k + f_k / (f_k - f_{k+1}) · (t_{k+1} - t_k). Lane ids grow to the driver's
left on every carriageway, so a +1 change is a left lane change (intention 1) and -1 a right one (2),
whatever the driving direction.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from samllm.samples.tracks import TrackIndex

LEFT, RIGHT = 1, 2


@dataclass
class LaneChanges:
    """Detected events (arrays of equal length) and how many lane-id changes were not events.

    Attributes:
        agent_id: the vehicle.
        t_ins: boundary-crossing time (s, recording clock).
        intention: 1 left, 2 right.
        from_lane, to_lane: lane ids before and after.
        frame_before: last frame in the old lane.
        dropped: reason -> count (multi_lane_jump: lane id changed by more than one between frames).
    """

    agent_id: np.ndarray
    t_ins: np.ndarray
    intention: np.ndarray
    from_lane: np.ndarray
    to_lane: np.ndarray
    frame_before: np.ndarray
    dropped: dict[str, int]

    def __len__(self) -> int:
        return len(self.agent_id)


def detect_lane_changes(index: TrackIndex) -> LaneChanges:
    """All single-lane changes of every vehicle between consecutive frames with a lane on both sides."""
    a, f, lane = index.agent, index.frame, index.lane
    consecutive = (a[1:] == a[:-1]) & (f[1:] == f[:-1] + 1)
    changed = consecutive & (lane[1:] != 0) & (lane[:-1] != 0) & (lane[1:] != lane[:-1])
    k = np.flatnonzero(changed)  # row k -> k + 1 is a change
    step = lane[k + 1] - lane[k]
    jump = np.abs(step) != 1
    dropped = {"multi_lane_jump": int(jump.sum())}
    k, step = k[~jump], step[~jump]
    apos, _ = index.agent_pos(a[k])
    cw = index.agent_dir[apos]
    xs, ys = index.cols["x"], index.cols["y"]
    f_k = np.zeros(len(k))
    f_k1 = np.zeros(len(k))
    for c in np.unique(cw):
        for lane_from in np.unique(lane[k][cw == c]):
            for s in (1, -1):
                sel = (cw == c) & (lane[k] == lane_from) & (step == s)
                if not sel.any():
                    continue
                side = "left" if s > 0 else "right"
                rk, rk1 = k[sel], k[sel] + 1
                f_k[sel] = ys[rk] - index.lanes.marking_y(int(c), int(lane_from), side, xs[rk])
                f_k1[sel] = ys[rk1] - index.lanes.marking_y(int(c), int(lane_from), side, xs[rk1])
    denom = f_k - f_k1
    alpha = np.clip(np.where(np.abs(denom) > 1e-12, f_k / np.where(denom == 0, 1, denom), 0.5), 0.0, 1.0)
    t_k = index.time_of(f[k])
    t_ins = t_k + alpha / index.fps
    return LaneChanges(
        agent_id=a[k],
        t_ins=t_ins,
        intention=np.where(step > 0, LEFT, RIGHT).astype(np.int8),
        from_lane=lane[k].astype(np.int16),
        to_lane=lane[k + 1].astype(np.int16),
        frame_before=f[k].astype(np.int64),
        dropped=dropped,
    )


def first_change_after(
    events: LaneChanges, agent_id: np.ndarray, t0: np.ndarray, t1: np.ndarray
) -> np.ndarray:
    """Intention of each vehicle's first lane change with t0 < t_ins <= t1, 0 when there is none."""
    if not len(events):
        return np.zeros(len(agent_id), dtype=np.int8)
    # One sorted key per event, agent-major then time; the stride exceeds every time involved, and keeps
    # the keys small enough for sub-microsecond resolution.
    t0, t1 = np.asarray(t0, dtype=np.float64), np.asarray(t1, dtype=np.float64)
    ids = np.unique(events.agent_id)
    stride = (
        float(np.ceil(max(np.abs(events.t_ins).max(), np.abs(t0).max(initial=0), np.abs(t1).max(initial=0))))
        * 2
        + 2
    )
    ekey = np.searchsorted(ids, events.agent_id) * stride + events.t_ins
    order = np.argsort(ekey)
    ekey, ea, et, ei = ekey[order], events.agent_id[order], events.t_ins[order], events.intention[order]
    qpos = np.clip(np.searchsorted(ids, agent_id), 0, len(ids) - 1)
    pos = np.minimum(np.searchsorted(ekey, qpos * stride + t0, side="right"), len(ekey) - 1)
    has = (ea[pos] == agent_id) & (et[pos] > t0) & (et[pos] <= t1)
    return np.where(has, ei[pos], 0).astype(np.int8)
