"""The time grid, once (issue 25): a replay cut on a 6 s horizon, or on a 2 s one with a 0.5 s history step,
goes samples -> cv predictor -> replay channels / evaluate at the grid's real evaluation times; the metric
keys are named by those times (`running_lat_rmse_1p5s` .. `_6s`) and hold the errors at them. The default
grid keeps its names (`running_lat_rmse_1s` .. `_4s`), so existing files keep their meaning."""

from __future__ import annotations

import json

import jsonschema
import numpy as np
import pytest

from samllm.evaluate.load import from_replay
from samllm.evaluate.metrics import evaluate
from samllm.layout import plotted_metrics
from samllm.predictors import get_predictor
from samllm.replay.channels import running_metrics
from samllm.replay.run import replay
from samllm.samples.config import SampleConfig
from samllm.store import channels
from samllm.store.mcap_reader import open_reader
from samllm.store.mcap_writer import save_mcap
from samllm.timegrid import TimeGrid, time_key

GRIDS = {
    "horizon6": (SampleConfig(horizon_s=6.0), [1.5, 3.0, 4.5, 6.0], ["1p5s", "3s", "4p5s", "6s"]),
    "step0.5": (
        SampleConfig(history_s=2.0, history_step_s=0.5, horizon_s=2.0),
        [0.5, 1.0, 1.5, 2.0],
        ["0p5s", "1s", "1p5s", "2s"],
    ),
}


def test_keys_name_the_times_and_the_default_grid_keeps_its_names():
    assert TimeGrid().eval_keys() == ("1s", "2s", "3s", "4s")
    assert TimeGrid(horizon_s=6.0).eval_keys() == ("1p5s", "3s", "4p5s", "6s")
    assert TimeGrid(gap_s=0.4, horizon_s=6.0).eval_keys() == ("1p9s", "3p4s", "4p9s", "6p4s")
    assert [time_key(t) for t in (0.04, 100.0, 2.0000001)] == ["0p04s", "100s", "2s"]
    assert [f for f, _, _ in plotted_metrics()] == [
        "running_lat_rmse_1s",
        "running_lat_rmse_2s",
        "running_lat_rmse_3s",
        "running_lat_rmse_4s",
        "running_lon_rmse_4s",
    ]
    six = plotted_metrics(TimeGrid(horizon_s=6.0))
    assert [f for f, _, _ in six][-2:] == ["running_lat_rmse_6s", "running_lon_rmse_6s"]
    assert six[0][1] == "lateral RMSE at 1.5 s (m)"


def test_running_metrics_take_their_names_from_the_times():
    # two stamps, one prediction each; errors 1..4 m (lat) and 10..40 m (lon) at the four times
    lat = np.array([[1.0, 2.0, 3.0, 4.0], [3.0, 2.0, 1.0, 0.0]])
    lon = 10 * lat
    ok = np.array([True, True])
    m = running_metrics(np.array([0, 1]), 2, ok, ok, lat, lon, ~ok, np.array([0.5, 1.0, 1.5, 2.0]))
    assert m[1]["running_lat_rmse_0p5s"] == pytest.approx(np.sqrt((1 + 9) / 2))
    assert m[1]["running_lat_rmse_2s"] == pytest.approx(np.sqrt(16 / 2))
    assert m[1]["running_lon_rmse_2s"] == pytest.approx(np.sqrt(1600 / 2))
    assert m[0]["mean_abs_lat_err_2s"] == 4.0 and m[1]["mean_abs_lon_err_2s"] == 0.0
    assert not any(k.endswith("_4s") for k in m[1])
    with pytest.raises(ValueError, match="4 error columns but 3 evaluation times"):
        running_metrics(np.array([0, 1]), 2, ok, ok, lat, lon, ~ok, np.array([1.0, 2.0, 3.0]))


@pytest.fixture(scope="module", params=sorted(GRIDS))
def replayed(request, synthetic_recording, tmp_path_factory):
    cfg, times, keys = GRIDS[request.param]
    d = tmp_path_factory.mktemp("grid")
    src = save_mcap(synthetic_recording, d / "in.mcap")
    out = d / "out.mcap"
    replay(src, out, get_predictor("cv"), mode="events", cfg=cfg)
    msgs: dict[str, list] = {}
    with open(out, "rb") as fh:
        for sch, ch, m in open_reader(fh).iter_messages():
            msgs.setdefault(ch.topic, []).append((sch, json.loads(m.data)))
    return out, times, keys, msgs


def _error_keys(m: dict) -> set[str]:
    return {k for k in m if "rmse" in k or "_err_" in k}


def test_metrics_keys_are_the_grid_s_times_and_validate(replayed):
    _, times, keys, msgs = replayed
    metrics = msgs[channels.METRICS.topic]
    expected = {f"running_lat_rmse_{k}" for k in keys} | {
        f"{name}_{keys[-1]}" for name in ("running_lon_rmse", "mean_abs_lat_err", "mean_abs_lon_err")
    }
    assert all(_error_keys(m) == expected for _, m in metrics)
    for sch, m in metrics[:20]:
        jsonschema.validate(m, json.loads(sch.data))  # the shipped schema accepts the grid's names


