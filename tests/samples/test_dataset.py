"""`samllm dataset`: Parquet + JSONL outputs, deterministic split by recording or vehicle, fit report."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from samllm import schema
from samllm.cli.main import main
from samllm.dataset import assign_splits, build_dataset, fit_report, open_inputs
from samllm.errors import SourceError
from samllm.prompts import FORMATS, parse_answer
from samllm.samples.config import SampleConfig
from samllm.synthetic import write_synthetic_highd


@pytest.fixture(scope="module")
def raw(tmp_path_factory) -> Path:
    folder = tmp_path_factory.mktemp("raw")
    for rid in (1, 2, 3, 4):
        write_synthetic_highd(
            folder, recording_id=rid, num_vehicles=70, num_frames=3000, lane_change_share=0.4, seed=rid
        )
    return folder


def run(*args: str) -> int:
    with pytest.raises(SystemExit) as exc:
        main(list(args))
    return exc.value.code


def test_cli_writes_samples_jsonl_and_stats(raw, tmp_path, capsys):
    out = tmp_path / "ds"
    assert run("dataset", str(raw), str(out), "--seed", "3", "--fit-report") == 0
    printed = capsys.readouterr().out
    assert "split by recording" in printed and "best SAM model: consistent" in printed
    table = pq.read_table(out / "samples.parquet")
    schema.conform("samples", table)  # every column documented in schemas/unified.json
    stats = json.loads((out / "stats.json").read_text())
    assert stats["samples"] == table.num_rows > 50
    assert stats["by_intention"]["keep"] == pytest.approx(
        (stats["by_intention"]["left"] + stats["by_intention"]["right"]) * 1836 / 930, abs=4
    )
    assert stats["fit_report"]["best"] == "consistent"
    rep = stats["fit_report"]["models"]
    assert rep["consistent"]["held_out_mean_rmse_m"] < rep["paper"]["held_out_mean_rmse_m"]
    # Split by recording: each recording in exactly one split, all three splits used.
    rec_split = {}
    for r, s in zip(table["recording_id"].to_pylist(), table["split"].to_pylist(), strict=True):
        assert rec_split.setdefault(r, s) == s
    assert set(rec_split.values()) == {"train", "val", "test"}
    lines = 0
    for fmt in FORMATS:
        for split in ("train", "val", "test"):
            for line in (out / "jsonl" / fmt / f"{split}.jsonl").read_text().splitlines():
                obj = json.loads(line)
                assert set(obj) == {
                    "sample_id",
                    "recording_id",
                    "agent_id",
                    "t_ins",
                    "intention",
                    "format",
                    "prompt_style",
                    "messages",
                }
                assert obj["prompt_style"] == "samllm"
                assert rec_split[obj["recording_id"]] == split and obj["format"] == fmt
                assert [m["role"] for m in obj["messages"]] == ["system", "user", "assistant"]
                p = parse_answer(obj["messages"][2]["content"], fmt)
                assert p.ok and p.intention == obj["intention"]
                lines += 1
    assert lines == len(FORMATS) * table.num_rows


def test_same_seed_same_dataset_other_seed_other_keep_samples(raw, tmp_path):
    for name, seed in (("a", "0"), ("b", "0"), ("c", "1")):
        assert run("dataset", str(raw), str(tmp_path / name), "--seed", seed) == 0
    a, b, c = (pq.read_table(tmp_path / n / "samples.parquet") for n in "abc")
    assert a.equals(b)
    assert (tmp_path / "a/jsonl/sam/train.jsonl").read_bytes() == (
        tmp_path / "b/jsonl/sam/train.jsonl"
    ).read_bytes()
    assert set(a["sample_id"].to_pylist()) != set(c["sample_id"].to_pylist())


def test_one_recording_is_split_by_vehicle_never_across(raw):
    n, recs = open_inputs(raw / "01")
    assert n == 1
    table, stats = build_dataset(recs, SampleConfig(seed=5))
    assert stats["split_by"] == "agent"
    seen = {}
    for a, s in zip(table["agent_id"].to_pylist(), table["split"].to_pylist(), strict=True):
        assert seen.setdefault(a, s) == s
    assert len(set(seen.values())) >= 2


def test_split_by_recording_is_deterministic_and_balanced():
    ids = [f"{i:02d}" for i in range(1, 21)]
    t = pa.table({"recording_id": ids, "agent_id": list(range(20))})
    s1, by = assign_splits(t, seed=1, by="recording")
    s2, _ = assign_splits(t, seed=1, by="recording")
    s3, _ = assign_splits(t, seed=2, by="recording")
    assert by == "recording" and s1.equals(s2) and not s1.equals(s3)
    counts = {k: s1["split"].to_pylist().count(k) for k in ("train", "val", "test")}
    assert counts == {"train": 16, "val": 2, "test": 2}


def test_fit_report_prefers_the_variant_matching_the_data(raw):
    _, recs = open_inputs(raw / "02")
    table, _ = build_dataset(recs)
    rep = fit_report(table)
    assert rep["best"] == "consistent"
    assert rep["models"]["consistent"]["held_out_mean_rmse_m"] < 0.01
    assert all(m["success_rate"] > 0.9 for m in rep["models"].values())
    assert rep["lane_change_samples"] == int(np.sum(table["intention"].to_numpy() > 0))


def test_bad_input_exits_2_with_a_message(tmp_path, capsys):
    assert run("dataset", str(tmp_path / "missing"), str(tmp_path / "out")) == 2
    assert "no such file or folder" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()
    with pytest.raises(SourceError):
        open_inputs(tmp_path)
    assert run("dataset", str(tmp_path), str(tmp_path / "o"), "--mix", "1:2") == 2


def test_simulation_summary_names_the_simulator_settings(tmp_path):
    from samllm.dataset import simulation_summary

    assert simulation_summary(tmp_path) is None
    for rid, lanes, noise in ((31, 2, 0.05), (32, 4, 0.2)):
        cfg = {
            "lanes": lanes,
            "lane_width": 3.5,
            "flow": 2000.0,
            "truck_share": 0.3,
            "position_noise": noise,
            "seed": 7000 + rid,
        }
        (tmp_path / f"{rid}_simulation.json").write_text(json.dumps({"config": cfg}))
    (tmp_path / "33_simulation.json").write_text("{not json")
    text = simulation_summary(tmp_path)
    assert (
        text.startswith("2 simulated recordings")
        and "2/4 lanes" in text
        and "position noise 0.05-0.2 m" in text
    )
