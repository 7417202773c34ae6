"""`replay --json` and `evaluate --json`: one JSON document on stdout that scripts can read."""

from __future__ import annotations

import json
import math
import subprocess
import sys

import pytest

from samllm.synthetic import write_synthetic_highd


def samllm(*args):
    return subprocess.run(
        [sys.executable, "-m", "samllm", *map(str, args)], capture_output=True, text=True, timeout=300
    )


def strict(text: str):
    def no_constants(name):
        raise ValueError(f"non-JSON constant {name}")

    return json.loads(text, parse_constant=no_constants)


@pytest.fixture(scope="module")
def replayed(tmp_path_factory):
    d = tmp_path_factory.mktemp("json")
    prefix = write_synthetic_highd(d, num_vehicles=40, num_frames=2000, seed=3)
    out = d / "r_cv.mcap"
    res = samllm("replay", prefix, out, "--predictor", "cv", "--limit", "6", "--json")
    assert res.returncode == 0, res.stderr
    return out, res


def test_replay_json_summary(replayed):
    out, res = replayed
    s = strict(res.stdout)  # the whole stdout is one document: no text lines around it
    assert s["out"] == str(out) and s["predictor"] == "cv" and s["mode"] == "events"
    assert s["predictions"] == 6 and 1 <= s["stamps"] <= 6
    assert s["predict_s"] >= 0 and s["total_s"] >= s["predict_s"]
    assert math.isclose(s["s_per_prediction"], s["predict_s"] / 6)
    assert s["describe"]["predictor"] == "cv" and s["evaluation"]["samples"] == 6
    assert 0 <= s["evaluation"]["overall_accuracy"] <= 1
    assert "predictions at" not in res.stdout and "replay (cv)" in res.stderr  # progress stays on stderr


def test_evaluate_json_matches_report_json(replayed, tmp_path):
    out, _ = replayed
    res = samllm("evaluate", out, "--json", "--out", tmp_path / "eval", "--no-plots")
    assert res.returncode == 0, res.stderr
    results = strict(res.stdout)
    assert results == json.loads((tmp_path / "eval" / "report.json").read_text())
    assert [r["predictor"] for r in results] == ["cv"] and results[0]["samples"] == 6
    assert "| " not in res.stdout  # no markdown tables


def test_evaluate_json_bad_input_is_exit_2(tmp_path):
    res = samllm("evaluate", tmp_path / "missing.mcap", "--json")
    assert res.returncode == 2 and "missing.mcap" in res.stderr and res.stdout == ""
