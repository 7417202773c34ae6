"""Channels as data: every channel samllm writes is declared once (samllm.store.channels), the prediction and
metrics schemas are generated from schemas/unified.json and the messages validate against them, ground truth
is stripped by the schema's `future` flag, and evaluate reads replays written before schema v4."""

from __future__ import annotations

import json
from pathlib import Path

import jsonschema
import numpy as np
import pyarrow as pa
import pytest

from samllm import schema
from samllm.predictors.base import Prediction, Predictor
from samllm.predictors.table import predictions_table
from samllm.replay import replay, strip_future
from samllm.replay.aligned import align
from samllm.store import channel_schemas, channels, save_mcap
from samllm.store.mcap_face import JSON, JSON_SCHEMA, Channel, json_bytes, open_writer
from samllm.store.mcap_reader import open_reader

SCHEMAS = Path(__file__).resolve().parents[2] / "schemas"


class Mixed(Predictor):
    """Answers in every representation: SAM parameters (left), answer points (keep), unparsed (every 5th)."""

    name = "mixed"

    def predict(self, samples):
        t = self.grid.traj_times()
        out = []
        for i, r in enumerate(samples):
            xy = np.column_stack([r["vx"] * t, 0.1 * t])
            kw = dict(tokens=7, latency_s=0.0125, raw_text="text", thought="Thought: mixed")
            if i % 5 == 4:
                bad = Prediction(r["sample_id"], None, None, "points", None, None, t, xy * np.nan, **kw)
                bad.parse_ok, bad.parse_reason = False, "no Final Answer line"
                out.append(bad)
            elif i % 2:
                sam = {"W": 3.5, "D": 4.25, "v0": 0.5, "dvx": -0.75}
                out.append(Prediction(r["sample_id"], 1, [0.1, 0.85, 0.05], "sam", sam, None, t, xy, **kw))
            else:
                pts = np.array([[1.0, 0.0], [2.0, 0.125], [3.0, 0.25], [4.0, 0.5]])
                out.append(Prediction(r["sample_id"], 0, [0.9, 0.05, 0.05], "points", None, pts, t, xy, **kw))
        return out


@pytest.fixture(scope="module")
def outputs(synthetic_recording, tmp_path_factory):
    d = tmp_path_factory.mktemp("channels")
    src = save_mcap(synthetic_recording, d / "in.mcap")
    replay(src, d / "out.mcap", Mixed(), mode="stream", every=2.0)
    return src, d / "out.mcap"


def read(path: Path) -> tuple[dict, dict[str, list]]:
    """Channel records by topic (schema name, encodings, schema) and decoded messages by topic."""
    with open(path, "rb") as fh:
        r = open_reader(fh)
        chans, msgs = {}, {}
        for sch, ch, m in r.iter_messages():
            chans[ch.topic] = (sch.name, sch.encoding, ch.message_encoding, json.loads(sch.data))
            msgs.setdefault(ch.topic, []).append(json.loads(m.data))
    return chans, msgs


def test_every_written_channel_is_a_declared_one(outputs):
    src, out = outputs
    declared = {c.topic: c for c in channels.RECORDING_CHANNELS + channels.REPLAY_CHANNELS}
    in_chans, _ = read(src)
    out_chans, _ = read(out)
    assert set(in_chans) == {c.topic for c in channels.RECORDING_CHANNELS}
    assert set(out_chans) == set(declared)  # Mixed gives thoughts, so /samllm/reasoning is there too
    for topic, (name, sch_enc, msg_enc, _) in out_chans.items():
        assert (name, sch_enc, msg_enc) == (declared[topic].schema_name, "jsonschema", "json"), topic
    assert all(c.topic.startswith(channels.REPLAY_TOPIC_PREFIX) for c in channels.REPLAY_CHANNELS)
    assert not any(c.topic.startswith(channels.REPLAY_TOPIC_PREFIX) for c in channels.RECORDING_CHANNELS)


def test_prediction_and_metrics_messages_validate_against_the_generated_schemas(outputs):
    _, out = outputs
    chans, msgs = read(out)
    for topic, name in (
        (channels.PREDICTION.topic, "samllm.Predictions"),
        (channels.METRICS.topic, "samllm.Metrics"),
    ):
        generated = channel_schemas.message_schema(name)
        assert chans[topic][3] == generated  # the file carries the generated schema itself
        validator = jsonschema.Draft202012Validator(generated)
        assert len(msgs[topic]) >= 20
        for m in msgs[topic]:
            validator.validate(m)
    items = [p for m in msgs[channels.PREDICTION.topic] for p in m["predictions"]]
    reps = {(p["representation"], p["parse_ok"]) for p in items}
    assert reps == {("sam", True), ("points", True), ("points", False)}
    # A message that breaks the schema is caught: the old latency_ms spelling, a nested SAM object.
    bad = dict(items[0])
    bad["latency_ms"] = bad.pop("latency_s") * 1000
    with pytest.raises(jsonschema.ValidationError, match="latency_s"):
        jsonschema.validate(
            {"timestamp": {"sec": 0, "nsec": 0}, "predictions": [bad]}, chans[channels.PREDICTION.topic][3]
        )


