"""Evaluation metrics on hand-computed numbers, gates, report layout."""

from __future__ import annotations

import numpy as np
import pytest

from samllm.errors import SamllmError
from samllm.evaluate import EvalSet, check_gates, evaluate, markdown_report, parse_gates


def make_set(name="p"):
    # 4 samples: 2 keep, 1 left, 1 right; predicted keep, left(wrong), left, unparsed.
    true = np.array([0, 0, 1, 2])
    pred = np.array([0, 1, 1, -1])
    gt = np.zeros((4, 4, 2))
    gt[..., 0] = np.arange(1, 5) * 30.0
    pr = gt.copy()
    pr[0, :, 1] += [0.1, 0.2, 0.3, 0.4]  # keep sample 0: lateral errors 0.1..0.4
    pr[1, :, 1] -= [0.3, 0.3, 0.3, 0.3]
    pr[2, :, 0] += [1.0, 2.0, 2.0, 4.0]  # left: longitudinal errors only
    pr[3] = np.nan  # unparsed: no trajectory
    return EvalSet(
        name,
        true,
        pred,
        pr,
        gt,
        latency_s=np.array([0.1, 0.2, 0.3, 0.4]),
        tokens=np.array([10, 12, 14, 0]),
        parse_ok=np.array([True, True, True, False]),
    )


def test_metrics_match_hand_computation():
    r = evaluate(make_set())
    assert r["overall_accuracy"] == pytest.approx(0.5)
    assert r["classes"]["keep"]["accuracy"] == pytest.approx(0.5)
    assert r["classes"]["left"]["accuracy"] == 1.0 and r["classes"]["right"]["accuracy"] == 0.0
    keep = r["classes"]["keep"]
    assert keep["lat_rmse_at"][0] == pytest.approx(np.sqrt((0.1**2 + 0.3**2) / 2))
    assert keep["lat_rmse_at"][3] == pytest.approx(np.sqrt((0.4**2 + 0.3**2) / 2))
    pooled = np.sqrt(np.mean(np.r_[[0.1, 0.2, 0.3, 0.4], [0.3] * 4] ** 2))
    assert keep["lat_rmse"] == pytest.approx(pooled)
    assert r["classes"]["left"]["lon_rmse_at"] == pytest.approx([1.0, 2.0, 2.0, 4.0])
    assert r["classes"]["left"]["lat_rmse"] == 0.0
    assert r["classes"]["right"]["lat_rmse"] is None  # its only sample has no trajectory
    assert r["parse_failures"] == 1 and r["without_trajectory"] == 1
    assert r["confusion"]["counts"] == [[1, 1, 0, 0], [0, 1, 0, 0], [0, 0, 0, 1]]
    assert r["time_per_sample_ms"] == pytest.approx(250.0)
    assert r["lc_lat_rmse_last"] == 0.0 and r["keep_lat_rmse_last"] == pytest.approx(np.sqrt(0.125))
    # 95 % Wilson intervals: keep 1/2, overall 2/4
    assert r["classes"]["keep"]["accuracy_ci95"] == pytest.approx([0.0945, 0.9055], abs=1e-4)
    assert r["overall_accuracy_ci95"] == pytest.approx([0.1500, 0.8500], abs=1e-4)


def test_wilson_intervals_and_the_report_cells():
    """Known Wilson intervals (7/7 and 0/88 are where a normal approximation fails); a baseline's tokens are
    n/a and its microseconds '<0.1', not 0.0; the report says where its figures come from."""
    from samllm.evaluate.metrics import wilson
    from samllm.evaluate.report import markdown_report

    assert wilson(7, 7) == pytest.approx([0.6457, 1.0], abs=1e-4)
    assert wilson(0, 88) == pytest.approx([0.0, 0.0418], abs=1e-4)
    assert wilson(169, 266) == pytest.approx([0.5759, 0.6909], abs=1e-4) and wilson(0, 0) is None
    es = make_set()
    es.tokens, es.latency_s = np.zeros(4), np.full(4, 2e-6)
    es.meta = {"adapter_sha256": "sha256:" + "ab" * 32, "format": "sam", "mode": "events"}
    r = evaluate(es)
    assert r["tokens_per_sample"] is None
    md = markdown_report([r], inputs=["a.mcap"])
    row = next(line for line in md.splitlines() if line.startswith(f"| {r['predictor']} | 50.00"))
    assert row.endswith("| <0.1 | n/a |")
    assert "- inputs: `a.mcap`" in md and "adapter sha256:abababababab..." in md and "format sam" in md
    assert f"| {r['predictor']} | 50.0 [9.5, 90.5] (2) |" in md


