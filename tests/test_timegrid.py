"""One TimeGrid from the sample config to decoding: answers of a dataset cut with another horizon or gap are
decoded at the times they were written for, adapters record their grid and SAM variant and are decoded with
them, and samples cut on another grid than the model's are refused."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from samllm import sam
from samllm.cli.main import main
from samllm.errors import SamllmError
from samllm.prompts import FORMATS, parse_answer, trajectory_at
from samllm.prompts.render import system_text
from samllm.timegrid import TimeGrid


def run(*args: str) -> int:
    with pytest.raises(SystemExit) as exc:
        main(list(args))
    return exc.value.code


@pytest.fixture(scope="module")
def ds6(synthetic_prefix, tmp_path_factory) -> Path:
    """A dataset cut with a 0.4 s gap and a 6 s horizon, lane changes fitted with the paper's SAM."""
    out = tmp_path_factory.mktemp("grid") / "ds6"
    assert (
        run(
            "dataset",
            str(synthetic_prefix),
            str(out),
            "--gap",
            "0.4",
            "--horizon",
            "6",
            "--sam-model",
            "paper",
        )
        == 0
    )
    return out


def _truth(row: dict, times: np.ndarray) -> np.ndarray:
    t = np.asarray(row["gt_t"], float)
    return np.column_stack([np.interp(times, t, row["gt_x"]), np.interp(times, t, row["gt_y"])])


def test_the_dataset_records_its_grid_and_the_system_prompt_states_it(ds6):
    stats = json.loads((ds6 / "stats.json").read_text())
    assert stats["time_grid"] == {"history_s": 2.0, "history_step_s": 0.4, "gap_s": 0.4, "horizon_s": 6.0}
    line = json.loads((ds6 / "jsonl" / "lc4" / "train.jsonl").read_text().splitlines()[0])
    system = line["messages"][0]["content"]
    assert "from 0.4 s to 6.4 s after now" in system and "(1.9, 3.4, 4.9, 6.4 s)" in system
    # The default grid keeps the text the shipped adapters learned.
    assert "over the next 4 seconds" in system_text("sam") and "(1, 2, 3, 4 s)" in system_text("sam")


@pytest.mark.parametrize("fmt", ["lc4", "lc20", "sam_cv", "sam"])
def test_point_answers_of_another_grid_decode_at_their_times(ds6, fmt):
    from samllm.predictors.run import dataset_grid

    grid = dataset_grid(ds6)
    assert grid == TimeGrid(gap_s=0.4, horizon_s=6.0)
    rows = [r for r in pq.read_table(ds6 / "samples.parquet").to_pylist() if r["intention"] == 0][:20]
    assert len(rows) == 20
    times = grid.eval_times()
    np.testing.assert_allclose(times, [1.9, 3.4, 4.9, 6.4])
    for row in rows:
        parsed = parse_answer(row[f"answer_{fmt}"], fmt, grid=grid)
        assert parsed.ok, parsed.reason
        got = trajectory_at(parsed, times, row["vx"])
        # Written with two decimals: decoded within rounding of the truth (sam_cv adds vx*t back exactly).
        np.testing.assert_allclose(got, _truth(row, times), atol=0.011)
    # Decoded on the default grid (what samllm did before), the same text is metres off.
    wrong = trajectory_at(parse_answer(rows[0][f"answer_{fmt}"], fmt), times, rows[0]["vx"])
    assert np.abs(wrong - _truth(rows[0], times)).max() > 1.0


@pytest.fixture(scope="module")
def adapter6(ds6, tmp_path_factory) -> Path:
    from samllm.finetune import FinetuneConfig, finetune
    from samllm.models import TINY_MODEL

    out = tmp_path_factory.mktemp("a6") / "adapter"
    finetune(
        ds6,
        out,
        FinetuneConfig(
            model=TINY_MODEL,
            dtype="float32",
            rank=4,
            alpha=8,
            format="sam",
            max_steps=1,
            batch_size=2,
            eval_generate=0,
        ),
        progress=False,
    )
    return out


