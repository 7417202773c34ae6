"""ROS bag converter: bags written by rosbags from a known unified recording, converted back and compared.

Tolerances: objects in a fixed frame come back exactly (float64 on the wire): positions, velocities,
accelerations, headings to 1e-9, sizes and classes equal. Objects in an ego frame are moved with the ego
pose interpolated from 50 Hz odometry or /tf: positions to 1e-3 m; their velocities are derived from
positions rounded to 1 cm by the synthetic highD writer: to 0.1 m/s, accelerations to 0.2 m/s^2 for 95 % of
rows. Lane ids (inferred lanes) agree on >= 99.5 % of rows: they differ only within a few mm of a marking.
"""

from __future__ import annotations

import json
import shutil
import warnings
from pathlib import Path

import numpy as np
import pytest
from rosbag_fixtures import STAMP0_NS, known_recording, typestore, write_bag

from samllm.converters.rosbag import RosbagWarning, looks_like_rosbag, read_bag
from samllm.converters.rosbag.walker import Walker, WalkerError
from samllm.errors import SourceError
from samllm.synthetic import LOWER, UPPER


@pytest.fixture(scope="module")
def rec(tmp_path_factory):
    r = known_recording(tmp_path_factory.mktemp("known"), num_vehicles=12, num_frames=300, seed=3)
    assert r.agents.column("num_lane_changes").to_numpy().sum() >= 1  # the sample has lane changes
    assert set(r.agents.column("class").to_pylist()) == {"car", "truck"}
    return r


def _bag(tmp_path: Path, storage: str, name: str = "b") -> Path:
    return tmp_path / (f"{name}.bag" if storage == "ros1" else name)


def _source_ids(out, msgtype: str) -> dict[int, int]:
    rows = json.loads(out.extra_metadata["rosbag.agent_ids"])["rows"]
    if msgtype.startswith("autoware"):
        return {a: int(s, 16) for a, s, _ in rows}
    if msgtype == "odometry":
        return {a: int(s.split("_")[1].split("/")[0]) for a, s, _ in rows}
    return {a: int(s) for a, s, _ in rows}


def _joined(rec, out, msgtype: str):
    """Truth and converted rows matched by (frame, source id); converted frame 0 = truth's first frame."""
    a = rec.tracks.to_pandas()
    b = out.tracks.to_pandas()
    b["frame"] = b["frame"] + a["frame"].min()
    b["agent_id"] = b["agent_id"].map(_source_ids(out, msgtype))
    j = a.merge(b, on=["frame", "agent_id"], suffixes=("", "_b"))
    assert len(j) == len(a) == len(b)
    return j


def _angle_err(a, b):
    return np.abs(np.angle(np.exp(1j * (np.asarray(a) - np.asarray(b)))))


def _read(path, **kw):
    with warnings.catch_warnings():
        warnings.simplefilter("error", RosbagWarning)
        return read_bag(path, **kw)


CASES = [
    ("ros1", "derived", True),
    ("sqlite3", "derived", True),
    ("mcap", "derived", False),  # Foxy wire form (SolidPrimitive without polygon)
    ("sqlite3", "autoware", True),
    ("mcap", "autoware_auto", True),
]


@pytest.mark.parametrize("storage,msgtype,humble", CASES)
def test_round_trip_fixed_frame(tmp_path, rec, storage, msgtype, humble):
    path = write_bag(rec, _bag(tmp_path, storage), storage, msgtype, "map", humble=humble)
    assert looks_like_rosbag(path)
    (out,) = _read(path)
    assert out.meta["source"] == ("rosbag1" if storage == "ros1" else "rosbag2")
    assert out.meta["lanes_inferred"] is True
    assert out.meta["frame_rate"] == 25.0 and out.meta["first_frame"] == 0
    j = _joined(rec, out, msgtype)
    for c in ("x", "y", "vx", "vy", "ax", "ay"):
        assert np.abs(j[c] - j[c + "_b"]).max() < 1e-9, c
    assert _angle_err(j.heading, j.heading_b).max() < 1e-9
    assert (j.length == j.length_b).all() and (j.width == j.width_b).all()
    assert np.allclose(j.t_b, j.t - j.t.min())
    assert (j.lane_id == j.lane_id_b).mean() >= 0.995
    ids = _source_ids(out, msgtype)
    truth = rec.agents.to_pandas().set_index("agent_id")
    got = out.agents.to_pandas()
    got["src"] = got.agent_id.map(ids)
    got = got.set_index("src").loc[truth.index]
    assert (got["class"] == truth["class"]).all()
    assert (got.driving_direction == truth.driving_direction).all()
    assert (got.num_lane_changes == truth.num_lane_changes).all()
    assert np.allclose(got.length, truth.length)


