"""Replay: no future reaches a stream prediction, the output MCAP's channels, atomic output, unparsed
answers kept, evaluation of the replay file and gates."""

from __future__ import annotations

import json
import subprocess
import sys

import jsonschema
import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pytest

from samllm.predictors import get_predictor
from samllm.predictors.base import Prediction, Predictor
from samllm.recording import Recording
from samllm.replay import replay, stream_queries
from samllm.schema import future_fields
from samllm.store import save_mcap
from samllm.store.mcap_reader import open_reader
from tests.store.test_store import node_reader_available, read_with_node


def truncate(rec: Recording, t_end: float) -> Recording:
    """The recording as an online system sees it at t_end: no row after that time."""
    keep = pc.less_equal(rec.tracks.column("t"), t_end + 1e-9)
    tracks = rec.tracks.filter(keep)
    return Recording(rec.meta, tracks, rec.agents, rec.lanes)


def test_no_future_data_reaches_a_stream_prediction(synthetic_recording):
    rec = synthetic_recording
    t_end = 30.0
    full, _truth, _ = stream_queries(rec, every=0.4)
    cut, _, _ = stream_queries(truncate(rec, t_end), every=0.4)
    # Every column a predictor sees is identical whether or not the future exists.
    sel_full = full.filter(pc.less_equal(full.column("t_ins"), t_end))
    sel_cut = cut.filter(pc.less_equal(cut.column("t_ins"), t_end))
    assert sel_full.num_rows > 100
    ids = set(sel_cut.column("sample_id").to_pylist())
    sel_full = sel_full.filter(pa.array([s in ids for s in sel_full.column("sample_id").to_pylist()]))
    assert sel_full.num_rows == sel_cut.num_rows
    assert sel_full.sort_by("sample_id").equals(sel_cut.sort_by("sample_id"))
    assert not set(full.column_names) & future_fields("samples")


class Spy(Predictor):
    """Records what it is shown; answers 'unparsed' for every third sample."""

    name = "spy"

    def __init__(self):
        self.seen: list[dict] = []

    def predict(self, samples):
        self.seen.extend(samples)
        out = []
        t = self.grid.traj_times()
        for i, r in enumerate(samples):
            ok = i % 3 != 2
            xy = np.column_stack([r["vx"] * t, np.zeros_like(t)]) if ok else np.full((len(t), 2), np.nan)
            out.append(
                Prediction(
                    r["sample_id"],
                    0 if ok else None,
                    [0.8, 0.1, 0.1] if ok else None,
                    "points",
                    None,
                    None,
                    t,
                    xy,
                    thought="Thought: spy" if ok else None,
                    raw_text="garbage",
                    tokens=5,
                    latency_s=0.01,
                    parse_ok=ok,
                    parse_reason=None if ok else "no Final Answer line",
                )
            )
        return out


@pytest.fixture(scope="module")
def replayed(synthetic_recording, tmp_path_factory):
    d = tmp_path_factory.mktemp("replay")
    src = save_mcap(synthetic_recording, d / "in.mcap")
    spy = Spy()
    res = replay(src, d / "out.mcap", spy, mode="stream", every=0.8, batch_size=7)
    return src, d / "out.mcap", res, spy


def read_all(path):
    with open(path, "rb") as fh:
        r = open_reader(fh)
        meta = {m.name: dict(m.metadata) for m in r.iter_metadata()}
        msgs = {}
        for sch, ch, m in r.iter_messages():
            msgs.setdefault(ch.topic, []).append((sch, m))
    return meta, msgs


def test_predictor_sees_no_ground_truth(replayed):
    _, _, res, spy = replayed
    assert len(spy.seen) == res.predictions > 50
    future = future_fields("samples")
    assert {"intention", "gt_x", "sam_W", "lc_offset_s", "answer_sam", "thought"} <= future
    for row in spy.seen[:50]:
        assert not set(row) & future


