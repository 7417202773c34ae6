"""Several bags as one recording (a split ROS 2 bag), and topic include/exclude on the bag converter."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
from rosbag_fixtures import STAMP0_NS, known_recording, write_bag

from samllm.converters.rosbag import read_bag
from samllm.errors import SourceError
from samllm.store import load_recording


def samllm(*args):
    return subprocess.run(
        [sys.executable, "-m", "samllm", *map(str, args)], capture_output=True, text=True, timeout=300
    )


def split_bag(src, parts, at_ns):
    """Copy a ROS 2 bag into two bags (as `ros2 bag record --max-bag-duration` splits one): messages logged
    before `at_ns` into parts[0], the rest into parts[1]; every part has every connection."""
    from rosbags.rosbag2 import Reader, Writer

    with Reader(src) as reader:
        writers = [Writer(p, version=9) for p in parts]
        conns = []
        for w in writers:
            w.open()
            conns.append(
                {
                    c.id: w.add_connection(c.topic, c.msgtype, msgdef=c.msgdef.data, rihs01=c.digest)
                    for c in reader.connections
                }
            )
        for conn, stamp, raw in reader.messages():
            k = 0 if stamp < at_ns else 1
            writers[k].write(conns[k][conn.id], stamp, raw)
        for w in writers:
            w.close()


@pytest.fixture(scope="module")
def bags(tmp_path_factory):
    d = tmp_path_factory.mktemp("multibag")
    rec = known_recording(d / "known", num_vehicles=8, num_frames=250, seed=7)
    full = write_bag(rec, d / "full", "sqlite3", "derived", "map")
    parts = [d / "drive_0", d / "drive_1"]
    split_bag(full, parts, STAMP0_NS + 5 * 10**9)  # 10 s of data, cut at 5 s
    return d, rec, full, parts


def test_split_bag_converts_as_the_whole(bags):
    d, _rec, full, parts = bags
    whole = read_bag(full, recording_id="drive")[0]
    joined = read_bag(parts, recording_id="drive")[0]
    assert len(joined) == len(whole) > 1000
    for col in ("frame", "agent_id", "t", "x", "y", "vx", "heading", "lane_id"):
        assert joined.tracks.column(col).equals(whole.tracks.column(col)), col
    assert joined.agents.equals(whole.agents)
    assert joined.meta["time_origin_ns"] == whole.meta["time_origin_ns"] == STAMP0_NS
    assert joined.meta["source_path"] == f"{parts[0]}, {parts[1]}"
    assert json.loads(joined.extra_metadata["rosbag.paths"]) == [str(p) for p in parts]
    # One part alone is only its half.
    second = read_bag(parts[1])[0]
    assert 0 < len(second) < len(whole) and second.meta["time_origin_ns"] >= STAMP0_NS + 5 * 10**9 - 10**8


def test_convert_command_takes_several_bags(bags):
    d, _rec, full, parts = bags
    out = d / "out"
    res = samllm("convert", *parts, out, "--recording-id", "drive")
    assert res.returncode == 0, res.stderr
    assert "converted 1 recording(s)" in res.stdout
    got = load_recording(out / "drive")
    want = read_bag(full, recording_id="drive")[0]
    assert np.array_equal(got.tracks.column("x").to_numpy(), want.tracks.column("x").to_numpy())
    assert (out / "drive.mcap").is_file()


def test_several_inputs_must_all_be_bags(bags, synthetic_prefix, tmp_path):
    _d, rec, _full, parts = bags
    res = samllm("convert", parts[0], synthetic_prefix, tmp_path / "out")
    assert (
        res.returncode == 2
        and "only when all are ROS bags" in res.stderr
        and str(synthetic_prefix) in res.stderr
    )
    ros1 = write_bag(rec, tmp_path / "b.bag", "ros1", "derived", "map")
    with pytest.raises(SourceError, match="must be of one kind"):
        read_bag([parts[0], ros1])
    assert not (tmp_path / "out").exists()


@pytest.fixture(scope="module")
def odometry_bag(tmp_path_factory):
    d = tmp_path_factory.mktemp("odom")
    rec = known_recording(d / "known", num_vehicles=5, num_frames=150, seed=11)
    return rec, write_bag(rec, d / "odom", "sqlite3", "odometry", "map")  # one /vehicle_N/odom per vehicle


def test_topic_include_and_exclude(odometry_bag):
    rec, bag = odometry_bag
    ids = sorted(rec.agents.column("agent_id").to_pylist())
    everything = read_bag(bag)[0]
    assert everything.agents.num_rows == len(ids)
    some = read_bag(bag, topic=["/vehicle_*/odom"], exclude_topics=[f"/vehicle_{ids[0]}/odom"])[0]
    assert some.agents.num_rows == len(ids) - 1
    topics = json.loads(some.extra_metadata["rosbag.topics"])
    assert f"/vehicle_{ids[0]}/odom" not in topics and len(topics) == len(ids) - 1
    with pytest.raises(SourceError, match="no topic of a convertible type"):
        read_bag(bag, exclude_topics=["/vehicle_*"])
    with pytest.raises(SourceError, match="no convertible topic matches '/lidar/\\*'"):
        read_bag(bag, topic=["/lidar/*"])
    with pytest.raises(SourceError, match="both selected and excluded"):
        read_bag(bag, topic=[f"/vehicle_{ids[1]}/odom"], exclude_topics=[f"/vehicle_{ids[1]}/odom"])


def test_convert_exclude_topic_option(odometry_bag, tmp_path):
    rec, bag = odometry_bag
    ids = sorted(rec.agents.column("agent_id").to_pylist())
    res = samllm(
        "convert",
        bag,
        tmp_path / "out",
        "--exclude-topic",
        f"/vehicle_{ids[-1]}/odom",
        "--recording-id",
        "odo",
        "--to",
        "parquet",
    )
    assert res.returncode == 0, res.stderr
    assert load_recording(tmp_path / "out" / "odo").agents.num_rows == len(ids) - 1
    bad = samllm("convert", bag, tmp_path / "out2", "--topic", "/nothing/*")
    assert bad.returncode == 2 and "no convertible topic matches '/nothing/*'" in bad.stderr