def test_embedded_definitions_missing_uses_samllm_forms(tmp_path, rec):
    # No definition in the bag: samllm's own; the Foxy form is found by walking the first messages.
    path = write_bag(rec, tmp_path / "b", "sqlite3", "derived", "map", humble=False, embed=False)
    (out,) = _read(path)
    j = _joined(rec, out, "derived")
    assert np.abs(j.x - j.x_b).max() < 1e-9 and (j.width == j.width_b).all()


def test_bare_mcap_and_db3_files(tmp_path, rec):
    folder = write_bag(rec, tmp_path / "m", "mcap", "autoware", "map")
    (mcap_file,) = folder.glob("*.mcap")
    assert looks_like_rosbag(mcap_file)
    (out,) = _read(mcap_file)
    assert out.tracks.num_rows == rec.tracks.num_rows
    folder = write_bag(rec, tmp_path / "s", "sqlite3", "autoware", "map")
    (db3,) = folder.glob("*.db3")
    assert looks_like_rosbag(db3)
    (out2,) = _read(db3)
    assert out2.tracks.drop_columns(["recording_id"]).equals(out.tracks.drop_columns(["recording_id"]))


def test_ros1_mcap_file(tmp_path, rec):
    # An MCAP file of ROS 1 messages (profile ros1, ros1msg schemas): read with the mcap package.
    from mcap.writer import Writer

    bag = write_bag(rec, tmp_path / "b.bag", "ros1", "derived", "map")
    from rosbags.rosbag1 import Reader

    path = tmp_path / "ros1.mcap"
    with Reader(bag) as reader, open(path, "wb") as fh:
        w = Writer(fh)
        w.start(profile="ros1", library="test")
        (conn,) = reader.connections
        sid = w.register_schema("derived_object_msgs/ObjectArray", "ros1msg", conn.msgdef.data.encode())
        cid = w.register_channel(conn.topic, "ros1", sid)
        for _, stamp, raw in reader.messages():
            w.add_message(cid, log_time=stamp, data=raw, publish_time=stamp)
        w.finish()
    assert looks_like_rosbag(path)
    (out,) = _read(path)
    assert out.meta["source"] == "rosbag1"
    (ref,) = _read(bag)
    assert np.array_equal(out.tracks.column("x").to_numpy(), ref.tracks.column("x").to_numpy())


@pytest.mark.parametrize(
    "storage,msgtype,frame",
    [("mcap", "autoware_auto", "ego"), ("ros1", "derived", "tf"), ("sqlite3", "derived", "tf")],
)
def test_ego_frame_objects_are_moved(tmp_path, rec, storage, msgtype, frame):
    path = write_bag(rec, _bag(tmp_path, storage), storage, msgtype, frame)
    (out,) = _read(path)
    assert out.extra_metadata["rosbag.velocity"] == "derived from positions"
    assert out.extra_metadata["rosbag.fixed_frame"] == "map"
    j = _joined(rec, out, msgtype)
    assert np.abs(j.x - j.x_b).max() < 1e-3 and np.abs(j.y - j.y_b).max() < 1e-3
    assert _angle_err(j.heading, j.heading_b).max() < 1e-6
    assert np.abs(j.vx - j.vx_b).max() < 0.1 and np.abs(j.vy - j.vy_b).max() < 0.1
    assert np.percentile(np.abs(j.ay - j.ay_b), 95) < 0.2
    assert (j.lane_id == j.lane_id_b).mean() >= 0.995


def test_odometry_per_vehicle(tmp_path, rec):
    path = write_bag(rec, tmp_path / "b", "sqlite3", "odometry", "map")
    (out,) = _read(path)
    assert out.agents.num_rows == rec.agents.num_rows
    j = _joined(rec, out, "odometry")
    for c in ("x", "y", "vx", "vy"):
        assert np.abs(j[c] - j[c + "_b"]).max() < 1e-9, c
    # Odometry has no acceleration: derived from the velocity.
    assert np.percentile(np.abs(j.ax - j.ax_b), 95) < 0.1
    assert set(out.agents.column("class").to_pylist()) == {"unknown"}