def test_output_keeps_input_channels_and_adds_predictions(replayed):
    src, out, res, _ = replayed
    in_meta, in_msgs = read_all(src)
    meta, msgs = read_all(out)
    for topic, items in in_msgs.items():
        assert [m.data for _, m in msgs[topic]] == [m.data for _, m in items], topic
        assert [m.log_time for _, m in msgs[topic]] == [m.log_time for _, m in items]
    assert set(msgs) == set(in_msgs) | {
        "/samllm/prediction",
        "/samllm/prediction/scene",
        "/samllm/reasoning",
        "/samllm/metrics",
    }
    rep = {k: json.loads(v) for k, v in meta["samllm.replay"].items()}  # every metadata value is JSON
    assert rep["predictor"] == "spy" and rep["mode"] == "stream" and rep["predictions"] == res.predictions
    assert rep["schema_version"] >= 1 and isinstance(rep["sample_config"], dict)
    assert meta["samllm.recording"] == in_meta["samllm.recording"]
    preds = [p for _, m in msgs["/samllm/prediction"] for p in json.loads(m.data)["predictions"]]
    assert len(preds) == res.predictions
    # An unparseable answer is written with its status, never dropped.
    bad = [p for p in preds if not p["parse_ok"]]
    assert len(bad) == res.predictions // 3 or len(bad) > 0
    assert all(p["intention"] is None and p["parse_reason"] == "no Final Answer line" for p in bad)
    assert len(msgs["/samllm/reasoning"]) == len(preds) - len(bad)
    for topic in ("/samllm/prediction", "/samllm/prediction/scene", "/samllm/reasoning", "/samllm/metrics"):
        for sch, m in msgs[topic][:40]:
            data = json.loads(m.data)
            jsonschema.validate(data, json.loads(sch.data))
            stamp = data.get("timestamp") or data["entities"][0]["timestamp"]
            assert set(stamp) == {"sec", "nsec"} and m.log_time == m.publish_time
            assert m.log_time == stamp["sec"] * 10**9 + stamp["nsec"]


def test_prediction_geometry_in_the_map_frame(replayed, synthetic_recording):
    _, out, _, _ = replayed
    _, msgs = read_all(out)
    rows = {(r["agent_id"], r["frame"]): r for r in synthetic_recording.tracks.to_pylist()}
    checked = 0
    for _, m in msgs["/samllm/prediction"][::5]:
        for p in json.loads(m.data)["predictions"]:
            frame = round(p["t0"] * 25) + 1
            r = rows[(p["agent_id"], frame)]
            if not p["parse_ok"]:
                assert p["trajectory"] is None
                continue
            # The path starts at the vehicle; the truth follows the track 1 s later.
            assert p["trajectory"]["x"][0] == pytest.approx(r["x"], abs=1e-3)
            assert p["trajectory"]["y"][0] == pytest.approx(r["y"], abs=1e-3)
            if p["ground_truth"] is not None:
                later = rows[(p["agent_id"], frame + 25)]
                k = p["ground_truth"]["t"].index(1.0)
                assert p["ground_truth"]["x"][k] == pytest.approx(later["x"], abs=2e-3)
                assert p["ground_truth"]["y"][k] == pytest.approx(later["y"], abs=2e-3)
                checked += 1
            if p["parse_ok"] and p["eval"] is not None:
                # The spy drives straight along the road: its lateral error is minus the true lateral offset.
                assert p["eval"]["lat_err"][3] == pytest.approx(-p["eval"]["true_y"][3], abs=1e-3)
    assert checked > 10


def test_metrics_running_figures(replayed):
    _, out, res, _ = replayed
    _, msgs = read_all(out)
    last = json.loads(msgs["/samllm/metrics"][-1][1].data)
    from samllm.evaluate import evaluate

    r = evaluate(res.evalset())
    assert last["running_evaluated"] == r["samples"]
    assert last["running_accuracy"] == pytest.approx(r["overall_accuracy"])
    assert last["running_parse_failures"] >= r["parse_failures"]


