"""Source time: a ROS 2 bag converted and replayed keeps the bag's clock in the MCAP log times (t stays
seconds since the first state; the origin is recording.json's time_origin_ns), so the outputs overlay the
bag in Foxglove. highD has no source clock: its MCAP time is t."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
from mcap.reader import make_reader
from rosbag_fixtures import STAMP0_NS, known_recording, write_bag
from rosbags.highlevel import AnyReader

from samllm.store import load_recording


def samllm(*args):
    return subprocess.run(
        [sys.executable, "-m", "samllm", *map(str, args)], capture_output=True, text=True, timeout=300
    )


def mcap_times(path, topic):
    """(log_time, publish_time, message timestamp ns, message) of every message on `topic`."""
    out = []
    with open(path, "rb") as fh:
        for _s, _c, msg in make_reader(fh, validate_crcs=True).iter_messages(topics=[topic]):
            body = json.loads(msg.data)
            ts = body.get("timestamp")
            stamp = ts["sec"] * 1_000_000_000 + ts["nsec"] if ts else None
            out.append((msg.log_time, msg.publish_time, stamp, body))
    return out


def bag_header_stamps(bag, topic):
    with AnyReader([bag]) as reader:
        conns = [c for c in reader.connections if c.topic == topic]
        return sorted(
            reader.deserialize(raw, c.msgtype).header.stamp.sec * 1_000_000_000
            + reader.deserialize(raw, c.msgtype).header.stamp.nanosec
            for c, _t, raw in reader.messages(connections=conns)
        )


@pytest.fixture(scope="module")
def converted(tmp_path_factory):
    d = tmp_path_factory.mktemp("srctime")
    rec = known_recording(d / "known", num_vehicles=8, num_frames=250, seed=5)
    bag = write_bag(rec, d / "drive", "sqlite3", "derived", "map")  # a ROS 2 bag folder
    res = samllm("convert", bag, d / "out", "--recording-id", "drive")
    assert res.returncode == 0, res.stderr
    return d, bag, rec


def test_converted_mcap_keeps_the_bag_clock(converted):
    d, bag, _ = converted
    meta = json.loads((d / "out" / "drive" / "recording.json").read_text())
    origin = meta["time_origin_ns"]
    with AnyReader([bag]) as reader:
        topic = next(c.topic for c in reader.connections if c.msgtype.endswith("ObjectArray"))
    stamps = bag_header_stamps(bag, topic)
    assert origin == stamps[0] == STAMP0_NS  # t = 0 is the first state's header stamp
    rec = load_recording(d / "out" / "drive")
    t = np.unique(rec.tracks.column("t").to_numpy())
    assert t[0] == 0.0  # t stays seconds since the first state
    frames = mcap_times(d / "out" / "drive.mcap", "/tracks")
    log = np.array([f[0] for f in frames])
    assert np.array_equal(log, origin + np.round(t * 1e9).astype(np.int64))
    assert all(lt == pt == st for lt, pt, st, _ in frames)  # log = publish = the message's own timestamp
    # The converted frames sit on the bag's own stamps (resampled at the bag's 25 Hz: the same instants).
    assert set(log.tolist()) <= set(stamps) and log[0] == stamps[0] and log[-1] == stamps[-1]
    scene = mcap_times(d / "out" / "drive.mcap", "/scene")
    assert [s[0] for s in scene] == log.tolist()
    agents = mcap_times(d / "out" / "drive.mcap", "/agents")
    assert agents[0][0] == origin
    # Reading the MCAP back gives the same t (seconds since the first state), not bag-clock seconds.
    back = load_recording(d / "out" / "drive.mcap")
    assert np.array_equal(back.tracks.column("t").to_numpy(), rec.tracks.column("t").to_numpy())
    assert back.meta["time_origin_ns"] == origin


def test_replay_keeps_the_bag_clock(converted):
    d, bag, _ = converted
    out = d / "replay.mcap"
    res = samllm(
        "replay", d / "out" / "drive.mcap", out, "--predictor", "cv", "--mode", "stream", "--every", "1"
    )
    assert res.returncode == 0, res.stderr
    origin = json.loads((d / "out" / "drive" / "recording.json").read_text())["time_origin_ns"]
    preds = mcap_times(out, "/samllm/prediction")
    assert preds, "no predictions"
    for log_time, pub, stamp, body in preds:
        t0 = {p["t0"] for p in body["predictions"]}
        assert len(t0) == 1  # one message per prediction time
        assert log_time == pub == stamp == origin + round(t0.pop() * 1e9)
    tracks_in = [f[0] for f in mcap_times(d / "out" / "drive.mcap", "/tracks")]
    assert [f[0] for f in mcap_times(out, "/tracks")] == tracks_in  # input channels unchanged
    assert tracks_in[0] <= preds[0][0] <= preds[-1][0] <= tracks_in[-1]  # predictions inside the bag's span
    metrics = mcap_times(out, "/samllm/metrics")
    assert [m[0] for m in metrics] == [p[0] for p in preds]


def test_highd_keeps_its_documented_origin(tmp_path, synthetic_prefix):
    res = samllm("convert", synthetic_prefix, tmp_path / "out", "--to", "both")
    assert res.returncode == 0, res.stderr
    meta = json.loads((tmp_path / "out" / "01" / "recording.json").read_text())
    assert "time_origin_ns" not in meta or meta["time_origin_ns"] is None
    frames = mcap_times(tmp_path / "out" / "01.mcap", "/tracks")
    rec = load_recording(tmp_path / "out" / "01")
    t = np.unique(rec.tracks.column("t").to_numpy())
    assert [f[0] for f in frames] == np.round(t * 1e9).astype(np.int64).tolist()  # the MCAP clock is t
