"""highD neighbour ids and headways from box positions, vectorised over all rows of a recording.

Definitions (image frame, s = x times the travel direction, so s grows along the direction of travel;
boxes span s - length/2 .. s + length/2): a vehicle in the same lane is preceding when its centre is
ahead, following when behind (the nearest one each). On the lane to the driver's left or right, a vehicle
is alongside when the two boxes overlap along s (the one with the nearest centre), preceding when it is
wholly ahead and following when wholly behind (the nearest by bumper gap). dhw is the bumper gap (m) to
the preceding vehicle, thw = dhw / speed (s), ttc = dhw / closing speed (s) when closing; all three and
the ids are 0 when there is no such vehicle, as in highD.
"""

from __future__ import annotations

import numpy as np

from samllm.converters import highd_layout as layout

NEIGHBOUR_FIELDS = tuple(layout.NEIGHBOUR_COLUMNS)  # highD's neighbour id columns, in file order
# Boxes closer than this (m) count as touching, not overlapping: positions are sums of cm-rounded values.
EPS = 1e-6
_CANDIDATES = 6  # vehicles looked at on each side in the adjacent lane (a long truck overlaps ~4 cars)


def neighbours(
    frame: np.ndarray,
    vid: np.ndarray,
    lane: np.ndarray,
    direction: np.ndarray,
    x_centre: np.ndarray,
    length: np.ndarray,
    x_velocity: np.ndarray,
) -> dict[str, np.ndarray]:
    """Neighbour ids, dhw, thw, ttc and precedingXVelocity for every row.

    Args:
        frame, vid, lane: frame number, highD id and highD laneId per row.
        direction: highD drivingDirection (1 drives towards -x: its left is the next higher laneId).
        x_centre, length: box centre x and length along x (m, image frame).
        x_velocity: signed xVelocity (m/s).

    Returns:
        Columns named as in highD's tracks.csv, one value per input row (input order).
    """
    n = len(frame)
    sign = np.where(direction == 1, -1.0, 1.0)
    s = x_centre * sign
    group = frame.astype(np.int64) * 64 + lane.astype(np.int64)
    order = np.lexsort((s, group))
    out = {name: np.zeros(n, dtype=np.int64) for name in NEIGHBOUR_FIELDS}
    # Same lane: the next/previous row in (group, s) order.
    g_sorted = group[order]
    same_next = np.zeros(n, dtype=bool)
    same_next[:-1] = g_sorted[1:] == g_sorted[:-1]
    pre = np.full(n, -1, dtype=np.int64)
    pre[order[:-1][same_next[:-1]]] = order[1:][same_next[:-1]]
    fol = np.full(n, -1, dtype=np.int64)
    fol[order[1:][same_next[:-1]]] = order[:-1][same_next[:-1]]
    out["precedingId"] = np.where(pre >= 0, vid[np.maximum(pre, 0)], 0)
    out["followingId"] = np.where(fol >= 0, vid[np.maximum(fol, 0)], 0)
    for side, step in (("left", 1), ("right", -1)):
        target_lane = lane + np.where(direction == 1, step, -step)
        best = _adjacent(frame.astype(np.int64) * 64 + target_lane, group, order, s, length / 2.0)
        for kind, ids in best.items():
            out[f"{side}{kind}Id"] = np.where(ids >= 0, vid[np.maximum(ids, 0)], 0)
    return {**_headways(pre, s, length / 2.0, x_velocity), **out}


def _adjacent(
    target_group: np.ndarray, group: np.ndarray, order: np.ndarray, s: np.ndarray, half: np.ndarray
) -> dict[str, np.ndarray]:
    """Row index (-1: none) of the preceding, alongside and following vehicle of every row in the
    (frame, lane) group `target_group`: candidates around the row's s are looked up in that group."""
    n = len(s)
    g_sorted, s_sorted = group[order], s[order]
    span = float(np.max(np.abs(s)) * 2 + 100.0) if n else 1.0
    key_sorted = g_sorted * span + s_sorted
    pos = np.searchsorted(key_sorted, target_group * span + s)
    best = {
        k: (np.full(n, -1, dtype=np.int64), np.full(n, np.inf))
        for k in ("Preceding", "Alongside", "Following")
    }
    for off in range(-_CANDIDATES, _CANDIDATES):
        idx = pos + off
        ok = (idx >= 0) & (idx < n)
        cand = order[np.clip(idx, 0, n - 1)]
        ok &= group[cand] == target_group
        ds = s[cand] - s
        gap_ahead = ds - half[cand] - half  # > 0: wholly ahead
        gap_behind = -ds - half[cand] - half  # > 0: wholly behind
        for kind, mask, score in (
            ("Preceding", ok & (gap_ahead >= -EPS), gap_ahead),
            ("Following", ok & (gap_behind >= -EPS), gap_behind),
            ("Alongside", ok & (gap_ahead < -EPS) & (gap_behind < -EPS), np.abs(ds)),
        ):
            ids, dist = best[kind]
            better = mask & (score < dist)
            ids[better] = cand[better]
            dist[better] = score[better]
    return {kind: ids for kind, (ids, _) in best.items()}


def _headways(
    pre: np.ndarray, s: np.ndarray, half: np.ndarray, x_velocity: np.ndarray
) -> dict[str, np.ndarray]:
    """dhw (m), thw and ttc (s) to the preceding row `pre` (-1: none, then 0) and its xVelocity (m/s)."""
    has = pre >= 0
    p = np.maximum(pre, 0)
    dhw = np.where(has, (s[p] - half[p]) - (s + half), 0.0)
    speed = np.abs(x_velocity)
    closing = speed - np.abs(x_velocity[p])
    with np.errstate(divide="ignore", invalid="ignore"):
        thw = np.where(has & (speed > 0), dhw / speed, 0.0)
        ttc = np.where(has & (closing > 0) & (dhw > 0), dhw / closing, 0.0)
    return {
        "dhw": dhw,
        "thw": thw,
        "ttc": ttc,
        "precedingXVelocity": np.where(has, x_velocity[p], 0.0),
    }