def test_an_adapter_records_its_grid_and_sam_variant_and_decodes_with_them(adapter6):
    from samllm.finetune.adapter import read_meta
    from samllm.models.generate import Generation
    from samllm.predictors.llm import LLMPredictor

    card = read_meta(adapter6)
    assert card["time_grid"]["horizon_s"] == 6.0 and card["time_grid"]["gap_s"] == 0.4
    assert card["sam_model"] == "paper"
    p = LLMPredictor(adapter=adapter6, dtype="float32", device="cpu", retries=0)
    assert p.trained_grid == TimeGrid(gap_s=0.4, horizon_s=6.0) and p.sam_model == "paper"
    assert p.t[-1] == pytest.approx(6.4) and p.describe()["sam_model"] == "paper"
    text = (
        "Thought:\n- Notable features: x\n- Potential behavior: y\nFinal Answer:\n"
        '- Intention: "1: Left lane change"\n- SAM: "W=3.50, D=4.00, v0=0.20, dvx=0.50"'
    )
    import dataclasses

    fields = {f.name: 0 for f in dataclasses.fields(Generation)}  # counters this test does not look at
    gen = Generation(**dict(fields, text=text, token_ids=[], latency_s=0.0, probe_logits=np.zeros((0, 3))))
    parsed = parse_answer(text, "sam", grid=p.grid)
    pred = p._prediction({"sample_id": "s", "vx": 30.0, "vy": 0.0, "ax": 0.0, "ay": 0.0}, gen, parsed, 0.0, 1)
    params = np.array([[3.5, 4.0, 0.2, 0.5]])
    x, y = sam.evaluate("paper", params, p.t, 30.0)
    np.testing.assert_allclose(pred.traj_xy, np.column_stack([x[0], y[0]]), atol=1e-9)
    xc, yc = sam.evaluate("consistent", params, p.t, 30.0)
    assert np.abs(yc[0] - y[0]).max() > 0.1  # the variants differ: decoding with the default would be wrong


@pytest.mark.slow  # > 5 s (the durations list of a full run)
def test_samples_of_another_grid_are_refused_and_replay_uses_the_adapters_grid(
    adapter6, ds6, synthetic_prefix, tmp_path, capsys
):
    from samllm.predictors.run import run_predict

    ds4 = tmp_path / "ds4"
    assert run("dataset", str(synthetic_prefix), str(ds4)) == 0
    with pytest.raises(SamllmError, match="horizon 4 s.*horizon 6 s"):
        run_predict(
            ds4,
            "llm",
            tmp_path / "p.parquet",
            limit=1,
            adapter=adapter6,
            dtype="float32",
            device="cpu",
            retries=0,
            max_new_tokens=4,
        )
    out = tmp_path / "r.mcap"
    assert (
        run(
            "replay",
            str(synthetic_prefix),
            str(out),
            "--adapter",
            str(adapter6),
            "--dtype",
            "float32",
            "--device",
            "cpu",
            "--limit",
            "2",
        )
        == 0
    )
    from mcap.reader import make_reader

    with open(out, "rb") as fh:
        meta = {m.name: dict(m.metadata) for m in make_reader(fh).iter_metadata()}
    assert json.loads(meta["samllm.replay"]["sample_config"])["horizon_s"] == 6.0
    from samllm.evaluate.load import from_replay
    from samllm.evaluate.metrics import evaluate

    es = from_replay(out)
    np.testing.assert_allclose(es.times, [1.9, 3.4, 4.9, 6.4])
    assert evaluate(es)["times_s"] == list(es.times)


def test_files_of_different_grids_are_never_pooled():
    from samllm.evaluate.metrics import EvalSet, pool

    def es(times):
        n = 2
        return EvalSet(
            name="cv",
            true_intention=np.zeros(n, int),
            pred_intention=np.zeros(n, int),
            pred_xy=np.zeros((n, 4, 2)),
            true_xy=np.zeros((n, 4, 2)),
            latency_s=np.zeros(n),
            tokens=np.zeros(n),
            parse_ok=np.ones(n, bool),
            times=times,
        )

    with pytest.raises(SamllmError, match="different time grids"):
        pool([es((1.0, 2.0, 3.0, 4.0)), es((1.5, 3.0, 4.5, 6.0))])


def test_a_card_with_a_broken_grid_or_an_unknown_sam_variant_is_refused():
    from samllm.finetune.adapter import card_grid, card_sam_model

    with pytest.raises(SamllmError, match="horizon_s must be positive"):
        card_grid({"time_grid": {"horizon_s": -1}})
    with pytest.raises(SamllmError, match="sam_model 'nope'"):
        card_sam_model({"sam_model": "nope"})
    assert card_grid({}) == TimeGrid() and card_sam_model({}) == sam.DEFAULT_MODEL
    assert FORMATS  # every format decodes on a grid (parametrised above)