def test_prediction_items_are_the_predictions_table_rows(outputs):
    """The fields shared with the predictions Parquet hold the same values (one definition, two carriers)."""
    _, out = outputs
    _, msgs = read(out)
    items = [p for m in msgs[channels.PREDICTION.topic] for p in m["predictions"]]
    names = [f["name"] for f in channel_schemas.message_fields("samllm.Predictions")]
    assert all(list(p) == names for p in items)  # every field, in the schema's order
    sam = next(p for p in items if p["representation"] == "sam")
    assert (sam["sam_W"], sam["sam_D"], sam["sam_v0"], sam["sam_dvx"]) == (3.5, 4.25, 0.5, -0.75)
    assert sam["probs"] == [0.1, 0.85, 0.05] and sam["points_x"] is None and sam["intention_label"] == "left"
    pts = next(p for p in items if p["points_x"] is not None)
    assert pts["points_x"] == [1.0, 2.0, 3.0, 4.0] and pts["points_y"] == [0.0, 0.125, 0.25, 0.5]
    assert pts["latency_s"] == 0.0125 and pts["tokens"] == 7 and pts["sam_W"] is None
    table = predictions_table(
        Mixed().predict([{"sample_id": "a", "vx": 1.0}, {"sample_id": "b", "vx": 1.0}]), "mixed"
    )
    shared = set(table.column_names) & set(names)
    assert shared == set(table.column_names) - {"traj_t", "traj_x", "traj_y"}


def test_shipped_schema_files_are_the_generated_ones():
    for file, channel in channels.SHIPPED.items():
        assert (SCHEMAS / file).read_text() == channels.shipped_text(channel), (
            f"schemas/{file} is stale: run python -c 'import samllm.store.channels as c; "
            'c.write_shipped("schemas")\''
        )


def test_the_writer_refuses_fields_the_schema_does_not_list(outputs, monkeypatch, tmp_path):
    import samllm.replay.channels as rc

    real = rc.message_fields
    monkeypatch.setattr(rc, "message_fields", lambda name: real(name) + [{"name": "confidence"}])
    with pytest.raises(RuntimeError, match="confidence"):
        replay(outputs[0], tmp_path / "x.mcap", Mixed(), mode="stream", every=20.0)
    assert not (tmp_path / "x.mcap").exists()


def test_ground_truth_is_stripped_by_the_future_flag(monkeypatch):
    future = schema.future_fields("samples")
    # Every field of the former name rules is flagged, and fields no prefix caught (thought, split) too.
    for f in schema.field_names("samples"):
        if f.startswith(("gt_", "ans4_", "ans20_", "sam_", "answer_")):
            assert f in future, f
    assert {"intention", "split", "drop_reason", "lc_offset_s", "thought"} <= future
    assert not {"sample_id", "t_ins", "vx", "hist_x", "nb_ahead_dx", "prompt", "kind"} & future
    table = pa.table({"sample_id": ["a"], "vx": [1.0], "gt_x": [[1.0]], "thought": ["t"], "intention": [0]})
    assert strip_future(table).column_names == ["sample_id", "vx"]
    # The flag, not the name, decides: a field flagged future under any name goes.
    real = schema.fields

    def flagged(table_name, include_optional=True):
        out = real(table_name, include_optional)
        return [dict(f, future=True) if f["name"] == "vx" else f for f in out]

    monkeypatch.setattr(schema, "fields", flagged)
    assert strip_future(table).column_names == ["sample_id"]


