"""NGSIM files through the command line, found through the samllm.sources entry point: convert, info --check,
stats, dataset and replay on a hand-written file, source options, and a bad cell stopping with nothing
written."""

from __future__ import annotations

import json

import pytest

from tests.cli.test_cli import samllm
from tests.ngsim_fixture import traffic_rows, write_csv, write_txt

RID = "us-101_20050615_0750"


@pytest.fixture(scope="module")
def raw(tmp_path_factory):
    # 18 vehicles over 40 s; three change lanes at 21.5 s: two to NGSIM's lane 1 (left), one to lane 3
    return write_txt(tmp_path_factory.mktemp("ngsim") / "us-101" / "trajectories-0750am.txt", traffic_rows())


@pytest.fixture(scope="module")
def converted(raw, tmp_path_factory):
    out = tmp_path_factory.mktemp("out")
    res = samllm("convert", raw, out)
    assert res.returncode == 0, res.stderr
    assert "converted 1 recording(s)" in res.stdout
    return out


def test_convert_writes_one_recording_per_period(converted):
    assert sorted(p.name for p in converted.iterdir()) == [RID, f"{RID}.mcap"]
    meta = json.loads((converted / RID / "recording.json").read_text())
    assert meta["source"] == "NGSIM" and meta["start_time"] == "07:50" and meta["num_agents"] == 18


def test_info_check_on_the_raw_file_and_the_converted_one(raw, converted):
    for target in (raw, converted / RID, converted / f"{RID}.mcap"):
        res = samllm("info", target, "--check")
        assert res.returncode == 0, res.stdout + res.stderr
        assert "NGSIM" in res.stdout


def test_stats_and_dataset_find_the_lane_changes(raw, converted, tmp_path):
    res = samllm("stats", raw, "--json")
    assert res.returncode == 0, res.stderr
    res = samllm("dataset", converted, tmp_path / "ds")
    assert res.returncode == 0, res.stderr
    assert "left 2, right 1" in res.stdout


def test_replay_a_raw_file_and_a_converted_one(raw, converted, tmp_path):
    for src, out in ((raw, tmp_path / "a.mcap"), (converted / f"{RID}.mcap", tmp_path / "b.mcap")):
        res = samllm("replay", src, out, "-p", "cv", "--limit", "2")
        assert res.returncode == 0, res.stderr
        assert out.is_file()


def test_source_options_reach_the_reader(tmp_path):
    path = write_csv(tmp_path / "export.csv", traffic_rows())  # no Location column, no site in the path
    res = samllm("convert", path, tmp_path / "a", "--to", "parquet")
    assert res.returncode == 0, res.stderr
    assert [p.name for p in (tmp_path / "a").iterdir()] == ["export_20050615_1450"]  # UTC, no site
    res = samllm("convert", path, tmp_path / "b", "--to", "parquet", "--ngsim-location", "us-101")
    assert res.returncode == 0, res.stderr
    assert [p.name for p in (tmp_path / "b").iterdir()] == [RID]
    res = samllm("convert", path, tmp_path / "c", "--rate", "10")
    assert res.returncode == 2 and "--rate is not an option of NGSIM" in res.stderr


def test_bad_cell_exit_code_message_and_nothing_written(tmp_path):
    path = write_csv(tmp_path / "export.csv", traffic_rows(frames=50))
    lines = path.read_text().splitlines()
    cells = lines[41].split(",")
    cells[5] = "far"
    lines[41] = ",".join(cells)
    path.write_text("\n".join(lines) + "\n")
    res = samllm("convert", path, tmp_path / "out")
    assert res.returncode == 2
    assert f"{path}:42, column 'Local_Y': 'far' is not a number" in res.stderr
    assert not (tmp_path / "out").exists() or list((tmp_path / "out").iterdir()) == []