def test_lanes_file(tmp_path, rec):
    lanes = tmp_path / "road.yaml"
    lanes.write_text(
        "carriageways:\n"
        f"  - {{id: 1, travel_direction: -1, markings: {[-v for v in UPPER]}}}\n"
        f"  - {{id: 2, travel_direction: 1, markings: {[-v for v in LOWER]}}}\n",
        encoding="utf-8",
    )
    path = write_bag(rec, tmp_path / "b.bag", "ros1", "derived", "map")
    (out,) = _read(path, lanes=lanes)
    assert out.meta["lanes_inferred"] is False
    j = _joined(rec, out, "derived")
    assert (j.lane_id.fillna(0) == j.lane_id_b.fillna(0)).all()
    assert out.lanes.num_rows == rec.lanes.num_rows


def test_bad_lanes_file(tmp_path, rec):
    lanes = tmp_path / "road.json"
    lanes.write_text(
        '{"carriageways": [{"id": 1, "travel_direction": 2, "markings": [0, 3.5]}]}', encoding="utf-8"
    )
    path = write_bag(rec, tmp_path / "b.bag", "ros1", "derived", "map")
    with pytest.raises(SourceError, match=r"road.json.*carriageways\[0\]\.travel_direction"):
        read_bag(path, lanes=lanes)


def test_time_source_log(tmp_path, rec):
    path = write_bag(rec, tmp_path / "b.bag", "ros1", "derived", "map")
    (hdr,) = _read(path)
    (log,) = _read(path, time_source="log")
    assert int(hdr.extra_metadata["rosbag.t0_ns"]) == STAMP0_NS
    assert int(log.extra_metadata["rosbag.t0_ns"]) == STAMP0_NS + 5_000_000
    assert np.array_equal(hdr.tracks.column("x").to_numpy(), log.tracks.column("x").to_numpy())
    with pytest.raises(SourceError, match="time_source"):
        read_bag(path, time_source="wall")


def test_resampling_to_another_rate(tmp_path, rec):
    path = write_bag(rec, tmp_path / "b.bag", "ros1", "derived", "map")
    (out,) = _read(path, rate=10.0)
    a = rec.tracks.to_pandas()
    b = out.tracks.to_pandas()
    assert out.meta["frame_rate"] == 10.0
    # 10 Hz frame k is 25 Hz frame 2.5 k: compare where that is a whole frame (k even).
    b = b[b.frame % 2 == 0].copy()
    b["frame"] = b.frame * 5 // 2 + a.frame.min()
    b["agent_id"] = b.agent_id.map(_source_ids(out, "derived"))
    j = a.merge(b, on=["frame", "agent_id"], suffixes=("", "_b"))
    assert len(j) > 0.15 * len(a)
    assert np.abs(j.x - j.x_b).max() < 1e-9 and np.abs(j.y - j.y_b).max() < 1e-9


def test_gap_splits_track(tmp_path, rec):
    t = rec.tracks.to_pandas()
    aid = int(t.groupby("agent_id").size().idxmax())
    f = t[t.agent_id == aid].frame
    mid = int(f.median())
    keep = ~((t.agent_id == aid) & (t.frame > mid) & (t.frame <= mid + 25))  # a 1 s hole
    import pyarrow as pa

    cut = type(rec)(rec.meta, pa.Table.from_pandas(t[keep], preserve_index=False), rec.agents, rec.lanes)
    path = write_bag(cut, tmp_path / "b.bag", "ros1", "derived", "map")
    (out,) = _read(path, max_gap=0.5)
    rows = json.loads(out.extra_metadata["rosbag.agent_ids"])["rows"]
    pieces = [r for r in rows if r[1] == str(aid)]
    assert [r[2] for r in pieces] == [0, 1]
    assert out.agents.num_rows == rec.agents.num_rows + 1
    (joined,) = _read(path, max_gap=2.0)  # bridged: the hole is interpolated
    assert joined.agents.num_rows == rec.agents.num_rows
    assert joined.tracks.num_rows == rec.tracks.num_rows


