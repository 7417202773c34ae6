"""The command line as a user runs it: outputs, exit codes, messages, no partial output on failure."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from samllm.synthetic import write_synthetic_highd
from tests.highd_fixture import write_tiny

ROOT = Path(__file__).resolve().parents[2]


def samllm(*args, cwd=None):
    return subprocess.run(
        [sys.executable, "-m", "samllm.cli.main", *map(str, args)],
        capture_output=True,
        text=True,
        cwd=cwd,
        timeout=300,
    )


def test_convert_writes_the_documented_layout(tmp_path):
    prefix = write_tiny(tmp_path / "raw")
    res = samllm("convert", prefix, tmp_path / "out")
    assert res.returncode == 0, res.stderr
    out = tmp_path / "out"
    assert sorted(p.name for p in (out / "07").iterdir()) == [
        "agents.parquet",
        "lanes.parquet",
        "recording.json",
        "tracks.parquet",
    ]
    assert (out / "07.mcap").is_file()
    assert sorted(p.name for p in out.iterdir()) == ["07", "07.mcap"]  # no temporary leftovers


def test_convert_to_only_one_format(tmp_path):
    prefix = write_tiny(tmp_path / "raw")
    assert samllm("convert", prefix, tmp_path / "pq", "--to", "parquet").returncode == 0
    assert sorted(p.name for p in (tmp_path / "pq").iterdir()) == ["07"]
    assert samllm("convert", prefix, tmp_path / "mc", "--to", "mcap").returncode == 0
    assert sorted(p.name for p in (tmp_path / "mc").iterdir()) == ["07.mcap"]


def test_convert_dataset_folder_with_selection(tmp_path):
    for rid in (1, 2, 3, 4):
        write_synthetic_highd(tmp_path / "ds", recording_id=rid, num_vehicles=4, num_frames=300, seed=rid)
    res = samllm("convert", tmp_path / "ds", tmp_path / "out", "--recordings", "1-2,4", "--to", "parquet")
    assert res.returncode == 0, res.stderr
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == ["01", "02", "04"]
    assert "converted 3 recording(s)" in res.stdout


def test_bad_input_exit_code_message_and_nothing_written(tmp_path):
    prefix = write_tiny(tmp_path / "raw")
    p = prefix.parent / "07_tracks.csv"
    p.write_text(p.read_text().replace("-30.0", "oops", 1))
    res = samllm("convert", prefix, tmp_path / "out")
    assert res.returncode == 2
    assert "07_tracks.csv:2" in res.stderr and "column 'xVelocity'" in res.stderr and "'oops'" in res.stderr
    assert not (tmp_path / "out").exists() or list((tmp_path / "out").iterdir()) == []


def test_bad_recording_list(tmp_path):
    prefix = write_tiny(tmp_path / "raw")
    res = samllm("convert", prefix.parent, tmp_path / "out", "--recordings", "3-x")
    assert res.returncode == 2 and "bad recording list" in res.stderr


def test_missing_input(tmp_path):
    res = samllm("convert", tmp_path / "nope", tmp_path / "out")
    assert res.returncode == 2 and "no such file or folder" in res.stderr


def test_info_on_raw_parquet_and_mcap(tmp_path):
    prefix = write_synthetic_highd(tmp_path / "raw", num_vehicles=30, num_frames=1500, seed=5)
    assert samllm("convert", prefix, tmp_path / "out").returncode == 0
    summaries = []
    for target in (prefix, tmp_path / "out" / "01", tmp_path / "out" / "01.mcap"):
        res = samllm("info", target, "--json")
        assert res.returncode == 0, res.stderr
        summaries.append(json.loads(res.stdout))
    for s in summaries:
        assert s["agents"] == 30 and s["frame_rate_hz"] == 25.0
        assert sum(s["agents_by_class"].values()) == 30
        assert s["carriageways"]["1"]["lanes"] == 3
        assert s["lane_changes"] == summaries[0]["lane_changes"]
    channels = {c["topic"]: c["messages"] for c in summaries[2]["channels"]}
    assert channels["/tracks"] == channels["/scene"] == summaries[2]["frames_with_data"]
    text = samllm("info", tmp_path / "out" / "01.mcap").stdout
    assert "lane changes" in text and "/scene" in text and "foxglove.SceneUpdate" in text


def test_schema_page_is_generated_from_the_json():
    res = samllm("schema", "--markdown")
    assert res.returncode == 0
    assert (ROOT / "schemas" / "README.md").read_text() == res.stdout, (
        "schemas/README.md is stale: run `samllm schema --markdown > schemas/README.md`"
    )


@pytest.mark.parametrize("args", [["--help"], ["convert", "--help"], ["info", "--help"]])
def test_help(args):
    res = samllm(*args)
    assert res.returncode == 0 and "Usage:" in res.stdout


def test_convert_a_ros_bag_by_content(tmp_path):
    pytest.importorskip("rosbags")
    from tests.rosbag_fixtures import known_recording, write_bag

    rec = known_recording(tmp_path / "known", num_vehicles=6, num_frames=200)
    bag = write_bag(rec, tmp_path / "drive.bag", storage="ros1", msgtype="derived")
    res = samllm("convert", bag, tmp_path / "out")
    assert res.returncode == 0, res.stderr
    produced = sorted(p.name for p in (tmp_path / "out").iterdir())
    assert len(produced) == 2 and any(p.endswith(".mcap") for p in produced)
    info = json.loads(samllm("info", tmp_path / "out" / produced[0], "--json").stdout)
    assert info["agents"] == rec.agents.num_rows and info["source"] == "rosbag1"
    garbage = tmp_path / "not_a_bag.bag"
    garbage.write_bytes(b"#ROSBAG V2.0\n" + b"\x00" * 50)
    res = samllm("convert", garbage, tmp_path / "out2")
    assert res.returncode == 2 and "not_a_bag.bag" in res.stderr


def test_info_check_on_the_sample_and_a_planted_error(tmp_path):
    res = samllm("info", ROOT / "sample", "--check")
    assert res.returncode == 0, res.stdout + res.stderr
    assert res.stdout.count("check       ok") == 2
    prefix = write_tiny(tmp_path / "raw")
    meta = prefix.parent / "07_tracksMeta.csv"
    meta.write_text(
        meta.read_text().replace(
            "1,4.0,2.0,1,5,5,Car,1,4.8,-30.0,-30.0,-30.0,25.0,1.2,9.5,0",
            "1,4.0,2.0,1,5,5,Car,1,4.8,-30.0,-30.0,-30.0,25.0,1.2,9.5,2",
        )
    )
    res = samllm("info", prefix, "--check")
    assert res.returncode == 1
    assert "numLaneChanges disagrees with laneId changes" in res.stdout and "id 1: 2 vs 0" in res.stdout


def test_sample_names_the_embedded_sample_outside_a_checkout(tmp_path, monkeypatch):
    """The README's `samllm convert sample out/` must work from any folder (a wheel has no sample/ in the
    working directory); a real `sample` folder there still wins."""
    from samllm.cli.types import INPUT
    from samllm.embedded_sample import sample_dir

    monkeypatch.chdir(tmp_path)
    assert INPUT.convert("sample", None, None) == sample_dir()
    assert INPUT.convert("sample/02", None, None) == sample_dir() / "02"
    (tmp_path / "sample").mkdir()
    assert INPUT.convert("sample/02", None, None) == Path("sample/02")
    (tmp_path / "sample").rmdir()
    from samllm.cli.main import main

    with pytest.raises(SystemExit) as exc:
        main(["convert", "sample/01", str(tmp_path / "out")])
    assert exc.value.code == 0
    assert (tmp_path / "out" / "01.mcap").is_file()  # the embedded recording 01, converted
