"""Lane geometry in the map frame: building the lanes table and assigning lane ids to positions.

Lane numbering (see schemas/unified.json): per carriageway, lane 1 is the rightmost driving lane in the
direction of travel, increasing towards the driver's left.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pyarrow as pa

from samllm import schema


def straight_lanes(
    recording_id: str,
    carriageway: int,
    travel_direction: int,
    marking_y: Sequence[float],
    x_range: tuple[float, float],
) -> list[dict]:
    """Lane rows of one straight carriageway whose markings run parallel to the map x axis.

    Args:
        recording_id: recording id.
        carriageway: carriageway id (agents.driving_direction).
        travel_direction: +1 if traffic drives towards +x, -1 towards -x.
        marking_y: the marking positions (map frame, m), in any order; n markings give n - 1 lanes.
        x_range: (x_min, x_max) of the drawn markings (m).

    Returns:
        One dict per lane in the `lanes` schema, lane_id 1 (rightmost) first.
    """
    ys = np.sort(np.asarray(marking_y, dtype=np.float64))
    # Driving towards +x the driver's right is -y, so the rightmost lane is the lowest y; towards -x it is
    # the highest y.
    pairs = [(ys[i], ys[i + 1]) for i in range(len(ys) - 1)]  # (low, high)
    if travel_direction < 0:
        pairs = pairs[::-1]
    rows = []
    x0, x1 = float(x_range[0]), float(x_range[1])
    for lane_id, (lo, hi) in enumerate(pairs, start=1):
        left, right = (hi, lo) if travel_direction > 0 else (lo, hi)
        rows.append(
            {
                "recording_id": recording_id,
                "carriageway": int(carriageway),
                "lane_id": lane_id,
                "travel_direction": int(travel_direction),
                "geometry": "straight",
                "left_marking_x": [x0, x1],
                "left_marking_y": [float(left), float(left)],
                "right_marking_x": [x0, x1],
                "right_marking_y": [float(right), float(right)],
                "width": float(hi - lo),
            }
        )
    return rows


def lanes_table(rows: list[dict]) -> pa.Table:
    """The lanes table from rows, sorted by carriageway then lane_id, conformed to the schema."""
    rows = sorted(rows, key=lambda r: (r["carriageway"], r["lane_id"]))
    return pa.Table.from_pylist(rows, schema=schema.arrow_schema("lanes"))


def assign_lane_ids(x: np.ndarray, y: np.ndarray, carriageway: np.ndarray, lanes: pa.Table) -> np.ndarray:
    """Lane id of each position on its carriageway, 0 where the point is on no driving lane.

    Marking polylines are interpolated at each point's x, so straight and curved (x-monotonic) roads take
    the same path. A point exactly on a marking belongs to the lane on the marking's +y side.

    Args:
        x, y: positions in the map frame (m).
        carriageway: carriageway id of each position.
        lanes: the lanes table.

    Returns:
        int16 array; 0 means "no lane" (the caller stores it as null).
    """
    out = np.zeros(len(x), dtype=np.int16)
    lanes_py = lanes.to_pylist()
    for lane in lanes_py:
        sel = carriageway == lane["carriageway"]
        if not sel.any():
            continue
        xs = x[sel]
        yl = np.interp(xs, lane["left_marking_x"], lane["left_marking_y"])
        yr = np.interp(xs, lane["right_marking_x"], lane["right_marking_y"])
        lo, hi = np.minimum(yl, yr), np.maximum(yl, yr)
        ys = y[sel]
        inside = (ys >= lo) & (ys < hi)
        idx = np.flatnonzero(sel)[inside]
        out[idx] = lane["lane_id"]
    return out


def count_lane_changes(agent_id: np.ndarray, frame: np.ndarray, lane_id: np.ndarray) -> dict[int, int]:
    """Number of lane-id changes per agent, ignoring rows without a lane (0).

    Args:
        agent_id, frame, lane_id: one entry per track row, any order; lane_id 0 = no lane.

    Returns:
        agent id -> number of changes between consecutive non-zero lane ids.
    """
    keep = lane_id != 0
    a, f, lane = agent_id[keep], frame[keep], lane_id[keep]
    order = np.lexsort((f, a))
    a, lane = a[order], lane[order]
    change = (a[1:] == a[:-1]) & (lane[1:] != lane[:-1])
    ids, counts = np.unique(a[1:][change], return_counts=True)
    result = dict.fromkeys(np.unique(agent_id).tolist(), 0)
    result.update(zip(ids.tolist(), counts.tolist(), strict=True))
    return result


class LaneGeometry:
    """Lane markings per (carriageway, lane) and road direction per carriageway, from a `lanes` table (read
    by the samples' track index and the recording checks)."""

    def __init__(self, lanes: pa.Table):
        self.rows = {(int(r["carriageway"]), int(r["lane_id"])): r for r in lanes.to_pylist()}
        self.num_lanes: dict[int, int] = {}
        self.direction: dict[int, int] = {}
        for (cw, _), r in self.rows.items():
            self.num_lanes[cw] = self.num_lanes.get(cw, 0) + 1
            self.direction[cw] = int(r["travel_direction"])

    def marking_y(self, carriageway: int, lane: int, side: str, x: np.ndarray) -> np.ndarray:
        """y (m) of the `side` ('left'/'right') marking of a lane at map x."""
        r = self.rows[(carriageway, lane)]
        return np.interp(x, r[f"{side}_marking_x"], r[f"{side}_marking_y"])

    def yaw(self, carriageway: np.ndarray, x: np.ndarray) -> np.ndarray:
        """Road direction (rad, map frame) at map x on each carriageway: the lane-1 right marking's
        tangent."""
        out = np.zeros(len(x))
        for cw in np.unique(carriageway):
            sel = carriageway == cw
            r = self.rows.get((int(cw), 1))
            if r is None:
                continue
            d = self.direction[int(cw)]
            mx, my = np.asarray(r["right_marking_x"]), np.asarray(r["right_marking_y"])
            order = np.argsort(mx)
            mx, my = mx[order], my[order]
            seg = np.clip(np.searchsorted(mx, x[sel]) - 1, 0, max(len(mx) - 2, 0))
            dx = mx[seg + 1] - mx[seg] if len(mx) > 1 else np.ones(sel.sum())
            dy = my[seg + 1] - my[seg] if len(mx) > 1 else np.zeros(sel.sum())
            out[sel] = np.arctan2(d * dy, d * dx)
        # (-pi, pi] like tracks.heading (atan2 of a -0.0 gives -pi for straight roads towards -x).
        return np.where(out <= -np.pi, out + 2 * np.pi, out)