def test_several_object_topics_give_several_recordings(tmp_path, rec):
    path = write_bag(rec, tmp_path / "b", "sqlite3", "derived", "map")
    from rosbags.rosbag2 import Reader, Writer

    both = tmp_path / "both"
    ts = typestore(False)
    with Reader(path) as r, Writer(both, version=9) as w:
        conns = {}
        for name in ("/a/objects", "/b/objects"):
            conns[name] = w.add_connection(name, "derived_object_msgs/msg/ObjectArray", typestore=ts)
        for _, stamp, raw in r.messages():
            for c in conns.values():
                w.write(c, stamp, raw)
    recs = _read(both)
    assert [x.recording_id for x in recs] == ["both_a_objects", "both_b_objects"]
    (only,) = _read(both, topic="/b/objects", recording_id="x")
    assert only.recording_id == "x" and only.tracks.num_rows == rec.tracks.num_rows


# ---- hostile inputs --------------------------------------------------------------------------------


def test_unparsable_definition_skips_only_that_topic(tmp_path, rec):
    # A service-event-like definition (contains ---) on a convertible type, and one on an unknown type.
    # (ROS 2 bags hold one definition per type, so the broken one is of another type than the good topic.)
    bad = "bool bool_value\n---\nbool bool_value\n"
    path = write_bag(
        rec,
        tmp_path / "b",
        "sqlite3",
        "derived",
        "map",
        extra=[
            ("/broken/objects", "autoware_perception_msgs/msg/TrackedObjects", bad),
            ("/test_service/_service_event", "test_msgs/srv/BasicTypes_Event", bad),
        ],
    )
    with pytest.warns(
        RosbagWarning, match=r"/broken/objects .*skipped: its message definition does not parse"
    ):
        recs = read_bag(path)
    (out,) = recs  # the good topic converted, the unknown type was never touched
    assert out.tracks.num_rows == rec.tracks.num_rows


def test_definition_that_does_not_match_the_data(tmp_path, rec):
    wrong = "std_msgs/Header header\nuint8 x\n"
    path = write_bag(
        rec,
        tmp_path / "b",
        "mcap",
        "derived",
        "map",
        extra=[("/wrong/objects", "autoware_perception_msgs/msg/TrackedObjects", wrong)],
    )
    with pytest.warns(RosbagWarning, match=r"/wrong/objects .*skipped: .*has no field"):
        (out,) = read_bag(path)
    assert out.tracks.num_rows == rec.tracks.num_rows


