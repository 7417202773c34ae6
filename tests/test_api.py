"""The Python API as a pandas/pyarrow user meets it: Recording views, predictors fed Tables and DataFrames,
a missing file that is a FileNotFoundError."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pyarrow as pa
import pytest

from samllm.errors import SamllmError, SourceError, SourceNotFound
from samllm.predictors import get_predictor


@pytest.fixture(scope="module")
def rec(synthetic_recording):
    return synthetic_recording


def test_len_repr_and_to_pandas(rec):
    assert len(rec) == rec.tracks.num_rows > 1000
    text = repr(rec)
    assert (
        text.startswith(f"Recording('{rec.recording_id}', source=") and "\n" not in text and len(text) < 200
    )
    assert f"{rec.agents.num_rows} agents, {rec.tracks.num_rows} states" in text
    assert f"{rec.num_frames} frames" in text and rec.num_frames == len(np.unique(rec.tracks.column("frame")))
    df = rec.to_pandas()
    assert isinstance(df, pd.DataFrame) and df.shape == (rec.tracks.num_rows, rec.tracks.num_columns)
    assert rec.to_pandas("agents").shape[0] == rec.agents.num_rows
    assert rec.to_arrow("lanes") is rec.lanes
    with pytest.raises(ValueError, match="table must be one of tracks, agents, lanes"):
        rec.to_pandas("frames")


def test_agent(rec):
    aid = int(rec.agents.column("agent_id")[3].as_py())
    one = rec.agent(aid)
    ids = rec.tracks.column("agent_id").to_numpy()
    assert len(one) == int((ids == aid).sum()) > 0
    assert set(one.tracks.column("agent_id").to_pylist()) == {aid} and one.agents.num_rows == 1
    assert np.all(np.diff(one.tracks.column("t").to_numpy()) > 0)  # in time order
    assert one.lanes is rec.lanes
    one.validated()  # still a valid recording
    with pytest.raises(KeyError, match="no agent 999999"):
        rec.agent(999999)


def test_window_is_a_zero_copy_slice(rec):
    w = rec.window(10.0, 20.0)
    t = w.tracks.column("t").to_numpy()
    assert len(w) > 0 and t.min() >= 10.0 and t.max() < 20.0
    full_t = rec.tracks.column("t").to_numpy()
    assert len(w) == int(((full_t >= 10.0) & (full_t < 20.0)).sum())
    # The same Arrow buffer, at an offset: no copy of the states.
    assert (
        w.tracks.column("x").chunks[0].buffers()[1].address
        == rec.tracks.column("x").chunks[0].buffers()[1].address
    )
    assert set(w.agents.column("agent_id").to_pylist()) == set(w.tracks.column("agent_id").to_pylist())
    w.validated()
    assert len(rec.window(1e6, 2e6)) == 0
    with pytest.raises(ValueError, match="before its start"):
        rec.window(5.0, 1.0)
    with pytest.raises(ValueError, match="finite"):
        rec.window(float("nan"), 1.0)


@pytest.fixture(scope="module")
def sample_rows(rec):
    from samllm.replay.queries import event_queries
    from samllm.samples.config import SampleConfig

    inputs, _truth, _ = event_queries(rec, SampleConfig())
    return inputs.slice(0, 6)


@pytest.mark.parametrize("kind", ["list", "table", "batch", "dataframe"])
def test_predictors_take_tables_and_dataframes(sample_rows, kind):
    given = {
        "list": sample_rows.to_pylist(),
        "table": sample_rows,
        "batch": sample_rows.combine_chunks().to_batches()[0],
        "dataframe": sample_rows.to_pandas(),
    }[kind]
    want = get_predictor("cv").predict(sample_rows.to_pylist())
    got = get_predictor("cv").predict(given)
    assert len(got) == len(want) == 6
    for a, b in zip(got, want, strict=True):
        assert a.intention == b.intention
        np.testing.assert_allclose(a.traj_xy, b.traj_xy)


def test_predictors_name_what_they_cannot_take():
    with pytest.raises(SamllmError, match="not int"):
        get_predictor("ca").predict(42)
    assert isinstance(pa.table({"a": [1]}), pa.Table)


def test_missing_source_is_a_file_not_found_error(tmp_path):
    from samllm.store import load_recording

    missing = tmp_path / "nope.mcap"
    with pytest.raises(FileNotFoundError) as info:
        load_recording(missing)
    err = info.value
    assert isinstance(err, SourceNotFound) and isinstance(err, SourceError) and isinstance(err, OSError)
    assert (
        err.filename == str(missing) and err.errno == 2 and str(err) == f"{missing}: no such file or folder"
    )
    from samllm.converters.highd import read_recording  # noqa: F401
    from samllm.store.mcap_reader import read_mcap

    with pytest.raises(FileNotFoundError, match="file not found"):
        read_mcap(missing)


def test_load_predictions_reads_replays_and_prediction_tables(synthetic_prefix, tmp_path):
    """samllm.load_predictions: a replay MCAP (full or --predictions-only) and a predictions Parquet give the
    same columns and, for the same samples, the same predictions (the replay's map-frame paths turned back
    into the target frame)."""
    import json

    from samllm import load_predictions
    from samllm.cli.main import main

    def run(*args):
        with pytest.raises(SystemExit) as exc:
            main([str(a) for a in args])
        assert exc.value.code == 0

    run("convert", synthetic_prefix, tmp_path / "conv")
    run("dataset", tmp_path / "conv", tmp_path / "ds")
    run("predict", tmp_path / "ds", "-p", "cv", "--split", "all", "-o", tmp_path / "cv.parquet")
    run("replay", tmp_path / "conv" / "01.mcap", tmp_path / "r.mcap", "-p", "cv", "--predictions-only")
    table = load_predictions(tmp_path / "cv.parquet")
    replayed = load_predictions(tmp_path / "r.mcap")
    assert table.column_names == replayed.column_names[: table.num_columns]
    assert replayed.column_names[table.num_columns :] == [
        "recording_id", "agent_id", "t0", "true_intention", "origin_x", "origin_y", "yaw"
    ]  # fmt: skip
    assert json.loads(replayed.schema.metadata[b"samllm.predictor"])["predictor"] == "cv"
    a = {r["sample_id"]: r for r in table.to_pylist()}
    b = {r["sample_id"]: r for r in replayed.to_pylist()}
    common = sorted(set(a) & set(b))
    assert len(common) > 20
    for s in common:
        assert a[s]["intention"] == b[s]["intention"]
        assert np.allclose(
            np.interp(b[s]["traj_t"], a[s]["traj_t"], a[s]["traj_x"]), b[s]["traj_x"], atol=2e-3
        )
        assert np.allclose(
            np.interp(b[s]["traj_t"], a[s]["traj_t"], a[s]["traj_y"]), b[s]["traj_y"], atol=2e-3
        )
    with pytest.raises(SourceNotFound):
        load_predictions(tmp_path / "missing.mcap")
    (tmp_path / "x.parquet").write_text("junk")
    with pytest.raises(SourceError, match="not a predictions table"):
        load_predictions(tmp_path / "x.parquet")
    with pytest.raises(SourceError, match="not a samllm replay file|cannot read replay"):
        load_predictions(tmp_path / "conv" / "01.mcap")


def test_agent_ids_iteration_scene_and_a_short_prediction_repr(rec, sample_rows):
    ids = rec.agent_ids
    assert ids == sorted(ids) and len(ids) == rec.agents.num_rows
    first = next(iter(rec))
    assert first.agent_ids == [ids[0]] and len(first) == int(
        np.sum(rec.tracks.column("agent_id").to_numpy() == ids[0])
    )
    t = rec.tracks.column("t").to_numpy()
    mid = float(t[len(t) // 2])
    scene = rec.scene_at(mid + 0.4 / rec.frame_rate)  # nearest frame: the one at `mid`
    assert set(scene.column("t").to_pylist()) == {mid}
    assert scene.num_rows == int(np.sum(t == mid))
    with pytest.raises(ValueError, match="outside its states"):
        rec.scene_at(float(t[-1]) + 10)
    pred = get_predictor("cv").predict(sample_rows.to_pylist())[0]
    text = repr(pred)
    assert text.startswith("Prediction(") and "tokens" in text and "\n" not in text and len(text) < 200


def test_loading_a_replay_as_a_recording_says_what_it_left_out(synthetic_recording, tmp_path, caplog):
    import logging

    from samllm import load_recording
    from samllm.replay import replay
    from samllm.store import save_mcap

    src = save_mcap(synthetic_recording, tmp_path / "in.mcap")
    replay(src, tmp_path / "r.mcap", get_predictor("cv"), limit=3)
    with caplog.at_level(logging.INFO, logger="samllm"):
        rec = load_recording(tmp_path / "r.mcap")
    assert rec.tracks.num_rows == synthetic_recording.tracks.num_rows
    note = " ".join(r.getMessage() for r in caplog.records)
    assert "not part of it: /samllm/metrics, /samllm/prediction" in note and "load_predictions" in note