def test_interrupted_replay_leaves_nothing(synthetic_recording, tmp_path):
    src = save_mcap(synthetic_recording, tmp_path / "in.mcap")

    def stop(_n, _total):
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        replay(src, tmp_path / "out.mcap", get_predictor("cv"), mode="events", progress=stop)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["in.mcap"]


@pytest.mark.skipif(node_reader_available() is not None, reason=str(node_reader_available()))
def test_replay_file_decodes_with_the_typescript_reader(replayed):
    _, out, _, _ = replayed
    d = read_with_node(out, keep=5)
    topics = {c["topic"]: c for c in d["channels"]}
    assert {"/samllm/prediction", "/samllm/prediction/scene", "/samllm/reasoning", "/samllm/metrics"} <= set(
        topics
    )
    for topic, msgs in d["messages"].items():
        sch = json.loads(topics[topic]["schema"])
        for m in msgs:
            jsonschema.validate(m["data"], sch)


def run_cli(*args):
    return subprocess.run(
        [sys.executable, "-m", "samllm.cli.main", *map(str, args)],
        capture_output=True,
        text=True,
        timeout=300,
    )


def test_replay_and_evaluate_cli_with_gates(synthetic_prefix, tmp_path):
    res = run_cli("replay", synthetic_prefix, tmp_path / "cv.mcap", "--predictor", "cv")
    assert res.returncode == 0, res.stderr
    assert "predictions at" in res.stdout and "intention accuracy" in res.stdout
    res = run_cli("replay", synthetic_prefix, tmp_path / "ca.mcap", "--predictor", "ca", "--limit", "10")
    assert res.returncode == 0, res.stderr
    ok = run_cli(
        "evaluate",
        tmp_path / "cv.mcap",
        tmp_path / "ca.mcap",
        "--out",
        tmp_path / "eval",
        "--fail-under",
        "acc=0.5",
    )
    assert ok.returncode == 0, ok.stderr
    assert "| cv |" in ok.stdout and "| ca |" in ok.stdout and "Table 2" in ok.stdout
    report = json.loads((tmp_path / "eval" / "report.json").read_text())
    assert [r["predictor"] for r in report] == ["cv", "ca"] and report[1]["samples"] == 10
    assert (tmp_path / "eval" / "report.md").is_file()
    gate = run_cli("evaluate", tmp_path / "cv.mcap", "--fail-under", "lat4=0.01", "--no-plots")
    assert gate.returncode == 1 and "GATE FAILED: cv: lat4" in gate.stderr
    bad = run_cli("evaluate", tmp_path / "cv.mcap", "--fail-under", "speed=3")
    assert bad.returncode == 2 and "bad gate" in bad.stderr


def test_stream_truth_matches_make_samples(synthetic_recording):
    """The replay's light ground truth equals make_samples(with_future=True) on the same queries."""
    from samllm.samples.make import make_samples

    inputs, truth, _ = stream_queries(synthetic_recording, every=1.2)
    full = make_samples(
        synthetic_recording,
        inputs.column("agent_id").to_numpy(),
        inputs.column("t_ins").to_numpy(),
        with_future=True,
    )
    assert truth.column("sample_id").equals(full.column("sample_id"))
    assert truth.column("intention").equals(full.column("intention").cast(pa.int8()))
    valid = full.column("gt_x").is_valid().to_numpy(zero_copy_only=False)
    assert valid.sum() > 100
    assert (truth.column("gt_x").is_valid().to_numpy(zero_copy_only=False) == valid).all()
    for col in ("gt_x", "gt_y", "gt_t"):
        a = np.asarray(truth.column(col).filter(pa.array(valid)).combine_chunks().flatten())
        b = np.asarray(full.column(col).filter(pa.array(valid)).combine_chunks().flatten())
        assert np.allclose(a, b, atol=1e-9)


def file_order_log_times(path) -> list[int]:
    """Log times of every message in the order they lie in the file (chunks opened in sequence), as a
    streaming reader sees them."""
    from mcap.records import Message
    from mcap.stream_reader import StreamReader

    with open(path, "rb") as fh:
        return [r.log_time for r in StreamReader(fh).records if isinstance(r, Message)]


