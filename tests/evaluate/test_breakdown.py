"""Results by scene group (|vy| band, lane position, road, offset to the crossing): labels from a known
samples table, figures computed by hand, and `samllm evaluate --by` end to end on imported scenes."""

from __future__ import annotations

import numpy as np
import pyarrow as pa
import pytest

from samllm.cli.main import main
from samllm.errors import SamllmError
from samllm.evaluate import EvalSet
from samllm.evaluate import breakdown as bd

SAMPLES = pa.table(
    {
        "sample_id": ["a", "b", "c", "d", "e", "f"],
        "vy": [0.05, -0.29, 0.31, -0.7, 1.4, None],
        "lane_position": ["rightmost", "middle", "rightmost", "leftmost", None, "middle"],
        "num_lanes": [3, 3, 4, 3, 2, None],
        "lc_offset_s": [None, 0.0, 1.0, 3.9, 2.5, None],
        "intention": [0, 1, 1, 2, 1, 0],
        "class": ["car", "truck", "car", "car", "truck", "car"],
    }
)


def test_labels_of_each_grouping():
    assert bd.labels(SAMPLES, "vy").tolist() == [
        "0-0.3 m/s", "0-0.3 m/s", "0.3-0.6 m/s", "0.6-1 m/s", ">=1 m/s", "unknown"
    ]  # fmt: skip
    assert bd.labels(SAMPLES, "lane").tolist() == [
        "rightmost",
        "middle",
        "rightmost",
        "leftmost",
        "unknown",
        "middle",
    ]
    assert bd.labels(SAMPLES, "road").tolist() == [
        "3 lanes",
        "3 lanes",
        "4 lanes",
        "3 lanes",
        "2 lanes",
        "unknown",
    ]
    assert bd.labels(SAMPLES, "offset").tolist() == ["keep", "0-1 s", "1-2 s", "3-4 s", "2-3 s", "keep"]
    with pytest.raises(SamllmError, match="--by 'speed': expected one of vy, lane"):
        bd.labels(SAMPLES, "speed")


def _set() -> EvalSet:
    true = np.array([0, 1, 1, 2, 1, 0])
    pred = np.array([0, 0, 1, 2, -1, 1])
    gt = np.zeros((6, 4, 2))
    gt[..., 0] = np.arange(1, 5) * 25.0
    pr = gt.copy()
    pr[:, -1, 1] += [0.1, 1.0, 2.0, -3.0, 0.0, 0.2]  # lateral errors at 4 s
    pr[:, -1, 0] += [4.0, 0.0, 0.0, 0.0, 0.0, 2.0]  # longitudinal errors at 4 s
    pr[4] = np.nan  # unparsed
    return EvalSet("p", true, pred, pr, gt, np.zeros(6), np.zeros(6), pred >= 0, sample_ids=list("abcdef"))


def test_breakdown_figures_by_hand():
    es = _set()
    rows = {r["group"]: r for r in bd.breakdown(es, bd.aligned_labels(es, SAMPLES, "vy"))}
    assert list(rows) == ["0-0.3 m/s", "0.3-0.6 m/s", "0.6-1 m/s", ">=1 m/s", "unknown"]
    low = rows["0-0.3 m/s"]  # a keep (right, lon err 4) and a left predicted keep (lat err 1)
    assert low["n"] == 2 and low["accuracy"] == 0.5
    assert low["keep"] == {"n": 1, "accuracy": 1.0} and low["left"] == {"n": 1, "accuracy": 0.0}
    assert low["right"] == {"n": 0, "accuracy": None}
    assert low["lc_lat_rmse_last"] == pytest.approx(1.0) and low["keep_lon_rmse_last"] == pytest.approx(4.0)
    assert rows[">=1 m/s"]["lc_lat_rmse_last"] is None  # its only sample did not parse
    by_lane = {r["group"]: r for r in bd.breakdown(es, bd.aligned_labels(es, SAMPLES, "lane"))}
    assert by_lane["rightmost"]["lc_lat_rmse_last"] == pytest.approx(2.0)
    assert by_lane["middle"]["keep_lon_rmse_last"] == pytest.approx(2.0)
    assert by_lane["middle"]["accuracy"] == 0.0
    table = bd.markdown("lane", {"p": list(by_lane.values())})
    assert "| rightmost | p | 1/1/0 | 1.00 | 1.00 | n/a | 1.000 | 2.00 | 4.00 |" in table


def test_predictions_missing_from_the_samples_are_an_error():
    es = _set()
    with pytest.raises(SamllmError, match="1 prediction\\(s\\) not in the samples, e.g. 'f'"):
        bd.aligned_labels(es, SAMPLES.slice(0, 5), "vy")


def test_evaluate_by_on_imported_scenes(tmp_path, capsys):
    from tests.lcllm_fixture import write_drivex

    def run(*args: str) -> int:
        with pytest.raises(SystemExit) as exc:
            main(list(args))
        return exc.value.code

    ds = tmp_path / "ds"
    assert run("import", "lcllm", str(write_drivex(tmp_path / "s.json")), str(ds)) == 0
    assert run("predict", str(ds), "-p", "cv", "--split", "all", "-o", str(tmp_path / "cv.parquet")) == 0
    capsys.readouterr()
    assert (
        run(
            "evaluate",
            str(tmp_path / "cv.parquet"),
            "--against",
            str(ds),
            "--by",
            "vy",
            "--by",
            "road",
            "--no-plots",
        )
        == 0
    )
    out = capsys.readouterr().out
    # the fixture: left vy 0.7 m/s on 3 lanes, right -0.1 m/s on 4 lanes, keep 0.0 m/s on 2 lanes
    assert "## By vy" in out and "| 0.6-1 m/s | cv | 0/1/0 |" in out and "| 0-0.3 m/s | cv | 1/0/1 |" in out
    assert "## By road" in out and "| 4 lanes | cv | 0/0/1 |" in out
    assert run("evaluate", str(tmp_path / "cv.parquet"), "--by", "vy") == 2
    assert "--by needs --against" in capsys.readouterr().err