@pytest.mark.parametrize("storage", ["ros1", "mcap", "sqlite3"])
def test_truncated_bag(tmp_path, rec, storage):
    path = write_bag(rec, _bag(tmp_path, storage), storage, "derived", "map")
    target = path if storage == "ros1" else next(path.glob("*.mcap" if storage == "mcap" else "*.db3"))
    data = target.read_bytes()
    target.write_bytes(data[: len(data) // 2])
    with pytest.raises(SourceError, match=r"truncated|reindex|damaged") as exc:
        read_bag(target)
    assert str(target) in str(exc.value)


def test_empty_topic(tmp_path, rec):
    path = write_bag(
        rec, tmp_path / "b.bag", "ros1", "derived", "map", empty_topics=[("/empty/objects", "autoware")]
    )
    with pytest.raises(SourceError, match="'/empty/objects' has no messages"):
        read_bag(path, topic="/empty/objects")
    with pytest.warns(RosbagWarning, match="/empty/objects .*has no messages; skipped"):
        (out,) = read_bag(path)
    assert out.tracks.num_rows == rec.tracks.num_rows
    with pytest.raises(SourceError, match=r"'/nope' is not in the bag; convertible topics: /carla/objects"):
        read_bag(path, topic="/nope")


def test_non_monotonic_stamps(tmp_path, rec):
    path = write_bag(rec, tmp_path / "b.bag", "ros1", "derived", "map", stamp_swap=10)
    with pytest.warns(RosbagWarning, match=r"/carla/objects: 1 of \d+ messages have a header stamp earlier"):
        (out,) = read_bag(path)
    # Two messages were logged out of order; ordered by stamp they land on their true frames.
    (ref,) = _read(write_bag(rec, tmp_path / "ref.bag", "ros1", "derived", "map"))
    assert np.array_equal(out.tracks.column("x").to_numpy(), ref.tracks.column("x").to_numpy())


def test_missing_transform(tmp_path, rec):
    path = write_bag(rec, tmp_path / "b.bag", "ros1", "derived", "none")
    with pytest.raises(
        SourceError, match=r"missing transform: topic /carla/objects has states in frame 'base_link'"
    ):
        read_bag(path)


def test_unresolvable_object_frame(tmp_path, rec):
    path = write_bag(rec, tmp_path / "b.bag", "ros1", "derived", "tf", topic="/objects")
    # Rewrite the object frame to one /tf does not know.
    from rosbags.rosbag1 import Reader, Writer

    ts = typestore(True)
    other = tmp_path / "c.bag"
    with Reader(path) as r, Writer(other) as w:
        conns = {c.id: w.add_connection(c.topic, c.msgtype, typestore=ts) for c in r.connections}
        for c, stamp, raw in r.messages():
            if c.topic == "/objects":
                msg = ts.deserialize_ros1(raw, c.msgtype)
                msg.header.frame_id = "lidar_rear"
                for o in msg.objects:
                    o.header.frame_id = "lidar_rear"
                raw = ts.serialize_ros1(msg, c.msgtype)
            w.write(conns[c.id], stamp, raw)
    with pytest.raises(
        SourceError, match=r"cannot resolve frame 'lidar_rear' of topic /objects.*known frames: base_link"
    ):
        read_bag(other)


def test_transform_not_covering_the_stamps(tmp_path, rec):
    path = write_bag(rec, tmp_path / "b.bag", "ros1", "derived", "ego")
    with pytest.raises(SourceError, match=r"missing transform: no transform base_link -> map within 0.2 s"):
        _shifted_ego(tmp_path, path)


def _shifted_ego(tmp_path: Path, path: Path):
    """The ego odometry moved 100 s later: no object stamp is covered."""
    from rosbags.rosbag1 import Reader, Writer

    ts = typestore(True)
    other = tmp_path / "late.bag"
    with Reader(path) as r, Writer(other) as w:
        conns = {c.id: w.add_connection(c.topic, c.msgtype, typestore=ts) for c in r.connections}
        for c, stamp, raw in r.messages():
            if c.msgtype == "nav_msgs/msg/Odometry":
                msg = ts.deserialize_ros1(raw, c.msgtype)
                msg.header.stamp.sec += 100
                raw = ts.serialize_ros1(msg, c.msgtype)
            w.write(conns[c.id], stamp, raw)
    return read_bag(other)


def test_not_a_bag(tmp_path, rec):
    csv = tmp_path / "x.csv"
    csv.write_text("frame,id\n1,1\n", encoding="utf-8")
    assert not looks_like_rosbag(csv)
    assert not looks_like_rosbag(tmp_path / "missing.bag")
    assert not looks_like_rosbag(tmp_path)
    with pytest.raises(SourceError, match="x.csv"):
        read_bag(csv)
    # An MCAP file with JSON channels (samllm's own output) is not a bag.
    from mcap.writer import Writer

    js = tmp_path / "tracks.mcap"
    with open(js, "wb") as fh:
        w = Writer(fh)
        w.start(profile="", library="samllm")
        sid = w.register_schema("tracks", "jsonschema", b"{}")
        cid = w.register_channel("/tracks", "json", sid)
        w.add_message(cid, log_time=0, data=b"{}", publish_time=0)
        w.finish()
    assert not looks_like_rosbag(js)


def test_walker_rejects_data_that_does_not_match():
    ts = typestore(False)
    Odom = ts.types["nav_msgs/msg/Odometry"]
    msg = ts.deserialize_cdr(ts.serialize_cdr(_odom(ts), "nav_msgs/msg/Odometry"), "nav_msgs/msg/Odometry")
    assert isinstance(msg, Odom)
    raw = bytes(ts.serialize_cdr(msg, "nav_msgs/msg/Odometry"))
    w = Walker(ts.fielddefs, "nav_msgs/msg/Odometry", ["pose.pose.position.x", "child_frame_id"], cdr=True)
    b = w.walk_batch([raw, raw])
    assert b.values["pose.pose.position.x"].tolist() == [1.25, 1.25]
    assert b.strings["child_frame_id"] == ["base_link"]
    with pytest.raises(WalkerError, match="bytes, but its type"):
        w.walk_batch([raw + b"\0" * 8])
    with pytest.raises(WalkerError, match="shorter than its type|does not match"):
        w.walk_batch([raw[:40]])
    with pytest.raises(WalkerError, match="no field 'pose.pose.speed'"):
        Walker(ts.fielddefs, "nav_msgs/msg/Odometry", ["pose.pose.speed"], cdr=True)


def _odom(ts):
    T = ts.types
    v = T["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0)
    return T["nav_msgs/msg/Odometry"](
        header=T["std_msgs/msg/Header"](
            stamp=T["builtin_interfaces/msg/Time"](sec=1, nanosec=2), frame_id="map"
        ),
        child_frame_id="base_link",
        pose=T["geometry_msgs/msg/PoseWithCovariance"](
            pose=T["geometry_msgs/msg/Pose"](
                position=T["geometry_msgs/msg/Point"](x=1.25, y=2.0, z=0.0),
                orientation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0),
            ),
            covariance=np.zeros(36),
        ),
        twist=T["geometry_msgs/msg/TwistWithCovariance"](
            twist=T["geometry_msgs/msg/Twist"](linear=v, angular=v), covariance=np.zeros(36)
        ),
    )


def test_copy_of_bag_folder_keeps_working(tmp_path, rec):
    # Detection by content: a ROS 2 folder under any name.
    path = write_bag(rec, tmp_path / "b", "mcap", "derived", "map")
    copy = tmp_path / "renamed.data"
    shutil.copytree(path, copy)
    assert looks_like_rosbag(copy)
    (out,) = _read(copy)
    assert out.recording_id == "renamed.data"


def _rotated(rec, angle: float):
    """`rec` with the whole scene turned by `angle` (rad) about the map origin."""
    import pyarrow as pa

    t = rec.tracks.to_pandas()
    c, s = np.cos(angle), np.sin(angle)
    for a, b in (("x", "y"), ("vx", "vy"), ("ax", "ay")):
        t[a], t[b] = c * t[a] - s * t[b], s * t[a] + c * t[b]
    t["heading"] = t["heading"] + angle
    return type(rec)(rec.meta, pa.Table.from_pandas(t, preserve_index=False), rec.agents, rec.lanes)


def test_road_direction_inferred_and_from_lanes_file(tmp_path, rec):
    path = write_bag(_rotated(rec, np.deg2rad(30.0)), tmp_path / "b.bag", "ros1", "derived", "map")
    (out,) = _read(path)
    road = json.loads(out.extra_metadata["rosbag.road_frame"])
    assert abs(road["heading_rad"] - np.deg2rad(30.0)) < 1e-3
    j = _joined(rec, out, "derived")  # back in the road frame: the original coordinates
    assert np.abs(j.x - j.x_b).max() < 0.3 and np.abs(j.y - j.y_b).max() < 0.3
    assert (j.lane_id == j.lane_id_b).mean() >= 0.99
    lanes = tmp_path / "road.yaml"
    lanes.write_text(
        "road: {heading_deg: 30.0, origin: [0.0, 0.0]}\ncarriageways:\n"
        f"  - {{id: 1, travel_direction: -1, markings: {[-v for v in UPPER]}}}\n"
        f"  - {{id: 2, travel_direction: 1, markings: {[-v for v in LOWER]}}}\n",
        encoding="utf-8",
    )
    (exact,) = _read(path, lanes=lanes)
    j = _joined(rec, exact, "derived")
    assert np.abs(j.x - j.x_b).max() < 1e-9 and np.abs(j.vy - j.vy_b).max() < 1e-9
    assert (j.lane_id.fillna(0) == j.lane_id_b.fillna(0)).all()


def test_a_zero_or_negative_box_is_no_size():
    """A box of length -3 or width 0 was kept as the vehicle's size (highD refuses such rows); now the class
    default is used, and the warning counts them."""
    import warnings

    import numpy as np

    from converters.rosbag.convert import RosbagWarning, _sizes

    v = {"length": np.array([4.0, -3.0, 5.0, np.nan]), "width": np.array([1.9, 1.8, 0.0, np.nan])}
    cls = np.array([1, 2, 1, 1])  # car, truck, car, car
    with warnings.catch_warnings(record=True) as got:
        warnings.simplefilter("always")
        length, width = _sizes(v, cls, Path("x.bag"), "/objects", odometry=False)
    assert length.tolist() == [4.0, 12.0, 5.0, 4.5] and width.tolist() == [1.9, 1.8, 1.8, 1.8]
    (w,) = [x for x in got if issubclass(x.category, RosbagWarning)]
    assert "3 states give no box size (2 a zero or negative one)" in str(w.message)
