"""The Foxglove layout names only channels (and fields) samllm writes; replays register no empty channel;
metadata values are all JSON."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
from mcap.reader import make_reader

from samllm.layout import REASONING_TOPIC, foxglove_layout, layout_topics
from samllm.predictors import get_predictor
from samllm.replay import replay
from samllm.store import save_mcap
from tests.replay.test_replay import Spy


def channels_and_messages(path):
    with open(path, "rb") as fh:
        reader = make_reader(fh, validate_crcs=True)
        summary = reader.get_summary()
        topics = {c.topic for c in summary.channels.values()}
        first: dict[str, dict] = {}
        counts: dict[str, int] = {}
        for _s, ch, msg in reader.iter_messages():
            counts[ch.topic] = counts.get(ch.topic, 0) + 1
            first.setdefault(ch.topic, json.loads(msg.data))
        fh.seek(0)
        meta = {m.name: dict(m.metadata) for m in make_reader(fh).iter_metadata()}
    return topics, counts, first, meta


@pytest.fixture(scope="module")
def replays(synthetic_recording, tmp_path_factory):
    d = tmp_path_factory.mktemp("layout")
    src = save_mcap(synthetic_recording, d / "in.mcap")
    replay(src, d / "spy.mcap", Spy(), mode="events", batch_size=8)  # explains itself, like the LLM
    replay(src, d / "cv.mcap", get_predictor("cv"), mode="events")
    return {"spy": channels_and_messages(d / "spy.mcap"), "cv": channels_and_messages(d / "cv.mcap")}


def test_layout_command_prints_the_layout(tmp_path):
    res = subprocess.run(
        [sys.executable, "-m", "samllm", "layout"], capture_output=True, text=True, timeout=120
    )
    assert res.returncode == 0, res.stderr
    assert json.loads(res.stdout) == foxglove_layout()
    out = tmp_path / "samllm.json"
    res = subprocess.run(
        [sys.executable, "-m", "samllm", "layout", "--out", out], capture_output=True, text=True, timeout=120
    )
    assert res.returncode == 0 and json.loads(out.read_text()) == foxglove_layout()


def test_layout_panels():
    lay = foxglove_layout()
    cfg = lay["configById"]
    assert sorted(k.split("!")[0] for k in cfg) == ["3D", "Plot", "RawMessages", "RosOut"]
    assert cfg["3D!samllm"]["followTf"] == "map"
    assert set(cfg["3D!samllm"]["topics"]) == {"/scene", "/samllm/prediction/scene"}
    assert cfg["RosOut!samllm"]["topicToRender"] == "/samllm/reasoning"
    assert cfg["RawMessages!samllm"]["topicPath"] == "/samllm/prediction"

    def leaves(node):
        return [node] if isinstance(node, str) else leaves(node["first"]) + leaves(node["second"])

    assert sorted(leaves(lay["layout"])) == sorted(cfg)  # every panel placed once


def test_layout_names_only_channels_and_fields_samllm_writes(replays):
    topics, counts, first, _ = replays["spy"]
    schema = json.loads(open("schemas/samllm_metrics.json").read())["properties"]
    for topic, fields in layout_topics(foxglove_layout()).items():
        assert topic in topics and counts.get(topic, 0) > 0, topic
        for field in fields:
            assert field in schema and field in first[topic], (topic, field)
            assert isinstance(first[topic][field], int | float | None), (topic, field)


def test_no_empty_channels(replays):
    for name, (topics, counts, _, _) in replays.items():
        empty = sorted(t for t in topics if counts.get(t, 0) == 0)
        assert empty == [], f"{name} replay registers channels without messages: {empty}"
    assert REASONING_TOPIC in replays["spy"][0] and REASONING_TOPIC not in replays["cv"][0]


def test_every_metadata_value_is_json(replays):
    for name, (_, _, _, meta) in replays.items():
        for record, values in meta.items():
            for key, text in values.items():
                try:
                    json.loads(text)
                except json.JSONDecodeError:
                    pytest.fail(f"{name}: metadata {record}.{key} is not JSON: {text[:60]!r}")
    rep = {k: json.loads(v) for k, v in replays["cv"][3]["samllm.replay"].items()}
    assert rep["predictor"] == "cv" and rep["mode"] == "events" and rep["predictions"] > 0
    assert rep["model"] is None and rep["every_s"] is None
    sch = {k: json.loads(v) for k, v in replays["cv"][3]["samllm.schema"].items()}
    assert isinstance(sch["version"], int) and isinstance(sch["tracks_columns"], list)


def test_metadata_values_written_before_the_rule_still_read():
    from samllm.store.metadata import decode, decode_text, encode

    assert encode({"predictor": "cv", "n": 98, "cfg": {"h": 4.0}, "none": None}) == {
        "predictor": '"cv"',
        "n": "98",
        "cfg": '{"h": 4.0}',
        "none": "null",
    }
    assert decode({"predictor": "cv", "mode": '"events"', "n": "98"}) == {
        "predictor": "cv",
        "mode": "events",
        "n": 98,
    }
    # rosbag.* records hold strings: plain text in old files, JSON-quoted now.
    assert decode_text('"map"') == "map" and decode_text("map") == "map"
    assert decode_text("1234") == "1234" and decode_text('{"rows": []}') == '{"rows": []}'
    assert decode_text(json.dumps('{"rows": []}')) == '{"rows": []}'
    # Never a bare NaN (not JSON) in a metadata value: null instead.
    assert encode({"bad": float("nan"), "nested": {"x": [1.0, float("inf")]}}) == {
        "bad": "null",
        "nested": '{"x": [1.0, null]}',
    }


def test_plot_title_uses_foxglove_s_key():
    plot = foxglove_layout()["configById"]["Plot!samllm"]
    assert plot["foxglovePanelTitle"] == "running errors (m)" and "title" not in plot


def test_layout_aims_the_camera_at_the_recording_s_road(tmp_path):
    from samllm.embedded_sample import sample_dir
    from samllm.layout import road_view

    assert road_view([0.0, 420.0, np.nan], [-33.0, -10.0, 5.0]) == ((210.0, -21.5), 504.0)
    assert road_view([1.0], [2.0]) == ((1.0, 2.0), 60.0)  # at least 50 m of view
    out = tmp_path / "l.json"
    res = subprocess.run(
        [
            sys.executable,
            "-m",
            "samllm",
            "layout",
            "--recording",
            str(sample_dir() / "01"),
            "--out",
            str(out),
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert res.returncode == 0, res.stderr
    cam = json.loads(out.read_text())["configById"]["3D!samllm"]["cameraState"]
    # the embedded sample's road: x 0-420 m, y about -33 to -10 m
    assert 150 < cam["target"][0] < 270 and -30 < cam["target"][1] < -12 and cam["distance"] > 400