@pytest.mark.parametrize("source", ["mcap", "highd"])
@pytest.mark.parametrize("mode", ["events", "stream"])
def test_replay_writes_messages_in_log_time_order(
    synthetic_recording, synthetic_prefix, tmp_path, source, mode
):
    src = save_mcap(synthetic_recording, tmp_path / "in.mcap") if source == "mcap" else synthetic_prefix
    out = tmp_path / "out.mcap"
    res = replay(src, out, get_predictor("cv"), mode=mode, every=0.8)
    times = file_order_log_times(out)
    assert res.predictions > 0 and len(times) > 2 * len(synthetic_recording.tracks.column("frame").unique())
    assert all(a <= b for a, b in zip(times, times[1:], strict=False)), "log times decrease in file order"
    # Every input message is still there, unchanged in number.
    counts = read_all(out)[1]
    assert len(counts["/tracks"]) == len(synthetic_recording.tracks.column("frame").unique())


@pytest.mark.skipif(node_reader_available() is not None, reason=str(node_reader_available()))
def test_replay_file_order_is_log_time_order_for_the_typescript_stream_reader(replayed):
    _, out, _, _ = replayed
    assert read_with_node(out, keep=1)["fileOrdered"]


def test_an_input_changed_between_the_two_passes_is_refused(synthetic_recording, tmp_path, monkeypatch):
    """The copy pass skips CRCs the first pass checked, so a file replaced in between must be refused."""
    import os

    import samllm.replay.run as run
    from samllm.errors import SourceError

    src = save_mcap(synthetic_recording, tmp_path / "in.mcap", scene=False)
    real_load = run._load

    def load_then_touch(log):
        rec = real_load(log)
        st = os.stat(src)
        os.utime(src, ns=(st.st_atime_ns, st.st_mtime_ns + 1_000_000_000))
        return rec

    monkeypatch.setattr(run, "_load", load_then_touch)
    with pytest.raises(SourceError, match="changed while it was being replayed"):
        replay(src, tmp_path / "out.mcap", get_predictor("cv"), limit=5)
    assert not (tmp_path / "out.mcap").exists()


def test_predictions_only_writes_samllm_channels_beside_the_input(replayed, tmp_path):
    """`--predictions-only`: only /samllm/* channels and the metadata, on the input's clock; far smaller than
    the full replay, and evaluated to the same figures."""
    from samllm.evaluate import evaluate
    from samllm.evaluate.load import from_replay
    from samllm.predictors import get_predictor

    src, full, _, _ = replayed
    out = tmp_path / "only.mcap"
    replay(src, full.parent / "cv_full.mcap", get_predictor("cv"), mode="stream", every=0.8, batch_size=7)
    replay(src, out, get_predictor("cv"), mode="stream", every=0.8, batch_size=7, predictions_only=True)
    meta, msgs = read_all(out)
    assert set(msgs) and all(t.startswith("/samllm/") for t in msgs), sorted(msgs)
    assert "samllm.replay" in meta
    _, full_msgs = read_all(full.parent / "cv_full.mcap")
    for topic in msgs:
        assert [m.log_time for _, m in msgs[topic]] == [m.log_time for _, m in full_msgs[topic]]
    assert out.stat().st_size < 0.5 * (full.parent / "cv_full.mcap").stat().st_size
    a, b = evaluate(from_replay(out)), evaluate(from_replay(full.parent / "cv_full.mcap"))
    assert a["overall_accuracy"] == b["overall_accuracy"] and a["lc_lat_rmse_last"] == b["lc_lat_rmse_last"]
    res = run_cli("replay", src, tmp_path / "cli.mcap", "-p", "cv", "--predictions-only", "--limit", "5")
    assert res.returncode == 0, res.stderr
    _, cli_msgs = read_all(tmp_path / "cli.mcap")
    assert all(t.startswith("/samllm/") for t in cli_msgs)