def test_gates():
    r = evaluate(make_set())
    assert parse_gates("acc=0.4,lat4=0.1") == {"acc": 0.4, "lat4": 0.1}
    assert check_gates(r, {"acc": 0.4, "lat4": 0.1}) == []
    failed = check_gates(r, {"acc": 0.6, "acc_right": 0.5, "parse": 0.9})
    assert len(failed) == 3 and "acc = 0.5000, gate >= 0.6" in failed[0]
    with pytest.raises(SamllmError, match="bad gate 'accuracy=1'"):
        parse_gates("accuracy=1")
    with pytest.raises(SamllmError, match="needs a number"):
        parse_gates("acc=high")
    # Each of these would let a CI run pass without its check.
    for text, match in (
        ("acc=nan", "finite"),
        ("lat4=inf", "finite"),
        ("acc=0.9,acc=0.1", "given twice"),
        ("", "empty gate list"),
        ("  ", "empty gate list"),
    ):
        with pytest.raises(SamllmError, match=match):
            parse_gates(text)
    assert parse_gates(None) == {}
    assert check_gates(dict(r, overall_accuracy=float("nan")), {"acc": 0.1})  # a NaN figure fails


def test_markdown_report_has_paper_tables():
    r1, r2 = evaluate(make_set("llm")), evaluate(make_set("cv"))
    md = markdown_report([r1, r2])
    assert "| llm | 50.00 |" in md and "| cv | 50.00 |" in md
    assert "Keep Lane (2) Acc" in md and "| 4s | Lateral |" in md
    assert "## Confusion matrix: llm" in md
    assert "different samples" not in md


def test_report_counts_per_predictor_when_they_were_scored_on_different_samples():
    """Header counts from the first predictor would mislabel the others (issue: "Keep Lane (2850)" shown for
    a predictor scored on 150): each row then carries its own counts, and the report warns."""
    import dataclasses

    full = make_set("ca")
    part = dataclasses.replace(
        full,
        name="cv",
        true_intention=full.true_intention[1:],
        pred_intention=full.pred_intention[1:],
        pred_xy=full.pred_xy[1:],
        true_xy=full.true_xy[1:],
        latency_s=full.latency_s[1:],
        tokens=full.tokens[1:],
        parse_ok=full.parse_ok[1:],
    )
    md = markdown_report([evaluate(full), evaluate(part)])
    assert "Keep Lane (2)" not in md and "| Method | n (keep/left/right) | Keep Lane Acc |" in md
    assert "| ca | 2/1/1 |" in md and "| cv | 1/1/1 |" in md
    assert "scored on different samples" in md


def test_plots_are_written(tmp_path):
    pytest.importorskip("matplotlib")
    from samllm.evaluate.plots import write_plots

    s = make_set()
    s.sam_params = np.array([[np.nan] * 4, [3.7, 5.0, 0.4, 0.1], [3.6, 4.5, 0.5, -0.2], [np.nan] * 4])
    paths = write_plots([s], [evaluate(s)], tmp_path)
    assert {p.name for p in paths} == {"sam_params.png", "error_vs_horizon.png", "trajectories.png"}
    assert all(p.stat().st_size > 5000 and p.read_bytes()[:4] == b"\x89PNG" for p in paths)
    # with the dataset's true fits the SAM plot sets each parameter against its truth (four panels, wider)
    clusters = (tmp_path / "sam_params.png").stat().st_size
    s.true_sam = np.array([[np.nan] * 4, [3.5, 4.8, 0.5, 0.0], [-3.5, 4.0, -0.4, 0.1], [np.nan] * 4])
    (tmp_path / "fits").mkdir()
    write_plots([s], [evaluate(s)], tmp_path / "fits")
    from PIL import Image

    w_fits = Image.open(tmp_path / "fits" / "sam_params.png").size[0]
    w_clusters = Image.open(tmp_path / "sam_params.png").size[0] if clusters else 0
    assert w_fits > 1.4 * w_clusters


def test_pool_merges_files_of_the_same_predictor():
    from samllm.evaluate.metrics import pool

    a, b, c = make_set("llm"), make_set("llm"), make_set("cv")
    merged = pool([a, c, b])
    assert [m.name for m in merged] == ["llm", "cv"]
    assert len(merged[0].true_intention) == 8 and merged[0].pred_xy.shape == (8, 4, 2)
    r = evaluate(merged[0])
    assert r["classes"]["keep"]["n"] == 4 and r["overall_accuracy"] == pytest.approx(0.5)