def test_predictions_are_evaluated_at_the_grid_s_times(replayed, synthetic_recording):
    """Each evaluated prediction's errors are at the grid's times: the cv path is linear in t (x / t is one
    number), and the truth is the recorded track at t0 + t (interpolated between 25 Hz frames; compared as
    the distance from the start, which the target frame's rotation keeps)."""
    _, times, _, msgs = replayed
    preds = [p for _, m in msgs[channels.PREDICTION.topic] for p in m["predictions"] if p["eval"]]
    assert len(preds) > 20
    xy_of = {
        (r["agent_id"], r["frame"]): np.array([r["x"], r["y"]])
        for r in synthetic_recording.tracks.to_pylist()
    }

    def at(agent: int, tau: float) -> np.ndarray:  # map position at time tau (frame 1 at 0 s, 25 Hz)
        lo, w = divmod(tau * 25 + 1, 1.0)
        if w < 1e-6 or w > 1 - 1e-6:
            return xy_of[(agent, int(round(tau * 25 + 1)))]
        return (1 - w) * xy_of[(agent, int(lo))] + w * xy_of[(agent, int(lo) + 1)]

    for p in preds[::7]:
        ev, agent = p["eval"], p["agent_id"]
        assert ev["t"] == pytest.approx(times)
        speed = np.array(ev["pred_x"]) / np.array(times)
        assert speed == pytest.approx(np.full(4, speed[0]), abs=1e-3)
        for t, tx, ty in zip(times, ev["true_x"], ev["true_y"], strict=True):
            moved = np.hypot(*(at(agent, p["t0"] + t) - at(agent, p["t0"])))
            # 1 cm: the truth is resampled twice (the frames onto t0 + k / 25 s, then onto t), which cuts the
            # corners of a lane change's curve; a wrong time would be metres off
            assert np.hypot(tx, ty) == pytest.approx(moved, abs=0.01)


def test_running_errors_and_evaluate_agree_at_each_time(replayed):
    out, times, keys, msgs = replayed
    last = msgs[channels.METRICS.topic][-1][1]
    preds = [p for _, m in msgs[channels.PREDICTION.topic] for p in m["predictions"] if p["eval"]]
    lat = np.array([p["eval"]["lat_err"] for p in preds])
    lon = np.array([p["eval"]["lon_err"] for p in preds])
    for j, k in enumerate(keys):
        assert last[f"running_lat_rmse_{k}"] == pytest.approx(np.sqrt(np.mean(lat[:, j] ** 2)), abs=1e-3)
    assert last[f"running_lon_rmse_{keys[-1]}"] == pytest.approx(np.sqrt(np.mean(lon[:, -1] ** 2)), abs=1e-3)
    es = from_replay(out)
    assert list(es.times) == pytest.approx(times) and evaluate(es)["times_s"] == pytest.approx(times)
    err = es.pred_xy - es.true_xy
    ok = np.isfinite(err).all(axis=(1, 2))
    for j, k in enumerate(keys):
        assert last[f"running_lat_rmse_{k}"] == pytest.approx(np.sqrt(np.mean(err[ok, j, 1] ** 2)), abs=1e-3)
    # the errors grow with the time: a key named by index would put the last one under another name
    assert last[f"running_lat_rmse_{keys[-1]}"] > last[f"running_lat_rmse_{keys[0]}"]


def test_a_6s_dataset_predicts_and_evaluates_at_its_times(synthetic_prefix, tmp_path):
    """samllm dataset --horizon 6 -> cv predictions -> evaluate: the answer points and the evaluation are at
    1.5, 3, 4.5, 6 s, and the cv positions there are vx * t."""
    from samllm.cli.main import main
    from samllm.evaluate.load import load_any
    from samllm.predictors.run import run_predict
    from samllm.predictors.table import read_predictions

    with pytest.raises(SystemExit) as exc:
        main(["dataset", str(synthetic_prefix), str(tmp_path / "ds"), "--horizon", "6"])
    assert exc.value.code == 0
    out = tmp_path / "cv.parquet"
    run_predict(tmp_path / "ds", "cv", out)
    es = load_any(out, against=tmp_path / "ds")
    assert list(es.times) == [1.5, 3.0, 4.5, 6.0]
    r = evaluate(es)
    assert r["times_s"] == [1.5, 3.0, 4.5, 6.0] and len(r["classes"]["keep"]["lat_rmse_at"]) == 4
    preds, _ = read_predictions(out)
    p = preds[0]
    assert p.traj_t[-1] == pytest.approx(6.0) and p.points is not None and len(p.points) == 4
    vx = p.traj_xy[1, 0] / p.traj_t[1]
    assert p.points[:, 0] == pytest.approx(vx * np.array([1.5, 3.0, 4.5, 6.0]), rel=1e-6)


def test_the_layout_of_a_replay_plots_the_keys_it_wrote(replayed, tmp_path):
    from samllm.cli.main import main
    from samllm.layout import layout_topics, replay_grid

    out, times, keys, msgs = replayed
    assert list(replay_grid(out).eval_times()) == pytest.approx(times)
    layout = tmp_path / "layout.json"
    with pytest.raises(SystemExit) as exc:
        main(["layout", "--recording", str(out), "--out", str(layout)])
    assert exc.value.code == 0
    plotted = layout_topics(json.loads(layout.read_text()))[channels.METRICS.topic]
    assert plotted == {f"running_lat_rmse_{k}" for k in keys} | {f"running_lon_rmse_{keys[-1]}"}
    assert plotted <= set(msgs[channels.METRICS.topic][-1][1])
    assert replay_grid(tmp_path / "layout.json") is None  # not a replay: the default grid's keys
