"""The 8 neighbour slots of target vehicles, from positions and lane ids (no source neighbour columns).

At the reference frame, with s the offset along the target's x axis (centre to centre) and gaps between
box ends along s: same lane -> ahead (s > 0) / behind (nearest centre); lane to the left (lane id + 1) or
right (lane id - 1) -> front when wholly ahead (nearest by gap), rear when wholly behind (nearest by gap),
alongside ("left"/"right") when the boxes overlap along s (nearest centre). Only vehicles within
`max_range` m along s on the same carriageway count. These are highD's definitions (preceding, following,
left/right preceding, alongside, following), which a test checks against highD's own columns.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from samllm.samples.slots import SLOTS
from samllm.samples.tracks import TrackIndex, rotate_to_target, to_target_frame

_SLOT = {name: i for i, name in enumerate(SLOTS)}


def neighbour_slots(
    index: TrackIndex,
    agent_id: np.ndarray,
    frame: np.ndarray,
    yaw: np.ndarray,
    max_range: float = 200.0,
    chunk: int = 20000,
) -> dict[str, np.ndarray]:
    """Neighbours of each (agent, frame) target, vectorised over samples × vehicles of their frame.

    Args:
        index: the recording's TrackIndex.
        agent_id, frame: target and (integer) reference frame per sample.
        yaw: target-frame x axis per sample (rad, map frame).
        max_range: neighbour range along x (m).

    Returns:
        "<slot>_<field>" -> [n] arrays: id (int64, -1 none), class (object, None), vx, dx, dy, gap
        (float64, NaN none); vx is the neighbour's speed along the target x axis (m/s).
    """
    n = len(agent_id)
    out: dict[str, np.ndarray] = {}
    for slot in SLOTS:
        out[f"{slot}_id"] = np.full(n, -1, dtype=np.int64)
        out[f"{slot}_class"] = np.full(n, None, dtype=object)
        for fld in ("vx", "dx", "dy", "gap"):
            out[f"{slot}_{fld}"] = np.full(n, np.nan)
    for lo in range(0, n, chunk):
        sl = slice(lo, min(n, lo + chunk))
        _fill(index, np.asarray(agent_id)[sl], np.asarray(frame)[sl], np.asarray(yaw)[sl], max_range, out, sl)
    return out


@dataclass
class _Pairs:
    """Every (sample, vehicle in the sample's frame) pair, flattened; positions in the target frame."""

    sample: np.ndarray  # index of the sample within the chunk
    o_agent: np.ndarray  # the other vehicle's id
    o_apos: np.ndarray  # its dense index into the agents table
    dx: np.ndarray  # centre offset along the target's x axis (m)
    dy: np.ndarray  # centre offset along the target's y axis (m)
    vx: np.ndarray  # the other vehicle's speed along the target's x axis (m/s)
    half: np.ndarray  # half the sum of both lengths (m)
    rel: np.ndarray  # other lane id - target lane id
    valid: np.ndarray  # a candidate: another vehicle, same carriageway, both on a lane, within range


def _fill(index: TrackIndex, agent_id, frame, yaw, max_range, out, sl) -> None:
    """Writes the nearest vehicle per slot of the targets (agent_id, frame) into out's rows `sl`."""
    p = _pairs(index, agent_id, frame, yaw, max_range)
    if p is None:
        return
    slot, score, gap = _slots(p)
    idx = np.flatnonzero(p.valid & (slot >= 0))
    if not len(idx):
        return
    key = p.sample[idx] * len(SLOTS) + slot[idx]
    order = np.lexsort((score[idx], key))
    first = np.r_[True, key[order][1:] != key[order][:-1]]
    chosen = idx[order][first]
    s_idx, s_slot = p.sample[chosen], slot[chosen]
    base = np.arange(sl.start, sl.stop)
    for k, name in enumerate(SLOTS):
        m = s_slot == k
        rows = base[s_idx[m]]
        c = chosen[m]
        out[f"{name}_id"][rows] = p.o_agent[c]
        out[f"{name}_class"][rows] = index.agent_class[p.o_apos[c]]
        out[f"{name}_vx"][rows] = p.vx[c]
        out[f"{name}_dx"][rows] = p.dx[c]
        out[f"{name}_dy"][rows] = p.dy[c]
        out[f"{name}_gap"][rows] = gap[c]


def _pairs(index: TrackIndex, agent_id, frame, yaw, max_range) -> _Pairs | None:
    """The targets paired with every vehicle of their frame (None when the frames hold no rows)."""
    fsorted = index.tracks_frame[index.tracks_order]
    start = np.searchsorted(fsorted, frame, side="left")
    count = np.searchsorted(fsorted, frame, side="right") - start
    total = int(count.sum())
    if total == 0:
        return None
    sample = np.repeat(np.arange(len(frame)), count)
    within = np.arange(total) - np.repeat(np.cumsum(count) - count, count)
    other = index.tracks_order[np.repeat(start, count) + within]  # rows of the original tracks table
    # Target's own row at the same frame (columns of the original table, by position).
    t_apos, _ = index.agent_pos(agent_id)
    t_row, t_found = index.rows(t_apos, frame)
    cols = index.orig
    o_agent = cols["agent_id"][other]
    o_apos, _ = index.agent_pos(o_agent)
    t_cw = index.agent_dir[t_apos]
    t_lane = index.lane[t_row]
    o_lane = cols["lane"][other]
    s_yaw = yaw[sample]
    dx, dy = to_target_frame(
        cols["x"][other],
        cols["y"][other],
        index.cols["x"][t_row][sample],
        index.cols["y"][t_row][sample],
        s_yaw,
    )
    vx, _ = rotate_to_target(cols["vx"][other], cols["vy"][other], s_yaw)
    valid = (
        t_found[sample]
        & (o_agent != agent_id[sample])
        & (index.agent_dir[o_apos] == t_cw[sample])
        & (t_lane[sample] != 0)
        & (o_lane != 0)
        & (np.abs(dx) <= max_range)
    )
    return _Pairs(
        sample=sample,
        o_agent=o_agent,
        o_apos=o_apos,
        dx=dx,
        dy=dy,
        vx=vx,
        half=(cols["length"][other] + index.cols["length"][t_row][sample]) / 2.0,
        rel=o_lane - t_lane[sample],
        valid=valid,
    )


def _slots(p: _Pairs) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(slot index or -1, score: smaller is nearer, gap between box ends (m)) of each pair."""
    dx, rel = p.dx, p.rel
    gap_ahead = dx - p.half
    gap_behind = -dx - p.half
    slot = np.full(len(dx), -1)
    score = np.abs(dx)
    slot[(rel == 0) & (dx > 0)] = _SLOT["ahead"]
    slot[(rel == 0) & (dx <= 0)] = _SLOT["behind"]
    for side, r in (("left", 1), ("right", -1)):
        front, rear = (rel == r) & (gap_ahead > 0), (rel == r) & (gap_behind > 0)
        slot[front] = _SLOT[f"{side}_front"]
        slot[rear] = _SLOT[f"{side}_rear"]
        slot[(rel == r) & ~front & ~rear] = _SLOT[side]
        score = np.where(front, gap_ahead, np.where(rear, gap_behind, score))
    gap = np.where(dx > 0, np.maximum(gap_ahead, 0.0), np.maximum(gap_behind, 0.0))
    return slot, score, gap
