"""The assembly every converter shares: per-row states + per-agent facts + lanes -> a validated Recording.

A converter's own work is reading its source and bringing the states into the map frame (x along the
road, y to the left of direction 2's travel, metres, seconds); what follows is the same for every source:
lane ids from the box centres and the markings, rows sorted by (frame, agent), lane changes counted per
agent, the agents table, the recordings row, and the schema checks (`Recording.validated`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import pyarrow as pa

from samllm import schema
from samllm.lanes import assign_lane_ids, count_lane_changes, lanes_table, straight_lanes
from samllm.recording import Recording


@dataclass
class States:
    """One entry per track row, any order (map frame).

    Attributes:
        frame: frame number (int); t = (frame - first_frame) / frame_rate.
        agent_id: agent of the row (int).
        x, y: box centre (m); vx, vy (m/s); ax, ay (m/s^2); heading (rad, from +x counter-clockwise).
        length, width: box size along and across the heading (m).
        carriageway: carriageway id the row's agent drives on (its lanes are searched for the lane id).
    """

    frame: np.ndarray
    agent_id: np.ndarray
    x: np.ndarray
    y: np.ndarray
    vx: np.ndarray
    vy: np.ndarray
    ax: np.ndarray
    ay: np.ndarray
    heading: np.ndarray
    length: np.ndarray
    width: np.ndarray
    carriageway: np.ndarray


@dataclass
class Agents:
    """One entry per agent, sorted by agent id: class name, size (m), carriageway, first/last frame."""

    agent_id: np.ndarray
    cls: Sequence[str]
    length: np.ndarray
    width: np.ndarray
    driving_direction: np.ndarray
    first_frame: np.ndarray
    last_frame: np.ndarray


#: An optional source column: (values per row in States order, Arrow type, null mask or None).
Column = tuple[np.ndarray, pa.DataType, "np.ndarray | None"]


def straight_road(
    recording_id: str, carriageways: Sequence[tuple[int, int, Sequence[float]]], x_range: tuple[float, float]
) -> pa.Table:
    """The lanes table of straight carriageways given as (id, travel direction +1/-1 along x, marking y's (m))
    over `x_range` (m)."""
    rows = [
        r
        for cid, travel, marks in carriageways
        for r in straight_lanes(recording_id, cid, travel, marks, x_range)
    ]
    return lanes_table(rows)


def build_recording(
    recording_id: str,
    states: States,
    agents: Agents,
    lanes: pa.Table,
    *,
    source: str,
    source_path: str,
    frame_rate: float,
    first_frame: int,
    lanes_inferred: bool,
    meta: dict[str, Any] | None = None,
    columns: dict[str, Column] | None = None,
    extra_metadata: dict[str, str] | None = None,
    where: str = "",
    tracks_where: str | None = None,
    agents_where: str | None = None,
    lane_id: np.ndarray | None = None,
) -> Recording:
    """The validated Recording of `states` (rows in any order) and `agents` on `lanes`.

    Args:
        meta: further fields of the recordings row (speed_limit, location_id, time_origin_ns, ...); the
            ones every source has (frame rate, frames, duration, agents, schema version) are computed.
        columns: optional tracks columns of the source (dhw, src_lane_id, ...), in `states` row order.
        extra_metadata: source-specific key -> JSON text pairs carried into the outputs.
        where: names the source in schema errors; `tracks_where` / `agents_where` conform those tables
            first with their own file names (highD: the tracks and tracksMeta files).
        lane_id: the lane of each row (0 = none) where the source decides it (NGSIM's Lane_ID mapped to
            the lanes table's numbering); None computes it from the box centres and the markings.

    Raises:
        SchemaError: a table or the recordings row does not fit the unified schema.
    """
    if lane_id is None:
        lane_id = assign_lane_ids(states.x, states.y, states.carriageway, lanes)
    tracks = _tracks_table(recording_id, states, lane_id, frame_rate, first_frame, columns or {})
    if tracks_where is not None:
        tracks = schema.conform("tracks", tracks, tracks_where)
    changes = count_lane_changes(states.agent_id, states.frame, lane_id)
    agents_t = _agents_table(recording_id, agents, changes)
    if agents_where is not None:
        agents_t = schema.conform("agents", agents_t, agents_where)
    last = int(states.frame.max())
    row = {
        "recording_id": recording_id,
        "source": source,
        "source_path": source_path,
        "frame_rate": float(frame_rate),
        "first_frame": first_frame,
        "num_frames": last - first_frame + 1,
        "duration": (last - first_frame) / frame_rate,
        "speed_limit": None,
        "location_id": None,
        "month": None,
        "weekday": None,
        "start_time": None,
        "num_agents": len(agents.agent_id),
        "lanes_inferred": bool(lanes_inferred),
        "schema_version": schema.version(),
        **(meta or {}),
    }
    return Recording(row, tracks, agents_t, lanes, dict(extra_metadata or {})).validated(where)


def _tracks_table(
    rid: str,
    s: States,
    lane_id: np.ndarray,
    frame_rate: float,
    first_frame: int,
    columns: dict[str, Column],
) -> pa.Table:
    """Rows sorted by (frame, agent). numpy columns are reordered with one index array rather than an
    Arrow take of the whole table (string and nullable columns make that the slowest step)."""
    order = np.lexsort((s.agent_id, s.frame))
    fr = s.frame[order]

    def arr(values: np.ndarray, typ: pa.DataType | None = None, mask: np.ndarray | None = None) -> pa.Array:
        return pa.array(values[order], typ, mask=None if mask is None else mask[order])

    cols: dict[str, pa.Array] = {
        "recording_id": pa.repeat(pa.scalar(rid, pa.string()), len(fr)),
        "frame": pa.array(fr, pa.int32()),
        "t": pa.array((fr - first_frame) / frame_rate),
        "agent_id": arr(s.agent_id, pa.int64()),
        "x": arr(s.x),
        "y": arr(s.y),
        "vx": arr(s.vx),
        "vy": arr(s.vy),
        "ax": arr(s.ax),
        "ay": arr(s.ay),
        "heading": arr(s.heading),
        "length": arr(s.length),
        "width": arr(s.width),
        "lane_id": arr(lane_id, pa.int16(), mask=lane_id == 0),
    }
    for name, (values, typ, mask) in columns.items():
        cols[name] = arr(values, typ, mask)
    return pa.table(cols)


def _agents_table(rid: str, a: Agents, changes: dict[int, int]) -> pa.Table:
    n = len(a.agent_id)
    return pa.table(
        {
            "recording_id": pa.array([rid] * n, pa.string()),
            "agent_id": pa.array(a.agent_id, pa.int64()),
            "class": pa.array(list(a.cls), pa.string()),
            "length": pa.array(a.length),
            "width": pa.array(a.width),
            "driving_direction": pa.array(a.driving_direction, pa.int8()),
            "first_frame": pa.array(a.first_frame, pa.int32()),
            "last_frame": pa.array(a.last_frame, pa.int32()),
            "num_lane_changes": pa.array([changes.get(int(i), 0) for i in a.agent_id], pa.int16()),
        }
    )
