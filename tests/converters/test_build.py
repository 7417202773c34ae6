"""converters/build.py: the Recording assembly both converters share (highD and ROS bags)."""

from __future__ import annotations

import numpy as np
import pyarrow as pa
import pytest

from samllm.converters.build import Agents, States, build_recording, straight_road
from samllm.errors import SchemaError

MARKS = [-3.5, 0.0, 3.5]  # carriageway 2 (towards +x): two lanes, lane 1 (rightmost) is y in (-3.5, 0)


def _states(frame, agent, y, carriageway=2):
    n = len(frame)
    return States(
        frame=np.asarray(frame, np.int64),
        agent_id=np.asarray(agent, np.int64),
        x=np.linspace(10.0, 20.0, n),
        y=np.asarray(y, float),
        vx=np.full(n, 30.0),
        vy=np.zeros(n),
        ax=np.zeros(n),
        ay=np.zeros(n),
        heading=np.zeros(n),
        length=np.full(n, 4.5),
        width=np.full(n, 1.8),
        carriageway=np.full(n, carriageway),
    )


def _agents(ids, first, last):
    k = len(ids)
    return Agents(
        agent_id=np.asarray(ids),
        cls=["car"] * k,
        length=np.full(k, 4.5),
        width=np.full(k, 1.8),
        driving_direction=np.full(k, 2),
        first_frame=np.asarray(first),
        last_frame=np.asarray(last),
    )


def test_rows_are_sorted_lanes_assigned_and_meta_computed():
    # Agent 2 changes from lane 1 (y = -1.75) to lane 2 (y = +1.75); agent 1 stays in lane 1. Rows given
    # out of order (by agent, frames descending) come back sorted by (frame, agent).
    frame = [3, 2, 1, 3, 2, 1]
    agent = [2, 2, 2, 1, 1, 1]
    y = [1.75, 1.75, -1.75, -1.75, -1.75, -1.75]
    lanes = straight_road("r1", [(2, +1, MARKS)], (0.0, 100.0))
    dhw = np.array([5.0, 6.0, 0.0, 1.0, 2.0, 3.0])
    rec = build_recording(
        "r1",
        _states(frame, agent, y),
        _agents([1, 2], [1, 1], [3, 3]),
        lanes,
        source="test",
        source_path="/nowhere",
        frame_rate=25.0,
        first_frame=1,
        lanes_inferred=False,
        meta={"speed_limit": 33.3},
        columns={"dhw": (dhw, pa.float64(), dhw == 0)},
        extra_metadata={"test.key": "1"},
    )
    t = rec.tracks.to_pydict()
    assert t["frame"] == [1, 1, 2, 2, 3, 3]
    assert t["agent_id"] == [1, 2, 1, 2, 1, 2]
    assert t["t"] == [0.0, 0.0, 0.04, 0.04, 0.08, 0.08]
    assert t["lane_id"] == [1, 1, 1, 2, 1, 2]
    assert t["dhw"] == [3.0, None, 2.0, 6.0, 1.0, 5.0]  # reordered with the rows, 0 stored as null
    a = rec.agents.to_pydict()
    assert a["num_lane_changes"] == [0, 1]
    assert a["driving_direction"] == [2, 2]
    m = rec.meta
    assert (m["num_frames"], m["duration"], m["num_agents"]) == (3, 0.08, 2)
    assert (m["first_frame"], m["frame_rate"], m["speed_limit"], m["lanes_inferred"]) == (
        1,
        25.0,
        33.3,
        False,
    )
    assert m["location_id"] is None  # fields a source does not give are null
    assert rec.extra_metadata == {"test.key": "1"}
    assert rec.lanes.num_rows == 2


def test_frames_from_zero_give_t_and_duration_from_zero():
    rec = build_recording(
        "r2",
        _states([0, 5], [1, 1], [-1.75, -1.75]),
        _agents([1], [0], [5]),
        straight_road("r2", [(2, +1, MARKS)], (0.0, 100.0)),
        source="test",
        source_path="/nowhere",
        frame_rate=10.0,
        first_frame=0,
        lanes_inferred=True,
        meta={"time_origin_ns": 7},
    )
    assert rec.tracks.column("t").to_pylist() == [0.0, 0.5]
    assert (rec.meta["num_frames"], rec.meta["duration"], rec.meta["time_origin_ns"]) == (6, 0.5, 7)
    assert rec.meta["lanes_inferred"] is True


def test_a_row_of_an_agent_without_an_agents_row_is_refused():
    with pytest.raises(SchemaError, match="agent_id 2 has no row in agents"):
        build_recording(
            "r3",
            _states([1, 1], [1, 2], [-1.75, 1.75]),
            _agents([1], [1], [1]),
            straight_road("r3", [(2, +1, MARKS)], (0.0, 100.0)),
            source="test",
            source_path="/nowhere",
            frame_rate=25.0,
            first_frame=1,
            lanes_inferred=False,
            where="r3-source",
        )


def test_a_row_off_every_lane_has_no_lane_id():
    rec = build_recording(
        "r4",
        _states([1, 2], [1, 1], [-1.75, 9.0]),  # y = 9 m lies beyond the left marking (3.5 m)
        _agents([1], [1], [2]),
        straight_road("r4", [(2, +1, MARKS)], (0.0, 100.0)),
        source="test",
        source_path="/nowhere",
        frame_rate=25.0,
        first_frame=1,
        lanes_inferred=False,
    )
    assert rec.tracks.column("lane_id").to_pylist() == [1, None]
    assert rec.agents.column("num_lane_changes").to_pylist() == [0]