def test_evaluate_reads_replays_written_before_schema_v4():
    """Rows of a v3 replay (latency_ms, nested sam_params) and of a v4 one give the same EvalSet."""
    from samllm.evaluate.load import _replay_set

    ev = {"t": [1.0, 2.0, 3.0, 4.0], "pred_x": [1.0, 2.0, 3.0, 4.0], "pred_y": [0.5, 1.0, 1.5, 2.0]}
    ev |= {"true_x": [1.0, 2.5, 3.0, 4.0], "true_y": [0.0, 1.0, 1.5, 2.0]}
    ev |= {"lat_err": [0.5, 0.0, 0.0, 0.0], "lon_err": [0.0, -0.5, 0.0, 0.0]}
    common = {
        "sample_id": "s1",
        "intention": 1,
        "true_intention": 1,
        "tokens": 9,
        "parse_ok": True,
        "eval": ev,
    }
    old = dict(common, latency_ms=250.0, sam_params={"W": 3.5, "D": 4.0, "v0": 0.5, "dvx": 0.25})
    new = dict(common, latency_s=0.25, sam_W=3.5, sam_D=4.0, sam_v0=0.5, sam_dvx=0.25)
    keep_old = dict(common, sample_id="s2", latency_ms=10.0, sam_params=None)
    keep_new = dict(common, sample_id="s2", latency_s=0.01, sam_W=None, sam_D=None, sam_v0=None, sam_dvx=None)
    rep = {"predictor": "x"}  # no sample_config: the default grid (evaluation at 1-4 s)
    a = _replay_set(Path("old.mcap"), [old, keep_old], rep)
    b = _replay_set(Path("new.mcap"), [new, keep_new], rep)
    assert a.latency_s.tolist() == b.latency_s.tolist() == [0.25, 0.01]
    np.testing.assert_array_equal(a.sam_params, b.sam_params)
    assert a.sam_params[0].tolist() == [3.5, 4.0, 0.5, 0.25] and np.isnan(a.sam_params[1]).all()
    with pytest.raises(KeyError):  # neither spelling: not a samllm row
        _replay_set(Path("bad.mcap"), [dict(common)], rep)


def test_aligned_errors_are_prediction_minus_truth():
    t = np.array([0.0, 1.0, 2.0])
    preds = [
        Prediction("a", 0, None, "points", None, None, t, np.array([[0, 0], [10, 0.5], [20, 1.0]])),
        Prediction("b", None, None, "points", None, None, t, np.full((3, 2), np.nan), parse_ok=False),
    ]
    lists = pa.list_(pa.float64())
    truth = pa.table(
        {
            "sample_id": ["a", "b"],
            "intention": pa.array([1, None], pa.int8()),
            "gt_t": pa.array([[1.0, 2.0], [1.0, 2.0]], lists),
            "gt_x": pa.array([[11.0, 19.0], [1.0, 2.0]], lists),
            "gt_y": pa.array([[0.0, 3.0], [0.0, 0.0]], lists),
        }
    )
    al = align(truth, preds, np.array([1.0, 2.0]))
    assert al.lat_err[0].tolist() == [0.5, -2.0] and al.lon_err[0].tolist() == [-1.0, 1.0]
    assert al.evaluated.tolist() == [True, False] and al.intent_pred.tolist() == [0, -1]
    assert al.correct.tolist() == [False, False] and np.isnan(al.lat_err[1]).all()


def test_generic_face_round_trip(tmp_path):
    toy = Channel("/toy", "toy.Msg", lambda name, unit: {"title": name, "description": unit}, json_bytes)
    path = tmp_path / "toy.mcap"
    with open_writer(path) as writer:
        reg = toy.register(writer, unit="m")
        reg.write(2_000_000_000, {"x": 1.5}, sequence=3)
    with open(path, "rb") as fh:
        ((sch, ch, msg),) = list(open_reader(fh).iter_messages())
    assert (ch.topic, ch.message_encoding, sch.encoding, sch.name) == ("/toy", JSON, JSON_SCHEMA, "toy.Msg")
    assert (JSON, JSON_SCHEMA) == ("json", "jsonschema")
    assert json.loads(sch.data) == {"title": "toy.Msg", "description": "m"}
    assert (
        msg.data == b'{"x":1.5}' and msg.log_time == msg.publish_time == 2_000_000_000 and msg.sequence == 3
    )
    with pytest.raises(TypeError):  # the schema function needs its context
        toy.schema_text()
    with pytest.raises(KeyError, match="/samllm/prediction"):
        channels.by_topic("/nope")
    assert channels.by_topic("/scene") is channels.SCENE


def test_an_error_inside_open_writer_leaves_no_finished_file(tmp_path):
    path = tmp_path / "broken.mcap"
    with pytest.raises(ValueError), open_writer(path) as writer:
        channels.LANES.register(writer)
        raise ValueError("stop")
    from mcap.exceptions import McapError

    assert path.stat().st_size < 100  # the magic and the header only: nothing was flushed as finished
    with open(path, "rb") as fh, pytest.raises(McapError):  # no footer: not a readable MCAP
        list(open_reader(fh).iter_messages())


def test_every_scene_entity_comes_from_the_one_builder(outputs):
    from samllm.foxglove import entity_texts

    keys = list(json.loads(entity_texts('{"sec":0,"nsec":0}', '"x"')[0].as_py()))
    _, out = outputs
    _, msgs = read(out)
    seen = set()
    for topic in (channels.SCENE.topic, channels.PREDICTION_SCENE.topic):
        for m in msgs[topic][::50]:
            for e in m["entities"]:
                assert list(e) == keys and e["frame_id"] == "map"
                seen.add(e["id"].split("/")[0])
    assert seen == {"lanes", "agent", "prediction"}
